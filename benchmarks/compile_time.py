"""Where the CLI's compile goes, and what XLA:CPU's compile options trade for it.

Part 1, the programs. In this process (one XLA device, no persistent cache) it traces,
lowers and compiles each program a CLI run compiles for the peers' setup (pendulum,
400×300, batch 100, buffer 2e5, 1 000 random warm-up steps, no normalisation, one run):
`init` (networks, optimisers, buffer and the warm-up scan) and `round` (`train_round`:
`eval_every` env steps with their updates, the evaluation, the λ update). It also compiles
the round's parts (`train_chunk`, `training_step`, `evaluate`), to see where the round's
compile goes. Per program: the tracing and lowering time, the compile's wall time and CPU
time (XLA compiles on several threads, so CPU time is the less noisy measure of its
work), and the fusions in the compiled program (each is a kernel that XLA:CPU compiles
with LLVM).

Part 2, the options (`--options`, each a set of XLA debug options given to
`.compile(compiler_options=…)`). For each set it compiles the vmapped `train_chunk` of
`--steps` env steps of `--runs` runs (1: the peers' run; 3: a device's share of the
README's run) with the set and without it, each twice in the order A B B A after an
untimed warm-up compile (a process's first compile is 1.5-4 s slower, which once made the
second side look faster), and gives the mean of each. It checks whether one chunk from the
same state ends in the same actor parameters, bit for bit, or else gives the largest
difference. It then times `--rounds` chunks of each in turn (ABAB…, then BABA…), so that
a drift of a shared machine hits both alike, and gives the median of the per-round time
ratios, with its 95 % bootstrap interval. A faster compile is no gain if training runs
slower for longer than the compile saved. Each set runs in a fresh worker process: these
are debug options, and some crash XLA:CPU on some CPUs (oneDNN's dots segfault on an AMD
EPYC without AVX-512, JAX 0.10.2). A set whose worker dies is reported as `failed`, with
its signal or exit code, and the other sets are still measured.

Part 3, the fusions (`--fusion-rounds`). Does the compile grow with the number of fused
kernels? JAX lowers its threefry2x32 hash (every `jax.random` call) to a rolled loop of
small fusions on CPU and unrolls it elsewhere; unrolled, `init` and `round` hold far fewer
fusions and compute the same bits (`op_profile --compare-threefry`). Each is compiled both
ways, the two in turn, `--fusion-rounds` times: fusions, median compile wall and CPU s.

    python -m benchmarks.compile_time [--variant td3] [--parts programs,fusions,options]
        [--options legacy_emitters,…] [--steps 250] [--rounds 40] [--runs 1] [--fusion-rounds 3]
        [--out FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import resource
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from std3_jax import trainer
from std3_jax.config import TrainConfig
from std3_jax.provenance import machine_info
from std3_jax.variants import VARIANTS

if __package__:
    from benchmarks import _common, op_profile
else:  # `python benchmarks/compile_time.py`: this folder is sys.path[0]
    import _common
    import op_profile

# XLA:CPU debug options worth trying for compile time or for the dots' speed.
OPTION_SETS: dict[str, dict[str, Any]] = {
    # XLA:CPU's elemental IR emitters instead of its newer MLIR fusion emitters
    "legacy_emitters": {"xla_cpu_use_fusion_emitters": False},
    # LLVM's -O1 instead of -O2 for the kernels
    "llvm_o1": {"xla_backend_optimization_level": 1},
    # XLA:CPU's own (Eigen) dots instead of YNNPACK's (XLA_FLAGS=
    # --xla_cpu_experimental_ynn_fusion_type=, an empty list). Measured here against
    # YNNPACK, it then became the CLI's default (`runtime.XLA_CPU_FLAGS`): against today's
    # default it compiles the same program.
    "eigen_dots": {"xla_cpu_experimental_ynn_fusion_type": ""},
    # each dot through YNNPACK: XLA:CPU's own default, and the CLI's before the Eigen dots
    "ynnpack_dots": {"xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"},
    # the dots through oneDNN instead of XLA:CPU's default library
    "onednn_dots": {
        "xla_cpu_use_onednn": True,
        "xla_cpu_experimental_onednn_fusion_type": "LIBRARY_FUSION_TYPE_DOT",
    },
}
PROGRAMS = ("init", "round", "train_chunk", "training_step", "evaluate")
PARTS = ("programs", "fusions", "options")


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _programs(
    setup: trainer.TrainSetup, keys: jax.Array, hparams: Any
) -> dict[str, tuple[Callable[..., Any], tuple[Any, ...]]]:
    """Name -> (per-run function, its vmapped arguments: the state as shapes alone)."""
    state = jax.eval_shape(jax.vmap(lambda k, h: trainer.init(setup, k, h)), keys, hparams)
    eval_keys = jax.eval_shape(lambda k: k, keys)
    return {
        "init": (lambda k, h: trainer.init(setup, k, h), (keys, hparams)),
        "round": (lambda s: trainer.train_round(setup, s), (state,)),
        "train_chunk": (lambda s: trainer.train_chunk(setup, s), (state,)),
        "training_step": (lambda s: trainer.training_step(setup, s), (state,)),
        "evaluate": (lambda s, k: trainer.evaluate(setup, s, k), (state, eval_keys)),
    }


def measure_programs(
    config: TrainConfig, variant: str, names: Sequence[str] = PROGRAMS
) -> list[dict[str, Any]]:
    """Part 1: trace + lower, compile (wall and CPU s) and fusions of each program."""
    setup = trainer.make_setup(config)
    keys, hparams = _common.run_inputs(config, variant, 1)
    programs = _programs(setup, keys, hparams)
    rows = []
    for name in names:
        fn, args = programs[name]
        start = time.perf_counter()
        lowered = jax.jit(jax.vmap(fn)).lower(*args)
        lower_s = time.perf_counter() - start
        start, cpu = time.perf_counter(), _cpu_s()
        compiled = lowered.compile()
        compile_s, compile_cpu_s = time.perf_counter() - start, _cpu_s() - cpu
        rows.append(
            {
                "program": name,
                "trace_lower_s": round(lower_s, 3),
                "compile_s": round(compile_s, 3),
                "compile_cpu_s": round(compile_cpu_s, 3),
                "fusions": compiled.as_text().count(" fusion("),
            }
        )
    return rows


def measure_fusion_count(
    config: TrainConfig, variant: str, rounds: int, names: Sequence[str] = ("init", "round")
) -> dict[str, Any]:
    """Part 3: does the compile scale with the fusions? Each of `names` compiled with JAX's
    rolled threefry loop (its CPU lowering, the default) and with the unrolled one (its
    lowering for other platforms), which leaves far fewer fusions; `rounds` times in turn.
    Per program and lowering: the fusions, and the median compile wall and CPU s."""
    lowerings = {"rolled": contextlib.nullcontext, "unrolled": op_profile.unrolled_threefry}
    rows: dict[str, dict[str, list[dict[str, Any]]]] = {
        n: {k: [] for k in lowerings} for n in names
    }
    for _ in range(rounds):
        for lowering, context in lowerings.items():
            with context():
                for row in measure_programs(config, variant, names):
                    rows[row["program"]][lowering].append(row)
    return {
        name: {
            lowering: {
                "fusions": measured[0]["fusions"],
                "compile_s": round(statistics.median(r["compile_s"] for r in measured), 3),
                "compile_cpu_s": round(statistics.median(r["compile_cpu_s"] for r in measured), 3),
                "compile_s_per_round": [r["compile_s"] for r in measured],
            }
            for lowering, measured in by_lowering.items()
        }
        for name, by_lowering in rows.items()
    }


def _largest_difference(a: Any, b: Any) -> float:
    return max(
        (float(np.max(np.abs(np.asarray(x) - np.asarray(y)))) for x, y in zip(a, b)),
        default=0.0,
    )


def measure_options(
    config: TrainConfig,
    variant: str,
    option_sets: dict[str, dict[str, Any]],
    rounds: int,
    runs: int = 1,
) -> list[dict[str, Any]]:
    """Part 2: per option set, its compile of the vmapped `train_chunk` of `runs` runs
    against the default one (the mean of two compiles each, after a warm-up compile), one
    chunk's parameters against the default's, and `rounds` paired chunk times."""
    chunk_trainer = trainer.make_train(config)
    keys, hparams = _common.run_inputs(config, variant, runs)
    init = jax.jit(jax.vmap(chunk_trainer.init))
    chunk = jax.jit(jax.vmap(chunk_trainer.train_chunk), donate_argnums=0)

    state = init(keys, hparams)  # only its shapes matter to the lowering: made once

    def compiled_with(options: dict[str, Any]) -> tuple[Any, float, float]:
        # A fresh lowering and cleared caches: a real compile each time (a `Lowered`
        # compiled again, or JAX's caches, hand back the executable of the last one).
        lowered = chunk.lower(state)
        jax.clear_caches()
        start, cpu = time.perf_counter(), _cpu_s()
        program = lowered.compile(compiler_options=options or None)
        return program, time.perf_counter() - start, _cpu_s() - cpu

    # A process's first compile pays for warming the compiler up (about 1.5-4 s here): one
    # compile first, untimed, then each side twice in the order A B B A.
    compiled_with({})
    rows = []
    for name, options in option_sets.items():
        programs: dict[str, Any] = {}
        walls: dict[str, list[float]] = {"default": [], name: []}
        cpus: dict[str, list[float]] = {"default": [], name: []}
        for side in ("default", name, name, "default"):
            program, wall_s, cpu_s = compiled_with({} if side == "default" else options)
            programs.setdefault(side, program)
            walls[side].append(wall_s)
            cpus[side].append(cpu_s)
        compile_s = {side: statistics.fmean(w) for side, w in walls.items()}
        compile_cpu_s = {side: statistics.fmean(c) for side, c in cpus.items()}
        params = {
            side: jax.tree.leaves(jax.device_get(program(init(keys, hparams))[0].actor_params))
            for side, program in programs.items()
        }
        difference = _largest_difference(params["default"], params[name])
        states = {side: init(keys, hparams) for side in programs}
        times: dict[str, list[float]] = {side: [] for side in programs}
        for k in range(rounds):
            for side in list(programs) if k % 2 == 0 else list(programs)[::-1]:
                start = time.perf_counter()
                states[side] = jax.block_until_ready(programs[side](states[side])[0])
                times[side].append(time.perf_counter() - start)
        ratios = [t / d for t, d in zip(times[name], times["default"])]
        rows.append(
            {
                "options": name,
                "compiler_options": options,
                "compile_s": {side: round(s, 3) for side, s in compile_s.items()},
                "compile_cpu_s": {side: round(s, 3) for side, s in compile_cpu_s.items()},
                "compile_s_each": {side: [round(w, 3) for w in ws] for side, ws in walls.items()},
                "same_parameters_after_a_chunk": difference == 0.0,
                "largest_parameter_difference": difference,
                "env_steps_per_s": {
                    side: round(config.eval_every / statistics.fmean(t), 1)
                    for side, t in times.items()
                },
                "chunk_time_over_default": round(statistics.median(ratios), 4),
                "chunk_time_over_default_ci95": _common.median_interval(ratios, digits=4),
                "chunk_time_over_default_per_round": [round(r, 4) for r in ratios],
            }
        )
    return rows


def _worker_command(name: str, variant: str, steps: int, rounds: int, runs: int = 1) -> list[str]:
    return [
        sys.executable,
        "-m",
        "benchmarks.compile_time",
        "--worker",
        name,
        "--variant",
        variant,
        "--steps",
        str(steps),
        "--rounds",
        str(rounds),
        "--runs",
        str(runs),
    ]


def _failure(returncode: int) -> str:
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit code {returncode}"


def measure_options_in_workers(
    names: Sequence[str], variant: str, steps: int, rounds: int, runs: int = 1
) -> list[dict[str, Any]]:
    """Part 2 with each option set in its own fresh process (`measure_options` there); a
    worker that dies gives a row with `failed` and the tail of its stderr."""
    rows = []
    for name in names:
        result = subprocess.run(
            _worker_command(name, variant, steps, rounds, runs),
            capture_output=True,
            text=True,
            # this tree's std3_jax and benchmarks, whatever the venv's editable install points at
            env=_common.subprocess_env(PYTHONPATH=_common.REPO),
            cwd=_common.REPO,
        )
        if result.returncode == 0:
            rows.append(json.loads(result.stdout.strip().splitlines()[-1]))
            continue
        rows.append(
            {
                "options": name,
                "compiler_options": OPTION_SETS[name],
                "failed": _failure(result.returncode),
                "stderr_tail": result.stderr.strip().splitlines()[-5:],
            }
        )
        print(f"{name}: {rows[-1]['failed']}", file=sys.stderr, flush=True)
    return rows


def _setup(variant: str, total_steps: int, eval_every: int) -> TrainConfig:
    """The peers' setup for `variant`: as the CLI, only td3 compiles plain TD3."""
    return _common.for_variant(
        _common.peers_setup(total_steps=total_steps, eval_every=eval_every), variant
    )


