"""Per-seed, on-device circular replay buffer B.

brax's `UniformSamplingQueue` is not used: once full it `jnp.roll`s the whole buffer on
every insert (O(capacity) per step, and under a vmap over seeds its `lax.cond` runs both
branches). Here an insert is one `dynamic_update_slice` at a wrapping write index and a
sample is `randint` over the filled size (SPEC §8).
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
from flax import struct


class Transition(NamedTuple):
    """(s_t, a_t, r_t, s_{t+1}) with separate end-of-episode flags.

    `next_obs` is the true final observation at an episode end, never the reset one.
    `action` is in the agent's units, [−1, 1]^A. `reward` is raw (unnormalised).
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array


@struct.dataclass
class ReplayBufferState:
    """Storage [capacity, ...] per field, the next write index and the filled size."""

    data: Transition
    insert_position: jax.Array
    size: jax.Array


def init(capacity: int, observation_size: int, action_size: int) -> ReplayBufferState:
    """An empty buffer with room for `capacity` transitions."""
    if capacity < 1:
        raise ValueError(f"buffer_size must be >= 1, got {capacity}")
    zeros = lambda *shape: jnp.zeros((capacity, *shape), jnp.float32)  # noqa: E731
    data = Transition(
        obs=zeros(observation_size),
        action=zeros(action_size),
        reward=zeros(),
        next_obs=zeros(observation_size),
        terminated=zeros(),
        truncated=zeros(),
    )
    return ReplayBufferState(data=data, insert_position=jnp.int32(0), size=jnp.int32(0))


def capacity(state: ReplayBufferState) -> int:
    """Static capacity of the buffer."""
    return state.data.reward.shape[0]


def insert(state: ReplayBufferState, transition: Transition) -> ReplayBufferState:
    """Write one (unbatched) transition, overwriting the oldest once full."""
    chex.assert_rank(transition.reward, 0)
    position = state.insert_position
    data = jax.tree.map(
        lambda store, x: jax.lax.dynamic_update_index_in_dim(
            store, jnp.asarray(x, store.dtype), position, axis=0
        ),
        state.data,
        transition,
    )
    cap = capacity(state)
    return ReplayBufferState(
        data=data,
        insert_position=(position + 1) % cap,
        size=jnp.minimum(state.size + 1, cap),
    )


def insert_many(state: ReplayBufferState, transitions: Transition) -> ReplayBufferState:
    """Write a batch of transitions [n, ...] (the run's n envs) in order, wrapping around and
    overwriting the oldest once full; n must not exceed the capacity."""
    n = transitions.reward.shape[0]
    cap = capacity(state)
    if n > cap:
        raise ValueError(f"cannot insert {n} transitions into a buffer of {cap}")
    positions = (state.insert_position + jnp.arange(n)) % cap
    data = jax.tree.map(
        lambda store, x: store.at[positions].set(jnp.asarray(x, store.dtype)),
        state.data,
        transitions,
    )
    return ReplayBufferState(
        data=data,
        insert_position=(state.insert_position + n) % cap,
        size=jnp.minimum(state.size + n, cap),
    )


def sample(state: ReplayBufferState, key: jax.Array, batch_size: int) -> Transition:
    """A uniform batch [batch_size, ...] drawn with replacement from the filled part."""
    indices = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree.map(lambda store: jnp.take(store, indices, axis=0), state.data)
