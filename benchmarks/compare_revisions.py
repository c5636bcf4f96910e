"""Trainer throughput of a base git revision against the working tree, on one machine.

Two modes, both with the paper's networks on pendulum (400×300, batch 100, buffer 2e5), one
XLA device, `jax.jit(jax.vmap(train_chunk))` as `throughput.py` measures it:

- `--mode in-process` (default): the base revision's `std3_jax` and `envs` are copied under
  other names (`std3_base`, `envs_base`) and both trainers are built in one process; their
  chunks then alternate, so a shared machine's drift hits both alike. Reports each side's
  rates and the median of the paired ratios. This is the precise comparison.
- `--mode processes`: each tree's own `benchmarks/throughput.py`, alternated
  `--alternations` times in separate processes (what a user would run; noisier).

    python -m benchmarks.compare_revisions --base 1c811b9 \\
        --out benchmarks/results/compare_revisions/refactor_xeon.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

from benchmarks import _common

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASE_NAMES = {"std3_jax": "std3_base", "envs": "envs_base"}


# ----- in-process mode ------------------------------------------------------------------------
def copy_renamed(tree: str, target: str) -> None:
    """Copy `tree`'s std3_jax and envs packages into `target` as std3_base and envs_base,
    rewriting their imports (and the registry's "envs.module:factory" strings)."""
    for package, renamed in BASE_NAMES.items():
        shutil.copytree(os.path.join(tree, package), os.path.join(target, renamed))
    patterns = [
        (re.compile(r"\bstd3_jax\b"), "std3_base"),
        (re.compile(r"^(\s*)import envs\b", re.M), r"\1import envs_base as envs"),
        (re.compile(r"^(\s*)from envs(\.| import)", re.M), r"\1from envs_base\2"),
        (re.compile(r'"envs\.'), '"envs_base.'),
        (re.compile(r"\bstd3_jax_envs\b"), "envs_base"),  # envs/'s import name from 0.2.0
    ]
    for root, _, files in os.walk(target):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(root, name)
                with open(path) as f:
                    text = f.read()
                for pattern, replacement in patterns:
                    text = pattern.sub(replacement, text)
                with open(path, "w") as f:
                    f.write(text)


def _build(package: str, variant: str, seeds: int, steps: int, chunks: int) -> list[Any]:
    """A compiled vmapped train_chunk and its warmed state, for either API generation."""
    import importlib

    import jax

    config_module = importlib.import_module(f"{package}.config")
    trainer_module = importlib.import_module(f"{package}.trainer")
    variants = importlib.import_module(f"{package}.variants")
    total = 10_000 + steps * (chunks + 2)
    config = config_module.TrainConfig(
        env="pendulum", total_steps=total, warmup_steps=10_000, eval_every=steps
    )
    if "use_smoothing" in config_module.TrainConfig.__dataclass_fields__:
        trainer = trainer_module.make_train(config.replace(use_smoothing=variant != "td3"))
    else:  # before the static switches: make_train(config, with_smoothing=...)
        trainer = trainer_module.make_train(config, with_smoothing=variant != "td3")
    hparams = variants.stack([variants.make_hyperparams(config, variant)] * seeds)
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    state = jax.block_until_ready(jax.jit(jax.vmap(trainer.init))(keys, hparams))
    chunk = jax.jit(jax.vmap(trainer.train_chunk), donate_argnums=0).lower(state).compile()
    state, _ = jax.block_until_ready(chunk(state))  # warm
    return [chunk, state]


def in_process_worker(base_dir: str, variants: list[str], seeds: int, steps: int, chunks: int):
    """Alternate base and head chunks (ABBA order) in this process; return the report.

    Both sides compile on one XLA device with the XLA:CPU flags the head's CLI trains with
    (`_common.setup_process`, before JAX starts)."""
    sys.path.insert(0, base_dir)
    _common.setup_process(host_devices=1, compilation_cache=False)
    import jax

    report = {}
    for variant in variants:
        programs = {
            "base": _build("std3_base", variant, seeds, steps, chunks),
            "head": _build("std3_jax", variant, seeds, steps, chunks),
        }
        times: dict[str, list[float]] = {"base": [], "head": []}
        for i in range(chunks):
            for side in ("base", "head") if i % 2 == 0 else ("head", "base"):
                chunk, state = programs[side]
                start = time.perf_counter()
                state, _ = jax.block_until_ready(chunk(state))
                times[side].append(time.perf_counter() - start)
                programs[side][1] = state
        rates = {side: [round(steps * seeds / t, 1) for t in ts] for side, ts in times.items()}
        report[f"{variant} × {seeds}"] = {
            "base_env_steps_per_s": rates["base"],
            "head_env_steps_per_s": rates["head"],
            "base_median": statistics.median(rates["base"]),
            "head_median": statistics.median(rates["head"]),
            **paired_change(times["base"], times["head"]),
        }
    return report


def paired_change(base_s: list[float], head_s: list[float]) -> dict[str, Any]:
    """Head's speed-up over base from chunks timed next to each other: the median of the
    paired ratios base time / head time, as a change in percent (> 0: head faster), and the
    bootstrap 95 % interval of that median (`_common.median_interval`)."""
    ratios = [100 * (b / h - 1) for b, h in zip(base_s, head_s, strict=True)]
    return {
        "change_pct": round(statistics.median(ratios), 1),
        "change_pct_interval": _common.median_interval(ratios, digits=1),
    }


# ----- processes mode ---------------------------------------------------------------------------
def run_throughput(tree: str, flags: list[str]) -> dict[str, Any]:
    """One run of `tree`'s benchmarks/throughput.py, importing that tree's packages."""
    result = subprocess.run(
        [sys.executable, os.path.join("benchmarks", "throughput.py"), *flags],
        cwd=tree,
        env=dict(os.environ, PYTHONPATH=tree),
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(result.stdout)


def summarize_processes(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Median and best env-steps/s per (variant, seeds) and side; change of head vs base."""
    rates: dict[str, dict[str, list[float]]] = {}
    for side, reports in runs.items():
        for report in reports:
            for row in report["results"]:
                key = f"{row['variant']} × {row['seeds']}"
                rates.setdefault(key, {}).setdefault(side, []).append(row["env_steps_per_s"])
    out = {}
    for key, sides in rates.items():
        base, head = sides["base"], sides["head"]
        base_median, head_median = statistics.median(base), statistics.median(head)
        out[key] = {
            "base_median": base_median,
            "head_median": head_median,
            "change_pct": round(100 * (head_median / base_median - 1), 1),
            "base_best": max(base),
            "head_best": max(head),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="git revision to compare against")
    parser.add_argument("--mode", choices=("in-process", "processes"), default="in-process")
    parser.add_argument("--variants", default="td3,std3_c_fix")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=1000, help="env steps per timed chunk")
    parser.add_argument("--chunks", type=int, default=10, help="timed chunks per side")
    parser.add_argument("--alternations", type=int, default=4, help="processes mode")
    parser.add_argument("--out", default=None)
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    variants = args.variants.split(",")
    if args.worker:
        report = in_process_worker(args.worker, variants, args.seeds, args.steps, args.chunks)
        print(json.dumps({"xla_flags": os.environ.get("XLA_FLAGS"), "summary": report}))
        return

    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
    ).stdout.strip()
    with tempfile.TemporaryDirectory() as scratch:
        base_tree = os.path.join(scratch, "base")
        subprocess.run(
            ["git", "worktree", "add", "--detach", base_tree, args.base],
            cwd=REPO,
            check=True,
            capture_output=True,
        )
        try:
            if args.mode == "in-process":
                renamed = os.path.join(scratch, "renamed")
                copy_renamed(base_tree, renamed)
                flags = ["--variants", args.variants, "--seeds", str(args.seeds)]
                flags += ["--steps", str(args.steps), "--chunks", str(args.chunks)]
                result = subprocess.run(
                    [sys.executable, "-m", "benchmarks.compare_revisions", "--base", args.base,
                     "--worker", renamed, *flags],
                    cwd=REPO, capture_output=True, text=True, check=True,
                )  # fmt: skip
                worker = json.loads(result.stdout.strip().splitlines()[-1])
                summary, xla_flags = worker["summary"], worker["xla_flags"]
                runs = None
            else:
                flags = ["--seeds", str(args.seeds), "--variants", args.variants]
                flags += ["--steps", str(args.steps), "--repeats", "3"]
                runs = {"base": [], "head": []}
                for _ in range(args.alternations):
                    runs["base"].append(run_throughput(base_tree, flags))
                    runs["head"].append(run_throughput(REPO, flags))
                summary = summarize_processes(runs)
                xla_flags = None  # each tree's throughput.py sets its own
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", base_tree], cwd=REPO)
    from std3_jax.provenance import machine_info

    report = {
        "base": args.base,
        "head": head,
        "mode": args.mode,
        "config": {"env": "pendulum", "hidden": [400, 300], "batch": 100, "buffer": 200_000,
                   "steps_per_chunk": args.steps, "devices": 1},
        "machine": machine_info(),
        "xla_flags": xla_flags,
        "summary": summary,
    }  # fmt: skip
    if runs is not None:
        report["runs"] = runs
    print(json.dumps(report["summary"], indent=1), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
