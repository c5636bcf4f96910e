"""Per-environment presets: `paper` (Tables 1, 3, 4 and SPEC §2) and `quick` (CPU budget)."""

from __future__ import annotations

from typing import Any

from std3_jax.config import TrainConfig

PRESETS = ("paper", "quick")

# SPEC §2 table: steps, γ, buffer, noise, and the adaptive thresholds (ρ_m, ρ_M). λ fix = 0.2,
# (f_p1, λ_M) lin = (0.6, 0.4), λ_0 = 1e-4, λ_m = 1e-6, λ_M = 1, k_e = 5000, E = 5 everywhere.
_PAPER: dict[str, dict[str, Any]] = {
    "ant": dict(total_steps=1_000_000, gamma=0.98, buffer_size=200_000, rho_min=0.36, rho_max=0.4),
    "hopper": dict(
        total_steps=1_000_000, gamma=0.98, buffer_size=200_000, rho_min=0.04, rho_max=0.05
    ),
    "walker2d": dict(
        total_steps=1_000_000, gamma=0.98, buffer_size=200_000, rho_min=0.16, rho_max=0.18
    ),
    "inverted_double_pendulum": dict(
        total_steps=1_000_000, gamma=0.98, buffer_size=200_000, rho_min=0.08, rho_max=0.09
    ),
    "inverted_pendulum_swingup": dict(
        total_steps=500_000, gamma=0.98, buffer_size=200_000, rho_min=0.08, rho_max=0.1
    ),
    "pendulum": dict(
        total_steps=100_000, gamma=0.98, buffer_size=200_000, rho_min=0.08, rho_max=0.1
    ),
    "mountain_car_continuous": dict(
        total_steps=500_000,
        gamma=0.99,
        buffer_size=1_000_000,
        noise_type="ou",
        exploration_noise=0.5,
        ou_theta=0.15,
        rho_min=0.004,
        rho_max=0.005,
    ),
}
# The highway (sec. 5.1 and 5.3): 300 training episodes of 600 / 5000 steps, with one
# evaluation episode after every training episode. Table 4's 10 000 warm-up steps, rounded
# up to whole episodes on overtaking (17 × 600) so that the training steps are whole episodes.
# gamma and the buffer are not given for the highway; Table 3's common values are used.
_PAPER.update(
    highway_overtaking=dict(
        total_steps=300 * 600, warmup_steps=17 * 600, eval_every=600, eval_episodes=1, f_p1=2 / 3
    ),
    highway_overtaking_safe=dict(
        total_steps=300 * 600, warmup_steps=17 * 600, eval_every=600, eval_episodes=1, f_p1=2 / 3
    ),
    highway_driving=dict(
        total_steps=300 * 5000, warmup_steps=2 * 5000, eval_every=5000, eval_episodes=1, f_p1=1 / 3
    ),
)
_COMMON_PAPER = dict(
    warmup_steps=10_000,
    eval_every=5_000,
    eval_episodes=5,
    fix_weight=0.2,
    f_p1=0.6,
    lin_max_weight=0.4,
    adapt_init_weight=1e-4,
    adapt_min_weight=1e-6,
    adapt_max_weight=1.0,
)

# Normalisation defaults chosen by measurement (docs/design.md, "Normalisation on pendulum").
_NORMALIZATION = {
    "pendulum": dict(normalize_obs=True, normalize_reward=True),
}

