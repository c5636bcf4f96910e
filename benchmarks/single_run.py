"""One run through the CLI, as a user starts it: the run-axis layout and the CPU threads.

Each setting is a fresh `python -m std3_jax.train` process with an empty compilation cache
(so its wall time includes the compile), on pendulum with the paper's networks (400×300),
batch 100, buffer 2e5, 1 000 random warm-up steps and no normalisation: the setup of the
peers' comparison (`issue 11`). Settings:

- `default`: the CLI's default layout (`runtime.run_layout`): 1 run on 1 of the host
  devices, nothing padded;
- `exact`: `--exact`, the layout of earlier versions: ≥ 2 runs on every host device, so
  one run computes 4 on a 2-core machine;
- `one_device`: the default with `JAX_NUM_CPU_DEVICES=1` (one XLA device for the process);
- `no_eigen_threads`: the default with XLA's multi-threaded Eigen matmuls off
  (`--xla_cpu_multi_thread_eigen=false`), to see whether one run already uses both cores;
- `eigen_dots`: XLA:CPU's own (Eigen) dots instead of YNNPACK's
  (`--xla_cpu_experimental_ynn_fusion_type=`, an empty list); the CLI's default since
  it joined `runtime.XLA_CPU_FLAGS`, so now the same program as `default`;
- `ynnpack_dots`: the dots through YNNPACK, XLA:CPU's own default and the CLI's before
  (`--xla_cpu_experimental_ynn_fusion_type=LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT`);
- `multi_output_fusion`: the default with XLA:CPU's multi-output fusion pass on
  (`--xla_backend_extra_options=xla_cpu_use_multi_output_fusion`), off by default: sibling
  elementwise loops (an Adam step's moments and parameters) fused into one;
- `small_while_calls`: the default with XLA:CPU's small while loops hoisted into one
  compiled kernel each up to 64 KiB of bytes accessed
  (`--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=65536`, 1 KiB by
  default): threefry's rolled loops on a batch of random numbers, run op by op otherwise.

`--repeats N` runs the settings in turn N times (A B A B …), so that a drift of a shared
machine hits every setting alike. `paired` then sets each setting against the first one
named, repeat by repeat: the median of the per-repeat ratios of the process wall time, the
training time and the compile time, with the 95 % bootstrap interval of each median, and
whether every run ended at the first setting's return. `--pool A.json B.json …` measures
nothing: it pairs the rows of earlier reports of one setup and machine.

Prints one JSON document: per setting the process wall time, the compile time, the
training time and the steady env-steps/s of real runs (from summary.json's `timing`), and
the final return (so that no setting is compared on a run that does not learn).

    python -m benchmarks.single_run [--seeds 1] [--settings …] [--repeats 1] [--out FILE]
    python -m benchmarks.single_run --pool A.json B.json … [--settings …] [--out FILE]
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
from collections.abc import Sequence
from typing import Any

from std3_jax.provenance import machine_info
from std3_jax.rundir import read_metrics
from std3_jax.variants import VARIANTS

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/single_run.py`: this folder is sys.path[0]
    import _common

SETTINGS: dict[str, tuple[list[str], dict[str, str]]] = {
    "default": ([], {}),
    "exact": (["--exact"], {}),
    "one_device": ([], {"JAX_NUM_CPU_DEVICES": "1"}),
    "no_eigen_threads": ([], {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"}),
    "eigen_dots": ([], {"XLA_FLAGS": "--xla_cpu_experimental_ynn_fusion_type="}),
    "ynnpack_dots": (
        [],
        {"XLA_FLAGS": "--xla_cpu_experimental_ynn_fusion_type=LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"},
    ),
    "multi_output_fusion": (
        [],
        {"XLA_FLAGS": "--xla_backend_extra_options=xla_cpu_use_multi_output_fusion"},
    ),
    "small_while_calls": (
        [],
        {"XLA_FLAGS": "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=65536"},
    ),
}


def cli_args(
    variant: str, seeds: int, total_steps: int, eval_every: int, out: str, sets: Sequence[str] = ()
) -> list[str]:
    """The CLI command line of the measured setup; `sets`: further `--set KEY=VALUE`
    assignments, after the setup's own (a later one wins)."""
    return [
        "--env", "pendulum", "--variant", variant, "--seeds", str(seeds),
        "--total-steps", str(total_steps), "--eval-every", str(eval_every),
        "--set", "warmup_steps=1000", "--set", "normalize_obs=false",
        "--set", "normalize_reward=false", *(a for s in sets for a in ("--set", s)),
        "--out", out, "--no-progress",
    ]  # fmt: skip


def measure(
    setting: str,
    variant: str,
    seeds: int,
    total_steps: int,
    eval_every: int,
    sets: Sequence[str] = (),
) -> dict:
    """One fresh CLI process of `setting`; its wall time and summary.json's timing.
    `sets`: further `--set KEY=VALUE` assignments (`cli_args`); the row's final returns
    are the last round's, in seed order (one variant per process)."""
    extra_args, extra_env = SETTINGS[setting]
    with tempfile.TemporaryDirectory() as tmp:
        env = _common.subprocess_env(
            XDG_CACHE_HOME=os.path.join(tmp, "cache"), PYTHONPATH=_common.REPO, **extra_env
        )
        out = os.path.join(tmp, "run")
        command = [
            sys.executable, "-m", "std3_jax.train",
            *cli_args(variant, seeds, total_steps, eval_every, out, sets), *extra_args,
        ]  # fmt: skip
        start = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True, env=env)
        wall_s = time.perf_counter() - start
        if result.returncode != 0:
            raise RuntimeError(f"{setting}: the CLI failed:\n{result.stderr[-2000:]}")
        with open(os.path.join(out, "summary.json")) as f:
            summary = json.load(f)
        rows = read_metrics(os.path.join(out, "metrics.csv"))
    final = [r["eval_return"] for r in rows[-seeds:]]  # the last round
    return {
        "setting": setting,
        "variant": variant,
        "seeds": seeds,
        "process_wall_s": round(wall_s, 1),
        **summary["timing"],
        "final_return": [round(r, 1) for r in final],
        "extra_args": extra_args,
        "extra_env": extra_env,
    }