def _option_chunk_config(variant: str, steps: int, rounds: int) -> TrainConfig:
    """The options' chunk: `steps` env steps, enough of them for `rounds` paired rounds."""
    return _setup(variant, total_steps=1_000 + steps * (rounds + 2), eval_every=steps)


def _row_config(parser: argparse.ArgumentParser, env: str, variant: str) -> TrainConfig:
    """The config `benchmarks.paper_table2 --scale cpu` trains `variant` of `env` with (the
    budget piece's where the row's budget is not measured yet)."""
    if __package__:
        from benchmarks import paper_table2
    else:
        import paper_table2
    plans = paper_table2.SCALES["cpu"]
    if env not in plans:
        parser.error(f"--env {env!r}: not a Table 2 env; valid: {', '.join(plans)}")
    plan = plans[env]
    measured = plan.budget is None or plan.budget.chosen is not None
    changes = plan.row_changes() if measured else plan.budget_changes()
    return _common.build_config(env, preset=plan.preset, changes=changes, variants=variant)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="td3", choices=list(VARIANTS))
    parser.add_argument("--parts", default=",".join(PARTS), help="which parts to measure")
    parser.add_argument("--options", default=",".join(OPTION_SETS), help="option sets to try")
    parser.add_argument("--steps", type=int, default=250, help="env steps per timed chunk")
    parser.add_argument("--rounds", type=int, default=40, help="paired chunks per option set")
    parser.add_argument("--runs", type=int, default=1, help="vmapped runs in the options' chunk")
    parser.add_argument(
        "--fusion-rounds",
        type=int,
        default=3,
        help="rounds of init and round compiled with the rolled and the unrolled threefry",
    )
    parser.add_argument(
        "--env",
        default=None,
        help="measure the programs of this env's Table 2 row at --scale cpu "
        "(benchmarks.paper_table2's plan: its preset, changes and budget) instead of the "
        "peers' pendulum setup; only --parts programs",
    )
    parser.add_argument(
        "--program-names",
        default=",".join(PROGRAMS),
        help=f"which programs of --parts programs to compile (of {', '.join(PROGRAMS)})",
    )
    parser.add_argument("--out", default=None, help="also write the JSON here")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)  # one option set
    args = parser.parse_args()
    parts = _common.choose_names(parser, args.parts, list(PARTS), "--parts")
    names = _common.choose_names(parser, args.options, list(OPTION_SETS), "--options")
    if args.steps < 2 or args.steps % 2:
        parser.error(f"--steps must be an even number >= 2 (policy_delay 2), got {args.steps}")
    if args.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {args.rounds}")
    if args.runs < 1:
        parser.error(f"--runs must be >= 1, got {args.runs}")
    if args.fusion_rounds < 1:
        parser.error(f"--fusion-rounds must be >= 1, got {args.fusion_rounds}")
    programs = _common.choose_names(parser, args.program_names, list(PROGRAMS), "--program-names")
    if args.env is not None and parts != ["programs"]:
        parser.error("--env measures the programs only: pass --parts programs")
    if args.worker is not None and args.worker not in OPTION_SETS:
        parser.error(f"--worker {args.worker!r}: not an option set")
    _common.setup_process(host_devices=1, compilation_cache=False)
    if args.worker is not None:
        chunk = _option_chunk_config(args.variant, args.steps, args.rounds)
        options = {args.worker: OPTION_SETS[args.worker]}
        (row,) = measure_options(chunk, args.variant, options, args.rounds, args.runs)
        print(json.dumps(row), flush=True)
        return
    if args.env is None:
        cli_round = _setup(args.variant, total_steps=21_000, eval_every=5_000)  # the peers' run
    else:
        cli_round = _row_config(parser, args.env, args.variant)
    report: dict[str, Any] = {
        "benchmark": "compile_time",
        "machine": machine_info(),
        "variant": args.variant,
        "env": cli_round.env,
        "backend": cli_round.backend,
        "parts": parts,
    }
    if "programs" in parts:
        report["programs"] = measure_programs(cli_round, args.variant, programs)
    if "fusions" in parts:
        report["fusion_rounds"] = args.fusion_rounds
        report["fusion_count"] = measure_fusion_count(cli_round, args.variant, args.fusion_rounds)
    if "options" in parts:
        report["steps"], report["rounds"], report["runs"] = args.steps, args.rounds, args.runs
        report["options"] = measure_options_in_workers(
            names, args.variant, args.steps, args.rounds, args.runs
        )
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
