"""What a user does next, each step in a fresh process: train with the CLI on 2 host
devices, open the run with 1 device, resume and extend it elsewhere, interrupt it at any
moment, aim a failing start at a finished run, resume past a truncated checkpoint."""

import hashlib
import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

import envs
import std3_jax
from benchmarks._common import subprocess_env

TINY = [
    "--total-steps", "700", "--eval-every", "100", "--set", "warmup_steps=500",
    "--set", "eval_episodes=2", "--set", "batch_size=32", "--set", "buffer_size=1000",
    "--set", "actor_hidden=32,32", "--set", "critic_hidden=32,32", "--no-progress",
]  # fmt: skip
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _env(devices: int | None, cache: str, **extra: str) -> dict[str, str]:
    env = subprocess_env(XDG_CACHE_HOME=cache, PYTHONPATH=REPO, **extra)
    if devices is not None:
        env["JAX_NUM_CPU_DEVICES"] = str(devices)
    return env


def _cli(args, cache, devices=2, **extra) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "std3_jax.train", *args],
        capture_output=True,
        text=True,
        env=_env(devices, cache, **extra),
        timeout=600,
    )


def _python(code, cache, devices=1) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=_env(devices, cache),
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
def cache(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("xdg_cache"))


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, cache) -> str:
    """A run trained by the CLI on 2 host devices (sharded run axis)."""
    out = str(tmp_path_factory.mktemp("runs") / "two_devices")
    result = _cli([*TINY, "--variant", "td3,std3_c_adapt", "--seeds", "2", "--out", out], cache)
    assert result.returncode == 0, result.stderr
    assert "std3_c_adapt" in result.stdout  # the summary table
    with open(os.path.join(out, "run.log")) as f:  # what the other-count tests open
        assert "2 of 2 devices (cpu:0, cpu:1), 4 runs on the run axis" in f.read()
    return out


