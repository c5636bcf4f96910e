"""What a CLI process imports before it trains, and `runtime.exit_process`, in fresh processes.

The timings of both (interpreter start, imports, exit) were measured by `benchmarks/startup.py`,
since removed: docs/performance.md → What a process spends outside training."""

import json
import subprocess
import sys

import pytest

from benchmarks import _common

pytestmark = pytest.mark.e2e

# What `python -m std3_jax.train` imports before it trains: the CLI module itself is light
# (the package loads its names lazily), its `main` imports the trainer and its libraries.
CLI_IMPORTS = "import std3_jax.train, std3_jax.experiment"


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=_common.subprocess_env(PYTHONPATH=_common.REPO),
    )


def test_the_clis_imports_load_jax_brax_and_mujoco():
    code = (
        f"{CLI_IMPORTS}\n"
        "import json, sys\n"
        "print(json.dumps([n for n in ('jax', 'brax', 'mujoco') if n in sys.modules]))\n"
    )
    result = _python(code)
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout.strip().splitlines()[-1]) == ["jax", "brax", "mujoco"]


def test_exit_process_flushes_and_returns_the_status():
    code = (
        "import sys\n"
        "from std3_jax import runtime\n"
        "print('to stdout', end='')\n"  # no newline: a buffered line left for the exit
        "sys.stderr.write('to stderr')\n"
        "runtime.exit_process(3)\n"
    )
    result = _python(code)
    assert result.returncode == 3
    assert result.stdout == "to stdout" and result.stderr == "to stderr"
