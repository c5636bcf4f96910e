"""benchmarks/terminations.py reads each run's buffer from a CLI-written run directory."""

from __future__ import annotations

from counter_env import register_counter_envs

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
    experiment.run(
        experiment.prepare(config, "td3,std3_c_fix", 2, out), progress=False, make_plots=False
    )
    report = terminations.terminations(out)
    assert report["checkpoint"] == 2  # the second chunk's
    runs = [(r["label"], r["seed"]) for r in report["runs"]]
    assert runs == [("td3", 0), ("td3", 1), ("std3_c_fix", 0), ("std3_c_fix", 1)]
    # Pendulum's episodes end only by the time limit: truncations, never terminations. The
    # 100-transition buffer has wrapped after 120 steps, so it holds its capacity, and the
    # warm-up's transitions are gone.
    assert all(r["terminations"] == 0 and r["stored"] == 100 for r in report["runs"])
    assert all(r["in_warmup"] is None for r in report["runs"])


def test_known_counts_on_an_env_that_terminates_every_third_step(tmp_path):
    register_counter_envs()
    config = TrainConfig(
        env="counter_terminates",
        total_steps=40,
        warmup_steps=20,
        eval_every=10,
        eval_episodes=1,
        batch_size=4,
        buffer_size=64,
        actor_hidden=(4,),
        critic_hidden=(4,),
        normalize_obs=False,
        normalize_reward=False,
    )
    out = str(tmp_path / "run")
    experiment.run(experiment.prepare(config, "td3", 1, out), progress=False, make_plots=False)
    (row,) = terminations.terminations(out)["runs"]
    # Episodes of 3 steps: the 20 warm-up steps hold 6 ends, all 40 steps 13.
    assert (row["in_warmup"], row["terminations"], row["stored"]) == (6, 13, 40)
