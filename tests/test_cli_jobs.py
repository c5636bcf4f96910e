"""A CLI run as a job, each process a fresh one: two processes of a `--distributed` job write
the single-process run; a signal stops the whole job after one round; an interrupt at any
moment of a run (while compiling, a second one, during start-up) exits in one line, and the
run resumes."""

import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from _suite import TINY_FLAGS, XDG_CACHE, child_env, cli_flags, run_cli, start_cli

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def cache() -> str:
    """The suite's compile cache: the children compile what another test's did once."""
    return XDG_CACHE


def _cli(args, cache, devices=2, **extra):
    return run_cli(args, cache, devices, **extra)


def _start(args, cache) -> subprocess.Popen:
    return start_cli(args, cache, devices=2)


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
            env=child_env(1, cache),
        )
        for index in (0, 1)
    ]


def test_two_processes_of_a_distributed_job_write_the_single_process_run(cli_run, cache, tmp_path):
    """`--distributed` with 2 local processes of 1 device each: the run axis is sharded over
    both, process 0 writes one run directory, and it equals the single-process run on 2
    devices (conftest.py's `cli_run`) bit for bit; a single process then resumes it as any run."""
    out = str(tmp_path / "distributed")
    args = [*TINY_FLAGS, "--variant", "td3,std3_c_adapt", "--seeds", "2", "--out", out]
    processes = _start_job(args, cache)
    outputs = [p.communicate(timeout=600) for p in processes]
    for p, (_, stderr) in zip(processes, outputs):
        assert p.returncode == 0, stderr
    assert "std3_c_adapt" in outputs[0][0]  # process 0 prints the summary table
    assert f"process 1: trained its share; process 0 wrote {out}" in outputs[1][0]
    with open(os.path.join(out, "run.log")) as f:
        assert "2 of 2 devices (cpu:0, cpu:2048) in 2 processes" in f.read()
    for name in ("metrics.csv", "config.json"):
        with open(os.path.join(out, name)) as a, open(os.path.join(cli_run, name)) as b:
            assert a.read() == b.read(), name
    for mine, theirs in zip(_policy_leaves(out), _policy_leaves(cli_run), strict=True):
        np.testing.assert_array_equal(mine, theirs)
    # Opened anywhere: one process with one device extends both runs alike.
    reference = str(tmp_path / "single")
    shutil.copytree(cli_run, reference)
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
    args = cli_flags(total_steps=10500, eval_every=500)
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
        process = _start([*TINY_FLAGS, "--out", run], str(tmp_path / f"cache{attempt}"))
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
    long_chunks = [*cli_flags(total_steps=20500, eval_every=10000), "--seeds", "1"]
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


def _wait_until_it_catches(process: subprocess.Popen, signum: int) -> None:
    """Until `process` has a handler for `signum` (its SigCgt mask in /proc); an error if it
    ends first. No clock: a slow machine only waits longer."""
    while process.poll() is None:
        with open(f"/proc/{process.pid}/status") as f:
            caught = next(line for line in f if line.startswith("SigCgt:"))
        if int(caught.split()[1], 16) & (1 << (signum - 1)):
            return
        time.sleep(0.005)
    raise AssertionError(f"process {process.pid} ended before it caught signal {signum}")


@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_a_signal_during_start_up_exits_at_once_in_one_line(name, tmp_path, cache):
    """Within the first second the process is importing JAX and brax: a KeyboardInterrupt
    raised there could crash a C extension or be swallowed by one and train on. The signal
    goes as soon as the CLI's own code runs (its handler shows in /proc: before it, the
    interpreter itself is starting), and half a second later."""
    for delay in (0.0, 0.5):
        run = tmp_path / f"run{delay}"
        process = _start([*TINY_FLAGS, "--out", str(run)], cache)
        _wait_until_it_catches(process, signal.SIGTERM)
        time.sleep(delay)
        process.send_signal(getattr(signal, name))
        _, err = process.communicate(timeout=60)
        assert process.returncode == 130, (delay, err)
        assert err.strip().splitlines() == [
            f"interrupted by {name} before training started; nothing was written"
        ], err
        assert not run.exists()
