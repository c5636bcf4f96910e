"""Auto-reset that keeps the true final observation and resets from a fresh key.

brax's `AutoResetWrapper` has two traps for off-policy learning (SPEC §8): it overwrites
`state.obs` with the reset observation, so a transition built from it stores the wrong
`next_obs`; and it resets every episode to the same stored first state. This wrapper
stores the pre-reset observation in `info['final_obs']` and draws each new episode from
the env's initial distribution with a key carried in `info['reset_key']`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State, Wrapper

# Keys that describe the step just taken and must survive the reset.
_STEP_KEYS = ("truncation", "episode_done", "episode_metrics", "final_obs", "reset_key")


class FreshAutoResetWrapper(Wrapper):
    """Resets a done (unbatched) env with `jnp.where`, from a fresh random initial state.

    After `step`, `done`, `reward` and `info['truncation']` describe the step just taken,
    `info['final_obs']` is that step's true observation s_{t+1}, and `obs` is already the
    first observation of the next episode when `done`.
    """

    def reset(self, rng: jax.Array) -> State:
        reset_key, env_key = jax.random.split(rng)
        state = self.env.reset(env_key)
        state.info["reset_key"] = reset_key
        state.info["final_obs"] = state.obs
        return state

    def step(self, state: State, action: jax.Array) -> State:
        reset_key, env_key = jax.random.split(state.info["reset_key"])
        info = {k: v for k, v in state.info.items() if k not in ("final_obs", "reset_key")}
        stepped = self.env.step(state.replace(info=info), action)
        fresh = self.env.reset(env_key)
        done = stepped.done > 0

        def select(fresh_leaf: jax.Array, stepped_leaf: jax.Array) -> jax.Array:
            return jnp.where(done, fresh_leaf, stepped_leaf)

        new_info = dict(stepped.info)
        for key, value in fresh.info.items():
            if key not in _STEP_KEYS and key in new_info:
                new_info[key] = jax.tree.map(select, value, new_info[key])
        new_info["final_obs"] = stepped.obs
        new_info["reset_key"] = reset_key
        return stepped.replace(
            pipeline_state=jax.tree.map(select, fresh.pipeline_state, stepped.pipeline_state),
            obs=jax.tree.map(select, fresh.obs, stepped.obs),
            info=new_info,
        )
