"""Process set-up shared by the CLI and the benchmarks: devices, the run-axis sharding, the
persistent compilation cache, the processes of a `jax.distributed` job, and the exit.

`use_all_cores`, `use_xla_cpu_flags` and `initialize_processes` must run before JAX starts
its backends (before the first array is made).

Many processes (hosts) train one run set as one multi-controller program: the run axis is
sharded over every process's devices, each process computes the runs on its own devices,
and the host loop gathers the round's metrics (and, at a checkpoint, the state) to every
process with `to_host`. Only process 0 writes the run directory, so it is the same
directory a single process writes, readable and resumable with any process count.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import os
import re
import socket
import sys
import time
import warnings
from collections.abc import Sequence
from typing import Any, NoReturn

import jax
import numpy as np
from jax.experimental import multihost_utils

from std3_jax.errors import ResourceError, first_line
from std3_jax.provenance import installed_version

# With `exact`, at least this many runs per device: XLA compiles a size-1 batch axis into an
# unbatched program that rounds differently on CPU, so a run alone would not equal itself in
# a set.
MIN_RUNS_PER_DEVICE = 2


def use_all_cores() -> None:
    """On a CPU-only machine, expose one XLA host device per core (before JAX starts).

    One XLA:CPU program runs its elementwise fusions on one thread; sharding the run axis
    over one device per core is how a single process uses every core. Does nothing when
    `JAX_PLATFORMS` names an accelerator or `JAX_NUM_CPU_DEVICES` is set.
    """
    if (
        os.environ.get("JAX_PLATFORMS", "cpu") in ("", "cpu")
        and "JAX_NUM_CPU_DEVICES" not in os.environ
    ):
        # Backends already started (e.g. in a notebook): keep them.
        with contextlib.suppress(RuntimeError):
            jax.config.update("jax_num_cpu_devices", max(1, os.cpu_count() or 1))


# XLA:CPU options the CLIs and the benchmarks compile with.
# - Region analysis lets copy insertion see that a loop body's gathers from the replay
#   buffer read it before the buffer insert writes it in place: without it XLA copies each
#   buffer field it both reads and writes in a step (here 2 × 4 MB per env step at a buffer
#   of 2e5 transitions). It changes no bit (tests/test_runtime.py; docs/performance.md).
# - An empty YNNPACK fusion list leaves the dots to XLA:CPU's own (Eigen) kernels instead
#   of YNNPACK's: at our layer sizes they train 4-9 % faster and compile as fast
#   (`benchmarks/compile_time.py --options ynnpack_dots`, docs/performance.md). They round
#   differently, so runs differ in their last bits from runs compiled without it.
XLA_CPU_FLAGS = (
    "--xla_cpu_copy_insertion_use_region_analysis=true",
    "--xla_cpu_experimental_ynn_fusion_type=",
)
# The jaxlib release series (major, minor) `XLA_CPU_FLAGS` were measured and tested with
# (constraints.txt pins one). XLA ends the process on a flag it does not know ("Unknown
# flag in XLA_FLAGS"), and experimental flags come and go between releases, so other
# jaxlibs compile without them rather than risk every process.
XLA_CPU_FLAGS_JAXLIB = (0, 10)


def xla_cpu_flags(jaxlib_version: str | None = None) -> tuple[str, ...]:
    """`XLA_CPU_FLAGS` for `jaxlib_version` (default: the installed jaxlib's): all of them
    in the release series they were tested with (`XLA_CPU_FLAGS_JAXLIB`), none elsewhere."""
    if jaxlib_version is None:
        jaxlib_version = installed_version("jaxlib")
        if jaxlib_version is None:
            return ()
    series = tuple(int(part) for part in re.findall(r"\d+", jaxlib_version)[:2])
    return XLA_CPU_FLAGS if series == XLA_CPU_FLAGS_JAXLIB else ()


def use_xla_cpu_flags() -> None:
    """Add this jaxlib's `xla_cpu_flags()` to `XLA_FLAGS` (before JAX starts), each unless
    the environment already sets that flag; no effect once a backend has started or on
    other platforms. Warns where the jaxlib is not one the flags were tested with."""
    flags_for_jaxlib = xla_cpu_flags()
    if not flags_for_jaxlib:
        tested = ".".join(map(str, XLA_CPU_FLAGS_JAXLIB))
        warnings.warn(
            f"std3-jax's XLA:CPU flags ({' '.join(XLA_CPU_FLAGS)}) were tested with jaxlib "
            f"{tested}.x only, and XLA ends the process on a flag it does not know; this "
            "jaxlib compiles without them (on CPU a few per cent slower, and rounding "
            "differently in the last bits). Install with `-c constraints.txt` for the tested "
            "versions.",
            stacklevel=2,
        )
    flags = os.environ.get("XLA_FLAGS", "").split()
    names = {flag.split("=", 1)[0] for flag in flags}
    added = [flag for flag in flags_for_jaxlib if flag.split("=", 1)[0] not in names]
    if added:
        os.environ["XLA_FLAGS"] = " ".join([*flags, *added])


def _cache_dir(name: str) -> str:
    """`$XDG_CACHE_HOME/std3_jax/NAME` (or ~/.cache/std3_jax/NAME)."""
    root = os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache"))
    return os.path.join(root, "std3_jax", name)


def compilation_cache_dir() -> str:
    """Where compiled programs persist: `$XDG_CACHE_HOME/std3_jax/jax` (or ~/.cache)."""
    return _cache_dir("jax")


def program_cache_dir() -> str:
    """Where the CLI keeps exported training programs (`programs`):
    `$XDG_CACHE_HOME/std3_jax/programs` (or ~/.cache)."""
    return _cache_dir("programs")


def enable_compilation_cache(directory: str | None = None) -> None:
    """Persist compiled programs, so a second run (or a resume) starts in seconds."""
    jax.config.update("jax_compilation_cache_dir", directory or compilation_cache_dir())
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def exit_process(code: int) -> NoReturn:
    """Leave the process with exit status `code` (the CLIs' last step).

    The interpreter's finalization ends with a garbage collection over every object still
    alive; with JAX, brax and MuJoCo imported that is about half a second of a CLI process
    (docs/performance.md). Freezing them first skips it. Only objects in reference
    cycles then go without their finalizers, which the interpreter never promises at exit
    anyway; the run directory, its checkpoints and the TensorBoard writer are closed by then.
    """
    gc.freeze()
    sys.exit(code)


def start_devices() -> list[jax.Device]:
    """Start JAX's backend and return its devices; a failure is a one-line ResourceError."""
    try:
        return list(jax.devices())
    except RuntimeError as err:
        raise ResourceError(f"JAX could not start its devices: {first_line(err)}") from None
    except AssertionError:  # JAX_PLATFORMS naming a platform with no plugin installed (cuda)
        platforms = os.environ.get("JAX_PLATFORMS", "")
        raise ResourceError(
            f"JAX could not start its devices: JAX_PLATFORMS={platforms} names a platform "
            "this install has no backend for (for NVIDIA GPUs: pip install -e '.[cuda12]'; "
            "unset JAX_PLATFORMS to use the CPU)"
        ) from None


@dataclasses.dataclass(frozen=True)
class RunLayout:
    """How the run axis is laid out: the devices it is split over and its padded length (a
    multiple of their count; the extra runs repeat the last one and are dropped)."""

    devices: tuple[jax.Device, ...]
    num_padded: int


def run_layout(
    num_runs: int,
    devices: Sequence[jax.Device],
    exact: bool = False,
    every_device: bool = False,
) -> RunLayout:
    """The run axis of `num_runs` runs on `devices`.

    Default: no more devices than runs, and as few padding runs as the split allows (1 run:
    one device, no padding). `exact`: every device, ≥ 2 runs on each, so every device runs a
    batched program and each run equals itself in any larger set, bit for bit, at the cost
    of the padding (a run alone computes 2 runs per device). `every_device`: use every
    device even with fewer runs (a multi-process job: each process must hold a share).
    """
    if num_runs < 1 or not devices:
        raise ValueError(f"need runs and devices, got {num_runs} runs on {len(devices)} devices")
    used = len(devices) if exact or every_device else min(len(devices), num_runs)
    per_device = -(-num_runs // used)
    if exact:
        per_device = max(MIN_RUNS_PER_DEVICE, per_device)
    return RunLayout(tuple(devices[:used]), per_device * used)


def run_sharding(devices: Sequence[jax.Device]) -> jax.sharding.Sharding:
    """Split the leading run axis of every leaf over `devices`."""
    mesh = jax.sharding.Mesh(np.array(list(devices)), ("runs",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("runs"))


def available_memory_bytes(devices: Sequence[jax.Device] = ()) -> int | None:
    """Memory the training state may use: on accelerators the devices' own memory (their
    `memory_stats()` limit, summed); on CPU MemAvailable, or the cgroup limit if lower."""
    accelerators = [d for d in devices if d.platform != "cpu"]
    if accelerators:
        limits = [(d.memory_stats() or {}).get("bytes_limit") for d in accelerators]
        if all(limits):
            return int(sum(limits))
    available = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
    except OSError:
        pass
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as f:
                text = f.read().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 2**60:
            limit = int(text)
            available = limit if available is None else min(available, limit)
    if available is None and hasattr(os, "sysconf"):
        with contextlib.suppress(ValueError, OSError):
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    return available


# ----- the processes of a jax.distributed job -----------------------------------------------
DISTRIBUTED_TIMEOUT_S = 120


def initialize_processes(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    timeout_s: int = DISTRIBUTED_TIMEOUT_S,
) -> tuple[int, int]:
    """Join a `jax.distributed` job (before JAX starts its backends): (this process's index,
    the process count). Without arguments, the cluster's environment (SLURM, Open MPI, a TPU
    pod, ...) says where process 0 is; a failure is a one-line ResourceError.

    A process other than 0 first waits up to `timeout_s` for the coordinator to accept a
    connection: JAX itself aborts the process (a fatal log, no exception) when it gives up.
    """
    if coordinator is not None and process_id not in (None, 0):
        _wait_for_coordinator(coordinator, timeout_s)
    try:
        jax.distributed.initialize(
            coordinator_address=coordinator,
            num_processes=num_processes,
            process_id=process_id,
            initialization_timeout=timeout_s,
        )
    except (RuntimeError, ValueError) as err:
        raise ResourceError(f"jax.distributed could not start: {first_line(err)}") from None
    return jax.process_index(), jax.process_count()


def _wait_for_coordinator(address: str, timeout_s: float) -> None:
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ResourceError(f"--coordinator must be HOST:PORT, got {address!r}")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=2):
                return
        except OSError as err:
            if time.monotonic() >= deadline:
                raise ResourceError(
                    f"jax.distributed could not start: no coordinator answered at {address} "
                    f"within {timeout_s:g} s ({err.strerror or err}); start process 0 there "
                    "first, or raise --distributed-timeout"
                ) from None
            time.sleep(0.5)


def is_primary() -> bool:
    """Whether this process writes the run directory (process 0; every single process)."""
    return jax.process_index() == 0


def to_host(tree: Any) -> Any:
    """Every leaf as a host numpy array, in full on every process (gathered from the other
    processes' devices in a multi-process job; every process must call it)."""
    if jax.process_count() > 1:
        return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))
    return jax.tree.map(np.asarray, jax.device_get(tree))


def any_process(flag: bool) -> bool:
    """Whether `flag` is set on any process (every process must call it), so that all of
    them stop after the same round."""
    if jax.process_count() == 1:
        return flag
    return bool(np.any(multihost_utils.process_allgather(np.array([flag]))))


def barrier(name: str) -> None:
    """Wait until every process got here (nothing to wait for in a single process)."""
    if jax.process_count() > 1:
        multihost_utils.sync_global_devices(name)
