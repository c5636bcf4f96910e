"""Episodes that ended by termination during training, per run, from a run's replay buffer.

On mountain car a termination is reaching the goal; on the pendulums it is a fall. The
count is read from the latest checkpoint's buffer (every transition since the start while
the buffer has not wrapped), so it includes the warm-up; `in_warmup` counts the warm-up's
own (the buffer's first transitions), None once the buffer has wrapped over them:

    python -m benchmarks.terminations runs/mountain_car_continuous [--json]
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import orbax.checkpoint as ocp

from std3_jax.rundir import CHECKPOINT_DIR, RunDir


def terminations(run_dir: str) -> dict[str, object]:
    """{"run_dir", "checkpoint": the latest checkpoint's chunk, "runs": [{label, seed,
    terminations, in_warmup, stored}]}, one row per run of the spec, in its order."""
    directory = RunDir(run_dir)
    spec = directory.read_spec()
    checkpoints = os.path.join(os.path.abspath(run_dir), CHECKPOINT_DIR)
    steps = sorted(int(s) for s in os.listdir(checkpoints) if s.isdigit())
    if not steps:
        raise SystemExit(f"error: {run_dir} has no checkpoint")
    tree = ocp.StandardCheckpointer().restore(os.path.join(checkpoints, str(steps[-1]), "state"))
    buffer = tree["buffer"]
    terminated = np.asarray(buffer["data"]["terminated"])
    stored = np.asarray(buffer["size"])
    capacity = terminated.shape[1]
    config = spec.config
    warmup = config.warmup_steps // config.num_envs * config.num_envs  # the warm-up's transitions
    rows = []
    for i, (label, seed) in enumerate(spec.runs):
        size = int(stored[i])
        in_warmup = int(terminated[i, :warmup].sum()) if size < capacity else None
        count = int(terminated[i, :size].sum())
        rows.append(
            {"label": label, "seed": seed, "terminations": count, "in_warmup": in_warmup,
             "stored": size}
        )  # fmt: skip
    return {"run_dir": run_dir, "checkpoint": steps[-1], "runs": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args()
    report = terminations(args.run_dir)
    if args.json:
        print(json.dumps(report, indent=2))
        return
    for row in report["runs"]:
        warmup = "" if row["in_warmup"] is None else f" ({row['in_warmup']} in the warm-up)"
        print(f"{row['label']:<32} seed {row['seed']}: {row['terminations']} terminations"
              f"{warmup} in {row['stored']} stored transitions")  # fmt: skip


if __name__ == "__main__":
    main()
