"""What a measurement ran on, recorded next to every result (summary.json, benchmarks)."""

from __future__ import annotations

import importlib.metadata
import os
import platform
from typing import Any

import jax


def _read_cpuinfo() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return f.read()
    except OSError:
        return ""


def _first_processor(cpuinfo: str | None = None) -> dict[str, str]:
    """The fields of the first processor's block of /proc/cpuinfo (or of `cpuinfo`); empty
    where there is none."""
    if cpuinfo is None:
        cpuinfo = _read_cpuinfo()
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            if fields:
                break  # the first processor's block is enough
            continue
        name, _, value = line.partition(":")
        fields.setdefault(name.strip(), value.strip())
    return fields


def cpu_model(cpuinfo: str | None = None) -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    return _first_processor(cpuinfo).get("model name") or platform.processor() or platform.machine()


# The SIMD extensions XLA:CPU compiles for (x86 and Arm names as /proc/cpuinfo spells them).
SIMD_FLAGS = (
    "sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni",
    "avx512_bf16", "amx_tile", "asimd", "sve", "sve2",
)  # fmt: skip


def cpu_identity(cpuinfo: str | None = None) -> dict[str, str | None]:
    """The CPU's vendor, family/model/stepping and SIMD extensions (from /proc/cpuinfo).

    Virtual machines often mask the model name ("AMD EPYC"), and two CPUs of one name can
    compile one JAX program to code that rounds differently (with AVX-512 or without), so
    this is what tells two machines apart. Fields that cannot be read are None."""
    first = _first_processor(cpuinfo)
    parts = [first.get(k) for k in ("vendor_id", "cpu family", "model", "stepping")]
    cpu_id = None
    if all(parts):
        cpu_id = f"{parts[0]} {parts[1]}/{parts[2]}/{parts[3]}"
    flags = (first.get("flags") or first.get("Features") or "").split()
    simd = " ".join(f for f in SIMD_FLAGS if f in flags) if flags else None
    return {"cpu_id": cpu_id, "simd": simd}


LIBRARIES = ("std3-jax", "jax", "jaxlib", "flax", "optax", "brax", "chex", "orbax-checkpoint")


def installed_version(name: str) -> str | None:
    """The installed version of the distribution `name`; None where it is not installed."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def library_versions() -> dict[str, str | None]:
    """The installed versions of std3-jax and the libraries it trains with."""
    return {name: installed_version(name) for name in LIBRARIES}


def machine_info() -> dict[str, Any]:
    """CPU (name, `cpu_identity`), core count, OS, Python and JAX versions, the JAX devices,
    the `XLA_FLAGS` the process compiles with (they choose the dots' kernels, hence the last
    bits of a run) and the current load."""
    cpuinfo = _read_cpuinfo()
    return {
        "processor": cpu_model(cpuinfo),
        **cpu_identity(cpuinfo),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jax_devices": [str(d) for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }
