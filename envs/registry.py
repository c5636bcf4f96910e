"""Name → environment registry behind `std3_jax_envs.make`.

Entries are imported lazily ("module:factory") so that importing `std3_jax_envs` stays cheap
and an optional environment family (the Brax physics tasks, the highway simulator) only
pays its import cost when it is asked for.

A user's own environment comes in two ways: by an import path "package.module:factory" as
the env name (`--env mypkg.envs:make_env`; a fresh process resolves it, so a run of it
resumes and evaluates anywhere the package imports), or by `register(name, env_or_factory)`
in the process that trains it. Either is checked when it is made (`check_env`): the
attributes the trainer reads, and that `reset` and `step` trace under `jax.jit`.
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

    factory: str | Callable[..., brax_base.Env]
    episode_length: int
    kwargs: tuple[tuple[str, Any], ...] = ()
    backends: tuple[str, ...] = ()
    user: bool = False  # a user's env: checked by `check_env` when made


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
    "pendulum": EnvSpec("std3_jax_envs.pendulum:Pendulum", 200),
    "mountain_car_continuous": EnvSpec("std3_jax_envs.mountain_car:MountainCarContinuous", 999),
    "inverted_pendulum_swingup": EnvSpec(
        "std3_jax_envs.swingup:make_swingup", 1000, backends=PHYSICS_BACKENDS
    ),
    "highway_overtaking": EnvSpec("std3_jax_envs.highway.scenarios:make_overtaking", 600),
    # The overtaking scenario with the safety check on (App. A: unsafe actions are mapped to
    # the nearest safe ones): without it TD3 learns to drive into the lead vehicle, since
    # every reward is ≤ 0 and a crash ends the episode (results/RESULTS.md).
    "highway_overtaking_safe": EnvSpec(
        "std3_jax_envs.highway.scenarios:make_overtaking", 600, (("safety", True),)
    ),
    "highway_driving": EnvSpec("std3_jax_envs.highway.scenarios:make_driving", 5000),
    **{
        name: EnvSpec(
            "std3_jax_envs.brax_envs:make_brax",
            1000,
            (("name", name),),
            backends=("generalized",) if name == "swimmer" else PHYSICS_BACKENDS,
        )
        for name in BRAX_NAMES
    },
}


def register(
    name: str,
    env: EnvSpec | brax_base.Env | Callable[..., brax_base.Env] | str,
    *,
    episode_length: int | None = None,
) -> None:
    """Add (or replace) environment `name`: an `EnvSpec`, or a user's own env as a
    `brax.envs.Env` object, a factory returning one, or an import path "module:factory".

    A user's env needs a time limit: `episode_length` here, or an int `episode_length`
    attribute on the env. The registration lasts this process; a run records a factory
    that lives in an importable module (not `__main__`) in its config.json, so that
    resume and evaluate in a fresh process find it again (`factory_path`).
    """
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"an env's name must be a non-empty string without ':', got {name!r}")
    if isinstance(env, EnvSpec):
        _REGISTRY[name] = env
        return
    if isinstance(env, str):
        resolve_factory(env)  # a bad path is an error now
    elif not (isinstance(env, brax_base.Env) or callable(env)):
        raise ValueError(
            f"register({name!r}, …) needs a brax.envs.Env, a factory returning one, an "
            f"import path 'module:factory' or an EnvSpec, got {type(env).__name__}"
        )
    factory = env if not isinstance(env, brax_base.Env) else (lambda: env)
    _REGISTRY[name] = EnvSpec(factory, _time_limit(env, episode_length, name), user=True)


def _time_limit(env: Any, episode_length: int | None, name: str) -> int:
    """A user env's time limit: `episode_length`, else the env's own attribute; 0 until
    the env is built, when `make` asks for one."""
    if episode_length is not None:
        if isinstance(episode_length, bool) or not isinstance(episode_length, int):
            raise ValueError(f"episode_length of {name!r} must be an integer")
        return episode_length
    own = getattr(env, "episode_length", None)
    return own if isinstance(own, int) and not isinstance(own, bool) else 0


def is_import_path(name: str) -> bool:
    """Whether env `name` is an import path "package.module:factory" (a user's env)."""
    return isinstance(name, str) and ":" in name


def registered_names() -> tuple[str, ...]:
    """All names accepted by `make`, sorted (import paths are accepted besides them)."""
    return tuple(sorted(_REGISTRY))


def get_spec(name: str) -> EnvSpec:
    """The `EnvSpec` of `name` (a registered name or an import path "module:factory");
    unknown names raise a `ValueError` listing the valid ones."""
    if is_import_path(name):
        return EnvSpec(name, 0, user=True)
    if name not in _REGISTRY:
        valid = ", ".join(registered_names())
        raise ValueError(
            f"unknown env {name!r}; valid names are: {valid}, or your own env as "
            "'package.module:factory'"
        )
    return _REGISTRY[name]


def factory_path(name: str) -> str | None:
    """The import path "module:qualname" of a registered user env's factory, if a fresh
    process can import it (a module-level function or class outside `__main__`); None
    otherwise, and for an env named by its import path (the name says it)."""
    spec = _REGISTRY.get(name)
    if spec is None or not spec.user:
        return None
    if isinstance(spec.factory, str):
        return spec.factory
    module = getattr(spec.factory, "__module__", None)
    qualname = getattr(spec.factory, "__qualname__", "")
    if not module or module == "__main__" or "<" in qualname or "." in qualname:
        return None
    return f"{module}:{qualname}"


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


def check_import_path(path: str) -> tuple[str, str]:
    """(module, attribute) of an import path "package.module:factory"; a `ValueError` if it
    is not of that form (nothing is imported)."""
    module_name, _, attr = path.partition(":")
    names = [*module_name.split("."), attr]
    if not all(n.isidentifier() for n in names):
        raise ValueError(f"env {path!r}: an import path is 'package.module:factory'")
    return module_name, attr


def resolve_factory(factory: str | Callable[..., brax_base.Env]) -> Callable[..., brax_base.Env]:
    """The factory of an import path "module:attribute" (an env object there is returned
    as a factory of itself); errors are one line."""
    if not isinstance(factory, str):
        return factory
    module_name, attr = check_import_path(factory)
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"env {factory!r}: cannot import {module_name!r} ({err})") from None
    if not hasattr(module, attr):
        raise ValueError(f"env {factory!r}: module {module_name!r} has no {attr!r}")
    found = getattr(module, attr)
    if isinstance(found, brax_base.Env):
        return lambda: found
    if not callable(found):
        raise ValueError(f"env {factory!r}: {attr!r} is neither an env nor a factory of one")
    return found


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
    check_backend(name, overrides.get("backend"))
    kwargs = {**dict(spec.kwargs), **overrides}
    env = resolve_factory(spec.factory)(**kwargs)
    length = spec.episode_length if episode_length is None else int(episode_length)
    if spec.user:
        check_env(env, name)
        if episode_length is None:
            length = _time_limit(env, None, name) or spec.episode_length
        if length <= 0:
            raise ValueError(
                f"env {name!r} has no time limit: set episode_length (--set "
                "episode_length=N, or register(…, episode_length=N))"
            )
    if length <= 0:
        raise ValueError(f"episode_length must be a positive number of steps, got {length}")
    return brax_training.EpisodeWrapper(env, episode_length=length, action_repeat=1)


