"""Trainer throughput of two git revisions, measured alternately on the same machine.

Checks out `--base` in a temporary git worktree and runs each tree's own
`benchmarks/throughput.py` with the same flags, alternating base and working tree
`--alternations` times, so that slow drifts of a shared machine hit both alike. Prints
(and with `--out` writes) every run's rates and, per variant, the median and the best over
the alternations, with the change of the working tree against the base.

    python -m benchmarks.compare_revisions --base 1c811b9 --alternations 4 \\
        --out benchmarks/results_throughput_refactor.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from typing import Any

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_throughput(tree: str, flags: list[str]) -> dict[str, Any]:
    """One run of `tree`'s benchmarks/throughput.py, importing that tree's packages."""
    env = dict(os.environ, PYTHONPATH=tree)
    result = subprocess.run(
        [sys.executable, os.path.join("benchmarks", "throughput.py"), *flags],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(result.stdout)


def summarize(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Median and best env-steps/s per (variant, seeds) and side; change of head vs base."""
    rates: dict[tuple[str, int], dict[str, list[float]]] = {}
    for side, reports in runs.items():
        for report in reports:
            for row in report["results"]:
                key = (row["variant"], row["seeds"])
                rates.setdefault(key, {}).setdefault(side, []).append(row["env_steps_per_s"])
    out = {}
    for (variant, seeds), sides in rates.items():
        base, head = sides["base"], sides["head"]
        out[f"{variant} × {seeds}"] = {
            "base_median": statistics.median(base),
            "head_median": statistics.median(head),
            "median_change_pct": round(
                100 * (statistics.median(head) / statistics.median(base) - 1), 1
            ),
            "base_best": max(base),
            "head_best": max(head),
            "best_change_pct": round(100 * (max(head) / max(base) - 1), 1),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="git revision to compare against")
    parser.add_argument("--alternations", type=int, default=4)
    parser.add_argument("--seeds", default="2")
    parser.add_argument("--variants", default="td3,std3_c_fix")
    parser.add_argument("--steps", default="1000")
    parser.add_argument("--repeats", default="3")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    flags = ["--seeds", args.seeds, "--variants", args.variants]
    flags += ["--steps", args.steps, "--repeats", args.repeats]
    runs: dict[str, list[dict[str, Any]]] = {"base": [], "head": []}
    with tempfile.TemporaryDirectory() as scratch:
        base_tree = os.path.join(scratch, "base")
        subprocess.run(
            ["git", "worktree", "add", "--detach", base_tree, args.base],
            cwd=REPO,
            check=True,
            capture_output=True,
        )
        try:
            for _ in range(args.alternations):
                runs["base"].append(run_throughput(base_tree, flags))
                runs["head"].append(run_throughput(REPO, flags))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", base_tree], cwd=REPO)
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
    ).stdout.strip()
    report = {
        "base": args.base,
        "head": head,
        "flags": flags,
        "machine": runs["head"][-1]["machine"],
        "summary": summarize(runs),
        "runs": runs,
    }
    print(json.dumps(report["summary"], indent=1), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
