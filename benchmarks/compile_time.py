"""Where a training program's compile goes: per program of a CLI run, cold.

In this process (one XLA device, no persistent compile cache) it traces, lowers and
compiles each program a CLI run compiles — `init` (networks, optimisers, buffer and the
warm-up scan of random env steps) and `round` (`train_round`: `eval_every` env steps with
their updates, the evaluation episodes, the λ update) — and the round's parts
(`train_chunk`, `training_step`, `evaluate`) and the env's vmapped step alone (`env_step`),
to see where the compile goes and how often the env's step is compiled in it. Per program:
the tracing and lowering time, the compile's wall time and CPU time (XLA compiles on
several threads, so CPU time is the less noisy measure of its work) and the fusions in the
compiled program (each a kernel that XLA:CPU compiles with LLVM).

`--env ENV` measures the programs of ENV's Table 2 row (`benchmarks.paper_table2`'s plan
at `--scale cpu`: preset, changes, budget; the budget piece's where the row's budget is
not measured yet); without it, the peers' pendulum setup. A CLI run's whole compile, cold
or from the cache (init and round at once, the warm-up running meanwhile), is what it
prints as "compiled in … s".

    python -m benchmarks.compile_time [--env hopper] [--variant td3]
        [--program-names init,round,…] [--out FILE]
"""

from __future__ import annotations

import argparse
import resource
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax

from std3_jax import trainer
from std3_jax.config import TrainConfig
from std3_jax.provenance import machine_info
from std3_jax.variants import VARIANTS

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/compile_time.py`: this folder is sys.path[0]
    import _common

PROGRAMS = ("init", "round", "train_chunk", "training_step", "evaluate", "env_step")


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _programs(
    setup: trainer.TrainSetup, keys: jax.Array, hparams: Any
) -> dict[str, tuple[Callable[..., Any], tuple[Any, ...]]]:
    """Name -> (per-run function, its vmapped arguments: the state as shapes alone)."""
    state = jax.eval_shape(jax.vmap(lambda k, h: trainer.init(setup, k, h)), keys, hparams)
    eval_keys = jax.eval_shape(lambda k: k, keys)
    action = jax.ShapeDtypeStruct((len(keys), setup.info.action_size), jax.numpy.float32)
    return {
        "init": (lambda k, h: trainer.init(setup, k, h), (keys, hparams)),
        "round": (lambda s: trainer.train_round(setup, s), (state,)),
        "train_chunk": (lambda s: trainer.train_chunk(setup, s), (state,)),
        "training_step": (lambda s: trainer.training_step(setup, s), (state,)),
        "evaluate": (lambda s, k: trainer.evaluate(setup, s, k), (state, eval_keys)),
        "env_step": (lambda s, a: setup.train_env.step(s, a), (state.env_state, action)),
    }


def measure_programs(
    config: TrainConfig, variant: str, names: Sequence[str] = PROGRAMS
) -> list[dict[str, Any]]:
    """Trace + lower, compile (wall and CPU s) and fusions of each program, one run."""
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
        print(f"{name}: {rows[-1]}", flush=True)
    return rows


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
    parser.add_argument(
        "--env",
        default=None,
        help="measure the programs of this env's Table 2 row at --scale cpu "
        "(benchmarks.paper_table2's plan: its preset, changes and budget) instead of the "
        "peers' pendulum setup",
    )
    parser.add_argument(
        "--program-names",
        default=",".join(PROGRAMS),
        help=f"which programs to compile (of {', '.join(PROGRAMS)})",
    )
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    programs = _common.choose_names(parser, args.program_names, list(PROGRAMS), "--program-names")
    if args.env is None:  # the peers' run: 21 000 steps, an evaluation every 5 000
        peers = _common.peers_setup(total_steps=21_000, eval_every=5_000)
        config = _common.for_variant(peers, args.variant)
    else:
        config = _row_config(parser, args.env, args.variant)
    _common.setup_process(host_devices=1, compilation_cache=False)
    report: dict[str, Any] = {
        "benchmark": "compile_time",
        "machine": machine_info(),
        "variant": args.variant,
        "env": config.env,
        "backend": config.backend,
        "programs": measure_programs(config, args.variant, programs),
    }
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
