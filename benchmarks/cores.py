"""How much the second CPU core adds: to one run, to a second run, and to bare matmuls.

Two programs, each timed in fresh worker processes pinned to cores with
`os.sched_setaffinity` (one XLA device per copy):

- `matmuls`: the matmuls of one TD3 update block (`roofline.matmul_program`: the same
  shapes in the same order and nothing else), in GFLOP/s;
- `training`: one TD3 training round (1 000 env steps with their updates, then an
  evaluation), in env-steps/s.

Both on pendulum with the peers' setup (400×300, batch 100, buffer 2e5, no normalisation).
Settings:

- `alone, core N`: one copy on core N only (each of the two cores in turn);
- `alone, one device, both cores`: one copy free to use both cores, as a one-run CLI job;
- `together, one process per core`: two pinned copies at once, started together after both
  compiled, each timing for `--seconds`;
- `one process, one device per core`: two copies vmapped and split one per device, free to
  use both cores (a 2-run `python -m std3_jax.train` job).

`scaling` is the rate of every copy together over one copy alone on one core: two
independent cores give about 2.0 to two copies; one copy above 1.0 already uses the
second core (XLA's threads), which leaves that much less to a second run.

    python -m benchmarks.cores [--programs matmuls,training] [--seconds 15] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from std3_jax import trainer
from std3_jax.provenance import machine_info
from std3_jax.variants import make_hyperparams, stack

if __package__:
    from benchmarks import _common, roofline
else:  # `python benchmarks/cores.py`: this folder is sys.path[0]
    import _common
    import roofline

_POLL_S = 0.05
PROGRAMS = ("matmuls", "training")
UNITS = {"matmuls": "GFLOP/s", "training": "env-steps/s"}
_CONFIG = _common.peers_setup(total_steps=21_000)


def _split(copies: int) -> NamedSharding:
    return NamedSharding(Mesh(jax.devices()[:copies], ("runs",)), P("runs"))


def matmuls_program(copies: int, blocks: int) -> tuple[Callable[[], Any], float]:
    """(call, GFLOP per call) of `blocks` × one TD3 update block's matmuls: one copy, or
    `copies` vmapped and split one per device."""
    info = trainer.make_setup(_CONFIG).info
    shapes = roofline.update_matmuls(_CONFIG, info.observation_size, info.action_size, "td3")
    fn, args = roofline.matmul_program(shapes, blocks)
    if copies > 1:
        sharding = _split(copies)
        fn = jax.jit(jax.vmap(fn), in_shardings=sharding, out_shardings=sharding)
        args = (jax.device_put(jnp.zeros((copies,), jnp.float32), sharding),)
    compiled = fn.lower(*args).compile()
    return lambda: compiled(*args), copies * blocks * roofline.flops(shapes) / 1e9


def training_program(copies: int) -> tuple[Callable[[], Any], float]:
    """(call, env steps per call) of one TD3 training round (`eval_every` env
    steps with their updates and an evaluation) of `copies` runs, one per device, as the
    CLI lays them out."""
    setup = trainer.make_setup(_CONFIG)
    sharding = _split(copies)
    keys = jax.device_put(jax.random.split(jax.random.PRNGKey(0), copies), sharding)
    hparams = jax.device_put(stack([make_hyperparams(_CONFIG, "td3")] * copies), sharding)
    init = jax.jit(jax.vmap(lambda k, h: trainer.init(setup, k, h)), out_shardings=sharding)
    round_fn = jax.jit(
        jax.vmap(lambda s: trainer.train_round(setup, s)),
        in_shardings=sharding,
        out_shardings=sharding,
        donate_argnums=0,
    )
    state = [init(keys, hparams)]
    compiled = round_fn.lower(state[0]).compile()

    def call() -> Any:
        state[0], metrics = compiled(state[0])
        return metrics

    return call, float(copies * _CONFIG.eval_every)


def worker(
    program: str, cores: Sequence[int], copies: int, blocks: int, seconds: float, sync: str
) -> None:
    """Pin to `cores`, compile, report ready, wait for the go (when `sync` is set), time
    calls for `seconds`, print one JSON line."""
    os.sched_setaffinity(0, set(cores))
    _common.setup_process(host_devices=copies, compilation_cache=False)
    if program == "matmuls":
        call, work = matmuls_program(copies, blocks)
    else:
        call, work = training_program(copies)
    jax.block_until_ready(call())
    if sync:
        with open(os.path.join(sync, f"ready.{os.getpid()}"), "w"):
            pass
        while not os.path.exists(os.path.join(sync, "go")):
            time.sleep(_POLL_S)
    times: list[float] = []
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline or len(times) < 3:
        start = time.perf_counter()
        jax.block_until_ready(call())
        times.append(time.perf_counter() - start)
    report = {"cores": list(cores), "copies": copies, "calls": len(times)}
    report["median_rate"] = round(work / statistics.median(times), 1)
    report["best_rate"] = round(work / min(times), 1)
    print(json.dumps(report), flush=True)


def _command(
    program: str, cores: Sequence[int], copies: int, args: argparse.Namespace, sync: str
) -> list[str]:
    return [
        sys.executable,
        os.path.abspath(__file__),  # as a script: from any working directory
        "--worker",
        "--program",
        program,
        "--cores",
        ",".join(map(str, cores)),
        "--copies",
        str(copies),
        "--blocks",
        str(args.blocks),
        "--seconds",
        str(args.seconds),
        "--sync",
        sync,
    ]


def run_workers(
    program: str, jobs: Sequence[tuple[Sequence[int], int]], args: argparse.Namespace
) -> list[dict[str, Any]]:
    """Start one worker per (cores, copies) job at once; once all have compiled, let them
    time together; their reports in job order."""
    with tempfile.TemporaryDirectory() as sync:
        procs = [
            subprocess.Popen(_command(program, c, n, args, sync), stdout=subprocess.PIPE, text=True)
            for c, n in jobs
        ]
        try:
            while len([f for f in os.listdir(sync) if f.startswith("ready.")]) < len(procs):
                if any(p.poll() not in (None, 0) for p in procs):
                    raise RuntimeError("a worker failed before it was ready")
                time.sleep(_POLL_S)
            with open(os.path.join(sync, "go"), "w"):
                pass
            reports = []
            for p in procs:
                out, _ = p.communicate()
                if p.returncode != 0:
                    raise RuntimeError(f"a worker exited with {p.returncode}")
                reports.append(json.loads(out.strip().splitlines()[-1]))
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
    return reports


def measure(program: str, a: int, b: int, args: argparse.Namespace) -> list[dict[str, Any]]:
    """The settings of one program on cores `a` and `b`; `scaling`: the rate of every copy
    together over one copy alone on one core."""
    settings = {
        f"alone, core {a}": [((a,), 1)],
        f"alone, core {b}": [((b,), 1)],
        "alone, one device, both cores": [((a, b), 1)],
        "together, one process per core": [((a,), 1), ((b,), 1)],
        "one process, one device per core": [((a, b), 2)],
    }
    rows = [
        {"program": program, "setting": name, "workers": run_workers(program, jobs, args)}
        for name, jobs in settings.items()
    ]
    one_core = statistics.mean(r["workers"][0]["median_rate"] for r in rows[:2])
    for row in rows[2:]:
        total = sum(w["median_rate"] for w in row["workers"])
        row["scaling"] = round(total / one_core, 2)
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=15.0, help="timing per measurement")
    parser.add_argument("--blocks", type=int, default=20, help="update blocks per timed call")
    parser.add_argument("--programs", default=",".join(PROGRAMS))
    parser.add_argument("--out", default=None)
    parser.add_argument("--program", default="matmuls", help=argparse.SUPPRESS)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--cores", default="0", help=argparse.SUPPRESS)
    parser.add_argument("--copies", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--sync", default="", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.blocks < 1:
        parser.error("--seconds must be > 0 and --blocks >= 1")
    programs = _common.choose_names(parser, args.programs, list(PROGRAMS), "--programs")
    if args.worker:
        cores = [int(c) for c in _common.split_names(args.cores)]
        worker(args.program, cores, args.copies, args.blocks, args.seconds, args.sync)
        return
    available = sorted(os.sched_getaffinity(0))
    if len(available) < 2:
        parser.error(f"needs 2 cores, this process may use {len(available)}")
    a, b = available[:2]
    rows: list[dict[str, Any]] = []
    for program in programs:
        for row in measure(program, a, b, args):
            print(row, flush=True)
            rows.append(row)
    report = {"benchmark": "cores", "machine": machine_info(), "seconds": args.seconds}
    report.update(blocks=args.blocks, units=UNITS, rows=rows)
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
