"""benchmarks/_pieces.py: what `collect` copies and records for a finished piece."""

import json

from benchmarks import _pieces
from std3_jax.provenance import machine_info

TRAINING_MACHINE = {"processor": "AMD EPYC", "jax_devices": ["cpu:0", "cpu:1"], "cpu_count": 2}


def _piece(work, summary: dict) -> None:
    work.mkdir()
    (work / "metrics.csv").write_text("step,variant\n1000,td3\n")
    (work / "config.json").write_text('{"env": "pendulum"}\n')
    (work / "summary.json").write_text(json.dumps(summary))


def test_collect_records_the_training_machine_not_its_own(tmp_path):
    # Collected by hand from a plain python (one JAX CPU device), the piece trained on two.
    work, dest = tmp_path / "work", tmp_path / "dest"
    _piece(work, {"env": "pendulum", "machine": TRAINING_MACHINE})
    (work / _pieces.PARTIAL_TIMING).write_text('{"wall_s": 100.0}')
    _pieces.collect(str(work), str(dest), 20.04, "python -m std3_jax.train --seeds 6")
    timing = json.loads((dest / "timing.json").read_text())
    assert timing["machine"] == TRAINING_MACHINE
    assert timing["wall_s"] == 120.0 and timing["command"] == "python -m std3_jax.train --seeds 6"
    for name in _pieces.RAW_FILES:
        assert (dest / name).read_text() == (work / name).read_text()


def test_collect_falls_back_to_this_machine_for_a_summary_without_one(tmp_path):
    work, dest = tmp_path / "work", tmp_path / "dest"
    _piece(work, {"env": "pendulum"})
    _pieces.collect(str(work), str(dest), 5.0, "python -m std3_jax.train")
    machine = json.loads((dest / "timing.json").read_text())["machine"]
    expected = machine_info()
    assert machine.keys() == expected.keys()
    assert machine["jax_devices"] == expected["jax_devices"]
