"""benchmarks/compile_time.py: each program of a run compiled cold, with its figures."""

import sys

import pytest
from _suite import TINY

from benchmarks import compile_time


def test_each_program_is_compiled_and_counted():
    rows = compile_time.measure_programs(TINY, "td3", ["init", "training_step", "env_step"])
    assert [r["program"] for r in rows] == ["init", "training_step", "env_step"]
    for row in rows:
        assert row["compile_s"] > 0 and row["compile_cpu_s"] > 0 and row["trace_lower_s"] > 0
        assert row["fusions"] > 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--program-names", "everything"], "--program-names 'everything': the valid ones"),
        (["--env", "lunar"], "--env 'lunar': not a Table 2 env; valid: pendulum"),
    ],
)
def test_bad_arguments_are_refused_before_anything_compiles(monkeypatch, capsys, argv, message):
    monkeypatch.setattr(sys, "argv", ["compile_time", *argv])
    with pytest.raises(SystemExit) as stop:
        compile_time.main()
    assert stop.value.code == 2
    assert message in capsys.readouterr().err
