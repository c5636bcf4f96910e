"""Shared test setup: a persistent compilation cache for the session, two host devices and
the CLI's XLA:CPU options.

Most tests compile the same small programs; with the cache each compiles once.
"""

import os
import tempfile

# The suite runs on two pytest-xdist workers: on a GPU machine neither may take 75 % of its
# memory up front.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import jax  # noqa: E402
import pytest  # noqa: E402

from std3_jax import runtime  # noqa: E402

# The CLI's XLA:CPU options for every in-process test, before any test starts the backend:
# else they would hold in a worker only if a CLI test ran first in it, and a run's last bits
# (a borderline learning check among them) would depend on which tests shared its worker.
runtime.use_xla_cpu_flags()

jax.config.update(
    "jax_compilation_cache_dir",
    os.environ.get("STD3_TEST_CACHE", os.path.join(tempfile.gettempdir(), "std3_jax_test_cache")),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
# Two host devices, as the CLI uses on a 2-core machine: experiment tests run sharded.
jax.config.update("jax_num_cpu_devices", 2)

_CACHE_OPTIONS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")


@pytest.fixture(autouse=True)
def _keep_the_suite_cache_options():
    """The CLI's and the paper benchmarks' `main` set up the process as a user's run does:
    the compile cache's options and `XLA_FLAGS`. Put the suite's back after each test."""
    options = {name: getattr(jax.config, name) for name in _CACHE_OPTIONS}
    xla_flags = os.environ.get("XLA_FLAGS")
    yield
    for name, value in options.items():
        jax.config.update(name, value)
    if xla_flags is None:
        os.environ.pop("XLA_FLAGS", None)
    else:
        os.environ["XLA_FLAGS"] = xla_flags
