"""`load_policy(run_dir, variant, seed)`: a trained actor as a jittable obs → action function."""

from __future__ import annotations

import json
import os
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from std3_jax import checkpoint, normalization
from std3_jax.networks import Actor, to_env_units


def load_policy(
    run_dir: str, variant: str | None = None, seed: int = 0
) -> Callable[[jax.Array], jax.Array]:
    """The deterministic policy μ of one run, in the environment's own units.

    The returned `policy(obs) -> action` applies the run's observation normalisation,
    the actor and the rescaling from [−1, 1] to the env's action bounds, so it can drive
    an environment we did not write. It is pure and jittable, and works on a single
    observation [S] or a batch [..., S].

    Args:
      run_dir: the `--out` directory of `python -m std3_jax.train`.
      variant: which variant; may be omitted when the run has only one.
      seed: which seed of that variant.
    """
    with open(os.path.join(run_dir, "config.json")) as f:
        meta = json.load(f)
    runs = [(r["variant"], int(r["seed"])) for r in meta["runs"]]
    variants = sorted({v for v, _ in runs})
    if variant is None:
        if len(variants) != 1:
            raise ValueError(f"run has several variants {variants}; pass variant=")
        variant = variants[0]
    if (variant, seed) not in runs:
        raise ValueError(f"no run ({variant!r}, seed {seed}) in {run_dir}; runs are {runs}")
    index = runs.index((variant, seed))
    tree = checkpoint.load_tree(os.path.join(run_dir, "policy"))
    pick = lambda x: jnp.asarray(np.asarray(x)[index])  # noqa: E731
    params = jax.tree.map(pick, tree["actor_params"])
    rms = normalization.RunningMeanStd(
        mean=pick(tree["obs_mean"]), var=pick(tree["obs_var"]), count=jnp.float32(0)
    )
    config, env_meta = meta["config"], meta["env"]
    low = jnp.asarray(env_meta["action_low"], jnp.float32)
    high = jnp.asarray(env_meta["action_high"], jnp.float32)
    actor = Actor(tuple(config["actor_hidden"]), len(env_meta["action_low"]))
    normalize = bool(config["normalize_obs"])
    clip = float(config["obs_clip"])

    def policy(obs: jax.Array) -> jax.Array:
        obs = jnp.asarray(obs, jnp.float32)
        if normalize:
            obs = normalization.normalize_obs(rms, obs, clip)
        action = actor.apply(params, obs)
        return to_env_units(action, low, high)

    return policy
