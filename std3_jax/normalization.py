"""Observation and reward normalisation, following SB3's `VecNormalize` (SPEC §2).

Statistics are updated on every environment step and applied when a batch is sampled,
so the buffer keeps raw transitions. brax's `acme.running_statistics` is not used: it
starts from count 0 and normalises differently, and we want SB3's numbers exactly
(count starts at ε = 1e-4 with mean 0 and variance 1; the parallel-variance update of
Chan et al.).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

EPSILON = 1e-8  # VecNormalize.epsilon, added to the variance before the square root.
INITIAL_COUNT = 1e-4  # RunningMeanStd(epsilon=1e-4)


@struct.dataclass
class RunningMeanStd:
    """Running mean and (population) variance of a stream of vectors."""

    mean: jax.Array
    var: jax.Array
    count: jax.Array


def rms_init(shape: tuple[int, ...]) -> RunningMeanStd:
    """Fresh statistics: mean 0, variance 1, count 1e-4 (as SB3)."""
    return RunningMeanStd(
        mean=jnp.zeros(shape, jnp.float32),
        var=jnp.ones(shape, jnp.float32),
        count=jnp.float32(INITIAL_COUNT),
    )


def rms_update(rms: RunningMeanStd, batch: jax.Array) -> RunningMeanStd:
    """Fold a batch [N, *shape] into the statistics (SB3 `update_from_moments`)."""
    batch = jnp.asarray(batch, jnp.float32)
    batch_mean = jnp.mean(batch, axis=0)
    batch_var = jnp.var(batch, axis=0)
    batch_count = jnp.float32(batch.shape[0])
    delta = batch_mean - rms.mean
    total = rms.count + batch_count
    new_mean = rms.mean + delta * batch_count / total
    m2 = rms.var * rms.count + batch_var * batch_count
    m2 = m2 + jnp.square(delta) * rms.count * batch_count / total
    return RunningMeanStd(mean=new_mean, var=m2 / total, count=total)


@struct.dataclass
class NormalizerState:
    """VecNormalize's state for one env: observation stats, return stats, running return."""

    obs_rms: RunningMeanStd
    return_rms: RunningMeanStd
    discounted_return: jax.Array


def init(observation_size: int, per_env: tuple[int, ...] = ()) -> NormalizerState:
    """Fresh normaliser state for one run: one environment, or `per_env = (num_envs,)`
    environments stepped together (one discounted return each, shared statistics)."""
    return NormalizerState(
        obs_rms=rms_init((observation_size,)),
        return_rms=rms_init(()),
        discounted_return=jnp.zeros(per_env, jnp.float32),
    )


def update(
    state: NormalizerState,
    next_obs: jax.Array,
    reward: jax.Array,
    done: jax.Array,
    gamma: jax.Array,
) -> NormalizerState:
    """One env step of VecNormalize: update obs stats with the new observation(s), the
    return stats with R ← γR + r, and reset R at episode ends (terminated or truncated).

    One env: `next_obs` [obs], `reward` and `done` scalars; n envs: a leading axis n on
    each, folded into the statistics as one batch, as VecNormalize does."""
    obs_rms = rms_update(state.obs_rms, next_obs.reshape(-1, next_obs.shape[-1]))
    ret = state.discounted_return * gamma + reward
    return_rms = rms_update(state.return_rms, ret.reshape(-1))
    ret = jnp.where(done > 0, 0.0, ret)
    return NormalizerState(obs_rms=obs_rms, return_rms=return_rms, discounted_return=ret)


def normalize_obs(rms: RunningMeanStd, obs: jax.Array, clip: float | jax.Array) -> jax.Array:
    """clip((obs − μ)/√(σ² + ε), ±clip)."""
    return jnp.clip((obs - rms.mean) / jnp.sqrt(rms.var + EPSILON), -clip, clip)


def normalize_reward(rms: RunningMeanStd, reward: jax.Array, clip: float | jax.Array) -> jax.Array:
    """clip(r/√(σ²_R + ε), ±clip), σ²_R the variance of the discounted return."""
    return jnp.clip(reward / jnp.sqrt(rms.var + EPSILON), -clip, clip)
