"""Command line: `python -m std3_jax.train [--env ENV] [--variant V,...] [--seeds N] ...`.

With no arguments it trains the embedded default (pendulum, td3 and std3_c_lin, 3 seeds
each, the `quick` preset) in one vmapped program and prints a paper-style table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

DEFAULT_VARIANTS = "td3,std3_c_lin"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m std3_jax.train",
        description="Train TD3 / smoothed TD3 variants × seeds in one compiled program.",
    )
    parser.add_argument("--env", default="pendulum", help="environment name (see envs.make)")
    parser.add_argument(
        "--backend",
        default=None,
        help="physics backend of a Brax env: generalized, positional, spring or mjx "
        "(default: the env's measured default)",
    )
    parser.add_argument(
        "--variant", default=DEFAULT_VARIANTS, help="comma-separated variants, e.g. td3,std3_c_lin"
    )
    parser.add_argument("--seeds", type=int, default=3, help="seeds per variant")
    parser.add_argument(
        "--total-steps", type=int, default=None, help="env steps per run, warm-up included"
    )
    parser.add_argument("--eval-every", type=int, default=None, help="env steps between evals")
    parser.add_argument("--preset", default="quick", choices=("paper", "quick"))
    parser.add_argument("--out", default=None, help="output directory (default runs/ENV)")
    parser.add_argument(
        "--resume", default=None, metavar="DIR", help="continue the interrupted run in DIR"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any TrainConfig field (repeatable)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def resolve(args: argparse.Namespace):
    """Parse and validate everything before compiling; returns (config, variants, seeds, out)."""
    from std3_jax import presets
    from std3_jax.config import TrainConfig, parse_assignment
    from std3_jax.experiment import make_run_set

    if args.resume:
        with open(os.path.join(args.resume, "config.json")) as f:
            meta = json.load(f)
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["config"].items()}
        config = TrainConfig(**values)
        return config, ",".join(meta["variants"]), len(meta["seeds"]), args.resume
    config = presets.preset(args.env, args.preset)
    changes = {}
    if args.total_steps is not None:
        if args.total_steps <= 0:
            raise ValueError(f"--total-steps must be a positive integer, got {args.total_steps}")
        changes["total_steps"] = args.total_steps
    if args.eval_every is not None:
        changes["eval_every"] = args.eval_every
    if args.backend is not None:
        changes["backend"] = args.backend
    for assignment in args.set:  # applied together, then validated once
        key, value = parse_assignment(config, assignment)
        changes[key] = value
    if changes:
        config = config.replace(**changes)
    run_set = make_run_set(args.variant, args.seeds)
    out = args.out or os.path.join("runs", args.env)
    return config, ",".join(v.name for v in run_set.variants), args.seeds, out


def use_all_cores() -> None:
    """On a CPU-only machine, expose one XLA host device per core (before JAX starts).

    One XLA:CPU program runs its elementwise fusions on one thread; sharding the run axis
    over one device per core is how a single process uses every core.
    """
    import jax

    if (
        os.environ.get("JAX_PLATFORMS", "cpu") in ("", "cpu")
        and "JAX_NUM_CPU_DEVICES" not in os.environ
    ):
        jax.config.update("jax_num_cpu_devices", max(1, os.cpu_count() or 1))


def enable_compilation_cache() -> None:
    """Persist compiled programs under the user cache dir, so a second run starts fast."""
    import jax

    cache = os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "std3_jax", "jax"
    )
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config, variants, seeds, out = resolve(args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    use_all_cores()
    enable_compilation_cache()
    from std3_jax import experiment, summary

    on = config.env if config.backend is None else f"{config.env} ({config.backend})"
    print(f"training {variants} × {seeds} seeds on {on} for {config.total_steps} steps → {out}")
    try:
        result = experiment.run(
            config, variants, seeds, out, resume=bool(args.resume), progress=not args.no_progress
        )
    except KeyboardInterrupt:
        return 130
    except experiment.NonFiniteLossError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(summary.format_table(result, config.env))
    print(f"wall time {result['wall_time_s']:.0f} s; results in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
