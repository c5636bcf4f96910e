"""Learning checks on the physics envs, per backend (issue: environments at paper settings).

For each backend, trains `--variants` × `--seeds` on `--env` with the `quick` preset (or the
given budget) through `experiment.run`, the same program as `python -m std3_jax.train`,
and appends one JSON line per backend to `--results`: each seed's eval-return trace and
best eval return, how many seeds reached `--threshold`, and the paper-protocol summary
(return and roughness per variant, % vs TD3).

    # inverted_pendulum: TD3 solves it on generalized but not on spring
    python -m benchmarks.learning_envs --env inverted_pendulum --variants td3 \
        --backends generalized,spring --seeds 3 --total-steps 30000 --threshold 900
    # the swing-up: STD3_C,lin against TD3
    python -m benchmarks.learning_envs --env inverted_pendulum_swingup \
        --variants td3,std3_c_lin --backends mjx --seeds 3 --total-steps 100000

(`python benchmarks/learning_envs.py ...` is the same.) Each backend's run directory,
`--out/ENV_BACKEND`, is overwritten. `--backends default` is the env's default backend, and
the only choice for a pure-JAX env such as pendulum (it has no physics backend).
"""

from __future__ import annotations

import argparse
import json
import os
import time

from std3_jax import experiment
from std3_jax.errors import ConfigError
from std3_jax.provenance import machine_info
from std3_jax.rundir import RunDir

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/learning_envs.py`: this folder is sys.path[0]
    import _common


def _seed_traces(run_dir: RunDir) -> dict[str, dict[str, list[list[float]]]]:
    """variant → seed → [[step, eval_return], ...] from the run's metrics."""
    traces: dict[str, dict[str, list[list[float]]]] = {}
    for row in run_dir.read_metrics():
        seed_trace = traces.setdefault(row["variant"], {}).setdefault(str(row["seed"]), [])
        seed_trace.append([row["step"], round(row["eval_return"], 1)])
    return traces


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="inverted_pendulum")
    parser.add_argument("--variants", default="td3")
    parser.add_argument(
        "--backends", default="generalized,spring", help="comma-separated; 'default': the env's"
    )
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--total-steps", type=int, default=None)
    parser.add_argument("--threshold", type=float, default=None, help="a 'solved' eval return")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", default="runs/learning_envs")
    parser.add_argument("--results", default="benchmarks/results/learning_envs/backends.jsonl")
    args = parser.parse_args()

    _common.setup_process()  # as `python -m std3_jax.train` does
    backends = [None if b == "default" else b for b in _common.split_names(args.backends)]
    try:
        base = _common.build_config(
            args.env, args.set, total_steps=args.total_steps, variants=args.variants
        )
        configs = [base.replace(backend=b) for b in backends]  # all checked before training
    except ConfigError as err:
        parser.error(str(err))

    for config in configs:
        out = os.path.join(args.out, f"{config.env}_{config.backend or 'default'}")
        t0 = time.time()
        result = experiment.run(
            experiment.prepare(config, args.variants, args.seeds, out, overwrite=True),
            progress=False,
            make_plots=False,
        )
        run_dir = RunDir(out)
        traces = _seed_traces(run_dir)
        best = {
            v: {s: max(r for _, r in t) for s, t in by_seed.items()}
            for v, by_seed in traces.items()
        }
        line = {
            "env": config.env,
            "backend": run_dir.read_spec().env["backend"],
            "variants": _common.split_names(args.variants),
            "seeds": args.seeds,
            "total_steps": config.total_steps,
            "warmup_steps": config.warmup_steps,
            "eval_every": config.eval_every,
            "best_eval_return": best,
            "summary": {
                v: {
                    k: s[k]
                    for k in (
                        "return_mean",
                        "return_std",
                        "roughness_mean",
                        "roughness_std",
                        "return_change_pct",
                        "roughness_change_pct",
                        "median_seed_return",
                    )
                    if k in s
                }
                for v, s in result["variants"].items()
            },
            "eval_returns": traces,
            "wall_s": round(time.time() - t0, 1),
            "machine": machine_info(),
        }
        if args.threshold is not None:
            line["threshold"] = args.threshold
            line["seeds_reaching_threshold"] = {
                v: sum(r >= args.threshold for r in seeds.values()) for v, seeds in best.items()
            }
        print(json.dumps(line), flush=True)
        with open(args.results, "a") as f:
            f.write(json.dumps(line) + "\n")


if __name__ == "__main__":
    main()
