"""One-transition-at-a-time comparison of a JAX port with its gymnasium original.

Gymnasium works partly in float64, our ports in float32, so every transition starts from
the *same* float32 state on both sides (`env.unwrapped.state` / the port's `reset_to`) and
is compared on its own.
"""

from __future__ import annotations

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env


def gym_transitions(
    env_id: str, states: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gymnasium's (obs, reward, terminated) for each (state, action), each from `state`."""
    ref = gym.make(env_id).unwrapped
    ref.reset(seed=0)
    obs, rewards, terminated = [], [], []
    for state, action in zip(states, actions, strict=True):
        ref.state = np.array(state, dtype=np.float32)
        o, r, term, trunc, _ = ref.step(np.array(action, dtype=np.float32))
        assert not trunc  # the unwrapped env has no time limit
        obs.append(o)
        rewards.append(r)
        terminated.append(term)
    return np.array(obs), np.array(rewards), np.array(terminated)


def jax_transitions(
    env: Env, states: np.ndarray, actions: np.ndarray, use_jit: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The port's (obs, reward, done) for each (state, action), vmapped over the pairs."""

    def one(state, action):
        next_state = env.step(env.reset_to(state[0], state[1]), action)
        return next_state.obs, next_state.reward, next_state.done

    fn = jax.vmap(one)
    if use_jit:
        fn = jax.jit(fn)
    obs, reward, done = fn(jnp.asarray(states, jnp.float32), jnp.asarray(actions, jnp.float32))
    return np.asarray(obs), np.asarray(reward), np.asarray(done)


def gym_episodes(
    env_id: str, episodes: int, max_action: float, rng: np.random.Generator, steps: int = 200
) -> tuple[np.ndarray, ...]:
    """Episodes from gymnasium's own resets under uniform random actions in ±max_action,
    each ended at termination or after `steps`: (states, actions, obs, reward, terminated),
    one row per transition, the state kept in float32 so the port can start from it."""
    ref = gym.make(env_id).unwrapped
    rows: list[tuple[np.ndarray, ...]] = []
    for episode in range(episodes):
        ref.reset(seed=episode)
        ref.state = np.asarray(ref.state, dtype=np.float32)
        for _ in range(steps):
            action = rng.uniform(-max_action, max_action, (1,)).astype(np.float32)
            state = np.array(ref.state, dtype=np.float32)
            o, r, term, _, _ = ref.step(action)
            rows.append((state, action, o, r, term))
            if term:
                break
    return tuple(np.array(column) for column in zip(*rows))
