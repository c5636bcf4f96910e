"""Roughness and smoothness metrics of action signals (paper sec. 4.1 and 5.3).

All functions are pure and unbatched: `x` is one action `[A]`, `xs` is one signal `[T, A]`.
`vmap` them over episodes or seeds at the call site.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp


def normalized_weights(low: jax.Array, high: jax.Array) -> jax.Array:
    """Diagonal of P for ρ_norm: p_ii = Δa_i⁻², with Δa_i = high_i − low_i (sec. 4.1)."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    chex.assert_equal_shape([low, high])
    return 1.0 / jnp.square(high - low)


def _weighted_sq_norm(diff: jax.Array, P: jax.Array | None) -> jax.Array:
    if P is None:
        return jnp.sum(jnp.square(diff), axis=-1)
    P = jnp.asarray(P, diff.dtype)
    if P.ndim == 1:  # diagonal P, the common case (ρ_norm)
        return jnp.sum(P * jnp.square(diff), axis=-1)
    return jnp.einsum("...i,ij,...j->...", diff, P, diff)


def immediate_roughness(
    x_prev: jax.Array, x_next: jax.Array, P: jax.Array | None = None
) -> jax.Array:
    """Immediate roughness ρ(x0, x1) = (x0 − x1)ᵀ P (x0 − x1), eq. (4).

    Args:
      x_prev: x0, shape [A].
      x_next: x1, shape [A].
      P: None for P = I (unscaled roughness); a vector [A] for a diagonal P (e.g.
        `normalized_weights`); or a full [A, A] positive-definite matrix.

    Returns:
      Scalar roughness.
    """
    chex.assert_rank(x_prev, 1)
    chex.assert_equal_shape([x_prev, x_next])
    return _weighted_sq_norm(x_prev - x_next, P)


def _pair_mask(mask: jax.Array | None, num_steps: int) -> jax.Array:
    """Mask over the T−1 consecutive pairs: a pair counts when both its samples do."""
    if mask is None:
        return jnp.ones((num_steps - 1,), jnp.float32)
    mask = jnp.asarray(mask, jnp.float32)
    chex.assert_shape(mask, (num_steps,))
    return mask[1:] * mask[:-1]


def _pair_roughness(xs: jax.Array, P: jax.Array | None) -> jax.Array:
    chex.assert_rank(xs, 2)
    return _weighted_sq_norm(xs[1:] - xs[:-1], P)


def average_roughness(
    xs: jax.Array, P: jax.Array | None = None, mask: jax.Array | None = None
) -> jax.Array:
    """Average roughness ρ̄ = 1/k_M Σ_{k=1}^{k_M} ρ(x_{k−1}, x_k) of a signal, eq. (3).

    Args:
      xs: the signal x_0..x_{k_M}, shape [T, A].
      P: as in `immediate_roughness`.
      mask: optional [T] validity mask (1 = sample belongs to the episode); only pairs of
        valid samples count, and k_M is their number. A signal with no valid pair gives 0.

    Returns:
      Scalar average roughness.
    """
    rho = _pair_roughness(xs, P)
    pair_mask = _pair_mask(mask, xs.shape[0])
    total = jnp.sum(jnp.where(pair_mask > 0, rho, 0.0))
    return total / jnp.maximum(jnp.sum(pair_mask), 1.0)


def smoothness_score(
    xs: jax.Array, P: jax.Array | None = None, mask: jax.Array | None = None
) -> jax.Array:
    """Highway smoothness score s̃ = mean_k(exp(−ρ(x_{k−1}, x_k)) − 1) ∈ [−1, 0] (sec. 5.3).

    Same arguments as `average_roughness`; 0 is perfectly smooth.
    """
    rho = _pair_roughness(xs, P)
    pair_mask = _pair_mask(mask, xs.shape[0])
    score = jnp.where(pair_mask > 0, jnp.exp(-rho) - 1.0, 0.0)
    return jnp.sum(score) / jnp.maximum(jnp.sum(pair_mask), 1.0)


def fft_smoothness(xs: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """CAPS frequency-weighted smoothness Sm = 2/(n f_s) Σ_i M_i f_i (Mysore et al. 2021).

    M_i is the normalised amplitude of frequency f_i in the real FFT of each action
    component (f_s = 1, so f_i ∈ [0, 0.5] cycles per step), averaged over components.
    Lower is smoother. Masked samples are zeroed and the amplitudes normalised by the
    number of valid samples, so a padded episode scores like its valid part zero-padded.

    Args:
      xs: the signal, shape [T, A].
      mask: optional [T] validity mask.

    Returns:
      Scalar score, averaged over the A components.
    """
    chex.assert_rank(xs, 2)
    num_steps = xs.shape[0]
    if mask is None:
        weights = jnp.ones((num_steps,), xs.dtype)
    else:
        weights = jnp.asarray(mask, xs.dtype)
        chex.assert_shape(weights, (num_steps,))
    n_valid = jnp.maximum(jnp.sum(weights), 1.0)
    amplitudes = jnp.abs(jnp.fft.rfft(xs * weights[:, None], axis=0)) / n_valid
    freqs = jnp.fft.rfftfreq(num_steps)
    n_bins = freqs.shape[0]
    per_component = 2.0 / n_bins * jnp.sum(amplitudes * freqs[:, None], axis=0)
    return jnp.mean(per_component)


ROUGHNESS_NORMS = ("normalized", "unscaled")


def agent_weights(norm: str, low: jax.Array, high: jax.Array) -> jax.Array:
    """Diagonal P for actions in agent units [−1, 1] equal to the env-unit P of `norm`.

    An agent action a maps to low + (a + 1) Δa / 2, so a difference scales by Δa / 2:
    ρ_norm (P = Δa⁻² in env units) is P = 1/4 in agent units, and the unscaled P = I is
    P = (Δa / 2)² there.
    """
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    if norm == "normalized":
        return jnp.full(low.shape, 0.25, jnp.float32)
    if norm == "unscaled":
        return jnp.square((high - low) / 2.0)
    raise ValueError(f"roughness norm must be one of {ROUGHNESS_NORMS}, got {norm!r}")


def env_weights(norm: str, low: jax.Array, high: jax.Array) -> jax.Array | None:
    """P for actions in env units: Δa⁻² for ρ_norm, None (P = I) for the unscaled norm."""
    if norm == "normalized":
        return normalized_weights(low, high)
    if norm == "unscaled":
        return None
    raise ValueError(f"roughness norm must be one of {ROUGHNESS_NORMS}, got {norm!r}")
