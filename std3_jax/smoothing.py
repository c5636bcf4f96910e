"""Smoothness for any actor: the STD3 regularisers as pure functions (paper sec. 4).

Nothing here knows about TD3, flax or the replay buffer: a policy is any
`policy(params, obs) -> action` with actions in [−1, 1]^A (a flax `Module.apply`, an
equinox module called with its parameters, a plain function), and every function is
jittable and vmappable. The TD3 trainer builds its actor loss from these functions
(`std3_jax.losses`), so they are the one source of the regulariser.

Adding STD3 to an actor-critic's actor loss L_μ, eq. (6):

    weights = smoothing.roughness_weights(action_low, action_high)  # P of ρ_norm, eq. (4)
    action, next_action = smoothing.actions_at(policy, params, obs, next_obs)
    penalty = smoothing.contrastive(action, next_action, weights)  # or supervised(...)
    loss = actor_loss + smoothing.linear_weight(progress, f_p1=0.6, lam_max=0.4) * penalty

The roughness metrics of a whole action signal (ρ̄ of eq. 3, the FFT score) are in
`std3_jax.roughness`; the schedules' checks and closures in `std3_jax.schedules`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import chex
import jax
import jax.numpy as jnp

from std3_jax import roughness, schedules

Params = Any
Policy = Callable[[Params, jax.Array], jax.Array]

__all__ = [
    "Policy",
    "actions_at",
    "adaptive_weight",
    "contrastive",
    "fixed_weight",
    "immediate_roughness",
    "linear_weight",
    "roughness_weights",
    "spatial",
    "supervised",
]

immediate_roughness = roughness.immediate_roughness  # ρ(x0, x1) = ‖x0 − x1‖²_P, eq. (4)
_batched_roughness = jax.vmap(roughness.immediate_roughness, in_axes=(0, 0, None))


def roughness_weights(
    action_low: jax.Array, action_high: jax.Array, norm: str = "normalized"
) -> jax.Array:
    """Diagonal of P for actions in [−1, 1]: ρ_norm of the env's action box (P = Δa⁻² in
    env units, 1/4 in agent units) or, with `norm="unscaled"`, P = I in env units."""
    return roughness.agent_weights(norm, action_low, action_high)


def actions_at(
    policy: Policy, params: Params, obs: jax.Array, next_obs: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """μ(s_t) and μ(s_{t+1}) of a batch [B, obs], in one forward pass over both."""
    chex.assert_equal_shape([obs, next_obs])
    both = policy(params, jnp.concatenate([obs, next_obs]))
    return both[: obs.shape[0]], both[obs.shape[0] :]


def supervised(
    buffer_action: jax.Array, next_action: jax.Array, weights: jax.Array | None
) -> jax.Array:
    """R_smooth of the supervised variant (STD3_S, sec. 4.2): E[ρ(a_t, μ(s_{t+1}))] over a
    batch, a_t the replay buffer's action, both [B, A] in [−1, 1]."""
    chex.assert_equal_shape([buffer_action, next_action])
    return jnp.mean(_batched_roughness(buffer_action, next_action, weights))


def contrastive(action: jax.Array, next_action: jax.Array, weights: jax.Array | None) -> jax.Array:
    """R_smooth of the contrastive variant (STD3_C, sec. 4.2, CAPS's temporal term):
    E[ρ(μ(s_t), μ(s_{t+1}))] over a batch, both [B, A] in [−1, 1]."""
    chex.assert_equal_shape([action, next_action])
    return jnp.mean(_batched_roughness(action, next_action, weights))


def spatial(
    policy: Policy,
    params: Params,
    obs: jax.Array,
    action: jax.Array,
    key: jax.Array,
    sigma: float | jax.Array,
    weights: jax.Array | None,
) -> jax.Array:
    """CAPS's spatial term E[ρ(μ(s), μ(s + ε))], ε ~ N(0, σ²I), over a batch; `action` is
    μ(s) [B, A], already computed for the actor loss."""
    perturbed = obs + sigma * jax.random.normal(key, obs.shape)
    return jnp.mean(_batched_roughness(action, policy(params, perturbed), weights))


def fixed_weight(lam: float | jax.Array) -> jax.Array:
    """λ_s(f) = λ at every progress f (the •,fix variants)."""
    return jnp.asarray(lam, jnp.float32)


def linear_weight(
    progress: jax.Array, f_p1: float | jax.Array, lam_max: float | jax.Array
) -> jax.Array:
    """λ_s(f): 0 up to f_p1, then a linear ramp to λ_{s,M} at f = 1 (the •,lin variants);
    `progress` f = env steps / total steps."""
    return schedules.linear_value(progress, jnp.float32(f_p1), jnp.float32(lam_max))


# λ_{k+1} of the adaptive variants (•,adapt, sec. 4.2) from λ_k and the roughness estimate ρ̃
# of the evaluation episodes, eq. (7): down by s⁻ below ρ_m, up by s⁺ above ρ_M, in [λ_m, λ_M].
adaptive_weight = schedules.adaptive_step
