"""A user's own JAX env, outside std3_jax, for tests/test_user_env.py: a point on a line
pushed by a force in [−0.5, 0.5], rewarded for staying near 0; and envs that are wrong in
one way each, for the one-line errors."""

import jax.numpy as jnp
from brax.envs.base import Env, State


class Drift(Env):
    """obs [x, v]; v' = v + 0.1 a, x' = x + 0.1 v'; r = −x² − 0.01 a²; never terminates."""

    episode_length = 40
    action_bounds = (jnp.array([-0.5]), jnp.array([0.5]))

    def reset(self, rng):
        import jax

        x = jax.random.uniform(rng, (), minval=-1.0, maxval=1.0)
        obs = jnp.stack([x, jnp.float32(0.0)])
        return State(None, obs, jnp.float32(0.0), jnp.float32(0.0), {}, {})

    def step(self, state, action):
        x, v = state.obs
        v = v + 0.1 * action[0]
        x = x + 0.1 * v
        reward = -(x**2) - 0.01 * action[0] ** 2
        return state.replace(obs=jnp.stack([x, v]), reward=reward)

    @property
    def observation_size(self):
        return 2

    @property
    def action_size(self):
        return 1

    @property
    def backend(self):
        return "jax"


def make_drift(**kwargs):
    return Drift(**kwargs)


class NoObservationSize(Drift):
    @property
    def observation_size(self):
        raise AttributeError("observation_size")


class WrongActionBox(Drift):
    action_bounds = (jnp.array([-0.5, -0.5]), jnp.array([0.5, 0.5]))


class PythonBranch(Drift):
    def step(self, state, action):
        if state.obs[0] > 0:  # a Python branch on a traced value: not jittable
            return state
        return super().step(state, action)


DRIFT = Drift()  # an env object at module level: an import path to it works too
