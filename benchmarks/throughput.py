"""Training throughput of the jitted trainer: env-steps/s and gradient updates/s.

For td3, std3_s_fix and std3_c_fix at 1, 2 and 4 vmapped seeds on pendulum (or `--env`) with the
paper's networks (400×300), batch 100 and buffer 2e5, on one XLA device and without the
persistent compilation cache (so `compile_s` is a compile). Prints one JSON document.

    python -m benchmarks.throughput [--steps 1000] [--repeats 2] [--seeds 1,2,4] [--out FILE]
    python -m benchmarks.throughput --interleave [--repeats 9] ...
    python -m benchmarks.throughput --pool A.json B.json ... [--out FILE]
    python benchmarks/throughput.py ...   # the same

By default each variant's chunks are timed one variant after the other. `--interleave`
compiles every variant first, then times one chunk of each in turn, `--repeats` rounds: a
drift of a shared machine then hits every variant alike, and each variant's overhead over
TD3 is the median of the per-round paired ratios (each round's is kept too), with the
95 % bootstrap interval of that median (`overhead_vs_td3_pct_ci95`). `--pool A.json B.json`
measures nothing: it pools the paired rounds of earlier `--interleave` reports of one setup,
measured on one machine (`machine_info`'s CPU and core count).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import jax

from std3_jax.config import TrainConfig
from std3_jax.provenance import machine_info
from std3_jax.trainer import make_train
from std3_jax.variants import VARIANTS

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/throughput.py`: this folder is sys.path[0]
    import _common


def _chunk_and_state(config: TrainConfig, variant: str, num_seeds: int) -> tuple[Any, Any]:
    """The vmapped, donating `train_chunk` of `variant` and its initial state."""
    config = _common.for_variant(config, variant)
    trainer = make_train(config)
    keys, hparams = _common.run_inputs(config, variant, num_seeds)
    state = jax.block_until_ready(jax.jit(jax.vmap(trainer.init))(keys, hparams))
    return jax.jit(jax.vmap(trainer.train_chunk), donate_argnums=0), state


def _rates(
    config: TrainConfig, variant: str, num_seeds: int, chunk_s: float, compile_s: float
) -> dict[str, Any]:
    """Rates of one chunk of `eval_every` env steps per run that took `chunk_s` on average."""
    env_steps = config.eval_every * num_seeds
    ratio = config.updates_per_step / config.num_envs  # critic updates per transition
    return {
        "variant": variant,
        "seeds": num_seeds,
        "env_steps_per_s": round(env_steps / chunk_s, 1),
        "critic_updates_per_s": round(env_steps * ratio / chunk_s, 1),
        "actor_updates_per_s": round(env_steps * ratio / config.policy_delay / chunk_s, 1),
        "compile_s": round(compile_s, 2),
    }


def measure(config: TrainConfig, variant: str, num_seeds: int, repeats: int) -> dict[str, Any]:
    """Rates of `repeats` chunks of `eval_every` steps (after a warm-up chunk), vmapped."""
    chunk, state = _chunk_and_state(config, variant, num_seeds)
    timing = _common.time_jitted(
        chunk, (state,), repeats=repeats, next_args=lambda out, _: (out[0],)
    )
    # The rates are means over all timed chunks.
    mean_s = statistics.fmean(timing.times_s)
    return _rates(config, variant, num_seeds, mean_s, timing.compile_s)


def measure_interleaved(
    config: TrainConfig, variants: list[str], num_seeds: int, repeats: int
) -> list[dict[str, Any]]:
    """Every variant compiled and warmed up, then `repeats` rounds of one timed chunk per
    variant in turn; rates are means over the rounds, the overhead over TD3 (if measured)
    the median of the rounds' paired ratios."""
    compiled, states, compile_s = {}, {}, {}
    for variant in variants:
        chunk, state = _chunk_and_state(config, variant, num_seeds)
        start = time.perf_counter()
        compiled[variant] = chunk.lower(state).compile()
        compile_s[variant] = time.perf_counter() - start
        states[variant] = jax.block_until_ready(compiled[variant](state)[0])  # warm-up chunk
    times: dict[str, list[float]] = {v: [] for v in variants}
    for _ in range(repeats):
        for variant in variants:
            start = time.perf_counter()
            states[variant] = jax.block_until_ready(compiled[variant](states[variant])[0])
            times[variant].append(time.perf_counter() - start)
    rows = []
    for variant in variants:
        row = _rates(
            config, variant, num_seeds, statistics.fmean(times[variant]), compile_s[variant]
        )
        row["chunk_s_per_round"] = [round(t, 6) for t in times[variant]]
        if "td3" in times:
            paired = [100 * (t / b - 1) for t, b in zip(times[variant], times["td3"])]
            row["overhead_vs_td3_pct"] = round(statistics.median(paired), 1)
            row["overhead_vs_td3_pct_ci95"] = _common.median_interval(paired, digits=1)
            row["overhead_vs_td3_pct_per_round"] = [round(x, 1) for x in paired]
        rows.append(row)
    return rows


