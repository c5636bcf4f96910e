"""Presets: `paper` carries SPEC §2's table; `quick` is a smaller, valid budget for every env."""

import pytest

import std3_jax_envs as envs
from std3_jax import presets

# SPEC §2 (the paper's Tables 1, 3, 4): steps, γ, buffer, noise (type, σ), (ρ_m, ρ_M).
PAPER_TABLE = {
    "ant": (1_000_000, 0.98, 200_000, ("gaussian", 0.1), (0.36, 0.4)),
    "hopper": (1_000_000, 0.98, 200_000, ("gaussian", 0.1), (0.04, 0.05)),
    "walker2d": (1_000_000, 0.98, 200_000, ("gaussian", 0.1), (0.16, 0.18)),
    "inverted_double_pendulum": (1_000_000, 0.98, 200_000, ("gaussian", 0.1), (0.08, 0.09)),
    "inverted_pendulum_swingup": (500_000, 0.98, 200_000, ("gaussian", 0.1), (0.08, 0.1)),
    "pendulum": (100_000, 0.98, 200_000, ("gaussian", 0.1), (0.08, 0.1)),
    "mountain_car_continuous": (500_000, 0.99, 1_000_000, ("ou", 0.5), (0.004, 0.005)),
}


@pytest.mark.parametrize("env", sorted(PAPER_TABLE))
def test_paper_preset_is_the_spec_table(env: str) -> None:
    steps, gamma, buffer, (noise_type, sigma), (rho_min, rho_max) = PAPER_TABLE[env]
    config = presets.preset(env, "paper")
    assert (config.total_steps, config.gamma, config.buffer_size) == (steps, gamma, buffer)
    assert (config.noise_type, config.exploration_noise) == (noise_type, sigma)
    assert (config.rho_min, config.rho_max) == (rho_min, rho_max)
    assert config.fix_weight == 0.2  # λ of fix
    assert (config.f_p1, config.lin_max_weight) == (0.6, 0.4)
    assert (config.adapt_init_weight, config.adapt_min_weight, config.adapt_max_weight) == (
        1e-4,
        1e-6,
        1.0,
    )
    assert (config.eval_every, config.eval_episodes) == (5_000, 5)  # k_e, E
    if noise_type == "ou":
        assert config.ou_theta == 0.15


@pytest.mark.parametrize("env", envs.registered_names())
def test_quick_preset_is_a_smaller_valid_budget(env: str) -> None:
    quick, paper = presets.preset(env, "quick"), presets.preset(env, "paper")
    assert quick.warmup_steps + quick.num_chunks * quick.eval_every == quick.total_steps
    assert quick.total_steps < paper.total_steps
    assert quick.num_chunks >= 1
    # Only the budget (and the calibrated thresholds) differ: the method's hyperparameters
    # are the paper's.
    same = ("gamma", "buffer_size", "noise_type", "fix_weight", "f_p1", "lin_max_weight")
    assert all(getattr(quick, k) == getattr(paper, k) for k in same)
    if env not in presets.TD3_ROUGHNESS:
        assert (quick.rho_min, quick.rho_max) == (paper.rho_min, paper.rho_max)


@pytest.mark.parametrize(
    "env, expected, paper_rho_max",
    [
        ("pendulum", (0.11, 0.12), 0.1),
        ("inverted_pendulum_swingup", (0.047, 0.052), 0.1),
        ("mountain_car_continuous", (0.0031, 0.0034), 0.005),
    ],
)
def test_quick_thresholds_are_calibrated_on_td3s_roughness(env, expected, paper_rho_max) -> None:
    quick = presets.preset(env, "quick")
    assert (quick.rho_min, quick.rho_max) == expected
    # sec. 5.2: ρ_M about half of TD3's roughness, ρ_m about 90 % of ρ_M.
    assert quick.rho_max == pytest.approx(presets.TD3_ROUGHNESS[env] / 2, rel=0.05)
    assert quick.rho_min == pytest.approx(0.9 * quick.rho_max, rel=0.05)
    assert presets.preset(env, "paper").rho_max == paper_rho_max  # the paper's Table 1 stays


def test_calibration_rejects_a_non_positive_roughness() -> None:
    with pytest.raises(ValueError, match="positive"):
        presets.calibrated_thresholds(0.0)


def test_unknown_preset_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="valid presets are: paper, quick"):
        presets.preset("pendulum", "fast")


@pytest.mark.parametrize(
    "env, episode, f_p1",
    [
        ("highway_overtaking", 600, 2 / 3),
        ("highway_overtaking_safe", 600, 2 / 3),
        ("highway_driving", 5000, 1 / 3),
    ],
)
def test_highway_paper_preset_is_sections_5_1_and_5_3(env, episode, f_p1) -> None:
    """300 training episodes, one evaluation episode after each, smoothing from f_p1."""
    config = presets.preset(env, "paper")
    assert envs.make(env).episode_length == episode
    assert config.total_steps == 300 * episode and config.eval_every == episode
    assert config.warmup_steps % episode == 0 and config.warmup_steps >= 10_000
    assert config.eval_episodes == 1 and config.f_p1 == f_p1


@pytest.mark.parametrize(
    "env, episode",
    [("highway_overtaking", 600), ("highway_overtaking_safe", 600), ("highway_driving", 5000)],
)
def test_highway_quick_preset_is_whole_episodes_with_an_evaluation_after_each(env, episode):
    """The measured CPU budgets (tests/test_paper_highway.py checks them against the
    committed runs' configs)."""
    quick = presets.preset(env, "quick")
    assert quick.total_steps % episode == 0 and quick.warmup_steps % episode == 0
    assert quick.eval_every == episode and quick.eval_episodes == 1
    assert quick.total_steps < presets.preset(env, "paper").total_steps
