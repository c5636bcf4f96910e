"""Exploration noise: the exact OU step, its stationary variance, the Gaussian noise, and
the trainer's behaviour policy β(s) = clip(μ(s) + x, −1, 1) with the OU state reset at an
episode end."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax import exploration, trainer
from std3_jax.config import TrainConfig, validate
from std3_jax.errors import ConfigError
from std3_jax.variants import make_hyperparams


class NoiseTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_ou_step_is_exact(self):
        key = jax.random.PRNGKey(3)
        x = jnp.array([0.3, -1.2, 0.0])
        white = np.asarray(jax.random.normal(key, x.shape), np.float64)
        x64 = np.asarray(x, np.float64)
        step = self.variant(exploration.ou_noise, static_argnames="dt")
        got = step(x, key, jnp.float32(0.4), jnp.float32(0.15))
        want = x64 - 0.15 * x64 * 0.01 + 0.4 * np.sqrt(0.01) * white
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
        assert exploration.OU_DT == 1e-2  # SB3's default time step
        got = step(x, key, jnp.float32(0.4), jnp.float32(0.5), dt=0.2)
        want = x64 - 0.5 * x64 * 0.2 + 0.4 * np.sqrt(0.2) * white
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
        # σ = 0: a pure geometric decay toward μ = 0.
        got = step(x, key, jnp.float32(0.0), jnp.float32(0.5), dt=0.2)
        np.testing.assert_allclose(got, x64 * 0.9, rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_ou_variance_from_zero_and_stationary(self):
        """Var[x_n] = σ² dt (1 − a^{2n}) / (1 − a²), a = 1 − θ dt, from x_0 = 0."""
        sigma, theta, dt = 0.3, 0.15, exploration.OU_DT
        chains, steps = 1000, 5000

        def run(key):
            def step(x, key):
                x = exploration.ou_noise(x, key, sigma, theta)
                return x, x

            _, xs = jax.lax.scan(step, jnp.zeros(chains), jax.random.split(key, steps))
            return xs

        xs = np.asarray(self.variant(run)(jax.random.PRNGKey(0)), np.float64)  # [T, chains]
        a = 1.0 - theta * dt
        stationary = sigma**2 * dt / (1.0 - a**2)
        n = 200  # early: well below the stationary variance
        np.testing.assert_allclose(np.var(xs[n - 1]), stationary * (1 - a ** (2 * n)), rtol=0.12)
        assert (1 - a ** (2 * n)) < 0.5
        tail = xs[-1500:]  # a^{2·3500} ≈ 3e-5: stationary
        np.testing.assert_allclose(np.mean(tail**2), stationary, rtol=0.08)
        assert abs(np.mean(tail)) < 0.1 * np.sqrt(stationary)
        # Not the white-noise variance σ² dt, nor σ²: the formula is what is checked.
        assert stationary > 3 * sigma**2

    @chex.variants(with_jit=True, without_jit=True)
    def test_gaussian_noise(self):
        key = jax.random.PRNGKey(1)
        noise = self.variant(exploration.gaussian_noise, static_argnums=1)
        got = noise(key, (200_000,), jnp.float32(0.3))
        assert got.shape == (200_000,)
        np.testing.assert_allclose(got, 0.3 * jax.random.normal(key, (200_000,)), rtol=1e-6)
        np.testing.assert_allclose(np.std(got), 0.3, rtol=0.01)
        assert abs(np.mean(got)) < 0.005
        np.testing.assert_array_equal(noise(key, (4, 2), jnp.float32(0.0)), 0.0)


def _config(noise_type):
    return TrainConfig(
        env="pendulum",
        total_steps=7,
        warmup_steps=5,
        eval_every=2,
        eval_episodes=1,
        episode_length=3,
        batch_size=4,
        buffer_size=16,
        actor_hidden=(4,),
        critic_hidden=(4,),
        noise_type=noise_type,
        normalize_obs=False,
        exploration_noise=0.5,
        ou_theta=0.15,
    )


def _setup_and_state(noise_type):
    config = _config(noise_type)
    setup = trainer.make_setup(config)
    hp = make_hyperparams(config, "td3")
    state = jax.jit(lambda key: trainer.init(setup, key, hp))(jax.random.PRNGKey(0))
    return setup, state


def _mean_action(setup, state):
    return np.asarray(setup.actor.apply(state.actor_params, state.env_state.obs), np.float64)


def test_trainer_explore_ou_stores_the_noise_and_clips():
    setup, state = _setup_and_state("ou")
    explore = jax.jit(lambda state, key: trainer.explore(setup, state, key))
    np.testing.assert_array_equal(state.exploration_state, 0.0)  # the warm-up does not use it
    key = jax.random.PRNGKey(7)
    white = np.asarray(jax.random.normal(key, (1,)), np.float64)
    for x0 in (0.0, 0.3, 5.0, -5.0):  # ±5: the action clip at ±1 is hit
        before = state.replace(exploration_state=jnp.array([x0], jnp.float32))
        after, action = explore(before, key)
        x = x0 * (1 - 0.15 * 0.01) + 0.5 * 0.1 * white
        np.testing.assert_allclose(after.exploration_state, x, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(
            action, np.clip(_mean_action(setup, before) + x, -1, 1), rtol=1e-6, atol=1e-7
        )
        if abs(x0) == 5.0:
            np.testing.assert_array_equal(action, np.sign(x0))
        # Nothing but the noise changes.
        np.testing.assert_array_equal(after.env_steps, before.env_steps)
        np.testing.assert_array_equal(after.env_state.obs, before.env_state.obs)


def test_trainer_gaussian_noise_ignores_the_previous_noise():
    setup, state = _setup_and_state("gaussian")
    explore = jax.jit(lambda state, key: trainer.explore(setup, state, key))
    key = jax.random.PRNGKey(7)
    noise = 0.5 * np.asarray(jax.random.normal(key, (1,)), np.float64)
    for x0 in (0.0, 5.0):
        _, action = explore(state.replace(exploration_state=jnp.array([x0])), key)
        np.testing.assert_allclose(
            action, np.clip(_mean_action(setup, state) + noise, -1, 1), rtol=1e-6, atol=1e-7
        )


def test_trainer_env_step_resets_the_ou_state_at_an_episode_end():
    setup, state = _setup_and_state("ou")
    explore = jax.jit(lambda state, key: trainer.explore(setup, state, key))
    env_step = jax.jit(lambda state, action: trainer.env_step(setup, state, action))
    # 5 warm-up steps with a 3-step time limit: the episode is at its step 2 of 3.
    assert int(state.env_state.info["steps"]) == 2
    state = state.replace(exploration_state=jnp.array([0.7]))
    keys = jax.random.split(jax.random.PRNGKey(1), 7)
    # steps before the env step: 2 (ends the episode), 0, 1, 2 (ends), 0, 1, 2 (ends)
    ends = [True, False, False, True, False, False, True]
    for key, end in zip(keys, ends):
        explored, action = explore(state, key)
        x = np.asarray(explored.exploration_state)
        assert np.all(x != 0.0)
        state = env_step(explored, action)
        assert bool(state.env_state.done) == end
        if end:
            np.testing.assert_array_equal(state.exploration_state, 0.0)
            assert int(state.env_state.info["steps"]) == 0  # the next episode has begun
        else:
            np.testing.assert_array_equal(state.exploration_state, x)  # carried over
        np.testing.assert_array_equal(state.prev_action, action)
    assert int(state.env_steps) == 5 + 7


def _warmup_keys(config):
    # trainer.init splits its key into (key, actor, critic, env, warm-up), and the warm-up
    # scan splits its key into one per step.
    warmup_key = jax.random.split(jax.random.PRNGKey(0), 5)[4]
    return jax.random.split(warmup_key, config.warmup_steps)


@pytest.mark.parametrize("noise_type", ["ou", "gaussian"])
def test_noise_warmup_stores_the_noise_alone(noise_type):
    config = _config(noise_type).replace(warmup_actions="noise")
    setup = trainer.make_setup(config)
    state = jax.jit(lambda key: trainer.init(setup, key, make_hyperparams(config, "td3")))(
        jax.random.PRNGKey(0)
    )
    # The reference: the noise process by hand, reset where the 3-step episode ends (after
    # warm-up step 2); μ plays no part.
    x, expected = np.zeros(1), []
    for step, key in enumerate(_warmup_keys(config)):
        white = np.asarray(jax.random.normal(key, (1,)), np.float64)
        x = x * (1 - 0.15 * 0.01) + 0.5 * 0.1 * white if noise_type == "ou" else 0.5 * white
        expected.append(np.clip(x, -1.0, 1.0))
        if step == 2:
            x = np.zeros(1)
    stored = np.asarray(state.buffer.data.action[: config.warmup_steps], np.float64)
    np.testing.assert_allclose(stored, np.array(expected), rtol=1e-5, atol=1e-7)
    if noise_type == "ou":  # the process runs on into training from its last value
        np.testing.assert_allclose(state.exploration_state, x, rtol=1e-5, atol=1e-7)


def test_uniform_warmup_is_unchanged_by_the_noise_process():
    stored = {}
    for noise_type in ("ou", "gaussian"):
        setup, state = _setup_and_state(noise_type)
        stored[noise_type] = np.asarray(state.buffer.data.action[:5])
        np.testing.assert_array_equal(state.exploration_state, 0.0)
    np.testing.assert_array_equal(stored["ou"], stored["gaussian"])
    keys = _warmup_keys(_config("ou"))
    uniform = [np.asarray(jax.random.uniform(k, (1,), minval=-1.0, maxval=1.0)) for k in keys]
    np.testing.assert_array_equal(stored["ou"], np.array(uniform))


def test_an_unknown_warmup_is_refused_with_the_choices():
    with pytest.raises(ConfigError, match="warmup_actions must be one of uniform, noise"):
        validate(_config("ou").replace(warmup_actions="ou"))