def pool(reports: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The paired rounds of several `--interleave` reports (name -> report) of one setup,
    per variant and seed count: the median overhead over TD3 of all their rounds, with its
    95 % bootstrap interval, and each report's own median. A ValueError if the reports'
    setups or machines differ, or none has paired rounds."""
    for name, report in reports.items():
        _common.report_rows(name, report, "results", {"variant", "seeds"}, "throughput")
        if "config" not in report:
            raise ValueError(f"{name} is not a throughput report: it needs a config")
    # Reports from before "steps" was recorded timed chunks of the default 1 000 steps.
    configs = {json.dumps({"steps": 1000, **r["config"]}, sort_keys=True) for r in reports.values()}
    if len(configs) > 1:
        raise ValueError(f"the reports measured different setups: {sorted(configs)}")
    machine = _common.common_machine(reports)
    xla_cpu_flags = _common.common_xla_cpu_flags(reports)
    rounds: dict[tuple[str, int], list[float]] = {}
    per_report: dict[tuple[str, int], dict[str, float]] = {}
    for name, report in reports.items():
        for row in report["results"]:
            if row["variant"] == "td3" or "overhead_vs_td3_pct_per_round" not in row:
                continue
            key = (row["variant"], row["seeds"])
            rounds.setdefault(key, []).extend(row["overhead_vs_td3_pct_per_round"])
            per_report.setdefault(key, {})[name] = row["overhead_vs_td3_pct"]
    if not rounds:
        raise ValueError("no report has paired rounds (measured with --interleave)")
    pooled = []
    for (variant, seeds), values in rounds.items():
        pooled.append(
            {
                "variant": variant,
                "seeds": seeds,
                "rounds": len(values),
                "overhead_vs_td3_pct": round(statistics.median(values), 1),
                "overhead_vs_td3_pct_ci95": _common.median_interval(values, digits=1),
                "overhead_vs_td3_pct_per_report": per_report[(variant, seeds)],
            }
        )
    return {
        "benchmark": "throughput_pool",
        "config": json.loads(configs.pop()),
        "machine": machine,
        "xla_cpu_flags": xla_cpu_flags,
        "pooled": pooled,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="env steps per timed chunk")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seeds", default="1,2,4")
    parser.add_argument("--variants", default="td3,std3_s_fix,std3_c_fix")
    parser.add_argument("--env", default="pendulum")
    parser.add_argument("--num-envs", type=int, default=1, help="envs per run (replay ratio)")
    parser.add_argument("--updates-per-step", type=int, default=1, help="critic updates per step")
    parser.add_argument(
        "--interleave", action="store_true", help="time the variants' chunks in turn"
    )
    parser.add_argument(
        "--pool", nargs="+", metavar="REPORT", help="pool --interleave reports; measure nothing"
    )
    parser.add_argument("--out", default=None, help="also write the JSON report here")
    args = parser.parse_args()
    if args.pool:
        reports = _common.read_reports(parser, args.pool)
        try:
            _common.emit_json(pool(reports), args.out, indent=1)
        except ValueError as err:
            parser.error(f"--pool: {err}")
        return
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    seed_counts = _common.choose_counts(parser, args.seeds, "--seeds")
    variants = _common.choose_names(parser, args.variants, list(VARIANTS), "--variants")
    _common.setup_process(host_devices=1, compilation_cache=False)
    config = TrainConfig(
        env=args.env,
        total_steps=10_000 + args.steps * (args.repeats + 1),
        warmup_steps=10_000,
        eval_every=args.steps,
        num_envs=args.num_envs,
        updates_per_step=args.updates_per_step,
    )
    if args.interleave:
        results = [
            r for n in seed_counts for r in measure_interleaved(config, variants, n, args.repeats)
        ]
    else:
        results = [
            measure(config, variant, n, args.repeats) for n in seed_counts for variant in variants
        ]
    by_key = {(r["variant"], r["seeds"]): r for r in results}
    for r in results:
        base = by_key.get(("td3", r["seeds"]))
        if base and "overhead_vs_td3_pct" not in r:
            r["overhead_vs_td3_pct"] = round(
                100 * (base["env_steps_per_s"] / r["env_steps_per_s"] - 1), 1
            )
    report = {
        "machine": machine_info(),
        "xla_cpu_flags": _common.our_xla_cpu_flags(),
        "config": {
            "env": args.env,
            "steps": args.steps,
            "hidden": [400, 300],
            "batch": 100,
            "buffer": 200_000,
            "num_envs": args.num_envs,
            "updates_per_step": args.updates_per_step,
            "interleave": args.interleave,
        },
        "results": results,
    }
    _common.emit_json(report, args.out, indent=1)


if __name__ == "__main__":
    main()
