"""benchmarks/first_run.py: what it reads from the CLI, and its argument checks."""

import sys

import pytest

from benchmarks import first_run


def test_it_reads_the_line_the_cli_prints_when_the_training_program_is_compiled():
    line = "runs/hopper: compiled in 61.4 s\n"  # experiment._run's log line
    assert float(first_run.COMPILED.search(line).group(1)) == 61.4
    assert first_run.COMPILED.search("compiling the training program …") is None


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--envs", "hopper,lunar"], "--envs 'lunar': the valid ones are"),
        (["--seeds", "0"], "--seeds must be >= 1, got 0"),
    ],
)
def test_bad_arguments_are_refused_before_anything_runs(monkeypatch, capsys, argv, message):
    monkeypatch.setattr(sys, "argv", ["first_run", *argv])
    with pytest.raises(SystemExit) as stop:
        first_run.main()
    assert stop.value.code == 2
    assert message in capsys.readouterr().err
