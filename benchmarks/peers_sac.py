"""Our SAC beside sbx's SAC, in one run on one machine: the final returns and env-steps/s.

The setup of `benchmarks/peers.py` with SAC on both sides: Pendulum (gymnasium's
Pendulum-v1 for sbx, our `pendulum`, the same dynamics), 400×300 ReLU networks for the actor
and both critics, batch 100, buffer 2e5, 1 000 uniformly random warm-up steps inside
`--total-steps` (21 000), γ = 0.98, τ = 0.005, Adam 1e-3 for the actor, the critics and
the entropy coefficient α, which is learned from 1.0 towards the target entropy −|A| = −1,
one gradient step per env step with the actor updated at every one (policy delay 1), no
observation or reward normalisation, then 5 deterministic episodes (tanh of the mean
action).

- sbx (`sbx-rl` 0.28.0, pinned in `requirements-peers.txt`): one fresh process of the
  peers' venv per seed (`_peer_worker.py sbx_sac --seed S`, seeds 0 … n−1, in turn). Per
  process: `wall_s` (from the agent's creation to the end of training, its compile
  included), `process_wall_s` (the whole process, interpreter start and imports included,
  timed from here), the steady env-steps/s from env step 2 000 on (after its compiles), the
  final return (the 5 episodes' mean after training), and the Dense kernels' shapes that
  sbx built, the arguments it was given and α at the end.
- ours: for each of `--variants` (default `sac`; `ssac_c_lin` adds STD3's contrastive
  term, linear schedule, to the same SAC), one fresh CLI process, `python -m
  std3_jax.train` (`single_run.measure`), with all seeds vmapped in that one program.
  Per process: `process_wall_s`, `compile_s`, `train_s`, the steady env-steps/s from
  summary.json (`env_steps_per_s`: the chunks after the compile, with their evaluations
  and checkpoints, over all seeds) and per seed (that over the seed count), the whole
  process's env-steps/s (seeds × total_steps / process_wall_s) and per seed, and each
  seed's final return (metrics.csv's last evaluation, 5 episodes). The report keeps the
  command line and the config it builds (`our_configs`).

The return test (`spread_test`), of each of our rows against sbx: with n seeds each, means
m and sample standard deviations s (n − 1 in the denominator), ours is "within the seeds'
spread" of sbx when |m_ours − m_sbx| ≤ 2 · sqrt(s_ours²/n_ours + s_sbx²/n_sbx), twice the
standard error of the difference of the means (Welch's; `z` is the difference over that
error). It needs two seeds a side; it is None with fewer. With 3 seeds a side it is a coarse
check that the two learn alike, not a test of equality.

The speed comparison (`speed`): per seed, our steady rate per seed over sbx's mean steady
rate per process; over all seeds, the time to train all n seeds, sbx's n processes in turn
(the sum of their process_wall_s) over our one process (`all_seeds_process_wall`), and our
steady rate over all seeds over sbx's mean steady rate (`all_seeds_steady`; sbx trains one
seed at a time). > 1 means ours is faster. `load_avg_1min` of each row is the host's load
before it started: on a shared box other work slows every row it overlaps.

What is not matched: the random streams (seeds, minibatches, the evaluation episodes'
initial states); gymnasium's NumPy Pendulum-v1 against our JAX `pendulum` (the same
dynamics, 200-step episodes, truncation bootstrapped on both sides); sbx's actor and α
steps reuse the critic step's minibatch, ours samples a fresh one for them; sbx's actor
has separate mean and log σ heads (300 → 1 each), ours one 300 → 2 layer (the same
function class; LeCun-normal kernels and zero biases on both sides); sbx makes the critics'
Polyak step before the actor's, ours after it (the same values: the actor's step does not
change the critics); ours evaluates 5 episodes after every `--eval-every` steps inside its
timed training (the last is the final return), sbx once, after its timing; ours trains the
n seeds as one vmapped program, split over the host's XLA devices and padded to a multiple
of them (`devices`, `padded_runs`: 3 seeds are 4 runs on 2 devices), sbx one seed on
JAX's default CPU client.

    python -m benchmarks.peers_sac [--seeds 3] [--variants sac[,ssac_c_lin]]
        [--total-steps 21000] [--eval-every 5000] [--out benchmarks/results/peers_sac/NAME.json]

`total_steps − 1 000` must be a multiple of `--eval-every`. With `--out` the report is
rewritten after every row, so an interrupted run keeps what it measured (`"complete": false`
until the last row).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import sys
from collections.abc import Sequence
from typing import Any

from std3_jax.errors import ConfigError
from std3_jax.provenance import machine_info
from std3_jax.variants import VARIANTS

if __package__:
    from benchmarks import _common, peers, single_run
else:  # `python benchmarks/peers_sac.py`: this folder is sys.path[0]
    import _common
    import peers
    import single_run

SBX = "sbx sac"  # the sbx rows' name
# Our side of the setup beyond single_run's (pendulum, 1 000 warm-up steps, no normalisation).
OUR_SETS = (
    "batch_size=100",
    "buffer_size=200000",
    "actor_hidden=400,300",
    "critic_hidden=400,300",
    "actor_lr=0.001",
    "critic_lr=0.001",
    "gamma=0.98",
    "tau=0.005",
    "policy_delay=1",
    "init_entropy_coef=1.0",
)
SPREAD_FACTOR = 2.0  # the test's multiple of the standard error of the difference


def our_row(variant: str) -> str:
    """The name of our row for `variant`."""
    return f"std3-jax {variant}"


def our_command(variant: str, seeds: int, total_steps: int, eval_every: int) -> list[str]:
    """The CLI arguments our row runs (`single_run.cli_args`, OUT for its temporary run
    directory)."""
    return single_run.cli_args(variant, seeds, total_steps, eval_every, "OUT", OUR_SETS)


def sbx_command(total_steps: int) -> str:
    """The command line of an sbx row (`peers.peer`), from the repository's root."""
    python = os.path.relpath(peers.PEERS_PYTHON, _common.REPO)
    worker = os.path.relpath(peers.PEER_WORKER, _common.REPO)
    return f"{python} {worker} sbx_sac --seeds 1 --seed S --total-steps {total_steps}"


