"""Deprecated: `std3_jax.evaluation` is now `std3_jax.episodes` (the jitted episode runner).

The old name is kept for std3-jax 0.2 only.
"""

import warnings

from std3_jax.episodes import *  # noqa: F403

warnings.warn(
    "std3_jax.evaluation is now std3_jax.episodes; the old name goes in std3-jax 0.3",
    DeprecationWarning,
    stacklevel=2,
)
