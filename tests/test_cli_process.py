"""What a user does next, each step in a fresh process: open a run the CLI trained on 2 host
devices with another device count, resume and extend it elsewhere, aim a failing start at a
finished run, resume past a truncated checkpoint. (Distributed jobs and interrupts are in
test_cli_jobs.py; the run itself is conftest.py's `cli_run`, trained once a session.)"""

import hashlib
import json
import os
import shutil
import subprocess
import sys

import jax
import pytest
from _suite import TINY_FLAGS, XDG_CACHE, child_env, run_cli

import std3_jax
import std3_jax_envs as envs

pytestmark = pytest.mark.e2e


def _cli(args, cache, devices=2, **extra):
    return run_cli(args, cache, devices, **extra)


def _python(code, cache, devices=1):
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=child_env(devices, cache),
        timeout=600,
    )


def _tree_digest(path: str) -> dict[str, str]:
    """sha256 of every file under `path` (and the set of directories)."""
    digest = {}
    for root, dirs, files in os.walk(path):
        for name in dirs:
            digest[os.path.relpath(os.path.join(root, name), path) + "/"] = "dir"
        for name in files:
            full = os.path.join(root, name)
            with open(full, "rb") as f:
                digest[os.path.relpath(full, path)] = hashlib.sha256(f.read()).hexdigest()
    return digest


def _error_line(result: subprocess.CompletedProcess) -> str:
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert "Traceback" not in result.stderr, result.stderr
    return lines[-1]


@pytest.fixture(scope="module")
def cache() -> str:
    """The suite's compile cache: the children compile what another test's did once."""
    return XDG_CACHE


@pytest.fixture
def finished_run(cli_run) -> str:
    """`TINY_FLAGS`' td3, std3_c_adapt × 2 seeds trained by the CLI on 2 host devices."""
    return cli_run


@pytest.mark.parametrize("devices", [None, 3])  # None: plain `python`, JAX's own default
def test_a_run_trained_on_two_devices_opens_in_a_process_with_another_count(
    finished_run, cache, devices
):
    """conftest.py gives *this* process 2 devices; the subprocesses get none of its
    settings (`child_env` drops every JAX_/XLA_ variable)."""
    code = f"""
import jax, numpy as np, std3_jax
import std3_jax_envs as envs
assert len(jax.devices()) != 2, jax.devices()
print("devices", len(jax.devices()))
policy = jax.jit(std3_jax.load_policy({finished_run!r}, variant="std3_c_adapt", seed=1))
env = envs.make("pendulum")
state = env.reset(jax.random.PRNGKey(0))
print("first action", repr(float(policy(state.obs)[0])))
for _ in range(5):
    action = policy(state.obs)
    assert action.shape == (1,) and abs(float(action[0])) <= 2.0
    state = env.step(state, action)
print("stepped", float(state.reward))
"""
    result = _python(code, cache, devices=devices)
    assert result.returncode == 0, result.stderr
    assert "stepped" in result.stdout
    # The same policy, opened here on this process's 2 devices, acts the same to the bit.
    policy = jax.jit(std3_jax.load_policy(finished_run, variant="std3_c_adapt", seed=1))
    here = float(policy(envs.make("pendulum").reset(jax.random.PRNGKey(0)).obs)[0])
    assert f"first action {here!r}" in result.stdout, (here, result.stdout)


def test_a_swept_cli_run_opens_by_label_in_a_plain_python_process(cache, tmp_path):
    """A `--sweep` run trained by the CLI on 2 devices, opened from plain `python` (JAX's
    own device count): the spec's sweep and labels, the summary per point, and each point's
    policy by its label."""
    out = str(tmp_path / "swept")
    args = [*TINY_FLAGS, "--variant", "td3,std3_s_lin", "--seeds", "1", "--out", out]
    result = _cli([*args, "--sweep", "lin_max_weight=0.1,0.8"], cache)
    assert result.returncode == 0, result.stderr
    assert "std3_s_lin[lin_max_weight=0.8]" in result.stdout  # the printed table
    assert "× 1 seed over 2 sweep points (3 runs)" in result.stdout  # td3 trained once
    code = f"""
import json, jax, numpy as np, std3_jax
from std3_jax.rundir import RunDir
assert len(jax.devices()) != 2, jax.devices()
spec = RunDir({out!r}).read_spec()
print("labels", spec.labels)
assert spec.sweep == (("lin_max_weight", (0.1, 0.8)),)
summary = json.load(open({out!r} + "/summary.json"))
assert list(summary["variants"]) == spec.labels
obs = jax.numpy.array([0.3, -0.9, 1.7])
actions = [float(jax.jit(std3_jax.load_policy({out!r}, label, 0))(obs)[0]) for label in spec.labels]
assert all(abs(a) <= 2.0 for a in actions), actions
print("actions", actions)
"""
    opened = _python(code, cache, devices=None)
    assert opened.returncode == 0, opened.stderr
    assert (
        "labels ['td3', 'std3_s_lin[lin_max_weight=0.1]', 'std3_s_lin[lin_max_weight=0.8]']"
        in opened.stdout
    )