def our_config(variant: str, seeds: int, total_steps: int, eval_every: int) -> dict[str, Any]:
    """The config our CLI builds for `our_command` (a ConfigError if it is invalid)."""
    args = our_command(variant, seeds, total_steps, eval_every)
    assignments = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    config = _common.build_config(
        "pendulum",
        assignments,
        total_steps=total_steps,
        changes={"eval_every": eval_every},
        variants=variant,
    )
    return dataclasses.asdict(config)


def load_avg() -> float | None:
    """The host's 1-minute load average (None where the OS has none)."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def sbx_row(seed: int, total_steps: int) -> dict[str, Any]:
    """One sbx SAC seed in a fresh process of the peers' venv (`peers.peer`)."""
    row = peers.peer("sbx_sac", 1, total_steps, seed=seed)
    return {
        **row,
        "peer": SBX,
        "process_env_steps_per_s": round(total_steps / row["process_wall_s"], 1),
    }


def ours(variant: str, seeds: int, total_steps: int, eval_every: int) -> dict[str, Any]:
    """Our CLI, one fresh process of `seeds` vmapped runs of `variant`."""
    row = single_run.measure("default", variant, seeds, total_steps, eval_every, OUR_SETS)
    steady = row["env_steps_per_s"]
    wall = row["process_wall_s"]
    return {
        "peer": our_row(variant),
        "variant": variant,
        "seeds": seeds,
        "process_wall_s": wall,
        "compile_s": row["compile_s"],
        "train_s": row["train_s"],
        "steady_env_steps_per_s": steady,
        "steady_env_steps_per_s_per_seed": round(steady / seeds, 1),
        "process_env_steps_per_s": round(seeds * total_steps / wall, 1),
        "process_env_steps_per_s_per_seed": round(total_steps / wall, 1),
        "devices": row.get("devices"),
        "padded_runs": row.get("padded_runs"),
        "final_return": row["final_return"],
    }


def describe(returns: Sequence[float]) -> dict[str, Any]:
    """Mean and sample standard deviation (n − 1; None below two values) of `returns`."""
    return {
        "final_return": list(returns),
        "mean": round(statistics.mean(returns), 2),
        "std": round(statistics.stdev(returns), 2) if len(returns) > 1 else None,
    }


