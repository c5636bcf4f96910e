"""`load_policy(run_dir, variant, seed)`: a trained actor as a jittable obs → action function."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from std3_jax import normalization
from std3_jax.errors import RunDirError
from std3_jax.networks import Actor, to_env_units
from std3_jax.rundir import RunDir


def load_policy(
    run_dir: str, variant: str | None = None, seed: int = 0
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
      seed: which seed of that variant.
    """
    directory = RunDir(run_dir)
    spec = directory.read_spec()
    runs = spec.runs
    if variant is None:
        if len(spec.labels) != 1:
            raise RunDirError(f"run has several variants {spec.labels}; pass variant=")
        variant = spec.labels[0]
    if (variant, seed) not in runs:
        raise RunDirError(f"no run ({variant!r}, seed {seed}) in {run_dir}; runs are {runs}")
    index = runs.index((variant, seed))
    tree = directory.load_policy_tree()
    pick = lambda x: jnp.asarray(np.asarray(x)[index])  # noqa: E731
    params = jax.tree.map(pick, tree["actor_params"])
    rms = normalization.RunningMeanStd(
        mean=pick(tree["obs_mean"]), var=pick(tree["obs_var"]), count=jnp.float32(0)
    )
    config = spec.config
    low = jnp.asarray(spec.env["action_low"], jnp.float32)
    high = jnp.asarray(spec.env["action_high"], jnp.float32)
    actor = Actor(config.actor_hidden, len(spec.env["action_low"]))
    normalize = config.normalize_obs
    clip = config.obs_clip

    def policy(obs: jax.Array) -> jax.Array:
        obs = jnp.asarray(obs, jnp.float32)
        if normalize:
            obs = normalization.normalize_obs(rms, obs, clip)
        return to_env_units(actor.apply(params, obs), low, high)

    return policy
