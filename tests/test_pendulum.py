"""`pendulum` against gymnasium `Pendulum-v1`, one transition at a time, each from the same
float32 state on both sides (see `gym_parity`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gym_parity import gym_episodes, gym_transitions, jax_transitions

import std3_jax_envs as envs
from std3_jax_envs.pendulum import Pendulum

ATOL = 1e-5


@pytest.mark.parametrize("use_jit", [True, False], ids=["jit", "nojit"])
def test_random_transitions_match_gymnasium(use_jit: bool) -> None:
    rng = np.random.default_rng(0)
    n = 1200
    # θ beyond ±π (unwrapped, as gymnasium keeps it), θ̇ beyond ±max_speed (clipped),
    # torques beyond ±max_torque (clipped before the cost).
    states = np.stack([rng.uniform(-3 * np.pi, 3 * np.pi, n), rng.uniform(-10, 10, n)], axis=1)
    states = states.astype(np.float32)
    actions = rng.uniform(-3.0, 3.0, (n, 1)).astype(np.float32)
    ref_obs, ref_reward, ref_term = gym_transitions("Pendulum-v1", states, actions)
    obs, reward, done = jax_transitions(Pendulum(), states, actions, use_jit)

    np.testing.assert_allclose(obs, ref_obs, atol=ATOL, rtol=0)
    np.testing.assert_allclose(reward, ref_reward, atol=ATOL, rtol=0)
    np.testing.assert_array_equal(done, 0.0)
    assert not ref_term.any()  # Pendulum-v1 never terminates
    assert np.sum(np.abs(ref_obs[:, 2]) == np.float32(8.0)) > 50  # speed clipping exercised


def test_episodes_from_gymnasium_resets_match() -> None:
    """Start states drawn by gymnasium's own reset; random torques; re-synced every step."""
    states, actions, ref_obs, ref_reward, ref_term = gym_episodes(
        "Pendulum-v1", 6, 2.0, np.random.default_rng(1)
    )
    obs, reward, _ = jax_transitions(Pendulum(), states, actions, use_jit=True)
    assert not ref_term.any()
    assert len(states) >= 1000
    np.testing.assert_allclose(obs, ref_obs, atol=ATOL, rtol=0)
    np.testing.assert_allclose(reward, ref_reward, atol=ATOL, rtol=0)


def test_reset_distribution_and_time_limit() -> None:
    env = envs.make("pendulum")
    assert tuple(map(list, envs.action_bounds(env))) == ([-2.0], [2.0])
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 4000))
    theta = np.arctan2(np.asarray(states.obs[:, 1]), np.asarray(states.obs[:, 0]))
    theta_dot = np.asarray(states.obs[:, 2])
    assert states.obs.shape == (4000, 3)
    assert np.all(np.abs(theta_dot) <= 1.0) and np.abs(theta_dot).max() > 0.99
    assert np.abs(theta).max() > 3.1  # θ ~ U(-π, π)

    def run(key):
        def body(state, _):
            state = env.step(state, jnp.zeros(1))
            return state, (state.done, state.info["truncation"])

        return jax.lax.scan(body, env.reset(key), None, length=200)[1]

    done, truncation = jax.jit(run)(jax.random.PRNGKey(0))
    assert float(done[:-1].max()) == 0.0 and float(done[-1]) == 1.0
    assert float(truncation[-1]) == 1.0
