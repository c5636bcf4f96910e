"""Shared test setup: a persistent compilation cache for the session.

Most tests compile the same small programs; with the cache each compiles once.
"""

import os
import tempfile

# The suite runs on two pytest-xdist workers: on a GPU machine neither may take 75 % of its
# memory up front.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import jax  # noqa: E402

jax.config.update(
    "jax_compilation_cache_dir",
    os.environ.get("STD3_TEST_CACHE", os.path.join(tempfile.gettempdir(), "std3_jax_test_cache")),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
# Two host devices, as the CLI uses on a 2-core machine: experiment tests run sharded.
jax.config.update("jax_num_cpu_devices", 2)