@pytest.mark.parametrize("devices", [None, 3])  # None: plain `python`, JAX's own default
def test_a_run_trained_on_two_devices_opens_in_a_process_with_another_count(
    finished_run, cache, devices
):
    """conftest.py gives *this* process 2 devices; the subprocesses get none of its
    settings (`_env` drops every JAX_/XLA_ variable)."""
    code = f"""
import jax, numpy as np, envs, std3_jax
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
    args = [*TINY, "--variant", "td3,std3_s_lin", "--seeds", "1", "--out", out]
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


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


def _policy_leaves(run: str) -> list:
    import jax

    from std3_jax.rundir import RunDir

    return jax.tree.leaves(RunDir(run).load_policy_tree())


def _start_job(args, cache) -> list[subprocess.Popen]:
    """The 2 processes, of 1 device each, of a local `--distributed` job training `args`."""
    job = ["--distributed", "--coordinator", f"localhost:{_free_port()}", "--num-processes", "2"]
    return [
        subprocess.Popen(
            [sys.executable, "-m", "std3_jax.train", *args, *job, "--process-id", str(index)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(1, cache),
        )
        for index in (0, 1)
    ]


def test_two_processes_of_a_distributed_job_write_the_single_process_run(
    finished_run, cache, tmp_path
):
    """`--distributed` with 2 local processes of 1 device each: the run axis is sharded over
    both, process 0 writes one run directory, and it equals the single-process run on 2
    devices (`finished_run`) bit for bit; a single process then resumes it as any run."""
    out = str(tmp_path / "distributed")
    args = [*TINY, "--variant", "td3,std3_c_adapt", "--seeds", "2", "--out", out]
    processes = _start_job(args, cache)
    outputs = [p.communicate(timeout=600) for p in processes]
    for p, (_, stderr) in zip(processes, outputs):
        assert p.returncode == 0, stderr
    assert "std3_c_adapt" in outputs[0][0]  # process 0 prints the summary table
    assert f"process 1: trained its share; process 0 wrote {out}" in outputs[1][0]
    with open(os.path.join(out, "run.log")) as f:
        assert "2 of 2 devices (cpu:0, cpu:2048) in 2 processes" in f.read()
    for name in ("metrics.csv", "config.json"):
        with open(os.path.join(out, name)) as a, open(os.path.join(finished_run, name)) as b:
            assert a.read() == b.read(), name
    for mine, theirs in zip(_policy_leaves(out), _policy_leaves(finished_run), strict=True):
        np.testing.assert_array_equal(mine, theirs)
    # Opened anywhere: one process with one device extends both runs alike.
    reference = str(tmp_path / "single")
    shutil.copytree(finished_run, reference)
    resumes = [_cli(["--resume", r, "--total-steps", "800", "--no-progress"], cache, 1)
               for r in (out, reference)]  # fmt: skip
    assert all(r.returncode == 0 for r in resumes), [r.stderr for r in resumes]
    with (
        open(os.path.join(out, "metrics.csv")) as a,
        open(os.path.join(reference, "metrics.csv")) as b,
    ):
        assert a.read() == b.read()


def test_a_signal_to_one_process_stops_the_whole_job_after_the_same_round(tmp_path, cache):
    """SIGINT to process 1 of a 2-process job: both stop after the same round and exit 130,
    process 0 has checkpointed it, and one process resumes the run to its end."""
    out = str(tmp_path / "distributed")
    # 20 rounds of 500 steps, so that the job is still training when the signal comes.
    args = ["--total-steps", "10500", "--eval-every", "500", *TINY[4:]]
    args += ["--variant", "td3", "--seeds", "2", "--out", out]
    processes = _start_job(args, cache)
    _wait_for(processes[0], "compiled in")
    metrics = pathlib.Path(out, "metrics.csv")
    # Until process 0 has written a round's rows (or ended, which the asserts then report).
    while processes[0].poll() is None and not (
        metrics.exists() and len(metrics.read_text().splitlines()) > 1
    ):
        time.sleep(0.2)
    processes[1].send_signal(signal.SIGINT)
    errors = [p.communicate(timeout=300)[1] for p in processes]
    assert [p.returncode for p in processes] == [130, 130], errors
    assert "interrupted by SIGINT" in errors[1], errors[1]
    assert (
        "interrupted by a signal to another process of the job: checkpoint of chunk" in (errors[0])
    ), errors[0]
    with open(metrics) as f:
        steps = [int(line.split(",")[0]) for line in f.readlines()[1:]]
    saved = sorted(int(s) for s in os.listdir(os.path.join(out, "checkpoints")) if s.isdigit())
    assert len(steps) == 2 * saved[-1] and saved[-1] < 20  # every row of every saved round
    result = _cli(["--resume", out, "--no-progress"], cache, 1)
    assert result.returncode == 0, result.stderr
    with open(metrics) as f:
        steps = [int(line.split(",")[0]) for line in f.readlines()[1:]]
    assert steps == [s for s in range(1000, 10600, 500) for _ in range(2)]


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
        (["--out", run, *TINY], {}, 3, "is not empty"),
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


def _start(args, cache) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "std3_jax.train", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(2, cache),
    )


def _wait_for(process: subprocess.Popen, text: str) -> list[str]:
    lines = []
    while True:
        line = process.stderr.readline()
        assert line, f"process ended before printing {text!r}: {lines}"
        lines.append(line)
        if text in line:
            return lines


def test_sigint_while_compiling_exits_cleanly_and_truthfully(tmp_path):
    """Four tries, each with an empty compile cache, interrupted 0 to 3 s into the compile
    (or just after it, on a fast machine): exit code 130, no traceback, and the message
    says exactly what is on disk."""
    for attempt, delay in enumerate((0.0, 1.0, 2.0, 3.0)):
        run = str(tmp_path / f"run{attempt}")
        process = _start([*TINY, "--out", run], str(tmp_path / f"cache{attempt}"))
        _wait_for(process, "compiling the training program")
        time.sleep(delay)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=300)
        assert process.returncode == 130, (attempt, err)
        assert "Traceback" not in err and "Segmentation" not in err, err
        message = [line for line in err.splitlines() if line.startswith("interrupted by SIGINT")]
        assert len(message) == 1, err
        checkpoints = os.path.join(run, "checkpoints")
        saved = sorted(int(s) for s in os.listdir(checkpoints) if s.isdigit())
        if "no chunk had finished, so no checkpoint was saved" in message[0]:
            assert saved == [], (message, saved)
        else:
            assert f"checkpoint of chunk {saved[-1]}/2" in message[0], (message, saved)
        with open(os.path.join(run, "config.json")) as f:
            json.load(f)  # the run directory is readable: --resume can continue it


def test_a_second_interrupt_exits_at_once_and_the_run_still_resumes(tmp_path, cache):
    run = str(tmp_path / "run")
    long_chunks = ["--total-steps", "20500", "--eval-every", "10000", *TINY[4:], "--seeds", "1"]
    process = _start([*long_chunks, "--out", run], cache)
    _wait_for(process, "compiled in")
    time.sleep(0.5)
    process.send_signal(signal.SIGINT)
    _wait_for(process, "stopping after the current chunk")
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130 and "exiting now; no chunk had finished" in err, err
    # It did not wait for the chunk in flight (the first interrupt alone would have).
    assert not [s for s in os.listdir(os.path.join(run, "checkpoints")) if s.isdigit()]
    result = _cli(["--resume", run, "--no-progress"], cache)
    assert result.returncode == 0, result.stderr
    with open(os.path.join(run, "metrics.csv")) as f:
        assert len(f.readlines()) == 1 + 2 * 2  # header + 2 chunks × 2 runs


def _wait_until_it_catches(pid: int, signum: int) -> None:
    """Until process `pid` has a handler for `signum` (its SigCgt mask in /proc)."""
    deadline = time.time() + 60
    while time.time() < deadline:
        with open(f"/proc/{pid}/status") as f:
            caught = next(line for line in f if line.startswith("SigCgt:"))
        if int(caught.split()[1], 16) & (1 << (signum - 1)):
            return
        time.sleep(0.005)
    raise AssertionError(f"process {pid} never caught signal {signum}")


@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_a_signal_during_start_up_exits_at_once_in_one_line(name, tmp_path, cache):
    """Within the first second the process is importing JAX and brax: a KeyboardInterrupt
    raised there could crash a C extension or be swallowed by one and train on. The signal
    goes as soon as the CLI's own code runs (its handler shows in /proc: before it, the
    interpreter itself is starting), and half a second later."""
    for delay in (0.0, 0.5):
        run = tmp_path / f"run{delay}"
        process = _start([*TINY, "--out", str(run)], cache)
        _wait_until_it_catches(process.pid, signal.SIGTERM)
        time.sleep(delay)
        process.send_signal(getattr(signal, name))
        _, err = process.communicate(timeout=60)
        assert process.returncode == 130, (delay, err)
        assert err.strip().splitlines() == [
            f"interrupted by {name} before training started; nothing was written"
        ], err
        assert not run.exists()


def _evaluate(args, cache, **extra) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "std3_jax.evaluate", *args],
        capture_output=True,
        text=True,
        env=_env(1, cache, **extra),
        timeout=600,
    )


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
