"""Where one run's time goes inside XLA:CPU: op time by kind, from a `jax.profiler` trace.

One TD3 run of the peers' setup (pendulum, 400×300, batch 100, buffer 2e5, no
normalisation) on one XLA device; two programs, each compiled, run once, then timed once
untraced and traced once:

- `train_chunk`: `eval_every` env steps, each with its env step, buffer insert, sampling and
  critic update, and an actor update every `policy_delay` steps;
- `evaluate`: the E deterministic evaluation episodes that end a round.

The trace records every op XLA:CPU runs (a "thunk": a library dot, a fused loop, a copy, a
while loop's control) on its threads; their durations are summed by kind, as thread time
(an op split over both cores counts on both):

- `dot`: matmuls (a plain `dot` on XLA:CPU's own Eigen kernels, the CLI's flags, or
  `ynn_fusion*` where XLA hands them to YNNPACK, its own default);
- `fusion`: XLA's own fused elementwise and reduction loops (activations, losses, Adam,
  Polyak, the env, random numbers);
- `copy`: copies and copy fusions (loop-carried values moved between buffers);
- `control`: while, conditional and call thunks (their own time, not their bodies');
- `other`: the rest (gathers, scatters, dynamic slices, FFTs, …).

`ops_per_step` counts the thunks run per env step. Tracing slows the programs (the
traced and untraced times are both given), so the shares are the number to read, not the
milliseconds.

    python -m benchmarks.op_profile [--programs train_chunk,evaluate] [--out FILE]
    python -m benchmarks.op_profile --compare-threefry [--rounds 8]

`--compare-threefry` asks how much of that is the random numbers. On CPU, JAX lowers
its threefry2x32 hash (every `jax.random` call) to a rolled loop of 5 iterations, a while
loop of small ops; on other platforms it unrolls it. The benchmark compiles `train_chunk`
twice in this process, with JAX's CPU lowering and with its unrolled one (registered for
CPU in this process only, through JAX's internal `mlir.register_lowering`), checks that the
two produce the same state bit for bit, profiles both, and then calls them in turn
`--rounds` times: the median env-steps/s of each and the median of the paired ratios.

The programs compile with the CLI's XLA:CPU flags (`runtime.xla_cpu_flags()`: those of
`runtime.XLA_CPU_FLAGS` on the jaxlib series they were tested with, none on another); a
flag in `XLA_FLAGS` takes precedence, e.g.
`XLA_FLAGS=--xla_cpu_experimental_ynn_fusion_type=LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT python -m
benchmarks.op_profile` (dots on YNNPACK, the CLI's default before 2026-12-24).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import glob
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import jax

from std3_jax import trainer
from std3_jax.provenance import machine_info
from std3_jax.variants import make_hyperparams

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/op_profile.py`: this folder is sys.path[0]
    import _common

PROGRAMS = ("train_chunk", "evaluate")
KINDS = ("dot", "fusion", "copy", "control", "other")
_WRAPPERS = ("ThunkExecutor", "SlinkyThreadPool", "end: ")
_CONFIG = _common.peers_setup(total_steps=21_000)


def op_kind(name: str) -> str | None:
    """The kind of an XLA:CPU thunk from its trace name; None for the executor's own
    bookkeeping events (which contain the ops)."""
    if name.startswith(_WRAPPERS):
        return None
    if name.startswith(("ynn_fusion", "xnn_fusion", "dot")):
        return "dot"
    if name.startswith("copy"):
        return "copy"
    if name.startswith(("while", "conditional", "call")):
        return "control"
    if "fusion" in name:
        return "fusion"
    return "other"


def op_times(trace_dir: str) -> tuple[dict[str, float], dict[str, int]]:
    """Summed ns and counts per kind of every op XLA ran in a trace (on its pool's threads
    or, for small programs, inline on its client's), the Python thread left out."""
    (path,) = glob.glob(os.path.join(trace_dir, "**", "*.xplane.pb"), recursive=True)
    ns: collections.Counter[str] = collections.Counter()
    count: collections.Counter[str] = collections.Counter()
    for plane in jax.profiler.ProfileData.from_file(path).planes:
        for line in plane.lines:
            if line.name == "python":  # the Python calls, which contain the ops
                continue
            for event in line.events:
                kind = op_kind(event.name)
                if kind is not None:
                    ns[kind] += event.duration_ns
                    count[kind] += 1
    return dict(ns), dict(count)


def _initial_state(setup: trainer.TrainSetup) -> trainer.TrainState:
    hparams = make_hyperparams(_CONFIG, "td3")
    return jax.jit(lambda k: trainer.init(setup, k, hparams))(jax.random.PRNGKey(0))


def chunk_call(setup: trainer.TrainSetup) -> tuple[Callable[[], Any], list[Any]]:
    """(call, [state]): `train_chunk` of one run, compiled now (with the lowering rules
    registered at this moment), advancing its own state in place."""
    state = [_initial_state(setup)]
    chunk = jax.jit(lambda s: trainer.train_chunk(setup, s)[0], donate_argnums=0)
    compiled = chunk.lower(state[0]).compile()

    def call() -> Any:
        state[0] = compiled(state[0])
        return state[0]

    return call, state


def programs() -> dict[str, tuple[Callable[[], Any], int]]:
    """Per program: (call, env steps per call), compiled for one run on one device."""
    setup = trainer.make_setup(_CONFIG)
    train_call, state = chunk_call(setup)
    evaluate = jax.jit(lambda s, k: trainer.evaluate(setup, s, k))
    key = jax.random.PRNGKey(1)
    eval_steps = _CONFIG.eval_episodes * setup.info.episode_length
    return {
        "train_chunk": (train_call, _CONFIG.eval_every),
        "evaluate": (lambda: evaluate(state[0], key), eval_steps),
    }


def profile(call: Callable[[], Any], steps: int) -> dict[str, Any]:
    """Untraced and traced time of one call, and the traced op time by kind."""
    jax.block_until_ready(call())  # compile and warm
    start = time.perf_counter()
    jax.block_until_ready(call())
    untraced_s = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as trace_dir:
        with jax.profiler.trace(trace_dir):
            start = time.perf_counter()
            jax.block_until_ready(call())
            traced_s = time.perf_counter() - start
        ns, count = op_times(trace_dir)
    total = sum(ns.values())
    return {
        "env_steps": steps,
        "untraced_s": round(untraced_s, 3),
        "traced_s": round(traced_s, 3),
        "share": {k: round(ns.get(k, 0) / total, 3) for k in KINDS},
        "ops_per_step": {k: round(count.get(k, 0) / steps, 1) for k in KINDS},
        "op_ms": {k: round(ns.get(k, 0) / 1e6, 1) for k in KINDS},
    }


@contextlib.contextmanager
def unrolled_threefry() -> Iterator[None]:
    """Within the block, programs lowered for CPU get JAX's unrolled threefry2x32 (its
    lowering for other platforms) instead of the rolled loop; restored afterwards."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry
    except ImportError as error:  # an internal module moved in another JAX version
        raise SystemExit(f"--compare-threefry: JAX {jax.__version__} has no {error.name}") from None
    primitive = threefry.threefry2x32_p
    mlir.register_lowering(primitive, threefry._threefry2x32_lowering_rule, platform="cpu")
    try:
        yield
    finally:
        mlir.register_lowering(primitive, threefry._threefry2x32_cpu_lowering_rule, platform="cpu")


def compare_threefry(rounds: int) -> dict[str, Any]:
    """The CPU's rolled threefry against the unrolled one in `train_chunk`: same state bit
    for bit, ops by kind, and env-steps/s called in turn."""
    setup = trainer.make_setup(_CONFIG)
    calls = {"rolled": chunk_call(setup)}
    with unrolled_threefry():
        calls["unrolled"] = chunk_call(setup)
    ends = {name: jax.block_until_ready(call()) for name, (call, _) in calls.items()}
    same = jax.tree_util.tree_all(
        jax.tree.map(lambda a, b: bool((a == b).all()), ends["rolled"], ends["unrolled"])
    )
    row: dict[str, Any] = {"identical_state_after_a_chunk": same}
    for name, (call, _) in calls.items():
        row[name] = profile(call, _CONFIG.eval_every)
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(rounds):
        for name, (call, _) in calls.items():
            start = time.perf_counter()
            jax.block_until_ready(call())
            times[name].append(time.perf_counter() - start)
    for name, values in times.items():
        row[name]["env_steps_per_s"] = round(_CONFIG.eval_every / statistics.median(values), 1)
    ratios = [r / u for r, u in zip(times["rolled"], times["unrolled"], strict=True)]
    row["unrolled_speedup_median"] = round(statistics.median(ratios), 3)
    row["unrolled_speedups"] = [round(r, 3) for r in ratios]
    return row


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--programs", default=",".join(PROGRAMS))
    parser.add_argument("--compare-threefry", action="store_true")
    parser.add_argument("--rounds", type=int, default=8, help="calls of each, in turn")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    chosen = _common.choose_names(parser, args.programs, list(PROGRAMS), "--programs")
    if args.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {args.rounds}")
    _common.setup_process(host_devices=1, compilation_cache=False)
    report: dict[str, Any] = {"benchmark": "op_profile", "machine": machine_info()}
    report["xla_flags"] = os.environ.get("XLA_FLAGS", "")
    if args.compare_threefry:
        report["threefry"] = compare_threefry(args.rounds)
    else:
        built = programs()
        report["rows"] = []
        for name in chosen:
            row = {"program": name, **profile(*built[name])}
            print(row, flush=True)
            report["rows"].append(row)
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
