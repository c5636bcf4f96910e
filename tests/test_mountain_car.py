"""`mountain_car_continuous` against gymnasium `MountainCarContinuous-v0`, one transition at
a time, each from the same float32 state on both sides (see `gym_parity`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gym_parity import gym_episodes, gym_transitions, jax_transitions

import std3_jax_envs as envs
from std3_jax_envs.mountain_car import MountainCarContinuous

ATOL = 1e-5


def _random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """States over the whole box, plus the goal region and the left wall, and actions
    including some outside [-1, 1] (the force is clipped, the cost is not)."""
    uniform = np.stack([rng.uniform(-1.2, 0.6, n), rng.uniform(-0.07, 0.07, n)], axis=1)
    near_goal = np.stack([rng.uniform(0.35, 0.6, n // 4), rng.uniform(-0.02, 0.07, n // 4)], 1)
    near_wall = np.stack([rng.uniform(-1.2, -1.1, n // 4), rng.uniform(-0.07, 0.0, n // 4)], 1)
    at_wall = np.stack([np.full(n // 8, -1.2), rng.uniform(-0.07, 0.0, n // 8)], axis=1)
    states = np.concatenate([uniform, near_goal, near_wall, at_wall]).astype(np.float32)
    actions = rng.uniform(-1.5, 1.5, (len(states), 1)).astype(np.float32)
    return states, actions


@pytest.mark.parametrize("use_jit", [True, False], ids=["jit", "nojit"])
def test_random_transitions_match_gymnasium(use_jit: bool) -> None:
    states, actions = _random_states(np.random.default_rng(0), 1000)
    assert len(states) >= 1000
    ref_obs, ref_reward, ref_term = gym_transitions("MountainCarContinuous-v0", states, actions)
    obs, reward, done = jax_transitions(MountainCarContinuous(), states, actions, use_jit)

    np.testing.assert_allclose(obs, ref_obs, atol=ATOL, rtol=0)
    np.testing.assert_allclose(reward, ref_reward, atol=ATOL, rtol=0)
    np.testing.assert_array_equal(done.astype(bool), ref_term)
    # The sample exercises every branch: the goal, the wall stop, speed clipping.
    assert 50 < ref_term.sum() < len(states) - 50
    assert np.sum((ref_obs[:, 0] == np.float32(-1.2)) & (ref_obs[:, 1] == 0.0)) > 20
    assert np.sum(np.abs(ref_obs[:, 1]) == np.float32(0.07)) > 5


def test_episodes_from_gymnasium_resets_match() -> None:
    """Start states drawn by gymnasium's own reset; random actions; re-synced every step."""
    states, actions, ref_obs, ref_reward, ref_term = gym_episodes(
        "MountainCarContinuous-v0", 8, 1.0, np.random.default_rng(1)
    )
    obs, reward, done = jax_transitions(MountainCarContinuous(), states, actions, use_jit=True)
    assert len(states) >= 1000
    np.testing.assert_allclose(obs, ref_obs, atol=ATOL, rtol=0)
    np.testing.assert_allclose(reward, ref_reward, atol=ATOL, rtol=0)
    np.testing.assert_array_equal(done.astype(bool), ref_term)


def test_reset_distribution_matches_gymnasium() -> None:
    env = MountainCarContinuous()
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 4000))
    position, velocity = np.asarray(states.obs[:, 0]), np.asarray(states.obs[:, 1])
    assert states.obs.shape == (4000, 2) and states.obs.dtype == jnp.float32
    assert np.all((position >= -0.6) & (position < -0.4))
    np.testing.assert_array_equal(velocity, 0.0)
    assert abs(position.mean() + 0.5) < 0.005 and abs(position.std() - 0.2 / np.sqrt(12)) < 0.003
    np.testing.assert_array_equal(np.asarray(states.done), 0.0)


def test_termination_and_time_limit_through_make() -> None:
    env = envs.make("mountain_car_continuous")
    assert tuple(map(list, envs.action_bounds(env))) == ([-1.0], [1.0])
    assert env.observation_size == 2 and env.action_size == 1

    # Reaching the goal is a termination: done = 1, truncation = 0.
    near_goal = env.unwrapped.reset_to(0.44, 0.05)
    state = env.reset(jax.random.PRNGKey(0))
    state = state.replace(pipeline_state=near_goal.pipeline_state, obs=near_goal.obs)
    state = jax.jit(env.step)(state, jnp.ones(1))
    assert float(state.done) == 1.0 and float(state.info["truncation"]) == 0.0
    assert float(state.reward) == pytest.approx(100.0 - 0.1, abs=ATOL)

    # Without reaching it, the 999th step is a truncation: done = 1, truncation = 1.
    def run(key):
        def body(state, _):
            state = env.step(state, jnp.zeros(1))
            return state, (state.done, state.info["truncation"])

        return jax.lax.scan(body, env.reset(key), None, length=999)[1]

    done, truncation = jax.jit(run)(jax.random.PRNGKey(0))
    assert float(done[:-1].max()) == 0.0 and float(done[-1]) == 1.0
    assert float(truncation[-1]) == 1.0
