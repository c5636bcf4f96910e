"""`inverted_pendulum_swingup`: starts hanging down, rewards cos θ, never terminates."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import std3_jax_envs as envs
from std3_jax_envs.brax_envs import default_backend

STEPS = 300
ZERO, UNIFORM, BANG_BANG, PUMP = range(4)


@pytest.fixture(scope="module", params=[pytest.param("mjx", marks=pytest.mark.e2e), "generalized"])
def rollouts(request):
    """One jitted, vmapped program: reset, then 4 action modes x 8 envs x STEPS steps.

    On the default backend (mjx) and on generalized, whose stability needed the 0.01 s
    physics step.

    Modes: zero action; i.i.d. uniform; bang-bang (±1, flipping with prob. 0.1); an
    energy-pumping heuristic that swings the pole up.
    """
    env = envs.make("inverted_pendulum_swingup", backend=request.param)

    def run(key, mode):
        key_reset, key_flip, key_actions = jax.random.split(key, 3)
        first = env.reset(key_reset)
        flips = jax.random.bernoulli(key_flip, 0.1, (STEPS,))
        uniform = jax.random.uniform(key_actions, (STEPS,), minval=-1.0, maxval=1.0)

        def body(carry, inputs):
            state, sign = carry
            flip, u = inputs
            sign = jnp.where(flip, -sign, sign)
            x, _, cos, _, theta_dot = state.obs
            kick_or_pump = jnp.where(jnp.abs(theta_dot) < 0.3, 1.0, 0.5 * jnp.sign(theta_dot * cos))
            pump = jnp.clip(kick_or_pump - x, -1.0, 1.0)
            action = jnp.stack([0.0, u, sign, pump])[mode]
            state = env.step(state, action[None])
            q = state.pipeline_state.q
            return (state, sign), (state.obs, state.reward, state.done, q)

        _, out = jax.lax.scan(body, (first, jnp.float32(1.0)), (flips, uniform))
        return first, out

    modes = jnp.repeat(jnp.arange(4), 8)
    keys = jax.random.split(jax.random.PRNGKey(0), len(modes))
    # Tiny program run once: spend less time optimising it.
    fast_compile = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
    first, (obs, reward, done, q) = jax.jit(jax.vmap(run), compiler_options=fast_compile)(
        keys, modes
    )
    return {
        "first_q": np.asarray(first.pipeline_state.q),
        "first_obs": np.asarray(first.obs),
        "first_done": np.asarray(first.done),
        "obs": np.asarray(obs),
        "reward": np.asarray(reward),
        "done": np.asarray(done),
        "q": np.asarray(q),
        "modes": np.asarray(modes),
    }


def test_interface() -> None:
    env = envs.make("inverted_pendulum_swingup")
    assert env.observation_size == 5 and env.action_size == 1
    assert env.backend == default_backend("inverted_pendulum_swingup")
    low, high = envs.action_bounds(env)
    np.testing.assert_array_equal(low, [-1.0])
    np.testing.assert_array_equal(high, [1.0])
    assert float(env.dt) == pytest.approx(0.04)


def test_starts_hanging_down(rollouts) -> None:
    theta = rollouts["first_q"][:, 1]
    assert np.all(np.abs(theta) > 2.5)
    assert np.all(np.abs(theta - np.pi) <= 0.1) and np.ptp(theta) > 0.1  # π + U(-0.1, 0.1)
    np.testing.assert_allclose(rollouts["first_obs"][:, 2], np.cos(theta), atol=1e-6)
    np.testing.assert_array_equal(rollouts["first_done"], 0.0)


def test_reward_is_cos_theta_and_never_terminates(rollouts) -> None:
    theta = rollouts["q"][..., 1]
    np.testing.assert_allclose(rollouts["reward"], np.cos(theta), atol=1e-6)
    np.testing.assert_array_equal(rollouts["done"], 0.0)
    # Observation layout [x, ẋ, cos θ, sin θ, θ̇].
    np.testing.assert_allclose(rollouts["obs"][..., 0], rollouts["q"][..., 0], atol=1e-6)
    np.testing.assert_allclose(rollouts["obs"][..., 2], np.cos(theta), atol=1e-6)
    np.testing.assert_allclose(rollouts["obs"][..., 3], np.sin(theta), atol=1e-6)


def test_hinge_is_unlimited_and_pole_can_be_swung_up(rollouts) -> None:
    theta, modes = rollouts["q"][..., 1], rollouts["modes"]
    # With no force the pole just hangs (Brax's ±90° hinge limit would throw it about).
    assert np.all(np.abs(theta[modes == ZERO]) > 2.5)
    np.testing.assert_array_less(rollouts["reward"][modes == ZERO], -0.95)
    # The heuristic pumps it from hanging to (near) upright on every env.
    best = rollouts["reward"][modes == PUMP].max(axis=1)
    assert np.all(best > 0.8) and np.median(best) > 0.95


def test_random_actions_stay_finite_and_on_the_rail(rollouts) -> None:
    """Regression: at Brax's 0.02 s generalized step, this blew up to NaN."""
    assert np.all(np.isfinite(rollouts["obs"]))
    assert np.abs(rollouts["q"][..., 0]).max() < 1.25  # rail is ±1 m (soft limit)
