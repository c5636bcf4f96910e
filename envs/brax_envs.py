"""The Brax physics tasks by their Brax names, with a measured default backend each.

`make_brax(name)` returns `brax.envs.get_environment(name, backend=...)` in a thin
wrapper that adds `action_bounds`. Every Brax task takes agent actions in [-1, 1]:
`humanoid`, `humanoidstandup`, `inverted_pendulum` and `pusher` rescale [-1, 1] onto
their actuators' `ctrl_range` inside `step`; all the others pass the action straight to
actuators whose `ctrl_range` is [-1, 1]. The physics pipelines clip to `ctrl_range`, so
[-1, 1] is exactly the box with full authority (a larger box only saturates).
"""

from __future__ import annotations

import functools
from typing import Any

import brax.envs
import jax
import jax.numpy as jnp
import numpy as np
from brax import fluid as brax_fluid
from brax.envs.base import Env, PipelineEnv, Wrapper

from std3_jax_envs.registry import PHYSICS_BACKENDS, check_backend

BACKENDS = PHYSICS_BACKENDS

# Default backend per env. The paper's locomotion tasks (hopper, walker2d, ant) take the
# backend whose motion is closest to MuJoCo's own (`python -m benchmarks.env_throughput
# --agreement`: ||q_T - q_T(mj_step)|| / ||q_T(mj_step) - q_0|| after 0.25 s / 1 s of the same
# constant action, MuJoCo 4.0.1, Brax 0.14.2): mjx, at 0.004 / 0.000001 on hopper,
# 0.00007 / 0.0002 on walker2d and 0.026 / 0.024 on ant, where generalized is at
# 0.016 / 0.016, 0.84 / 3.5 and 0.79 / 1.2 and spring at 0.15 / 0.90, 0.41 / 0.57 and
# 0.16 / 0.18. Faithful dynamics matter more than speed there: at one env per run the env
# is at most about a fifth of the training time (`benchmarks/learning_envs.py`).
#
# The others take the one with the most env-steps/s at 64 vmapped envs (it also wins at 1 and 8
# envs) in `python -m benchmarks.env_throughput` (jit of a 200-step lax.scan, compile excluded, best
# of >= 3 runs), measured 2026-12-14 on the 2-core x86_64 CPU dev container shared with other jobs
# (JAX 0.10.2, Brax 0.14.2, MuJoCo 4.0.1); the table is in docs/environments.md (Env throughput per
# backend). Two exceptions: Brax's swimmer only runs on generalized, and the swing-up excludes
# spring (its soft rail limit lets the cart run 1 m past the rail end and the pole spin at 100 rad/s
# under random actions), so it takes the fastest of the others, mjx. Spring and positional are also
# the least faithful to MuJoCo; pass `backend=` to choose another. inverted_pendulum and
# inverted_double_pendulum are chosen by learning, not speed (`benchmarks/learning_envs.py`, TD3, 3
# seeds, 30 000 steps, quick preset): the best eval returns per seed were 1000, 1000, 1000 on
# generalized against 76, 69, 70 on spring for the pendulum, and 2950, 2024, 2176 against 1188,
# 1088, 884 for the double pendulum. At one env per run the trainer is not env-bound: the spring
# runs took 196 s and 240 s of wall time, the generalized ones 269 s and 252 s, though spring steps
# 2-5x faster alone.
DEFAULT_BACKENDS: dict[str, str] = {
    "ant": "mjx",
    "halfcheetah": "spring",
    "hopper": "mjx",
    "humanoid": "spring",
    "humanoidstandup": "spring",
    "inverted_pendulum": "generalized",
    "inverted_double_pendulum": "generalized",
    "pusher": "spring",
    "reacher": "spring",
    "swimmer": "generalized",
    "walker2d": "mjx",
    "inverted_pendulum_swingup": "mjx",
}

# Tasks whose `step` maps an action in [-1, 1] onto the actuator ctrl_range itself.
RESCALED_IN_STEP = frozenset({"humanoid", "humanoidstandup", "inverted_pendulum", "pusher"})


class _NumpyWithOldClip:
    """`jax.numpy`, except that `clip` also takes the `a_min`/`a_max` keywords."""

    def __getattr__(self, name: str) -> Any:
        return getattr(jnp, name)

    @staticmethod
    def clip(x, min=None, max=None, *, a_min=None, a_max=None):
        return jnp.clip(x, a_min if min is None else min, a_max if max is None else max)


def _patch_brax_fluid() -> None:
    """Brax 0.14.2's fluid drag (used by `swimmer`) calls `jp.clip(..., a_min=...)`, which
    newer JAX removed (TypeError). Give that one module a `jp` that still accepts it."""
    try:
        jnp.clip(1.0, a_min=0.0)
    except TypeError:
        brax_fluid.jp = _NumpyWithOldClip()


_patch_brax_fluid()


def default_backend(name: str) -> str:
    """The measured-fastest backend for `name` (see `DEFAULT_BACKENDS`)."""
    if name not in DEFAULT_BACKENDS:
        raise ValueError(f"no default backend for {name!r}; known: {sorted(DEFAULT_BACKENDS)}")
    return DEFAULT_BACKENDS[name]


def brax_action_bounds(name: str, env: PipelineEnv) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the action box that `env.step` accepts with full authority."""
    ones = np.ones((env.action_size,), dtype=np.float32)
    if name in RESCALED_IN_STEP:
        return -ones, ones
    ctrl_range = np.asarray(env.sys.actuator.ctrl_range, dtype=np.float32)
    low = np.where(np.isfinite(ctrl_range[:, 0]), ctrl_range[:, 0], -ones)
    high = np.where(np.isfinite(ctrl_range[:, 1]), ctrl_range[:, 1], ones)
    return low.astype(np.float32), high.astype(np.float32)


class BraxEnv(Wrapper):
    """A Brax task with its `action_bounds` attached; steps and resets are unchanged."""

    def __init__(self, env: Env, name: str, action_bounds: tuple[np.ndarray, np.ndarray]):
        super().__init__(env)
        self.name = name
        self._action_bounds = action_bounds

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self._action_bounds

    @functools.cached_property
    def observation_size(self) -> int:
        # Brax's own `observation_size` runs an un-jitted reset (seconds on CPU); tracing
        # the reset for its output shape gives the same number at a fraction of the cost.
        return jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1]


def make_brax(name: str, backend: str | None = None, **kwargs: Any) -> BraxEnv:
    """The Brax task `name` (un-time-limited; `envs.make` adds the time limit).

    Args:
      name: a Brax environment name, e.g. "hopper".
      backend: one of `BACKENDS`; defaults to `default_backend(name)`.
      **kwargs: forwarded to the Brax env's constructor (e.g. `n_frames`).

    Returns:
      The env, with an `action_bounds` attribute.
    """
    backend = default_backend(name) if backend is None else backend
    check_backend(name, backend)
    env = brax.envs.get_environment(name, backend=backend, **kwargs)
    return BraxEnv(env, name, brax_action_bounds(name, env))
