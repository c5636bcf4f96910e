"""benchmarks/terminations.py reads each run's buffer from a CLI-written run directory."""

from __future__ import annotations

from benchmarks import terminations
from std3_jax import experiment
from std3_jax.config import TrainConfig


def test_counts_per_run_from_the_latest_checkpoint(tmp_path):
    config = TrainConfig(
        env="pendulum",
        episode_length=50,
        total_steps=120,
        warmup_steps=60,
        eval_every=30,
        eval_episodes=1,
        batch_size=8,
        buffer_size=100,
        actor_hidden=(8,),
        critic_hidden=(8,),
    )
    out = str(tmp_path / "run")
    experiment.run(config, "td3,std3_c_fix", 2, out, progress=False, make_plots=False)
    report = terminations.terminations(out)
    assert report["checkpoint"] == 2  # the second chunk's
    runs = [(r["label"], r["seed"]) for r in report["runs"]]
    assert runs == [("td3", 0), ("td3", 1), ("std3_c_fix", 0), ("std3_c_fix", 1)]
    # Pendulum's episodes end only by the time limit: truncations, never terminations. The
    # 100-transition buffer has wrapped after 120 steps, so it holds its capacity.
    assert all(r["terminations"] == 0 and r["stored"] == 100 for r in report["runs"])
