"""`load_policy(run_dir, variant, seed)`: a trained actor as a jittable obs → action function."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from std3_jax import normalization
from std3_jax.errors import ConfigError
from std3_jax.networks import make_actor, to_env_units
from std3_jax.rundir import RunDir


def choose_run(spec: Any, variant: str | None, seed: int | None) -> tuple[str, int]:
    """The (label, seed) of one run of a run directory's `spec` (`RunDir.read_spec`):
    `variant` may be omitted when the run has one, `seed` for its first seed. A choice the
    run does not have is a `ConfigError` that lists what it has."""
    if variant is None:
        if len(spec.labels) != 1:
            raise ConfigError(
                "the run has several variants; pass --variant (variant= in Python), one of: "
                + ", ".join(spec.labels)
            )
        variant = spec.labels[0]
    if variant not in spec.labels:
        raise ConfigError(f"no variant {variant!r} in the run; it has: {', '.join(spec.labels)}")
    seed = spec.seeds[0] if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ConfigError(
            f"seed must be an integer, got {seed!r} ({type(seed).__name__}); its seeds are "
            f"{list(spec.seeds)}"
        )
    seed = int(seed)
    if seed not in spec.seeds:
        raise ConfigError(f"no seed {seed} in the run; its seeds are {list(spec.seeds)}")
    return variant, seed


def load_policy(
    run_dir: str | os.PathLike[str], variant: str | None = None, seed: int | None = None
) -> Callable[[jax.Array], jax.Array]:
    """The deterministic policy μ of one run, in the environment's own units.

    The returned `policy(obs) -> action` applies the run's observation normalisation,
    the actor and the rescaling from [−1, 1] to the env's action bounds, so it can drive
    an environment we did not write. It is pure and jittable, and works on a single
    observation [S] or a batch [..., S]. It works in any process, with any device count:
    the run directory stores plain arrays.

    Args:
      run_dir: the `--out` directory of `python -m std3_jax.train`.
      variant: which variant, or in a sweep which variant at which point, by its label
        (`std3_s_lin[lin_max_weight=0.4]`); may be omitted when the run has only one.
      seed: which seed of that variant; None: the run's first (0 unless `--first-seed`).

    A variant or seed the run does not have raises a `ConfigError` naming what it has; an
    observation whose last axis is not the env's observation size raises a ValueError
    (when the policy is traced, so at no cost inside `jax.jit`).
    """
    directory = RunDir(run_dir)
    spec = directory.read_spec()
    index = spec.runs.index(choose_run(spec, variant, seed))
    tree = directory.load_policy_tree()
    pick = lambda x: jnp.asarray(np.asarray(x)[index])  # noqa: E731
    params = jax.tree.map(pick, tree["actor_params"])
    rms = normalization.RunningMeanStd(
        mean=pick(tree["obs_mean"]), var=pick(tree["obs_var"]), count=jnp.float32(0)
    )
    config = spec.config
    low = jnp.asarray(spec.env["action_low"], jnp.float32)
    high = jnp.asarray(spec.env["action_high"], jnp.float32)
    actor = make_actor(config.algorithm, config.actor_hidden, len(spec.env["action_low"]))
    normalize = config.normalize_obs
    clip = config.obs_clip

    size = spec.env.get("observation_size")

    def policy(obs: jax.Array) -> jax.Array:
        obs = jnp.asarray(obs, jnp.float32)
        if size is not None and (obs.ndim == 0 or obs.shape[-1] != size):
            raise ValueError(
                f"the policy of {spec.config.env} takes observations of shape [{size}] or "
                f"[..., {size}], got {tuple(obs.shape)}"
            )
        if normalize:
            obs = normalization.normalize_obs(rms, obs, clip)
        return to_env_units(actor.apply(params, obs), low, high)

    return policy
