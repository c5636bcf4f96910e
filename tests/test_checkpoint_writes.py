"""benchmarks/checkpoint_writes.py: its two arms, its setups and its paired summary."""

from __future__ import annotations

import os

import numpy as np

from benchmarks import checkpoint_writes
from std3_jax.rundir import CheckpointStore


def test_the_arms_switch_every_two_chunks_and_each_repeat_starts_with_the_other():
    first = [checkpoint_writes.arm_of(chunk, 0) for chunk in range(1, 7)]
    assert first == ["background"] * 2 + ["waiting"] * 2 + ["background"] * 2
    assert [checkpoint_writes.arm_of(chunk, 1) for chunk in range(1, 5)] == (
        ["waiting"] * 2 + ["background"] * 2
    )


def test_only_the_waiting_chunks_return_with_the_checkpoint_on_disk(tmp_path):
    store = CheckpointStore(str(tmp_path / "ckpt"), str(tmp_path / "corrupt"))
    blocked: dict[int, float] = {}
    state = {"weights": np.arange(4_000_000, dtype=np.float32)}  # 16 MB: a write that takes time
    with checkpoint_writes.timed_saves(lambda chunk: checkpoint_writes.arm_of(chunk, 1), blocked):
        store.save(1, state, "abc")  # waiting
        assert os.listdir(tmp_path / "ckpt") == ["1"]  # complete: not orbax's temporary name
        store.save(3, state, "abc")  # background
    assert sorted(blocked) == [1, 3] and min(blocked.values()) > 0
    store.close()
    assert sorted(os.listdir(tmp_path / "ckpt")) == ["1", "3"]


def test_timed_saves_puts_the_store_back():
    original = CheckpointStore.save
    with checkpoint_writes.timed_saves(lambda chunk: "waiting", {}):
        assert CheckpointStore.save is not original
    assert CheckpointStore.save is original


def test_the_setups_are_the_readme_run_and_the_peers_run():
    config, variants, seeds = checkpoint_writes.setup("readme")
    assert (config.env, variants, seeds, config.num_chunks) == ("pendulum", "td3,std3_c_lin", 3, 30)
    assert config.use_smoothing  # std3_c_lin needs the smoothing term
    config, variants, seeds = checkpoint_writes.setup("peers")
    assert (variants, seeds, config.total_steps, config.eval_every) == ("td3", 1, 21_000, 1000)
    assert config.num_chunks == 20 and not config.use_smoothing


def _row(repeat: int, chunk: int, period_s: float) -> dict:
    arm = checkpoint_writes.arm_of(chunk, repeat)
    previous = checkpoint_writes.arm_of(chunk - 1, repeat)
    blocked = 0.05 if arm == "background" else 0.3
    return {
        "repeat": repeat,
        "chunk": chunk,
        "arm": arm,
        "previous_arm": previous,
        "period_s": period_s,
        "save_blocked_s": blocked,
    }


def test_summarize_compares_the_second_chunk_of_each_pair_with_its_neighbour():
    # repeat 0: B B W W B B; chunk 2 (B after B), 4 (W after W), 6 (B after B) are compared;
    # chunks 3 and 5 follow the other arm and are left out, however slow.
    periods = {2: 10.0, 3: 99.0, 4: 11.0, 5: 99.0, 6: 10.5}
    rows = [_row(0, chunk, period) for chunk, period in periods.items()]
    report = checkpoint_writes.summarize(rows)
    assert report["arms"]["background"]["chunks"] == 2
    assert report["arms"]["waiting"]["chunks"] == 1
    assert report["arms"]["waiting"]["period_s"] == 11.0
    assert report["arms"]["background"]["period_s"] == 10.25
    # chunk 2 with chunk 4 (-1.0), chunk 6 with chunk 4 (-0.5): median -0.75
    assert report["pairs"] == 2
    assert report["background_minus_waiting_s"] == -0.75
    assert report["background_minus_waiting_fraction"] == round((-1.0 / 11 - 0.5 / 11) / 2, 4)
    assert report["arms"]["waiting"]["save_blocked_s"] == 0.3
