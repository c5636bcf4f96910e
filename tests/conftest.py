"""Shared test setup: a persistent compilation cache for the session and the processes it
starts, two host devices, the CLI's XLA:CPU options, and the CLI run several files open.

Most tests compile the same small programs (tests/_suite.py's `TINY`); with the cache each
compiles once.
"""

import os
import subprocess
import sys

# The suite runs on two pytest-xdist workers: on a GPU machine neither may take 75 % of its
# memory up front.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import jax  # noqa: E402
import pytest  # noqa: E402
from _suite import (  # noqa: E402
    COMPILE_CACHE,
    TINY,
    TINY_FLAGS,
    XDG_CACHE,
    child_env,
    link_xdg_cache,
    once_per_session,
    suite_xla_flags,
)

from std3_jax import runtime  # noqa: E402

# The suite's optimisation level (tests/_suite.py) and the CLI's XLA:CPU options for every
# in-process test, before any test starts the backend: else the CLI's would hold in a worker
# only if a CLI test ran first in it, and a run's last bits (a borderline learning check
# among them) would depend on which tests shared its worker.
os.environ["XLA_FLAGS"] = suite_xla_flags(os.environ.get("XLA_FLAGS"))
runtime.use_xla_cpu_flags()

# The suite's compile-cache options: every program, however quick to compile, is kept.
_SUITE_OPTIONS = {
    "jax_compilation_cache_dir": COMPILE_CACHE,
    "jax_persistent_cache_min_compile_time_secs": 0.0,
    "jax_persistent_cache_min_entry_size_bytes": 0,
}
for _name, _value in _SUITE_OPTIONS.items():
    jax.config.update(_name, _value)
_SUITE_XLA_FLAGS = os.environ.get("XLA_FLAGS")
# Two host devices, as the CLI uses on a 2-core machine: experiment tests run sharded.
jax.config.update("jax_num_cpu_devices", 2)
# Every process the suite starts inherits XDG_CACHE_HOME (`subprocess_env` keeps it): the CLIs
# there, and `train.main` / `evaluate.main` here, compile into the same cache as this process.
link_xdg_cache()
os.environ["XDG_CACHE_HOME"] = XDG_CACHE


def _suite_settings() -> None:
    for name, value in _SUITE_OPTIONS.items():
        jax.config.update(name, value)
    if _SUITE_XLA_FLAGS is None:
        os.environ.pop("XLA_FLAGS", None)
    else:
        os.environ["XLA_FLAGS"] = _SUITE_XLA_FLAGS


@pytest.fixture(autouse=True)
def _keep_the_suite_cache_options():
    """The CLI's and the paper benchmarks' `main` set up the process as a user's run does:
    the compile cache's options (a 1 s minimum compile time among them) and `XLA_FLAGS`.
    Each test starts and ends with the suite's, also after a module fixture that ran a
    `main` before its first test: else the rest of that worker kept no quick program, and
    its programs' keys in the cache depended on which files had run before (a miss when
    xdist schedules them otherwise, or a file runs alone)."""
    _suite_settings()
    yield
    _suite_settings()


@pytest.fixture(scope="session")
def cli_run(tmp_path_factory) -> str:
    """A run trained by the CLI in a fresh process on 2 host devices (4 runs on a sharded run
    axis: `TINY_FLAGS`, td3 and std3_c_adapt × 2 seeds), once a session, for every file that
    opens, evaluates, resumes or extends one (tests/test_cli_process.py, test_cli_jobs.py,
    test_evaluate.py). Read it in place; copy it before changing anything."""

    def build(out: str) -> None:
        result = subprocess.run(
            [sys.executable, "-m", "std3_jax.train", *TINY_FLAGS, "--variant", "td3,std3_c_adapt",
             "--seeds", "2", "--out", out],
            capture_output=True,
            text=True,
            env=child_env(devices=2),
            timeout=600,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        assert "std3_c_adapt" in result.stdout  # the summary table
        with open(os.path.join(out, "run.log")) as f:  # what the other-count tests open
            assert "2 of 2 devices (cpu:0, cpu:1), 4 runs on the run axis" in f.read()

    return once_per_session(tmp_path_factory, "cli_run", build)


@pytest.fixture(scope="session")
def td3_run(tmp_path_factory) -> str:
    """`TINY`'s td3 × 1 seed trained here (`experiment.run`, one device), once a session,
    for the files that compare with, open or change one (tests/test_runtime.py,
    test_runlock.py, test_trainer.py). Read it in place; copy it before changing anything."""
    from std3_jax import experiment

    def build(out: str) -> None:
        experiment.run(experiment.prepare(TINY, "td3", 1, out), progress=False, make_plots=False)

    return once_per_session(tmp_path_factory, "td3_run", build)
