"""Name → environment registry behind `envs.make`.

Entries are imported lazily ("module:factory") so that importing `envs` stays cheap and
an optional environment family (the Brax physics tasks, the highway simulator) only
pays its import cost when it is asked for.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from typing import Any, NamedTuple

from brax.envs import base as brax_base
from brax.envs.wrappers import training as brax_training


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """How to build one named environment.

    Attributes:
      factory: "module:callable" returning an (un-time-limited) `brax.envs.Env`.
      episode_length: the time limit k_M; reaching it is a *truncation*, not a termination.
      kwargs: default keyword arguments for the factory, overridable in `make`.
      backends: the physics backends the factory takes as `backend=`; empty for the
        pure-JAX envs, which have none to choose.
    """

    factory: str
    episode_length: int
    kwargs: tuple[tuple[str, Any], ...] = ()
    backends: tuple[str, ...] = ()


# Brax's physics pipelines.
PHYSICS_BACKENDS = ("generalized", "positional", "spring", "mjx")


# The Brax physics tasks, by their Brax names.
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

_REGISTRY: dict[str, EnvSpec] = {
    "pendulum": EnvSpec("envs.pendulum:Pendulum", 200),
    "mountain_car_continuous": EnvSpec("envs.mountain_car:MountainCarContinuous", 999),
    "inverted_pendulum_swingup": EnvSpec(
        "envs.swingup:make_swingup", 1000, backends=PHYSICS_BACKENDS
    ),
    "highway_overtaking": EnvSpec("envs.highway.scenarios:make_overtaking", 600),
    # The overtaking scenario with the safety check on (App. A: unsafe actions are mapped to
    # the nearest safe ones): without it TD3 learns to drive into the lead vehicle, since
    # every reward is ≤ 0 and a crash ends the episode (results/RESULTS.md).
    "highway_overtaking_safe": EnvSpec(
        "envs.highway.scenarios:make_overtaking", 600, (("safety", True),)
    ),
    "highway_driving": EnvSpec("envs.highway.scenarios:make_driving", 5000),
    **{
        name: EnvSpec(
            "envs.brax_envs:make_brax",
            1000,
            (("name", name),),
            backends=("generalized",) if name == "swimmer" else PHYSICS_BACKENDS,
        )
        for name in BRAX_NAMES
    },
}


def register(name: str, spec: EnvSpec) -> None:
    """Add (or replace) environment `name`, e.g. a user's own brax `Env`."""
    if not name or not isinstance(spec, EnvSpec):
        raise ValueError("register(name, spec) needs a non-empty name and an EnvSpec")
    _REGISTRY[name] = spec


def registered_names() -> tuple[str, ...]:
    """All names accepted by `make`, sorted."""
    return tuple(sorted(_REGISTRY))


def get_spec(name: str) -> EnvSpec:
    """The `EnvSpec` of `name`; unknown names raise a `ValueError` listing the valid ones."""
    if name not in _REGISTRY:
        valid = ", ".join(registered_names())
        raise ValueError(f"unknown env {name!r}; valid names are: {valid}")
    return _REGISTRY[name]


def check_backend(name: str, backend: str | None) -> None:
    """Raise a `ValueError` saying what is allowed unless `backend` is None (the env's
    default) or one of the physics backends that env `name` accepts."""
    if backend is None:
        return
    valid = get_spec(name).backends
    if not valid:
        raise ValueError(f"env {name!r} is pure JAX and has no physics backend to choose")
    if backend not in valid:
        raise ValueError(
            f"backend {backend!r} is not available for {name!r}; valid: {', '.join(valid)}"
        )


def _resolve(factory: str) -> Callable[..., brax_base.Env]:
    module_name, attr = factory.split(":")
    return getattr(importlib.import_module(module_name), attr)


def make(name: str, *, episode_length: int | None = None, **overrides: Any) -> brax_base.Env:
    """Build environment `name` as a `brax.envs.Env` with its time limit applied.

    The returned env is wrapped in brax's `EpisodeWrapper`, so reaching the time limit
    sets `done = 1` and `info['truncation'] = 1`; a true termination has
    `done = 1, truncation = 0`. It is a single (unbatched) instance: `vmap` it, or wrap it
    with `brax.envs.wrappers.training.VmapWrapper`.

    Args:
      name: one of `registered_names()`.
      episode_length: override the time limit k_M (steps); defaults to the env's own.
      **overrides: keyword arguments for the env's constructor (e.g. `backend="mjx"`).

    Returns:
      The time-limited environment.
    """
    spec = get_spec(name)
    length = spec.episode_length if episode_length is None else int(episode_length)
    if length <= 0:
        raise ValueError(f"episode_length must be a positive number of steps, got {length}")
    check_backend(name, overrides.get("backend"))
    kwargs = {**dict(spec.kwargs), **overrides}
    env = _resolve(spec.factory)(**kwargs)
    return brax_training.EpisodeWrapper(env, episode_length=length, action_repeat=1)


def action_bounds(env: brax_base.Env) -> tuple[Any, Any]:
    """(low, high) of the env's action box, in the env's own units.

    Envs may define an `action_bounds` attribute (brax wrappers forward attribute
    lookups to the wrapped env); Brax physics envs without one take [-1, 1].
    """
    import numpy as np

    bounds = getattr(env, "action_bounds", None)
    if bounds is None:
        ones = np.ones(env.action_size, dtype=np.float32)
        return -ones, ones
    low, high = bounds
    return np.asarray(low, np.float32), np.asarray(high, np.float32)


class EnvInfo(NamedTuple):
    """Static facts about an environment: sizes, action box, time limit and backend."""

    observation_size: int
    action_size: int
    action_low: Any  # np.ndarray [A], env units
    action_high: Any  # np.ndarray [A]
    episode_length: int
    backend: str  # the physics backend in use ("jax" for the pure-JAX envs)


def env_info(env: brax_base.Env) -> EnvInfo:
    """The `EnvInfo` of an env built by `make`."""
    low, high = action_bounds(env)
    return EnvInfo(
        observation_size=int(env.observation_size),
        action_size=int(env.action_size),
        action_low=low,
        action_high=high,
        episode_length=int(env.episode_length),
        backend=str(env.backend),
    )
