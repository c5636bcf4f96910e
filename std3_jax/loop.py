"""Deprecated: `std3_jax.loop` is now `std3_jax.host_loop` (the host loop and its hooks).

The old name is kept for std3-jax 0.2 only.
"""

import warnings

from std3_jax.host_loop import *  # noqa: F403

warnings.warn(
    "std3_jax.loop is now std3_jax.host_loop; the old name goes in std3-jax 0.3",
    DeprecationWarning,
    stacklevel=2,
)
