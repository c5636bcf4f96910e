"""The paper's highway experiments with our code: Fig. 2 (overtaking) and Fig. 6 (driving).

    nohup python -m benchmarks.paper_highway --scale cpu --commit > hw.log 2>&1 &
    python -m benchmarks.paper_highway --scale cpu --resume --commit   # after an interruption
    python -m benchmarks.paper_highway --scale cpu --figures-only      # from committed results
    python -m benchmarks.paper_highway --scale cpu --pieces driving_td3  # one piece only

Pieces, each one compiled program (`experiment.run`) in `--work/SCALE/PIECE`, resumable,
their raw `metrics.csv`, `config.json`, `summary.json` and `timing.json` copied to
`--results/SCALE/highway/PIECE/` as each finishes:

- `overtaking` (Fig. 2, sec. 3 and 5.1): td3 and std3_s_lin on `highway_overtaking_safe`
  (the overtaking scenario with App. A's safety check; without it TD3 learns to crash).
  Afterwards every seed's final policy drives `--episodes` deterministic episodes (fresh
  process state, `load_policy`): collisions and s̃ per episode, measured on the executed
  action. `fig2.png` is the lateral and speed reference of one episode, TD3 against
  STD3_S,lin (seed 0, the same start).
- Fig. 6 (sec. 5.3) on `highway_driving`, three programs: `driving_td3` (td3);
  `driving_penalty` (td3_reward_penalty swept over w_S); `driving_lin` (std3_s_lin and
  std3_c_lin swept over λ_M). `fig6.png`: violins of the performance (reward per step
  without r_S) and of s̃ over the pooled best B = 20 evaluations per seed in the last half
  of training (the highway protocol), TD3 against the reward penalty and STD3_S,lin (top)
  and STD3_S,lin against STD3_C,lin (bottom).

The numbers behind both figures go to `--results/highway[_SCALE].json`. The paper gives no
w_S or λ_M values; ours are `W_S` and `LAMBDA_M` below.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import std3_jax_envs as envs
from std3_jax import plots, roughness, summary
from std3_jax import sweep as sweep_lib
from std3_jax.config import TrainConfig
from std3_jax.errors import ConfigError
from std3_jax.policy import load_policy
from std3_jax.rundir import RunDir, write_atomic

if __package__:
    from benchmarks import _common, _pieces
else:  # `python benchmarks/paper_highway.py`: this folder is sys.path[0]
    import _common
    import _pieces

W_S = (0.5, 1.0, 2.0, 4.0)  # the reward penalty's weight; Σ of the other driving weights is 4
LAMBDA_M = (0.1, 0.4, 1.0)  # λ_M of the lin schedule (the paper's default is 0.4)


@dataclasses.dataclass(frozen=True)
class Piece:
    """One compiled program of the highway experiments."""

    name: str
    figure: str  # "fig2" or "fig6"
    env: str
    variants: tuple[str, ...]
    sweep: tuple[tuple[str, tuple[float, ...]], ...] = ()


PIECES = (
    Piece("overtaking", "fig2", "highway_overtaking_safe", ("td3", "std3_s_lin")),
    Piece("driving_td3", "fig6", "highway_driving", ("td3",)),
    Piece(
        "driving_penalty",
        "fig6",
        "highway_driving",
        ("td3_reward_penalty",),
        (("reward_penalty_weight", W_S),),
    ),
    Piece(
        "driving_lin",
        "fig6",
        "highway_driving",
        ("std3_s_lin", "std3_c_lin"),
        (("lin_max_weight", LAMBDA_M),),
    ),
)


@dataclasses.dataclass(frozen=True)
class Scale:
    """A budget for every piece: a preset and seeds."""

    preset: str
    seeds: int


SCALES = {
    # The paper (sec. 5.1, 5.3): 300 episodes, one evaluation episode after each, 5 seeds.
    "paper": Scale("paper", 5),
    # The quick preset's highway budgets, 3 seeds: 60 overtaking episodes (smoothing from
    # episode 40) and 20 driving episodes (from episode 7), measured in results/RESULTS.md.
    "cpu": Scale("quick", 3),
}


def piece_config(piece: Piece, args: argparse.Namespace) -> TrainConfig:
    """The piece's checked config (every swept value is checked by `experiment.prepare`)."""
    scale = SCALES[args.scale]
    changes: dict[str, Any] = {}
    if any(v == "td3_reward_penalty" for v in piece.variants):
        changes["reward_penalty_weight"] = max(W_S)  # the variant needs w_S > 0; swept anyway
    return _common.build_config(
        piece.env,
        args.set,
        preset=scale.preset,
        total_steps=args.total_steps,
        changes=changes,
        variants=",".join(piece.variants),
    )


