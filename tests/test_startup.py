"""benchmarks/startup.py and `runtime.exit_process`, in fresh processes."""

import subprocess
import sys

import pytest

from benchmarks import _common, startup

IMPORTTIME = """\
import time: self [us] | cumulative | imported package
import time:       120 |        120 |   _io
import time:      9000 |     812000 |     ml_dtypes._ml_dtypes_ext
import time:       500 |     830000 |   ml_dtypes
import time:      2000 |    1500000 | jax
import time:        10 |         10 | ml_dtypes
"""


def test_importtime_lines_give_each_modules_first_cumulative_time():
    times = startup.parse_importtime(IMPORTTIME)
    assert times == {
        "_io": 0.00012,
        "ml_dtypes._ml_dtypes_ext": 0.812,
        "ml_dtypes": 0.83,  # listed twice: its first import counts
        "jax": 1.5,
    }


@pytest.mark.parametrize("exit_kind", startup.EXITS)
def test_a_process_splits_into_start_imports_and_exit(exit_kind):
    row = startup.measure(sys.executable, exit_kind)
    assert row["exit"] == exit_kind and row["ml_dtypes"]
    assert row["imported"] == ["jax", "brax", "mujoco"]  # what the CLI imports before training
    assert 0 < row["imports_s"] < row["wall_s"]
    # the child's clocks and the parent's agree: its last line runs before the parent sees
    # the exit, and after the interpreter has started
    assert 0 <= row["exit_s"] < row["wall_s"] and row["start_s"] > 0


def test_an_unknown_exit_is_refused():
    with pytest.raises(ValueError, match="exit must be one of cli, plain"):
        startup.child_code("os._exit")


def test_paired_differences_are_per_round():
    a = [{"wall_s": w, "imports_s": 1.0, "start_s": 0.1, "exit_s": 0.5} for w in (3.0, 4.0, 5.0)]
    b = [{"wall_s": w, "imports_s": 0.5, "start_s": 0.1, "exit_s": 0.1} for w in (2.5, 3.5, 4.0)]
    diff = startup.paired_differences(a, b)
    assert diff["wall_s"] == -0.5 and diff["imports_s"] == -0.5 and diff["exit_s"] == -0.4
    assert diff["wall_s_ci95"][0] <= -0.5 <= diff["wall_s_ci95"][1]


def test_exit_process_flushes_and_returns_the_status():
    code = (
        "import sys\n"
        "from std3_jax import runtime\n"
        "print('to stdout', end='')\n"  # no newline: a buffered line left for the exit
        "sys.stderr.write('to stderr')\n"
        "runtime.exit_process(3)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=_common.subprocess_env(PYTHONPATH=_common.REPO),
    )
    assert result.returncode == 3
    assert result.stdout == "to stdout" and result.stderr == "to stderr"
