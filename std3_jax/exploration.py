"""Exploration noise ε of the behaviour policy β(s) = clip(μ(s) + ε, −1, 1) (TD3, SPEC §2)."""

from __future__ import annotations

import jax
import numpy as np

# SB3's OrnsteinUhlenbeckActionNoise default time step.
OU_DT = 1e-2


def gaussian_noise(key: jax.Array, shape: tuple[int, ...], sigma: jax.Array) -> jax.Array:
    """ε ~ N(0, σ²) per action component."""
    return sigma * jax.random.normal(key, shape)


def ou_noise(
    noise: jax.Array, key: jax.Array, sigma: jax.Array, theta: jax.Array, dt: float = OU_DT
) -> jax.Array:
    """One Ornstein-Uhlenbeck step x ← x − θ x dt + σ √dt ξ, ξ ~ N(0, I), μ = 0.

    The update of SB3's `OrnsteinUhlenbeckActionNoise`; the caller resets x to 0 at an
    episode end.
    """
    white = jax.random.normal(key, noise.shape)
    return noise * (1.0 - theta * dt) + sigma * np.sqrt(dt) * white
