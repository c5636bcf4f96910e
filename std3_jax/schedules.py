"""Smoothing-weight schedules λ_s(f) of the training progress f ∈ [0, 1] (sec. 4.2).

As in optax, a schedule is a pure `Callable[[progress], λ]` whose arguments are checked in
Python when it is built; the traced body only computes. The adaptive schedule is a pure
update rule for λ_k, which lives in the training state.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

Schedule = Callable[[jax.Array], jax.Array]


def _check_finite(name: str, value: float) -> None:
    if not math.isfinite(float(value)):
        raise ValueError(f"{name} must be finite, got {value}")


def validate_fixed(value: float, *, name: str = "lam") -> None:
    """Raise ValueError unless λ ≥ 0; `name` is the caller's name for λ."""
    _check_finite(name, value)
    if value < 0:
        raise ValueError(f"{name} must be >= 0, got {value}")


def validate_linear(
    f_p1: float, lam_max: float, *, names: tuple[str, str] = ("f_p1", "lam_max")
) -> None:
    """Raise ValueError unless f_p1 ∈ [0, 1) and λ_M ≥ 0; `names` are the caller's names."""
    f_name, lam_name = names
    _check_finite(f_name, f_p1)
    _check_finite(lam_name, lam_max)
    if not 0.0 <= f_p1 < 1.0:
        raise ValueError(f"{f_name} (end of phase 1) must be in [0, 1), got {f_p1}")
    if lam_max < 0:
        raise ValueError(f"{lam_name} must be >= 0, got {lam_max}")


_ADAPTIVE_NAMES = {arg: arg for arg in ("lam_min", "lam_max", "rho_min", "rho_max")}
_ADAPTIVE_NAMES.update({arg: arg for arg in ("s_up", "s_down", "lam_init", "ema")})


def validate_adaptive(
    lam_min: float,
    lam_max: float,
    rho_min: float,
    rho_max: float,
    s_up: float = 2.0,
    s_down: float = 0.5,
    lam_init: float | None = None,
    ema: float | None = None,
    *,
    names: dict[str, str] | None = None,
) -> None:
    """Raise ValueError unless 0 ≤ λ_m ≤ λ_0 ≤ λ_M, ρ_m ≤ ρ_M, s⁺ > 1, s⁻ ∈ (0, 1), α ∈ (0, 1].

    `names` maps each argument name to the caller's name for it in the messages.
    """
    n = {**_ADAPTIVE_NAMES, **(names or {})}
    values = dict(lam_min=lam_min, lam_max=lam_max, rho_min=rho_min, rho_max=rho_max)
    values.update(s_up=s_up, s_down=s_down)
    if lam_init is not None:
        values["lam_init"] = lam_init
    if ema is not None:
        values["ema"] = ema
    for arg, v in values.items():
        _check_finite(n[arg], v)
    if lam_min < 0:
        raise ValueError(f"{n['lam_min']} must be >= 0, got {lam_min}")
    if lam_min > lam_max:
        raise ValueError(
            f"need {n['lam_min']} <= {n['lam_max']}, got {n['lam_min']}={lam_min}, "
            f"{n['lam_max']}={lam_max}"
        )
    if rho_min > rho_max:
        raise ValueError(
            f"need {n['rho_min']} <= {n['rho_max']}, got {n['rho_min']}={rho_min}, "
            f"{n['rho_max']}={rho_max}"
        )
    if rho_min < 0:
        raise ValueError(f"{n['rho_min']} must be >= 0 (roughness is non-negative), got {rho_min}")
    if not s_up > 1.0:
        raise ValueError(f"{n['s_up']} must be > 1, got {s_up}")
    if not 0.0 < s_down < 1.0:
        raise ValueError(f"{n['s_down']} must be in (0, 1), got {s_down}")
    if lam_init is not None and not lam_min <= lam_init <= lam_max:
        raise ValueError(
            f"{n['lam_init']} must be in [{n['lam_min']}, {n['lam_max']}] = "
            f"[{lam_min}, {lam_max}], got {lam_init}"
        )
    if ema is not None and not 0.0 < ema <= 1.0:
        raise ValueError(f"{n['ema']} must be in (0, 1], got {ema}")


def fixed(value: float) -> Schedule:
    """λ_s(f) = λ for all f (STD3_•,fix)."""
    validate_fixed(value)

    def schedule(progress: jax.Array) -> jax.Array:
        del progress
        return jnp.asarray(value, jnp.float32)

    return schedule


def linear_value(progress: jax.Array, f_p1: jax.Array, lam_max: jax.Array) -> jax.Array:
    """Traced body of `linear`: 0 for f ≤ f_p1, λ_M (f − f_p1)/(1 − f_p1) after (STD3_•,lin)."""
    progress = jnp.clip(jnp.asarray(progress, jnp.float32), 0.0, 1.0)
    ramp = (progress - f_p1) / (1.0 - f_p1)
    return jnp.where(progress <= f_p1, 0.0, lam_max * ramp).astype(jnp.float32)


def linear(f_p1: float, lam_max: float) -> Schedule:
    """Two-phase schedule: λ_s = 0 up to f_p1, then a linear ramp to λ_M at f = 1."""
    validate_linear(f_p1, lam_max)

    def schedule(progress: jax.Array) -> jax.Array:
        return linear_value(progress, jnp.float32(f_p1), jnp.float32(lam_max))

    return schedule


def adaptive_step(
    lam: jax.Array,
    rho_estimate: jax.Array,
    *,
    lam_min: float | jax.Array,
    lam_max: float | jax.Array,
    rho_min: float | jax.Array,
    rho_max: float | jax.Array,
    s_up: float | jax.Array = 2.0,
    s_down: float | jax.Array = 0.5,
) -> jax.Array:
    """Next λ_{k+1} of the adaptive schedule from the roughness estimate ρ̃ (sec. 4.2).

    λ_{k+1} = max(λ_m, s⁻λ_k) if ρ̃ < ρ_m; λ_k if ρ̃ ∈ [ρ_m, ρ_M]; min(λ_M, s⁺λ_k) if ρ̃ > ρ_M.
    Pure and traceable; the hyperparameters may be traced (a sweep is a vmap).
    """
    lam = jnp.asarray(lam, jnp.float32)
    down = jnp.maximum(lam_min, s_down * lam)
    up = jnp.minimum(lam_max, s_up * lam)
    return jnp.where(rho_estimate < rho_min, down, jnp.where(rho_estimate > rho_max, up, lam))


@struct.dataclass
class RoughnessEMA:
    """Exponential moving average of the roughness estimate ρ̃ (the fix of sec. 5.2)."""

    value: jax.Array
    initialized: jax.Array


def ema_init() -> RoughnessEMA:
    """An empty EMA; its first update takes the estimate as is."""
    return RoughnessEMA(value=jnp.float32(0.0), initialized=jnp.bool_(False))


def ema_update(ema: RoughnessEMA, rho_estimate: jax.Array, alpha: jax.Array) -> RoughnessEMA:
    """ρ̄_{k+1} = α ρ̃ + (1 − α) ρ̄_k; α = 1 recovers the paper's from-scratch estimate."""
    rho_estimate = jnp.asarray(rho_estimate, jnp.float32)
    blended = alpha * rho_estimate + (1.0 - alpha) * ema.value
    value = jnp.where(ema.initialized, blended, rho_estimate)
    return RoughnessEMA(value=value.astype(jnp.float32), initialized=jnp.bool_(True))
