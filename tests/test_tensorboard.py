"""TensorBoard scalars (`experiment.run(..., tensorboard=DIR)`, the CLI's --tensorboard):
one event directory per variant and seed, holding every metrics.csv column at its step."""

import glob
import os
import struct

import pytest
from _suite import TINY

from std3_jax import experiment
from std3_jax.host_loop import TENSORBOARD_SCALARS


def _scalars(directory: str) -> dict[tuple[str, int], float]:
    """(tag, step) → value of every scalar in the event files of `directory`, read with the
    TFRecord framing (length, CRC, payload, CRC) and tensorboardX's Event proto."""
    from tensorboardX.proto import event_pb2

    values = {}
    for path in glob.glob(os.path.join(directory, "events.out.tfevents.*")):
        with open(path, "rb") as f:
            data = f.read()
        offset = 0
        while offset < len(data):
            (length,) = struct.unpack("<Q", data[offset : offset + 8])
            payload = data[offset + 12 : offset + 12 + length]
            offset += 12 + length + 4
            event = event_pb2.Event.FromString(payload)
            for value in event.summary.value:
                values[(value.tag, event.step)] = value.simple_value
    return values


def test_every_run_gets_its_scalars_at_each_evaluation(tmp_path):
    out, board = str(tmp_path / "run"), str(tmp_path / "board")
    experiment.run(
        experiment.prepare(TINY, "td3,std3_c_fix", 2, out),
        progress=False,
        make_plots=False,
        tensorboard=board,
    )
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    assert sorted(os.listdir(board)) == ["std3_c_fix", "td3"]
    td3_scalars = [k for k in TENSORBOARD_SCALARS if k != "entropy_coef"]  # SAC's α: SAC only
    for row in rows:
        scalars = _scalars(os.path.join(board, row["variant"], f"seed_{row['seed']}"))
        for key in td3_scalars:
            assert scalars[(key, row["step"])] == pytest.approx(row[key], rel=1e-6), key
    assert len(_scalars(os.path.join(board, "td3", "seed_1"))) == 2 * len(td3_scalars)
