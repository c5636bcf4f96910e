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
  (`--xla_cpu_multi_thread_eigen=false`), to see whether one run already uses both cores.

`--repeats N` runs the settings in turn N times (A B A B …), so that a drift of a shared
machine hits every setting alike; compare the medians.

Prints one JSON document: per setting the process wall time, the compile time, the
training time and the steady env-steps/s of real runs (from summary.json's `timing`), and
the final return (so that no setting is compared on a run that does not learn).

    python -m benchmarks.single_run [--seeds 1] [--settings …] [--repeats 1] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

from std3_jax.machine import machine_info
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
}


def cli_args(variant: str, seeds: int, total_steps: int, eval_every: int, out: str) -> list[str]:
    """The CLI command line of the measured setup."""
    return [
        "--env", "pendulum", "--variant", variant, "--seeds", str(seeds),
        "--total-steps", str(total_steps), "--eval-every", str(eval_every),
        "--set", "warmup_steps=1000", "--set", "normalize_obs=false",
        "--set", "normalize_reward=false", "--out", out, "--no-progress",
    ]  # fmt: skip


def measure(setting: str, variant: str, seeds: int, total_steps: int, eval_every: int) -> dict:
    """One fresh CLI process of `setting`; its wall time and summary.json's timing."""
    extra_args, extra_env = SETTINGS[setting]
    with tempfile.TemporaryDirectory() as tmp:
        env = _common.subprocess_env(
            XDG_CACHE_HOME=os.path.join(tmp, "cache"), PYTHONPATH=_common.REPO, **extra_env
        )
        out = os.path.join(tmp, "run")
        command = [
            sys.executable, "-m", "std3_jax.train",
            *cli_args(variant, seeds, total_steps, eval_every, out), *extra_args,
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", default="td3")
    parser.add_argument("--seeds", default="1", help="comma-separated run-set sizes")
    parser.add_argument("--settings", default=",".join(SETTINGS))
    parser.add_argument("--total-steps", type=int, default=21_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--repeats", type=int, default=1, help="rounds of all settings, in turn")
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    settings = _common.choose_names(parser, args.settings, list(SETTINGS), "--settings")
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
        "rows": rows,
    }
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