@pytest.mark.parametrize("devices", [1, 3])
def test_resume_extends_the_run_on_another_device_count(finished_run, cache, tmp_path, devices):
    run = str(tmp_path / "run")
    shutil.copytree(finished_run, run)
    result = _cli(["--resume", run, "--total-steps", "900", "--no-progress"], cache, devices)
    assert result.returncode == 0, result.stderr
    with open(os.path.join(run, "metrics.csv")) as f:
        steps = [int(line.split(",")[0]) for line in f.readlines()[1:]]
    assert steps == [s for s in range(600, 1000, 100) for _ in range(4)]
    with open(os.path.join(run, "summary.json")) as f:
        assert json.load(f)["protocol"]["total_steps"] == 900
    with open(os.path.join(run, "run.log")) as f:  # trained on 2, resumed on `devices`
        resumed = [line for line in f if " resume after chunk " in line]
    assert len(resumed) == 1 and f" of {devices} devices " in resumed[0], resumed


def test_a_finished_run_is_byte_identical_after_failed_starts(finished_run, cache, tmp_path):
    run = str(tmp_path / "run")
    shutil.copytree(finished_run, run)
    before = _tree_digest(run)
    attempts = [
        (["--out", run, *TINY_FLAGS], {}, 3, "is not empty"),
        (["--resume", run, "--set", "gamma=0.5"], {}, 2, "--set cannot change it"),
        (["--resume", run, "--total-steps", "3000000000"], {}, 2, "total_steps must be in"),
        (["--resume", run, "--total-steps", "600"], {}, 2, "can only extend a run"),
        (["--resume", run, "--total-steps", "900"], {"JAX_PLATFORMS": "gpu"}, 4, "JAX could not"),
        (["--out", run, "--overwrite", "--set", "buffer_size=1e9"], {}, 4, "GiB"),
        (["--out", run, "--overwrite", "--set", "gamma=2"], {}, 2, "gamma must be in"),
        (["--resume", run], {}, 0, "is already trained to 700 steps"),
    ]
    for args, extra, code, message in attempts:
        result = _cli(args, cache, **extra)
        assert result.returncode == code, (args, result.stderr)
        assert message in result.stderr + result.stdout, (args, result.stderr)
        assert "Traceback" not in result.stderr
        assert _tree_digest(run) == before, args  # not one byte changed


def test_a_truncated_newest_checkpoint_is_set_aside_and_the_run_resumes_to_the_end(
    finished_run, cache, tmp_path
):
    run = str(tmp_path / "run")
    shutil.copytree(finished_run, run)
    newest = os.path.join(run, "checkpoints", "2")
    for root, _, files in os.walk(newest):
        for name in files:
            with open(os.path.join(root, name), "r+b") as f:
                f.truncate(os.path.getsize(os.path.join(root, name)) // 2)
    result = _cli(["--resume", run, "--total-steps", "800", "--no-progress"], cache)
    assert result.returncode == 0, result.stderr
    assert "checkpoint 2 is unreadable (" in result.stdout + result.stderr
    assert os.listdir(os.path.join(run, "corrupt_checkpoints"))
    with open(os.path.join(run, "metrics.csv")) as f:
        steps = [int(line.split(",")[0]) for line in f.readlines()[1:]]
    assert steps == [s for s in (600, 700, 800) for _ in range(4)]  # chunk 2 recomputed


def test_missing_resume_directory_and_bad_set_type_are_one_line(cache, tmp_path):
    result = _cli(["--resume", str(tmp_path / "nothing")], cache)
    assert result.returncode == 3
    assert _error_line(result) == f"error: cannot resume {tmp_path / 'nothing'}: no such directory"
    result = _cli(["--set", "fix_weight=abc", "--out", str(tmp_path / "x")], cache)
    assert result.returncode == 2
    assert _error_line(result) == "error: fix_weight expects a number, got 'abc'"
    assert not (tmp_path / "x").exists()


def _evaluate(args, cache, **extra):
    return run_cli(args, cache, 1, module="std3_jax.evaluate", **extra)


def test_a_platform_without_a_backend_is_one_line_in_train_and_evaluate(finished_run, cache):
    message = "error: JAX could not start its devices: JAX_PLATFORMS=cuda names a platform"
    for result in (
        _cli(["--resume", finished_run, "--total-steps", "900"], cache, JAX_PLATFORMS="cuda"),
        _evaluate([finished_run, "--variant", "td3"], cache, JAX_PLATFORMS="cuda"),
    ):
        assert result.returncode == 4, result.stderr
        assert _error_line(result).startswith(message), result.stderr


def test_evaluate_of_a_run_whose_config_names_another_env_is_one_line(
    finished_run, cache, tmp_path
):
    run = str(tmp_path / "run")
    shutil.copytree(finished_run, run)
    with open(os.path.join(run, "config.json")) as f:
        meta = json.load(f)
    meta["config"]["env"] = "mountain_car_continuous"  # 2 observations, not pendulum's 3
    with open(os.path.join(run, "config.json"), "w") as f:
        json.dump(meta, f)
    result = _evaluate([run, "--variant", "td3"], cache)
    assert result.returncode == 3, result.stderr
    assert "its policy takes 3 observations and gives 1 actions, but the env" in _error_line(result)
