"""What a measurement ran on, recorded next to every result (summary.json, benchmarks)."""

from __future__ import annotations

import importlib.metadata
import os
import platform
from typing import Any

import jax


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


LIBRARIES = ("std3-jax", "jax", "jaxlib", "flax", "optax", "brax", "chex", "orbax-checkpoint")


def library_versions() -> dict[str, str | None]:
    """The installed versions of std3-jax and the libraries it trains with."""
    versions: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def machine_info() -> dict[str, Any]:
    """CPU, core count, OS, Python and JAX versions, the JAX devices and the current load."""
    return {
        "processor": cpu_model(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jax_devices": [str(d) for d in jax.devices()],
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }
