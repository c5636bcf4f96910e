"""A tiny deterministic env for episode-boundary tests: obs = [steps since reset, start]."""

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

import std3_jax_envs as envs


class CounterEnv(Env):
    """Terminates when the counter reaches `terminate_at` (0 = never). The start value is
    random, so a reset from a fresh key is distinguishable from the stored first state."""

    def __init__(self, terminate_at: int = 3, nan_after_done: bool = False):
        self.terminate_at = terminate_at
        self.nan_after_done = nan_after_done

    def reset(self, rng):
        start = jax.random.uniform(rng)
        obs = jnp.stack([jnp.float32(0.0), start])
        return State(obs, obs, jnp.float32(0.0), jnp.float32(0.0), {}, {})

    def step(self, state, action):
        count = state.pipeline_state[0] + 1.0
        obs = jnp.stack([count, state.pipeline_state[1]])
        done = jnp.where((self.terminate_at > 0) & (count >= self.terminate_at), 1.0, 0.0).astype(
            jnp.float32
        )
        reward = jnp.float32(1.0)
        if self.nan_after_done:  # like a terminated physics state that keeps being stepped
            past_end = (self.terminate_at > 0) & (count > self.terminate_at)
            reward = jnp.where(past_end, jnp.nan, reward)
            obs = jnp.where(past_end, jnp.nan, obs)
        return state.replace(pipeline_state=obs, obs=obs, reward=reward, done=done)

    @property
    def observation_size(self):
        return 2

    @property
    def action_size(self):
        return 1

    @property
    def backend(self):
        return "jax"


class ClippingEnv(CounterEnv):
    """A never-ending CounterEnv that executes the requested action clipped to ±`limit` and
    reports it as `info["executed_action"]`, as the highway's safety check does."""

    def __init__(self, limit: float = 0.25):
        super().__init__(terminate_at=0)
        self.limit = limit

    def reset(self, rng):
        state = super().reset(rng)
        return state.replace(info={"executed_action": jnp.zeros(1, jnp.float32)})

    def step(self, state, action):
        executed = jnp.clip(action, -self.limit, self.limit)
        stepped = super().step(state, action)
        return stepped.replace(info={**state.info, "executed_action": executed})


def register_counter_envs() -> None:
    """Register `counter_terminates` (terminates every 3rd step, time limit 10) and
    `counter_truncates` (never terminates, time limit 4) for tests that train on them."""
    envs.register(
        "counter_terminates", envs.EnvSpec("counter_env:CounterEnv", 10, (("terminate_at", 3),))
    )
    envs.register(
        "counter_truncates", envs.EnvSpec("counter_env:CounterEnv", 4, (("terminate_at", 0),))
    )
