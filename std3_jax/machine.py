"""Deprecated: `std3_jax.machine` is now `std3_jax.provenance` (what a measurement ran on).

The old name is kept for std3-jax 0.2 only.
"""

import warnings

from std3_jax.provenance import *  # noqa: F403

warnings.warn(
    "std3_jax.machine is now std3_jax.provenance; the old name goes in std3-jax 0.3",
    DeprecationWarning,
    stacklevel=2,
)
