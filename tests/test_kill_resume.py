"""kill -9 at a random moment of a CLI run, then `--resume`, 20 times: every time the run
completes with one metrics row per (step, variant, seed), the rows of an uninterrupted run
bit for bit (slow: about 10 minutes on 2 cores)."""

import os
import random
import signal
import subprocess
import sys
import time

import pytest
from _suite import child_env

ARGS = [
    "--total-steps", "1500", "--eval-every", "100", "--set", "warmup_steps=500",
    "--set", "eval_episodes=2", "--set", "batch_size=32", "--set", "buffer_size=2000",
    "--set", "actor_hidden=32,32", "--set", "critic_hidden=32,32", "--no-progress",
    "--variant", "td3,std3_c_fix,std3_c_adapt", "--seeds", "2",
]  # fmt: skip
KILLS = 20


def _cli(args: list[str], cache: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "std3_jax.train", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(cache=cache),
    )


def _finish(args: list[str], cache: str) -> subprocess.CompletedProcess:
    process = _cli(args, cache)
    out, err = process.communicate(timeout=600)
    return subprocess.CompletedProcess(args, process.returncode, out, err)


def _metrics(run: str) -> list[str]:
    with open(os.path.join(run, "metrics.csv")) as f:
        return f.read().splitlines()


@pytest.mark.slow
@pytest.mark.e2e
def test_kill_9_at_random_moments_then_resume_gives_the_uninterrupted_rows(tmp_path):
    cache = str(tmp_path / "cache")
    reference = str(tmp_path / "reference")
    started = time.time()
    result = _finish([*ARGS, "--out", reference], cache)
    assert result.returncode == 0, result.stderr
    duration = time.time() - started
    expected = _metrics(reference)
    assert len(expected) == 1 + 10 * 6  # 10 chunks × 6 runs
    moments = random.Random(0).sample(range(1, 1000), KILLS)
    for i, moment in enumerate(moments):
        run = str(tmp_path / f"run{i}")
        process = _cli([*ARGS, "--out", run], cache)
        time.sleep(duration * moment / 1000)
        process.send_signal(signal.SIGKILL)
        process.communicate(timeout=60)
        if os.path.exists(os.path.join(run, "config.json")):
            result = _finish(["--resume", run, "--no-progress"], cache)
        else:  # killed before the run was written: the same command again
            result = _finish([*ARGS, "--out", run], cache)
        assert result.returncode == 0, (i, moment, result.stderr)
        assert "Traceback" not in result.stderr, result.stderr
        assert _metrics(run) == expected, (i, moment)