def spread_test(
    ours_returns: Sequence[float], theirs: Sequence[float], factor: float = SPREAD_FACTOR
) -> dict[str, Any] | None:
    """Whether the mean of `ours_returns` lies within the seeds' spread of `theirs`:
    |m_o − m_t| ≤ factor · sqrt(s_o²/n_o + s_t²/n_t), with sample standard deviations s.
    None unless each side has two values or more."""
    if len(ours_returns) < 2 or len(theirs) < 2:
        return None
    diff = statistics.mean(ours_returns) - statistics.mean(theirs)
    se = math.sqrt(
        statistics.variance(ours_returns) / len(ours_returns)
        + statistics.variance(theirs) / len(theirs)
    )
    return {
        "test": f"|mean_ours - mean_sbx| <= {factor:g} * sqrt(s_ours^2/n_ours + s_sbx^2/n_sbx)",
        "mean_diff": round(diff, 2),
        "se_diff": round(se, 2),
        "threshold": round(factor * se, 2),
        "z": round(diff / se, 2) if se > 0 else None,
        "within": abs(diff) <= factor * se,
    }


def sbx_summary(rows: Sequence[dict[str, Any]], total_steps: int) -> dict[str, Any]:
    """sbx's seeds together: their returns, and the rates and wall times per process."""
    steady = [r["steady_env_steps_per_s"] for r in rows]
    walls = [r["process_wall_s"] for r in rows]
    return {
        **describe([r["final_return"][0] for r in rows]),
        "seeds": [r["seed"] for r in rows],
        "steady_env_steps_per_s_per_process": steady,
        "steady_env_steps_per_s_mean": round(statistics.mean(steady), 1),
        "wall_s_per_process": [r["wall_s"] for r in rows],
        "process_wall_s_per_process": walls,
        "process_wall_s_all_seeds": round(sum(walls), 1),
        "process_env_steps_per_s_all_seeds": round(len(rows) * total_steps / sum(walls), 1),
    }


def compare(ours_row: dict[str, Any], sbx: dict[str, Any], sbx_returns: Sequence[float]) -> dict:
    """One of our rows against sbx's seeds: its returns, the spread test and the speed
    ratios (> 1: ours is faster)."""
    steady = sbx["steady_env_steps_per_s_mean"]
    return {
        **describe(ours_row["final_return"]),
        "spread_test": spread_test(ours_row["final_return"], sbx_returns),
        "speed": {
            "per_seed_steady": round(ours_row["steady_env_steps_per_s_per_seed"] / steady, 2),
            "all_seeds_steady": round(ours_row["steady_env_steps_per_s"] / steady, 2),
            "all_seeds_process_wall": round(
                sbx["process_wall_s_all_seeds"] / ours_row["process_wall_s"], 2
            ),
        },
    }


def summarize(rows: Sequence[dict[str, Any]], total_steps: int) -> dict[str, Any]:
    """The report's `summary`: sbx's seeds, then each of our rows against them."""
    sbx_rows = [r for r in rows if r["peer"] == SBX]
    sbx = sbx_summary(sbx_rows, total_steps)
    returns = sbx["final_return"]
    return {
        "sbx": sbx,
        **{r["peer"]: compare(r, sbx, returns) for r in rows if r["peer"] != SBX},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds a side (sbx: in turn)")
    parser.add_argument("--variants", default="sac", help="our rows, e.g. sac,ssac_c_lin")
    parser.add_argument("--total-steps", type=int, default=21_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    variants = _common.choose_names(parser, args.variants, list(VARIANTS), "--variants")
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    steps, every = args.total_steps, args.eval_every
    try:  # before anything trains: a setup our CLI would refuse fails here
        configs = {v: our_config(v, args.seeds, steps, every) for v in variants}
    except ConfigError as err:
        parser.error(str(err))
    peers.ensure_peers_venv()
    report: dict[str, Any] = {
        "benchmark": "peers_sac",
        "total_steps": steps,
        "eval_every": every,
        "seeds": args.seeds,
        "machine": machine_info(),
        "xla_cpu_flags": _common.our_xla_cpu_flags(),
        "commands": {
            SBX: sbx_command(steps),
            **{
                our_row(v): " ".join(
                    ["python", "-m", "std3_jax.train", *our_command(v, args.seeds, steps, every)]
                )
                for v in variants
            },
        },
        "our_configs": configs,
        "rows": [],
        "summary": None,
        "complete": False,
    }

    def add(row: dict[str, Any]) -> None:
        """Keep a measured row: printed, and in --out at once (an interrupt keeps it)."""
        print(json.dumps(row), file=sys.stderr, flush=True)
        report["rows"].append(row)
        if args.out:
            _common.write_json(report, args.out)

    for seed in range(args.seeds):
        load = load_avg()
        add({**sbx_row(seed, steps), "load_avg_1min": load})
    for variant in variants:
        load = load_avg()
        add({**ours(variant, args.seeds, steps, every), "load_avg_1min": load})
    report["summary"] = summarize(report["rows"], steps)
    report["complete"] = True
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
