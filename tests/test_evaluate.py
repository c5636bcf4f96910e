"""`python -m std3_jax.evaluate` in a fresh process (another device count than the CLI run
that trained it): the episode table, a rendered episode per kind of env (PNG for the
classic envs, GIF for the highway, Brax's HTML viewer), and one-line errors that list what
the run holds."""

import pytest
from _suite import cli_flags, run_cli

pytestmark = pytest.mark.e2e


def _run(module: str, args: list[str], devices: int):
    return run_cli(args, devices=devices, module=module)


@pytest.mark.parametrize(
    ("env", "extra", "suffix", "magic"),
    [
        ("pendulum", [], "png", b"\x89PNG"),
        ("highway_overtaking", [], "gif", b"GIF8"),
        ("inverted_pendulum", ["--backend", "spring"], "html", b"<!DOCTYPE html>"),
    ],
)
def test_a_cli_run_is_evaluated_and_rendered_in_a_fresh_process(
    env, extra, suffix, magic, request, tmp_path
):
    if env == "pendulum":  # conftest.py's run of td3 and std3_c_adapt × 2 seeds, on 2 devices
        run, variant, length = request.getfixturevalue("cli_run"), "std3_c_adapt", 200
    else:  # 40-step episodes: the highway's are 5 000 steps
        run, variant, length = str(tmp_path / env), "std3_c_fix", 40
        args = ["--env", env, *extra, *cli_flags(episode_length=length)]
        args += ["--variant", f"td3,{variant}", "--seeds", "2", "--out", run]
        trained = _run("std3_jax.train", args, devices=2)
        assert trained.returncode == 0, trained.stderr[-3000:]
    picture = str(tmp_path / f"episode.{suffix}")
    args = [run, "--variant", variant, "--seed", "1", "--episodes", "3", "--render", picture]
    result = _run("std3_jax.evaluate", args, devices=1)
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.splitlines()
    assert lines[0] == f"{env}: {variant}, seed 1, 3 deterministic episodes"
    rows = [line.split() for line in lines[2:5]]
    assert [r[0] for r in rows] == ["0", "1", "2"]
    assert all(1 <= int(r[1]) <= length for r in rows)  # steps, up to the episode length
    assert lines[5].startswith("pooled: return ") and "roughness" in lines[5]
    with open(picture, "rb") as f:
        assert f.read(len(magic)) == magic
    if env == "pendulum":  # bad arguments: one line that lists what the run has
        for bad, message in [
            (
                ["--variant", "std3_s_lin"],
                f"no variant 'std3_s_lin' in the run; it has: td3, {variant}",
            ),
            (["--variant", "td3", "--seed", "7"], "no seed 7 in the run; its seeds are [0, 1]"),
            ([], f"several variants; pass --variant (variant= in Python), one of: td3, {variant}"),
            (["--variant", "td3", "--render", "x.gif"], "writes a .png file"),
            (["--variant", "td3", "--render", ""], "--render must be a non-empty path"),
            (["--variant", "td3", "--render", "/no/such/dir/x.png"], "does not exist"),
            (["--variant", "td3", "--render", str(tmp_path / "d.png")], "is a directory"),
            (["--variant", "td3", "--episodes", "1000000"], "--episodes must be in [1, 10000]"),
        ]:
            (tmp_path / "d.png").mkdir(exist_ok=True)
            failed = _run("std3_jax.evaluate", [run, *bad], devices=1)
            assert failed.returncode == 2 and "Traceback" not in failed.stderr, failed.stderr
            assert message in failed.stderr.strip().splitlines()[-1], failed.stderr
