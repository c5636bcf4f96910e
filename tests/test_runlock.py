"""One writer per run directory (`runlock`): a second writer is refused with one line, a
killed writer's lock is taken over with a message, readers take no lock."""

import json
import os
import shutil
import subprocess
import sys
import time

import pytest
from _suite import TINY

from std3_jax import experiment, runlock
from std3_jax.errors import RunDirError
from std3_jax.runlock import RunLock

# Holds DIR's lock in another process until its stdin closes (or it is killed).
HOLDER = """
import sys
from std3_jax.runlock import RunLock
lock = RunLock(sys.argv[1])
lock.acquire()
print("held", flush=True)
sys.stdin.read()
"""


def _hold(directory: str) -> subprocess.Popen:
    process = subprocess.Popen(
        [sys.executable, "-c", HOLDER, directory],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert process.stdout.readline().strip() == "held"
    return process


def test_a_second_lock_is_refused_until_the_first_is_released(tmp_path):
    first, second = RunLock(str(tmp_path)), RunLock(str(tmp_path))
    assert first.acquire() is None and first.held
    with pytest.raises(RunDirError, match=rf"process {os.getpid()} on .* is training it"):
        second.acquire("resume")
    assert runlock.is_held(str(tmp_path))
    first.release()
    assert not runlock.is_held(str(tmp_path))
    assert second.acquire() is None  # released cleanly: nothing to take over
    second.release()


def test_a_killed_writers_lock_is_taken_over_with_a_message(tmp_path):
    holder = _hold(str(tmp_path))
    assert runlock.held_by(str(tmp_path)).startswith(f"process {holder.pid} on ")
    holder.kill()
    holder.wait()
    assert not runlock.is_held(str(tmp_path))  # the OS released it with the process
    lock = RunLock(str(tmp_path))
    message = lock.acquire()
    assert message is not None and f"from process {holder.pid} on " in message
    assert "no longer holds it" in message
    lock.release()


def test_no_lock_is_created_by_a_probe_or_counted_as_a_file_of_the_run(tmp_path):
    assert runlock.held_by(str(tmp_path / "nowhere")) is None
    assert not os.path.exists(tmp_path / "nowhere")
    with RunLock(str(tmp_path / "run")) as lock:
        lock.acquire()
        assert experiment.RunDir(str(tmp_path / "run")).contents() == []


def test_resume_and_overwrite_of_a_run_being_trained_are_refused_and_change_nothing(
    tmp_path, td3_run
):
    out = str(tmp_path / "run")
    shutil.copytree(td3_run, out)  # a finished run of TINY's td3 × 1 seed (conftest.py)
    run_files = experiment.RunDir(out).contents  # every entry but the lock itself
    before = {name: os.path.getmtime(os.path.join(out, name)) for name in run_files()}
    holder = _hold(out)  # as if a training process held it
    try:
        with pytest.raises(RunDirError, match=f"cannot resume {out}: process {holder.pid}"):
            experiment.prepare_resume(out, total_steps=900)
        with pytest.raises(RunDirError, match=f"cannot overwrite {out}: process {holder.pid}"):
            experiment.prepare(TINY, "td3", 1, out, overwrite=True)
        # prepared before the other writer started: refused when it takes the lock
        prepared = experiment.prepare(TINY, "td3", 1, str(tmp_path / "other"))
        prepared.run_dir = experiment.RunDir(out)
        prepared.overwrite = True
        with pytest.raises(RunDirError, match="is training it"):
            experiment.run(prepared, progress=False, make_plots=False)
    finally:
        holder.stdin.close()
        holder.wait()
    after = {name: os.path.getmtime(os.path.join(out, name)) for name in run_files()}
    assert after == before
    # Readers take no lock: a held lock does not stop load_policy.
    holder = _hold(out)
    try:
        experiment.RunDir(out).read_spec()
        from std3_jax import load_policy

        assert load_policy(out, "td3")([0.1, 0.2, 0.3]).shape == (1,)
    finally:
        holder.stdin.close()
        holder.wait()


@pytest.mark.e2e
def test_two_cli_writers_the_second_is_refused_and_the_first_finishes(tmp_path):
    """--resume and --out --overwrite while the CLI trains DIR: both exit 3 with one line;
    the first run finishes with one row per (step, variant, seed). The first compiles cold
    (its own empty cache, not the suite's): it must still be training when the others come."""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache"), "JAX_NUM_CPU_DEVICES": "2"}
    out = str(tmp_path / "run")
    tiny = ["--set", "warmup_steps=500", "--set", "eval_episodes=1", "--set", "batch_size=16",
            "--set", "buffer_size=1000", "--set", "actor_hidden=16", "--set", "critic_hidden=16",
            "--no-progress", "--seeds", "1", "--variant", "td3"]  # fmt: skip
    first = subprocess.Popen(
        [sys.executable, "-m", "std3_jax.train", "--total-steps", "4500",
         "--eval-every", "1000", *tiny, "--out", out],
        stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    while not runlock.is_held(out):  # no clock: a slow machine only waits longer
        assert first.poll() is None, first.communicate()
        time.sleep(0.2)
    for args in (["--resume", out], ["--out", out, "--overwrite", *tiny]):
        second = subprocess.run(
            [sys.executable, "-m", "std3_jax.train", *args],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        assert second.returncode == 3, second.stderr
        lines = [line for line in second.stderr.splitlines() if line.strip()]
        assert "Traceback" not in second.stderr
        assert lines[-1].startswith("error: cannot ") and "is training it" in lines[-1], lines
    _, err = first.communicate(timeout=600)
    assert first.returncode == 0, err
    with open(os.path.join(out, "metrics.csv")) as f:
        rows = f.read().splitlines()[1:]
    keys = [tuple(r.split(",")[:3]) for r in rows]
    assert len(keys) == len(set(keys)) == 4  # 4 chunks × 1 run, none twice
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["config"]["total_steps"] == 4500
    assert not runlock.is_held(out)