# CPU-sized budgets that still show the method's effect. The swing-up's is measured
# (docs/environments.md, "Learning on the swing-up"): at 30 000 steps one TD3 seed in three is still
# hanging; at 100 000 every seed of td3 and std3_c_lin holds the pole up (~960 of 1000). The double
# pendulum's too (results/RESULTS.md): at 30 000 steps TD3's best evaluations are 2 000-3 000 of
# about 9 360; at 100 000 every seed holds both poles up from 45 000 steps on.
#
# Adaptive thresholds calibrated on our envs as sec. 5.2 does on PyBullet's: ρ_M ≈ ½ of TD3's
# roughness ρ̃ at the CPU budget and ρ_m ≈ 0.9 ρ_M (`calibrated_thresholds`). The measurement
# is TD3's pooled ρ̃ under the summary protocol (best 5 evaluations in the last 20 %), seeds
# 0-2. The paper's Table 1 values stay in the `paper` preset: they are for its dynamics.
TD3_ROUGHNESS: dict[str, float] = {
    # ± 0.227, the README default run (25 000 steps) → ρ_M 0.12, ρ_m 0.11. (0.372 ± 0.160 on
    # the code before dbe0ee8 and ec845b0, which round differently, gave (0.17, 0.19).)
    "pendulum": 0.241,
    "inverted_pendulum_swingup": 0.104,  # ± 0.112 at 100 000 steps → ρ_M 0.052, ρ_m 0.047
    # ± 0.113 at 100 000 steps, generalized backend → ρ_M 0.052, ρ_m 0.047
    "inverted_double_pendulum": 0.104,
    # ± 0.0020 at 100 000 steps (50 000 of them OU warm-up), table 2's group 1 → ρ_M 0.0034,
    # ρ_m 0.0031
    "mountain_car_continuous": 0.00683,
}


def calibrated_thresholds(td3_roughness: float) -> tuple[float, float]:
    """(ρ_m, ρ_M) from TD3's measured roughness: ρ_M = ½ ρ̃_TD3, ρ_m = 0.9 ρ_M (sec. 5.2),
    each to two significant digits."""
    if not td3_roughness > 0:
        raise ValueError(f"TD3's roughness must be positive, got {td3_roughness}")
    rho_max = float(f"{0.5 * td3_roughness:.2g}")
    return float(f"{0.9 * rho_max:.2g}"), rho_max


_QUICK: dict[str, dict[str, Any]] = {
    "pendulum": dict(total_steps=25_000, warmup_steps=10_000, eval_every=500),
    "inverted_pendulum_swingup": dict(total_steps=100_000, warmup_steps=5_000, eval_every=5_000),
    "inverted_double_pendulum": dict(total_steps=100_000, warmup_steps=5_000, eval_every=5_000),
    # 50 warm-up episodes of the OU noise alone (uniform actions reach the goal in 0.15 % of
    # episodes, the OU process in 8.5 %; a μ learned from a goal-free buffer stops the OU
    # process from finding it: results/RESULTS.md), then 50 000 training steps.
    "mountain_car_continuous": dict(
        total_steps=100_000, warmup_steps=50_000, warmup_actions="noise", eval_every=2_500
    ),
    # 60 overtaking episodes, 6 of them warm-up, one evaluation episode after each: the budget
    # of results/RESULTS.md's Fig. 2 run (td3 and std3_s_lin × 3 seeds in 31.3 min on 2 CPU
    # cores; s̃ −0.026 against −5·10⁻⁷, no collisions).
    "highway_overtaking": dict(total_steps=60 * 600, warmup_steps=6 * 600, eval_every=600),
    "highway_overtaking_safe": dict(total_steps=60 * 600, warmup_steps=6 * 600, eval_every=600),
    # 20 driving episodes of 5 000 steps, 2 of them warm-up, one evaluation episode after each:
    # the budget of results/RESULTS.md's Fig. 6 runs (td3 × 3 seeds in 16.3 min on 2 CPU
    # cores; s̃ about 10× closer to 0 than TD3's for td3_reward_penalty at w_S = 2 and 4,
    # 10-60× for std3_s_lin).
    "highway_driving": dict(total_steps=20 * 5000, warmup_steps=2 * 5000, eval_every=5000),
}
_QUICK_DEFAULT = dict(total_steps=30_000, warmup_steps=5_000, eval_every=5_000)


def preset(env: str, name: str = "quick") -> TrainConfig:
    """The resolved `TrainConfig` of preset `name` ("paper" or "quick") for `env`."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid presets are: {', '.join(PRESETS)}")
    values: dict[str, Any] = dict(_COMMON_PAPER)
    values.update(_PAPER.get(env, {}))
    values.update(_NORMALIZATION.get(env, {}))
    if name == "quick":
        values.update(_QUICK.get(env, _QUICK_DEFAULT))
        if env in TD3_ROUGHNESS:
            values["rho_min"], values["rho_max"] = calibrated_thresholds(TD3_ROUGHNESS[env])
    return TrainConfig(env=env, **values)