# ----- Fig. 2: driving the trained overtaking policies ---------------------------------------
def drive(env_name: str, episode_length: int | None, policy: Any, keys: jax.Array) -> dict:
    """Deterministic episodes of `policy` from `keys`: executed actions [E, T, 2], steps
    alive, and whether the episode ended in a collision or off the road."""
    env = envs.make(env_name, episode_length=episode_length)
    length = envs.env_info(env).episode_length

    def one(key: jax.Array):
        def step(carry, _):
            state, alive = carry
            nxt = env.step(state, policy(state.obs))
            crashed = (nxt.metrics["collision"] + nxt.metrics["offroad"]) > 0
            out = (nxt.info["executed_action"], alive, alive & crashed)
            return (nxt, alive & (nxt.done == 0)), out

        init = (env.reset(key), jnp.bool_(True))
        _, (actions, alive, crash) = jax.lax.scan(step, init, None, length=length)
        return actions, jnp.sum(alive), jnp.any(crash)

    actions, steps, crashed = jax.jit(jax.vmap(one))(keys)
    return {"actions": np.asarray(actions), "steps": np.asarray(steps), "crashed": crashed}


def smoothness(actions: np.ndarray, steps: int, spec: Any) -> float:
    """s̃ of one episode's executed actions (sec. 5.3), up to its end, with the action
    weighting of the trainer's evaluation."""
    low = jnp.asarray(spec.env["action_low"], jnp.float32)
    high = jnp.asarray(spec.env["action_high"], jnp.float32)
    weights = roughness.env_weights(spec.config.roughness_norm, low, high)
    mask = jnp.asarray((np.arange(actions.shape[0]) < steps).astype(np.float32))
    return float(roughness.smoothness_score(jnp.asarray(actions), weights, mask))


def fig2_numbers(work: str, episodes: int) -> dict[str, Any]:
    """Per variant and seed: collisions and s̃ over `episodes` fresh deterministic episodes of
    the final policy; plus seed 0's first episode's executed actions (the figure)."""
    spec = RunDir(work).read_spec()
    keys = jax.random.split(jax.random.PRNGKey(12345), episodes)  # the same starts for all
    out: dict[str, Any] = {"episodes_per_seed": episodes, "variants": {}, "traces": {}}
    for variant in spec.variant_names:
        per_seed = {}
        for seed in spec.seeds:
            policy = load_policy(work, variant, seed)
            driven = drive(spec.config.env, spec.config.episode_length, policy, keys)
            s_tilde = [smoothness(a, n, spec) for a, n in zip(driven["actions"], driven["steps"])]
            per_seed[str(seed)] = {
                "collisions": int(np.sum(driven["crashed"])),
                "smoothness_mean": float(np.mean(s_tilde)),
            }
            if seed == spec.seeds[0]:
                out["traces"][variant] = driven["actions"][0][: int(driven["steps"][0])]
        all_s = [p["smoothness_mean"] for p in per_seed.values()]
        out["variants"][variant] = {
            "collisions": sum(p["collisions"] for p in per_seed.values()),
            "episodes": episodes * len(spec.seeds),
            "smoothness_mean": float(np.mean(all_s)),
            "smoothness_std_over_seeds": float(np.std(all_s)),
            "per_seed": per_seed,
        }
    return out


