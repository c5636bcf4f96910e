"""Environments for std3-jax, all behind the `brax.envs.Env` interface."""

import contextlib
import io

# mujoco.mjx prints "Failed to import warp" on import when its optional Warp backend is
# not installed; we never use that backend, so keep the message off the user's terminal.
with contextlib.redirect_stdout(io.StringIO()):
    import brax.envs  # noqa: F401

from std3_jax_envs.registry import (  # noqa: E402
    EnvInfo,
    EnvSpec,
    action_bounds,
    check_backend,
    env_info,
    get_spec,
    make,
    register,
    registered_names,
)

__all__ = [
    "EnvInfo",
    "EnvSpec",
    "action_bounds",
    "check_backend",
    "env_info",
    "get_spec",
    "make",
    "register",
    "registered_names",
]
