"""Small-budget learning checks. The default one runs in CI; longer ones are `-m slow`."""

import os

import pytest

from std3_jax import experiment
from std3_jax.config import TrainConfig

SMALL_TD3 = TrainConfig(
    env="pendulum",
    total_steps=10_000,
    warmup_steps=1_000,
    eval_every=1_000,
    eval_episodes=5,
    actor_hidden=(64, 64),
    critic_hidden=(64, 64),
    normalize_reward=True,
    use_smoothing=False,  # plain TD3: the regulariser is not compiled
)


def test_td3_learns_pendulum_with_small_nets(tmp_path):
    """3 seeds in one program: at this budget one seed in three may still be learning (the
    last bits of the numerics decide which), so the check is on the median seed."""
    result = experiment.run(
        experiment.prepare(SMALL_TD3, "td3", 3, os.path.join(tmp_path, "td3")),
        progress=False,
        make_plots=False,
    )
    rows = experiment.read_metrics(os.path.join(tmp_path, "td3", "metrics.csv"))
    first, best = [], []
    for seed in range(3):
        mine = [r["eval_return"] for r in rows if r["seed"] == seed]
        first.append(mine[0])
        best.append(max(mine))
    # A random policy scores about -1200 on pendulum; solved is about -150.
    median = sorted(range(3), key=lambda s: best[s])[1]
    assert best[median] > -400, rows
    assert best[median] > first[median] + 300, rows
    assert result["variants"]["td3"]["median_seed_return"] > -600


@pytest.mark.slow
def test_default_run_table(tmp_path):
    """The README claim: TD3 solves pendulum and STD3_C,lin cuts roughness by ≥ 70 %."""
    from std3_jax import presets

    config = presets.preset("pendulum", "quick")
    result = experiment.run(
        experiment.prepare(config, "td3,std3_c_lin", 3, os.path.join(tmp_path, "d")), progress=False
    )
    td3, c_lin = result["variants"]["td3"], result["variants"]["std3_c_lin"]
    assert td3["median_seed_return"] >= -250
    assert c_lin["roughness_mean"] <= 0.3 * td3["roughness_mean"]
    assert abs(c_lin["return_change_pct"]) <= 15


@pytest.mark.slow
def test_sac_learns_pendulum_with_small_nets(tmp_path):
    """SAC (an actor and α update per step), 3 seeds: the median seed's best evaluation of
    its deterministic action is near solved (about −150) within 10 000 steps."""
    config = SMALL_TD3.replace(algorithm="sac", policy_delay=1)
    experiment.run(
        experiment.prepare(config, "sac", 3, os.path.join(tmp_path, "sac")),
        progress=False,
        make_plots=False,
    )
    rows = experiment.read_metrics(os.path.join(tmp_path, "sac", "metrics.csv"))
    best = sorted(max(r["eval_return"] for r in rows if r["seed"] == s) for s in range(3))
    assert best[1] > -400, rows