def check_env(env: Any, name: str) -> None:
    """A one-line `ValueError` unless `env` is what the trainer needs: a `brax.envs.Env`
    (reset(key) and step(state, action) returning a `brax.envs.State`), positive integer
    `observation_size` and `action_size`, an action box of `action_size` (`action_bounds`,
    optional) and a reset and step that trace under `jax.jit` (checked abstractly, by
    `jax.eval_shape`: nothing is compiled) with an observation of `observation_size` and a
    scalar reward and done."""
    import jax
    import jax.numpy as jnp

    where = f"env {name!r}"
    for method in ("reset", "step"):
        if not callable(getattr(env, method, None)):
            raise ValueError(f"{where} has no {method}() method: it must be a brax.envs.Env")
    for attr in ("observation_size", "action_size"):
        try:
            value = getattr(env, attr)
        except Exception as err:  # noqa: BLE001 - a property that fails is the same fault
            raise ValueError(f"{where}: {attr} raised {type(err).__name__}: {err}") from None
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ValueError(f"{where}: {attr} must be a positive int, got {value!r}")
    low, high = action_bounds(env)
    if low.shape != (env.action_size,) or high.shape != (env.action_size,):
        raise ValueError(
            f"{where}: action_bounds have shapes {low.shape} and {high.shape}, not "
            f"({env.action_size},) for action_size {env.action_size}"
        )
    try:
        state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
        action = jax.ShapeDtypeStruct((env.action_size,), jnp.float32)
        stepped = jax.eval_shape(env.step, state, action)
    except Exception as err:  # noqa: BLE001 - any tracing failure is the env's
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ValueError(
            f"{where}: reset/step do not trace under jax.jit ({type(err).__name__}: {first})"
        ) from None
    for label, st in (("reset", state), ("step", stepped)):
        if not isinstance(st, brax_base.State):
            raise ValueError(f"{where}: {label} must return a brax.envs.State")
        if tuple(st.obs.shape) != (env.observation_size,):
            raise ValueError(
                f"{where}: {label}'s observation has shape {tuple(st.obs.shape)}, not "
                f"({env.observation_size},) for observation_size {env.observation_size}"
            )
        for field in ("reward", "done"):
            if tuple(getattr(st, field).shape) != ():
                raise ValueError(f"{where}: {label}'s {field} must be a scalar")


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
        backend=str(getattr(env, "backend", "jax")),
    )