# ----- Fig. 6: pooled evaluations per run group ----------------------------------------------
def pooled_groups(result_dir: str) -> dict[str, dict[str, np.ndarray]]:
    """label → {"performance", "smoothness"}: the best-B evaluations per seed (the highway
    protocol, ranked by reward per step) pooled over seeds, from a piece's metrics.csv."""
    run_dir = RunDir(result_dir)
    spec = run_dir.read_spec()
    best, last = summary.default_protocol(spec.config.env)
    by_run = summary.rows_by_run(run_dir.read_metrics(), sweep_lib.keys(spec.sweep))
    groups: dict[str, dict[str, np.ndarray]] = {}
    for label in spec.labels:
        per_seed_rows = {seed: by_run.get((label, seed), []) for seed in spec.seeds}
        pooled, _ = summary.pool_best(per_seed_rows, spec.config.total_steps, best, last)
        groups[label] = {
            "performance": pooled["reward_per_step"],
            "smoothness": pooled["smoothness"],
        }
    return groups


_TICK_NAMES = {
    "td3": "TD3",
    "td3_reward_penalty": "penalty",
    "std3_s_lin": "S,lin",
    "std3_c_lin": "C,lin",
}
_TICK_SYMBOLS = {"reward_penalty_weight": "w_S", "lin_max_weight": "λ_M"}


def tick_label(label: str) -> str:
    """A run group's short name on Fig. 6's axis: `penalty w_S=0.5` for
    `td3_reward_penalty[reward_penalty_weight=0.5]`."""
    variant, _, point = label.partition("[")
    name = _TICK_NAMES.get(variant, variant)
    for key, value in (kv.split("=") for kv in point.rstrip("]").split(",") if kv):
        name += f" {_TICK_SYMBOLS.get(key, key)}={value}"
    return name


def write_figures(results: str, scale: str) -> list[str]:
    """fig2, fig6 and highway.json from whatever pieces have results (the committed raw
    data, plus the driven episodes of a local overtaking run for Fig. 2)."""
    suffix = "" if scale == "paper" else f"_{scale}"
    base = os.path.join(results, scale, "highway")
    numbers: dict[str, Any] = {"scale": scale}
    written: list[str] = []
    fig2_path = os.path.join(base, "overtaking", "fig2_numbers.json")
    if os.path.exists(fig2_path):
        with open(fig2_path) as f:
            fig2 = json.load(f)
        numbers["fig2"] = fig2
        env = envs.make(PIECES[0].env).unwrapped
        from std3_jax_envs.highway.render import plot_references

        traces = fig2["traces"]
        path = os.path.join(results, f"fig2{suffix}.png")
        plot_references([np.asarray(traces[v]) for v in traces], env, path, labels=list(traces))
        written.append(path)
    groups: dict[str, dict[str, np.ndarray]] = {}
    for piece in PIECES:
        if piece.figure == "fig6" and os.path.exists(os.path.join(base, piece.name, "metrics.csv")):
            groups.update(pooled_groups(os.path.join(base, piece.name)))
    if groups:
        numbers["fig6"] = {
            label: {
                f"{k}_{stat}": float(getattr(np, stat)(v))
                for k, v in values.items()
                for stat in ("mean", "std", "min", "max")
            }
            | {"num_points": int(values["performance"].size)}
            for label, values in groups.items()
        }
        top = {k: v for k, v in groups.items() if not k.startswith("std3_c_lin")}
        bottom = {k: v for k, v in groups.items() if k.startswith(("td3[", "std3_"))}
        bottom = {"td3": groups["td3"], **bottom} if "td3" in groups else bottom
        panels = [
            ("TD3, the reward penalty (w_S) and STD3_S,lin (λ_M)", top),
            ("TD3, STD3_S,lin and STD3_C,lin (λ_M)", bottom),
        ]
        path = os.path.join(results, f"fig6{suffix}.png")
        plots.write_violins(
            path,
            [
                (title, {tick_label(k): v for k, v in panel.items()})
                for title, panel in panels
                if panel
            ],
            [("performance", "performance (reward per step without r_S)"), ("smoothness", "s̃")],
            f"highway_driving, --scale {scale}: best 20 evaluations per seed in the last half",
        )
        written.append(path)
    path = os.path.join(results, f"highway{suffix}.json")
    write_atomic(path, json.dumps(numbers, indent=2, default=_jsonable) + "\n")
    written.append(path)
    return written


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return np.round(value, 5).tolist()
    raise TypeError(type(value).__name__)


