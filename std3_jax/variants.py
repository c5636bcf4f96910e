"""The seven named TD3/STD3 variants and the traced `HyperParams` they resolve to.

A variant only picks traced values (which regulariser, which schedule, and the schedule's
parameters), so any set of variants trains in one compiled, vmapped program.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from std3_jax.config import TrainConfig

SCHEDULE_FIXED, SCHEDULE_LINEAR, SCHEDULE_ADAPTIVE = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class Variant:
    """A named method: R_smooth kind ("none", "supervised", "contrastive") and schedule."""

    name: str
    regularizer: str
    schedule: str


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("td3", "none", "fixed"),
        Variant("std3_s_fix", "supervised", "fixed"),
        Variant("std3_s_lin", "supervised", "linear"),
        Variant("std3_s_adapt", "supervised", "adaptive"),
        Variant("std3_c_fix", "contrastive", "fixed"),
        Variant("std3_c_lin", "contrastive", "linear"),
        Variant("std3_c_adapt", "contrastive", "adaptive"),
    )
}


def get_variant(name: str) -> Variant:
    """The `Variant` called `name`; unknown names raise a ValueError listing the valid ones."""
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; valid variants are: {', '.join(VARIANTS)}")
    return VARIANTS[name]


def parse_variants(spec: str | list[str] | tuple[str, ...]) -> tuple[Variant, ...]:
    """'td3,std3_c_lin' (or a list of names) → Variants, checked and de-duplicated."""
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise ValueError(f"no variant given; valid variants are: {', '.join(VARIANTS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"variant listed twice in {names}")
    return tuple(get_variant(n) for n in names)


@struct.dataclass
class HyperParams:
    """Traced hyperparameters of one run; stack them to vmap over runs."""

    gamma: jax.Array
    tau: jax.Array
    exploration_noise: jax.Array
    ou_theta: jax.Array
    target_noise: jax.Array
    target_noise_clip: jax.Array
    obs_clip: jax.Array
    reward_clip: jax.Array
    supervised: jax.Array  # 1.0 selects R_smooth = E[ρ(a_t, μ(s_{t+1}))]
    contrastive: jax.Array  # 1.0 selects R_smooth = E[ρ(μ(s_t), μ(s_{t+1}))]
    schedule_kind: jax.Array  # SCHEDULE_FIXED / _LINEAR / _ADAPTIVE
    fixed_weight: jax.Array
    f_p1: jax.Array
    lin_max_weight: jax.Array
    adapt_init_weight: jax.Array
    adapt_min_weight: jax.Array
    adapt_max_weight: jax.Array
    rho_min: jax.Array
    rho_max: jax.Array
    s_up: jax.Array
    s_down: jax.Array
    roughness_ema: jax.Array
    spatial_weight: jax.Array
    spatial_sigma: jax.Array
    reward_penalty_weight: jax.Array


def make_hyperparams(config: TrainConfig, variant: Variant | str) -> HyperParams:
    """Resolve `variant` against `config` into one run's traced hyperparameters."""
    if isinstance(variant, str):
        variant = get_variant(variant)
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    kind = {"fixed": SCHEDULE_FIXED, "linear": SCHEDULE_LINEAR, "adaptive": SCHEDULE_ADAPTIVE}
    is_td3 = variant.regularizer == "none"
    return HyperParams(
        gamma=f32(config.gamma),
        tau=f32(config.tau),
        exploration_noise=f32(config.exploration_noise),
        ou_theta=f32(config.ou_theta),
        target_noise=f32(config.target_noise),
        target_noise_clip=f32(config.target_noise_clip),
        obs_clip=f32(config.obs_clip),
        reward_clip=f32(config.reward_clip),
        supervised=f32(variant.regularizer == "supervised"),
        contrastive=f32(variant.regularizer == "contrastive"),
        schedule_kind=jnp.int32(kind[variant.schedule]),
        fixed_weight=f32(0.0 if is_td3 else config.smoothing_weight),
        f_p1=f32(config.f_p1),
        lin_max_weight=f32(config.lin_max_weight),
        adapt_init_weight=f32(config.adapt_init_weight),
        adapt_min_weight=f32(config.adapt_min_weight),
        adapt_max_weight=f32(config.adapt_max_weight),
        rho_min=f32(config.rho_min),
        rho_max=f32(config.rho_max),
        s_up=f32(config.s_up),
        s_down=f32(config.s_down),
        roughness_ema=f32(config.roughness_ema),
        spatial_weight=f32(config.spatial_weight),
        spatial_sigma=f32(config.spatial_sigma),
        reward_penalty_weight=f32(config.reward_penalty_weight),
    )


def stack(hyperparams: list[HyperParams]) -> HyperParams:
    """Stack per-run hyperparameters along a new leading run axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *hyperparams)


def needs_next_action(variants: tuple[Variant, ...]) -> bool:
    """Whether any variant needs μ(s_{t+1}) in its actor loss (static)."""
    return any(v.regularizer != "none" for v in variants)


def as_numpy(hp: HyperParams) -> dict[str, np.ndarray]:
    """Plain numpy dict of the hyperparameters (for logs)."""
    return {f.name: np.asarray(getattr(hp, f.name)) for f in dataclasses.fields(hp)}
