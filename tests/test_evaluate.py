"""`python -m std3_jax.evaluate` in a fresh process (another device count than the CLI run
that trained it): the episode table, a rendered episode per kind of env (PNG for the
classic envs, GIF for the highway, Brax's HTML viewer), and one-line errors that list what
the run holds."""

import os
import subprocess
import sys

import pytest

from benchmarks._common import subprocess_env

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = [
    "--total-steps", "600", "--eval-every", "100", "--set", "warmup_steps=500",
    "--set", "eval_episodes=1", "--set", "batch_size=16", "--set", "buffer_size=600",
    "--set", "actor_hidden=16", "--set", "critic_hidden=16", "--set", "episode_length=40",
    "--no-progress",
]  # fmt: skip


def _run(module: str, args: list[str], cache: str, devices: int) -> subprocess.CompletedProcess:
    env = subprocess_env(XDG_CACHE_HOME=cache, PYTHONPATH=REPO, JAX_NUM_CPU_DEVICES=str(devices))
    return subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, env=env, timeout=900
    )


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("xdg_cache"))


@pytest.mark.parametrize(
    ("env", "extra", "suffix", "magic"),
    [
        ("pendulum", [], "png", b"\x89PNG"),
        ("highway_overtaking", [], "gif", b"GIF8"),
        ("inverted_pendulum", ["--backend", "spring"], "html", b"<!DOCTYPE html>"),
    ],
)
def test_a_cli_run_is_evaluated_and_rendered_in_a_fresh_process(
    env, extra, suffix, magic, cache, tmp_path
):
    run = str(tmp_path / env)
    args = ["--env", env, *extra, *TINY, "--variant", "td3,std3_c_fix", "--seeds", "2"]
    trained = _run("std3_jax.train", [*args, "--out", run], cache, devices=2)
    assert trained.returncode == 0, trained.stderr[-3000:]
    picture = str(tmp_path / f"episode.{suffix}")
    args = [run, "--variant", "std3_c_fix", "--seed", "1", "--episodes", "3", "--render", picture]
    result = _run("std3_jax.evaluate", args, cache, devices=1)
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.splitlines()
    assert lines[0] == f"{env}: std3_c_fix, seed 1, 3 deterministic episodes"
    rows = [line.split() for line in lines[2:5]]
    assert [r[0] for r in rows] == ["0", "1", "2"]
    assert all(1 <= int(r[1]) <= 40 for r in rows)  # steps, up to the episode length
    assert lines[5].startswith("pooled: return ") and "roughness" in lines[5]
    with open(picture, "rb") as f:
        assert f.read(len(magic)) == magic
    if env == "pendulum":  # bad arguments: one line that lists what the run has
        for bad, message in [
            (
                ["--variant", "std3_s_lin"],
                "no variant 'std3_s_lin' in the run; it has: td3, std3_c_fix",
            ),
            (["--variant", "td3", "--seed", "7"], "no seed 7 in the run; its seeds are [0, 1]"),
            ([], "several variants; pass --variant (variant= in Python), one of: td3, std3_c_fix"),
            (["--variant", "td3", "--render", "x.gif"], "writes a .png file"),
            (["--variant", "td3", "--render", ""], "--render must be a non-empty path"),
            (["--variant", "td3", "--render", "/no/such/dir/x.png"], "does not exist"),
            (["--variant", "td3", "--render", str(tmp_path / "d.png")], "is a directory"),
            (["--variant", "td3", "--episodes", "1000000"], "--episodes must be in [1, 10000]"),
        ]:
            (tmp_path / "d.png").mkdir(exist_ok=True)
            failed = _run("std3_jax.evaluate", [run, *bad], cache, devices=1)
            assert failed.returncode == 2 and "Traceback" not in failed.stderr, failed.stderr
            assert message in failed.stderr.strip().splitlines()[-1], failed.stderr