# ----- the command -------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    parser.add_argument(
        "--figures", default="fig2,fig6", help="which figures' pieces to train (default both)"
    )
    parser.add_argument(
        "--seeds", type=int, default=None, help="seeds per variant (default: scale)"
    )
    parser.add_argument(
        "--pieces",
        default=None,
        help="comma-separated pieces to train, within --figures (default: all of them)",
    )
    parser.add_argument("--total-steps", type=int, default=None, help="override every budget")
    parser.add_argument("--episodes", type=int, default=10, help="Fig. 2 episodes per seed")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--work", default="runs/highway", help="where the run directories go")
    parser.add_argument("--results", default="results", help="where raw results and figures go")
    parser.add_argument("--resume", action="store_true", help="continue unfinished pieces")
    parser.add_argument("--overwrite", action="store_true", help="retrain finished pieces")
    parser.add_argument("--commit", action="store_true", help="git-commit each finished piece")
    parser.add_argument("--figures-only", action="store_true", help="only redraw the figures")
    args = parser.parse_args(argv)
    figures = _common.choose_names(parser, args.figures, ("fig2", "fig6"), "--figures")
    if args.seeds is not None and args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    pieces = [p for p in PIECES if p.figure in figures]
    if args.pieces is not None:
        valid = [p.name for p in pieces]
        flag = f"--pieces (of --figures {args.figures})"
        names = _common.choose_names(parser, args.pieces, valid, flag)
        pieces = [p for p in pieces if p.name in names]
    args.pieces = pieces
    return args


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    command = _pieces.command_line("benchmarks.paper_highway", argv)
    if args.figures_only:
        for path in write_figures(args.results, args.scale):
            print(f"wrote {path}")
        return
    _common.setup_process()
    seeds = args.seeds or SCALES[args.scale].seeds
    jobs = []
    for piece in args.pieces:  # every config is checked before anything trains
        try:
            config = piece_config(piece, args)
        except ConfigError as err:
            sys.exit(f"error: {piece.name}: {err}")
        work = os.path.join(args.work, args.scale, piece.name)
        dest = os.path.join(args.results, args.scale, "highway", piece.name)
        jobs.append((piece, config, work, dest))
    for piece, config, work, dest in jobs:
        print(f"== {piece.name}: {','.join(piece.variants)} × {seeds} seeds", flush=True)
        wall_s = _pieces.run_piece(
            config,
            piece.variants,
            seeds,
            work,
            dest,
            command,
            resume=args.resume,
            overwrite=args.overwrite,
            sweep=dict(piece.sweep) or None,
        )
        if piece.figure == "fig2":
            numbers = fig2_numbers(work, args.episodes)
            write_atomic(
                os.path.join(dest, "fig2_numbers.json"),
                json.dumps(numbers, indent=2, default=_jsonable) + "\n",
            )
        written = write_figures(args.results, args.scale)
        print(f"{piece.name}: {wall_s / 60:.1f} min; wrote {dest}, {', '.join(written)}")
        if args.commit:
            _pieces.git_commit(
                [dest, *written],
                f"results: highway --scale {args.scale}, {piece.name} "
                f"({','.join(piece.variants)} × {seeds} seeds, {config.total_steps} steps, "
                f"{wall_s / 60:.1f} min)",
            )


if __name__ == "__main__":
    main()