# The timings `paired` sets against the first setting's, each as this setting's over it.
PAIRED_TIMES = ("process_wall_s", "train_s", "compile_s")


def paired(rows: Sequence[dict[str, Any]], settings: Sequence[str]) -> list[dict[str, Any]]:
    """Each of `settings[1:]` against `settings[0]`, per variant and seed count, over the
    repeats that measured both (`report` and `repeat` of a row name its repeat): per timing
    in `PAIRED_TIMES` the ratios this setting / the first, < 1 meaning this one is faster,
    their median and its 95 % interval; `same_return`, whether every run ended at the first
    setting's final return."""
    by_key: dict[tuple[str, int, str], dict[tuple[Any, int], dict[str, Any]]] = {}
    for row in rows:
        key = (row["variant"], row["seeds"], row["setting"])
        by_key.setdefault(key, {})[(row.get("report"), row.get("repeat", 0))] = row
    out = []
    for variant, seeds in dict.fromkeys((r["variant"], r["seeds"]) for r in rows):
        base = by_key.get((variant, seeds, settings[0]), {})
        for setting in settings[1:]:
            other = by_key.get((variant, seeds, setting), {})
            repeats = [k for k in base if k in other]
            if not repeats:
                continue
            entry: dict[str, Any] = {
                "setting": setting,
                "against": settings[0],
                "variant": variant,
                "seeds": seeds,
                "pairs": len(repeats),
            }
            for field in PAIRED_TIMES:
                ratios = [other[k][field] / base[k][field] for k in repeats]
                name = field.removesuffix("_s")
                entry[f"{name}_ratio"] = round(statistics.median(ratios), 4)
                entry[f"{name}_ratio_ci95"] = _common.median_interval(ratios, digits=4)
                entry[f"{name}_ratio_per_pair"] = [round(x, 4) for x in ratios]
            entry["same_return"] = all(
                other[k]["final_return"] == base[k]["final_return"] for k in repeats
            )
            out.append(entry)
    return out


def pool(reports: dict[str, dict[str, Any]], settings: Sequence[str]) -> dict[str, Any]:
    """The rows of several reports (name -> report) of one setup and machine, each tagged
    with its report, and their `paired` summary. A ValueError if the setups or machines
    differ, or a report is not a single_run report."""
    fields = {"setting", "variant", "seeds", "final_return", *PAIRED_TIMES}
    rows = []
    for name, report in reports.items():
        for row in _common.report_rows(name, report, "rows", fields, "single_run"):
            rows.append({**row, "report": name})
    setups = {(r.get("total_steps"), r.get("eval_every")) for r in reports.values()}
    if len(setups) > 1:
        raise ValueError(
            f"the reports measured different setups (total_steps, eval_every): {sorted(setups)}"
        )
    machine = _common.common_machine(reports)
    xla_cpu_flags = _common.common_xla_cpu_flags(reports)
    total_steps, eval_every = setups.pop()
    return {
        "benchmark": "single_run_pool",
        "reports": list(reports),
        "total_steps": total_steps,
        "eval_every": eval_every,
        "machine": machine,
        "xla_cpu_flags": xla_cpu_flags,
        "paired": paired(rows, settings),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", default="td3")
    parser.add_argument("--seeds", default="1", help="comma-separated run-set sizes")
    parser.add_argument("--settings", default=",".join(SETTINGS))
    parser.add_argument("--total-steps", type=int, default=21_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--repeats", type=int, default=1, help="rounds of all settings, in turn")
    parser.add_argument("--out", default=None, help="also write the JSON here")
    parser.add_argument(
        "--pool", nargs="+", metavar="REPORT", help="pair earlier reports; measure nothing"
    )
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    settings = _common.choose_names(parser, args.settings, list(SETTINGS), "--settings")
    if args.pool:
        try:
            pooled = pool(_common.read_reports(parser, args.pool), settings)
        except ValueError as err:
            parser.error(f"--pool: {err}")
        _common.emit_json(pooled, args.out)
        return
    variants = _common.choose_names(parser, args.variants, list(VARIANTS), "--variants")
    seed_counts = _common.choose_counts(parser, args.seeds, "--seeds")
    rows: list[dict[str, Any]] = []
    for variant in variants:
        for seeds in seed_counts:
            for repeat in range(args.repeats):
                for setting in settings:
                    row = measure(setting, variant, seeds, args.total_steps, args.eval_every)
                    row["repeat"] = repeat
                    print(json.dumps(row), file=sys.stderr, flush=True)
                    rows.append(row)
    report = {
        "benchmark": "single_run",
        "total_steps": args.total_steps,
        "eval_every": args.eval_every,
        "machine": machine_info(),
        "xla_cpu_flags": _common.our_xla_cpu_flags(),
        "rows": rows,
        "paired": paired(rows, settings),
    }
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
