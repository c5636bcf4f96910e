"""Every Brax task by its Brax name: builds, resets and steps under jit and vmap.

Compilation dominates on CPU (several seconds per env and backend), so each env is
compiled once, on the backend that compiles fastest for it, for a 3-step scan.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import std3_jax_envs as envs
from std3_jax_envs.brax_envs import BACKENDS, DEFAULT_BACKENDS, make_brax

BRAX_NAMES = (
    "ant",
    "halfcheetah",
    "hopper",
    "humanoid",
    "humanoidstandup",
    "inverted_pendulum",
    "inverted_double_pendulum",
    "pusher",
    "reacher",
    "swimmer",
    "walker2d",
)
# Cheapest backend to compile, per `benchmarks/env_throughput.py` (compile_s, 1 env).
TEST_BACKEND = {**dict.fromkeys(BRAX_NAMES, "spring"), "swimmer": "generalized"}
STEPS = 3
# Tests run tiny programs once: spend less time optimising them (about 35% less compile).
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def test_every_brax_name_is_registered() -> None:
    brax_specs = {
        name
        for name in envs.registered_names()
        if envs.get_spec(name).factory == "std3_jax_envs.brax_envs:make_brax"
    }
    assert brax_specs == set(BRAX_NAMES)
    assert set(DEFAULT_BACKENDS) == set(BRAX_NAMES) | {"inverted_pendulum_swingup"}
    assert set(DEFAULT_BACKENDS.values()) <= set(BACKENDS)


@pytest.mark.parametrize("name", BRAX_NAMES)
def test_default_backend_override_and_action_bounds(name: str) -> None:
    env = envs.make(name)
    assert env.backend == DEFAULT_BACKENDS[name]
    supported = envs.get_spec(name).backends
    others = [b for b in supported if b != DEFAULT_BACKENDS[name]]
    if others:
        assert envs.make(name, backend=others[0]).backend == others[0]
    for unsupported in set(BACKENDS) - set(supported):
        with pytest.raises(ValueError, match="not available"):
            envs.make(name, backend=unsupported)
    low, high = envs.action_bounds(env)
    assert low.shape == high.shape == (env.action_size,)
    # Every Brax task takes [-1, 1] (see envs/brax_envs.py); the saturation test below
    # checks that this box has full authority.
    np.testing.assert_array_equal(low, -1.0)
    np.testing.assert_array_equal(high, 1.0)


def test_unknown_backend_is_rejected() -> None:
    with pytest.raises(ValueError, match="not available.*valid: generalized, positional"):
        make_brax("hopper", backend="bullet")
    with pytest.raises(ValueError, match="pure JAX"):
        envs.make("pendulum", backend="mjx")


def _rollout(env, key: jax.Array, actions: jax.Array):
    def body(state, action):
        state = env.step(state, action)
        return state, (state.obs, state.reward, state.done)

    first = env.reset(key)
    last, (obs, reward, done) = jax.lax.scan(body, first, actions)
    return first.obs, obs, reward, done, last.pipeline_state.q, last.pipeline_state.qd


@pytest.mark.parametrize("name", BRAX_NAMES)
def test_reset_and_step_under_jit_and_vmap(name: str) -> None:
    """One compiled program per env: `jit(vmap(reset, then a scan of steps))`.

    The 5 envs start from the same state and each holds one constant action: high and
    1.5·high must give the same motion (saturation), 0.5·high a different one (authority).
    """
    env = envs.make(name, backend=TEST_BACKEND[name])
    n_obs, n_act = env.observation_size, env.action_size
    low, high = (jnp.asarray(b) for b in envs.action_bounds(env))
    probe = jnp.stack([high, 1.5 * high, 0.5 * high, low, 1.5 * low])
    actions = jnp.broadcast_to(probe[:, None, :], (5, STEPS, n_act))
    keys = jnp.broadcast_to(jax.random.PRNGKey(0), (5, 2))

    rollout = jax.jit(jax.vmap(lambda k, a: _rollout(env, k, a)), compiler_options=FAST_COMPILE)
    rollouts = rollout(keys, actions)
    obs0, obs, reward, done, q, qd = (np.asarray(x) for x in rollouts)
    assert obs0.shape == (5, n_obs) and obs.shape == (5, STEPS, n_obs)
    assert reward.shape == done.shape == (5, STEPS)
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    np.testing.assert_array_equal(obs0, np.broadcast_to(obs0[0], obs0.shape))
    state = np.concatenate([q, qd], axis=1)
    np.testing.assert_allclose(state[0], state[1], atol=1e-5)  # high saturates
    np.testing.assert_allclose(state[3], state[4], atol=1e-5)  # low saturates
    assert not np.allclose(state[0], state[2], atol=1e-5)  # inside the box still matters


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", BRAX_NAMES)
def test_every_backend_steps_finite(name: str, backend: str) -> None:
    """Every (env, backend): one env under plain jit, and 4 under jit of vmap, 20 steps."""
    if backend not in envs.get_spec(name).backends:
        pytest.skip(f"Brax's {name} does not support {backend}")
    env = envs.make(name, backend=backend)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    actions = jax.random.uniform(keys[0], (4, 20, env.action_size), minval=-1, maxval=1)
    _, obs, reward, _, _, _ = jax.jit(lambda k, a: _rollout(env, k, a))(keys[0], actions[0])
    assert obs.shape == (20, env.observation_size)
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    _, obs, reward, _, _, _ = jax.jit(jax.vmap(lambda k, a: _rollout(env, k, a)))(keys, actions)
    assert obs.shape == (4, 20, env.observation_size)
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))


@pytest.mark.e2e  # MJX's and MuJoCo's programs
def test_mujoco_reference_matches_mjx_and_tells_backends_apart() -> None:
    """`env_throughput --agreement`: MuJoCo's own mj_step on the task's model is the
    reference. mjx (MuJoCo's JAX port) follows it on the inverted pendulum, spring does not,
    and the reference has moved (a no-op reference would make every distance 0)."""
    from benchmarks import env_throughput

    q0 = np.asarray(envs.make("inverted_pendulum", backend="mjx").unwrapped.sys.init_q)
    reference = env_throughput.mujoco_final_positions("inverted_pendulum", seconds=0.2)
    assert np.linalg.norm(reference - q0) > 0.05
    np.testing.assert_allclose(
        env_throughput.final_positions("inverted_pendulum", "mjx", seconds=0.2),
        reference,
        atol=1e-4,
    )
    distance = env_throughput.agreement_with_mujoco("inverted_pendulum", ["mjx", "spring"], 0.2)
    assert distance["mjx"] < 1e-3 < 0.1 < distance["spring"]
