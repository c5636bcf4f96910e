"""Termination vs truncation, the true final observation, and fresh-key resets (SPEC §8)."""

import jax
import numpy as np
import pytest
from counter_env import register_counter_envs

import std3_jax_envs as envs
from std3_jax.config import TrainConfig
from std3_jax.trainer import make_train
from std3_jax.variants import make_hyperparams
from std3_jax_envs.wrappers import FreshAutoResetWrapper


@pytest.fixture(scope="module", autouse=True)
def counter_envs():
    register_counter_envs()


def _tiny_trainer_state(env_name, warmup_steps, eval_episodes):
    """A td3 trainer with 4-unit networks on `env_name`, after its warm-up scan."""
    config = TrainConfig(
        env=env_name,
        total_steps=warmup_steps + 2,
        warmup_steps=warmup_steps,
        eval_every=2,
        eval_episodes=eval_episodes,
        batch_size=4,
        buffer_size=64,
        actor_hidden=(4,),
        critic_hidden=(4,),
    )
    trainer = make_train(config)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), make_hyperparams(config, "td3"))
    return trainer, state


def test_evaluation_counts_only_up_to_the_first_termination():
    envs.register(
        "counter_nan",
        envs.EnvSpec("counter_env:CounterEnv", 10, (("terminate_at", 3), ("nan_after_done", True))),
    )
    trainer, state = _tiny_trainer_state("counter_nan", warmup_steps=10, eval_episodes=3)
    evals = jax.jit(trainer.evaluate)(state, jax.random.PRNGKey(1))
    # 10-step scan, termination at step 3, NaN rewards and observations afterwards.
    np.testing.assert_array_equal(evals.episode_returns, 3.0)
    np.testing.assert_allclose(evals.reward_per_step, 1.0)
    assert np.isfinite(evals.roughness) and np.isfinite(evals.fft_smoothness)


def _warmup_buffer(env_name, steps=12):
    _, state = _tiny_trainer_state(env_name, warmup_steps=steps, eval_episodes=1)
    n = int(state.buffer.size)
    return jax.tree.map(lambda x: np.asarray(x[:n]), state.buffer.data)


def test_termination_stops_bootstrapping_and_keeps_final_obs():
    data = _warmup_buffer("counter_terminates")
    # Counter runs 0→1→2→3(terminal); the stored next_obs of the terminal step is 3, not the
    # reset observation 0 (brax's AutoResetWrapper would store 0 here).
    terminal = data.terminated == 1
    assert terminal.sum() == 4
    np.testing.assert_array_equal(data.next_obs[terminal, 0], 3.0)
    np.testing.assert_array_equal(data.truncated[terminal], 0.0)
    np.testing.assert_array_equal(data.obs[:, 0], np.tile([0, 1, 2], 4))


def test_truncation_bootstraps_and_keeps_final_obs():
    data = _warmup_buffer("counter_truncates")
    truncated = data.truncated == 1
    assert truncated.sum() == 3
    np.testing.assert_array_equal(data.terminated, 0.0)  # a time limit is not a termination
    np.testing.assert_array_equal(data.next_obs[truncated, 0], 4.0)


def test_each_episode_starts_from_a_fresh_random_state():
    data = _warmup_buffer("counter_truncates")
    starts = data.obs[data.obs[:, 0] == 0, 1]
    assert len(starts) == 3 and len(np.unique(starts)) == 3  # brax's wrapper repeats one state


def test_wrapper_under_vmap():
    env = FreshAutoResetWrapper(envs.make("counter_terminates"))
    keys = jax.random.split(jax.random.PRNGKey(1), 5)
    state = jax.vmap(env.reset)(keys)
    step = jax.jit(jax.vmap(env.step))
    for _ in range(3):
        state = step(state, np.zeros((5, 1), np.float32))
    np.testing.assert_array_equal(state.done, 1.0)
    np.testing.assert_array_equal(state.info["final_obs"][:, 0], 3.0)
    np.testing.assert_array_equal(state.obs[:, 0], 0.0)
