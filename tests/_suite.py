"""What the suite's tests share: one tiny run (as a `TrainConfig` and as the CLI's flags), the
compile cache of the suite and of the processes it starts, and runs trained once a session.

Each distinct config is its own XLA program: tests that need nothing particular train `TINY`
(or `cli_flags()`), so its programs compile once and come from the compile cache after that;
a test that needs one field else derives it (`TINY.replace(...)`, `cli_flags(field=...)`)
and keeps the rest equal.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable

from std3_jax import presets

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# The budget of every tiny run: 500 random warm-up steps, then 2 chunks of 100 steps (2
# evaluations of 2 episodes), batch 32 from a 1 000-transition buffer, 32×32 networks.
TINY_BUDGET = dict(
    total_steps=700,
    warmup_steps=500,
    eval_every=100,
    eval_episodes=2,
    batch_size=32,
    buffer_size=1000,
    actor_hidden=(32, 32),
    critic_hidden=(32, 32),
)
# The CLI's default (quick) pendulum preset on that budget: `cli_flags()` trains this config
# (tests/test_cli.py checks it), so in-process and CLI tests train the same programs.
TINY = presets.preset("pendulum", "quick").replace(**TINY_BUDGET)


def _flag_value(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "none"
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value)
    return str(value)


def cli_flags(**changes) -> list[str]:
    """The CLI flags of `TINY_BUDGET` (with `changes`) and --no-progress; the env, the
    variants, the seeds and --out are the caller's."""
    budget = {**TINY_BUDGET, **changes}
    flags = ["--total-steps", str(budget.pop("total_steps"))]
    flags += ["--eval-every", str(budget.pop("eval_every"))]
    for key, value in budget.items():
        flags += ["--set", f"{key}={_flag_value(value)}"]
    return [*flags, "--no-progress"]


TINY_FLAGS = cli_flags()

# The compile cache: the in-process tests' (conftest.py), and the one every process the suite
# starts reads through XDG_CACHE_HOME (the CLIs' `runtime.compilation_cache_dir()`, which is
# `$XDG_CACHE_HOME/std3_jax/jax`, a link to it) or JAX_COMPILATION_CACHE_DIR (notebooks'
# kernels and the documentation's snippets): one directory, kept between runs of the suite.
# JAX puts the directory's path in every key (its GPU autotuning cache's path is a compile
# option, on CPU too), so a program is compiled once for each path that names it: once for
# the CLIs (and `train.main` in-process), once for the in-process tests. Tests that need a
# cold compile pass their own empty directory.
COMPILE_CACHE = os.environ.get(
    "STD3_TEST_CACHE", os.path.join(tempfile.gettempdir(), "std3_jax_test_cache")
)
XDG_CACHE = COMPILE_CACHE + "_xdg"


def link_xdg_cache() -> None:
    """Make `XDG_CACHE/std3_jax/jax` the suite's compile cache (idempotent, race-free)."""
    os.makedirs(COMPILE_CACHE, exist_ok=True)
    os.makedirs(os.path.join(XDG_CACHE, "std3_jax"), exist_ok=True)
    link = os.path.join(XDG_CACHE, "std3_jax", "jax")
    if os.path.realpath(link) == os.path.realpath(COMPILE_CACHE):
        return
    if os.path.lexists(link):
        os.remove(link)
    with contextlib.suppress(FileExistsError):  # another worker made it meanwhile
        os.symlink(os.path.abspath(COMPILE_CACHE), link)


def once_per_session(tmp_path_factory, name: str, build: Callable[[str], None]) -> str:
    """The directory `name`, built by `build(path)` once in this pytest session: under
    pytest-xdist, the first worker to ask builds it while the others wait on a file lock,
    then all share it (read it, or copy it before changing anything). A build that failed
    is tried again by the next test that asks."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # this session's folder, shared by its workers
    path, done = root / name, root / f"{name}.done"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not done.exists():
                shutil.rmtree(path, ignore_errors=True)
                build(str(path))
                done.touch()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return str(path)


# The optimisation level the suite compiles at. Most of a cold suite is XLA compiling its
# tiny programs, each run once or twice (2 100 of its 2 600 s of compile-or-load on the 2-core
# box), and level 0 compiles a tiny run 2.8× faster at the same speed of training. What the
# tests compare (resume, vmap, device counts, processes, revisions) is compiled at the same
# level on both sides, so every guarantee holds as at XLA's default; the tests of the CLI's
# own XLA flags (tests/test_runtime.py) start their processes without these and compile as
# a user's run does. `STD3_TEST_XLA_FLAGS=` (empty) runs the whole suite at XLA's default.
SUITE_XLA_FLAGS = os.environ.get("STD3_TEST_XLA_FLAGS", "--xla_backend_optimization_level=0")


def suite_xla_flags(flags: str | None) -> str:
    """`flags` (an `XLA_FLAGS` value or None) with the suite's optimisation level first."""
    return " ".join(part for part in (SUITE_XLA_FLAGS, flags) if part)


def at_xla_default_level(flags: str | None) -> str:
    """`flags` without the suite's `SUITE_XLA_FLAGS`: a process that compiles as users' do."""
    suite = set(SUITE_XLA_FLAGS.split())
    return " ".join(flag for flag in (flags or "").split() if flag not in suite)


def child_env(devices: int | None = None, cache: str = XDG_CACHE, **extra: str) -> dict[str, str]:
    """A fresh process's environment: this one's without its JAX_/XLA_ settings, the suite's
    `SUITE_XLA_FLAGS`, the repository on PYTHONPATH, `cache` as XDG_CACHE_HOME and, unless
    None, `devices` host devices."""
    from benchmarks._common import subprocess_env

    env = subprocess_env(XDG_CACHE_HOME=cache, PYTHONPATH=REPO, **extra)
    if SUITE_XLA_FLAGS:
        env["XLA_FLAGS"] = SUITE_XLA_FLAGS
    if devices is not None:
        env["JAX_NUM_CPU_DEVICES"] = str(devices)
    return env


def run_cli(
    args: list[str],
    cache: str = XDG_CACHE,
    devices: int | None = 2,
    *,
    module="std3_jax.train",
    **extra: str,
) -> subprocess.CompletedProcess:
    """`python -m module args` in a fresh process (`child_env`), to its end."""
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        capture_output=True,
        text=True,
        env=child_env(devices, cache, **extra),
        timeout=600,
    )  # fmt: skip


def start_cli(args: list[str], cache: str = XDG_CACHE, devices: int | None = 2) -> subprocess.Popen:
    """The CLI training `args` in a fresh process (`child_env`), its output piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "std3_jax.train", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(devices, cache),
    )
