"""Command line: `python -m std3_jax.train [--env ENV] [--variant V,...] [--seeds N] ...`.

With no arguments it trains the embedded default (pendulum, td3 and std3_c_lin, 3 seeds
each, the `quick` preset) in one vmapped program and prints a paper-style table.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Literal

DEFAULT_ENV = "pendulum"
DEFAULT_VARIANTS = "td3,std3_c_lin"
DEFAULT_SEEDS = 3
DEFAULT_PRESET = "quick"

EPILOG = """\
exit status: 0 done; 2 invalid command line or config; 3 run directory problem (not empty,
not writable, not a run, checkpoint of another config, another process training it); 4 out
of memory, disk full, or devices failed to start; 5 a loss became NaN/inf; 130 interrupted
(Ctrl-C or SIGTERM; the message says what was saved). A traceback is a bug.

--resume DIR continues DIR with the config it was started with; add --total-steps N (larger
than the run's) to extend a finished or interrupted run.
"""


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), like every other error of the CLIs."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {message} (see --help)\n")


def _choices_epilog() -> str:
    """The envs and variants the CLI accepts, for --help."""
    import textwrap

    from std3_jax.variants import VARIANTS
    from std3_jax_envs import registered_names

    def wrap(text: str) -> str:
        return textwrap.fill(text, 92, initial_indent="  ", subsequent_indent="    ")

    envs_line = wrap(", ".join(registered_names()))
    variant_lines = "\n".join(
        f"  {v.name:20s} {v.algorithm.upper()}, R_smooth {v.regularizer}, λ_s schedule "
        f"{v.schedule}" + (", reward penalty w_S" if v.reward_penalty else "")
        for v in VARIANTS.values()
    )
    return f"environments (--env):\n{envs_line}\n\nvariants (--variant):\n{variant_lines}\n\n"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="python -m std3_jax.train",
        description="Train TD3 or SAC and their smoothed variants × seeds in one compiled program.",
        epilog=_choices_epilog() + EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--env", default=None, help=f"environment name (default {DEFAULT_ENV})")
    parser.add_argument(
        "--backend",
        default=None,
        help="physics backend of a Brax env: generalized, positional, spring or mjx "
        "(default: the env's measured default)",
    )
    parser.add_argument(
        "--variant",
        default=None,
        help=f"comma-separated variants (default {DEFAULT_VARIANTS})",
    )
    parser.add_argument(
        "--seeds", default=None, help=f"seeds per variant (default {DEFAULT_SEEDS})"
    )
    parser.add_argument(
        "--first-seed",
        default=None,
        metavar="S",
        help="the first seed (default 0): --seeds 3 --first-seed 3 trains seeds 3, 4, 5, to add "
        "seeds to an experiment",
    )
    parser.add_argument(
        "--total-steps",
        default=None,
        help="env steps per run, warm-up included (default: the preset's; quick pendulum 25000)",
    )
    parser.add_argument(
        "--eval-every",
        default=None,
        help="env steps between evaluations (default: the preset's; quick pendulum 500)",
    )
    parser.add_argument(
        "--preset",
        default=None,
        choices=("paper", "quick"),
        help="the env's budget and hyperparameters: paper (the paper's Tables 1, 3, 4) or "
        "quick (a measured CPU budget; the default)",
    )
    parser.add_argument("--out", default=None, help="run directory (default runs/ENV)")
    parser.add_argument("--overwrite", action="store_true", help="replace the run already in --out")
    parser.add_argument(
        "--resume", default=None, metavar="DIR", help="continue (or extend) the run in DIR"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any TrainConfig field (repeatable), e.g. --set fix_weight=0.5 --set "
        "actor_hidden=64,64; a wrong key lists the valid ones",
    )
    parser.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="train every variant × seed at each value of a traced hyperparameter, in the "
        "same program (repeatable: every combination); e.g. --sweep lin_max_weight=0.2,0.4",
    )
    parser.add_argument(
        "--summary-best",
        default=None,
        metavar="B",
        help="evaluations per seed in the summary (default 5; highway 20)",
    )
    parser.add_argument(
        "--summary-last",
        default=None,
        metavar="FRACTION",
        help="last fraction T_B/T_M of training they are taken from (default 0.2; highway 0.5)",
    )
    parser.add_argument(
        "--exact",
        action="store_true",
        help="pad the run axis to >= 2 runs per device so that every run equals itself in any "
        "larger set bit for bit (a run alone then costs 2 runs per device)",
    )
    parser.add_argument(
        "--keep-checkpoints",
        default=None,
        metavar="N",
        help="keep the newest N chunk checkpoints, each the whole training state with its "
        "replay buffers (default 2: one to fall back on if the newest is damaged)",
    )
    parser.add_argument(
        "--drop-checkpoints-when-done",
        action="store_true",
        help="delete the checkpoints once the policy and summary are written: the run stays "
        "readable, but extending it (--resume --total-steps) trains it from the start",
    )
    parser.add_argument(
        "--distributed",
        action="store_true",
        help="this process is one of a jax.distributed job (run the same command in every "
        "process, e.g. one per host under srun): the run axis is sharded over every "
        "process's devices and process 0 writes the run directory; without --coordinator, "
        "the cluster's environment (SLURM, Open MPI, ...) says where process 0 is",
    )
    parser.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        help="with --distributed: process 0's address (then also --num-processes, --process-id)",
    )
    parser.add_argument("--num-processes", metavar="N", help="with --coordinator")
    parser.add_argument("--process-id", metavar="I", help="with --coordinator: 0 … N−1")
    parser.add_argument(
        "--distributed-timeout",
        metavar="SECONDS",
        help="how long a process waits for the others to join (default 120)",
    )
    parser.add_argument(
        "--tensorboard",
        action="store_true",
        help="also write TensorBoard scalars to DIR/tensorboard, one run per variant and seed "
        "(tensorboard --logdir DIR/tensorboard)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _int_flag(flag: str, raw: str | None, minimum: Literal[0, 1] = 1) -> int | None:
    from std3_jax.config import parse_int
    from std3_jax.errors import ConfigError

    if raw is None:
        return None
    try:
        value = parse_int(raw)
    except (ValueError, OverflowError):
        raise ConfigError(f"{flag} expects an integer, got {raw!r}") from None
    if value < minimum:
        kind = "positive" if minimum == 1 else "non-negative"
        raise ConfigError(f"{flag} must be a {kind} integer, got {raw}")
    return value


def _fraction_flag(flag: str, raw: str | None) -> float | None:
    """The flag's number; its range is checked by `summary.validate_protocol`."""
    from std3_jax.errors import ConfigError

    if raw is None:
        return None
    try:
        return float(raw)
    except ValueError:
        raise ConfigError(f"{flag} expects a number in (0, 1], got {raw!r}") from None


def resolve(args: argparse.Namespace):
    """Parse and validate a new run's flags; returns (config, variants, seeds, first seed,
    out)."""
    from std3_jax import presets
    from std3_jax.config import parse_overrides
    from std3_jax.errors import ConfigError
    from std3_jax.experiment import MAX_RUNS
    from std3_jax.variants import parse_variants, with_default_switches

    env = args.env if args.env is not None else DEFAULT_ENV
    config = presets.preset(env, args.preset or DEFAULT_PRESET)
    changes = {}
    total_steps = _int_flag("--total-steps", args.total_steps)
    if total_steps is not None:
        changes["total_steps"] = total_steps
    eval_every = _int_flag("--eval-every", args.eval_every)
    if eval_every is not None:
        changes["eval_every"] = eval_every
    if args.backend is not None:
        changes["backend"] = args.backend
    overrides = parse_overrides(args.set)
    for key in overrides:
        if key in changes:
            flag = "--" + key.replace("_", "-")
            raise ConfigError(f"{flag} and --set {key}=… both set {key}; give one of them")
    swept = {spec.split("=", 1)[0].strip().replace("-", "_") for spec in args.sweep or ()}
    for key in overrides:
        if key in swept:
            raise ConfigError(f"--set {key}=… and --sweep {key}=… both set {key}; give one")
    changes.update(overrides)  # applied together, then validated once
    variants = parse_variants(args.variant if args.variant is not None else DEFAULT_VARIANTS)
    config = config.replace(**with_default_switches(changes, variants))
    seeds = _int_flag("--seeds", args.seeds) or DEFAULT_SEEDS
    if seeds > MAX_RUNS:
        raise ConfigError(f"--seeds must be at most {MAX_RUNS}, got {seeds}")
    # its upper bound, first seed + seeds ≤ 2**32, is make_spec's check (the API's too)
    first_seed = _int_flag("--first-seed", args.first_seed, minimum=0) or 0
    # an import path's ':' is not a file-name character everywhere
    out = args.out if args.out is not None else f"runs/{env.replace(':', '.')}"
    if not out.strip():
        raise ConfigError("--out must be a non-empty path")
    return config, variants, seeds, first_seed, out


def _retention(args: argparse.Namespace):
    from std3_jax.rundir import MAX_KEPT_CHECKPOINTS, Retention

    keep = _int_flag("--keep-checkpoints", args.keep_checkpoints)
    if keep is not None and keep > MAX_KEPT_CHECKPOINTS:
        from std3_jax.errors import ConfigError

        raise ConfigError(f"--keep-checkpoints must be at most {MAX_KEPT_CHECKPOINTS}, got {keep}")
    return Retention(keep=keep or Retention.keep, drop_when_done=args.drop_checkpoints_when_done)


def _check_resume_flags(args: argparse.Namespace) -> None:
    from std3_jax.errors import ConfigError

    given = [
        flag
        for flag, value in (
            ("--env", args.env),
            ("--backend", args.backend),
            ("--variant", args.variant),
            ("--seeds", args.seeds),
            ("--first-seed", args.first_seed),
            ("--eval-every", args.eval_every),
            ("--preset", args.preset),
            ("--out", args.out),
            ("--set", args.set or None),
            ("--sweep", args.sweep or None),
            ("--overwrite", args.overwrite or None),
            ("--exact", args.exact or None),
            ("--keep-checkpoints", args.keep_checkpoints),
            ("--drop-checkpoints-when-done", args.drop_checkpoints_when_done or None),
        )
        if value is not None
    ]
    if given:
        raise ConfigError(
            f"--resume continues a run with the config it was started with; {given[0]} "
            "cannot change it (only --total-steps N, to extend the run, and --no-progress "
            "may be given)"
        )


def _exit_before_training(signum: int, frame: object) -> None:  # noqa: ARG001
    import signal

    name = signal.Signals(signum).name
    print(f"\ninterrupted by {name} before training started; nothing was written", file=sys.stderr)
    sys.stderr.flush()
    os._exit(130)


def _signals_raise_keyboard_interrupt() -> None:
    """From here on (in the `__main__` process), signals are Python's KeyboardInterrupt:
    `experiment.run`'s handler takes over while it trains, and restores this one."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        for each in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(each) is _exit_before_training:
                signal.signal(each, signal.default_int_handler)


def main(argv: list[str] | None = None) -> int:
    try:
        try:
            args = build_parser().parse_args(argv)  # imports the env registry (brax, jax)
        except SystemExit as exit_:  # --help, or a one-line argparse error
            return int(exit_.code or 0)
        return _main(args)
    except KeyboardInterrupt:  # before the training loop's own handler is installed
        print("\ninterrupted before training started; nothing was written", file=sys.stderr)
        return 130


def _main(args: argparse.Namespace) -> int:
    from std3_jax import experiment, runtime, summary
    from std3_jax.errors import (
        EXIT_INTERRUPTED,
        ConfigError,
        ResourceError,
        RunDirError,
        Std3Error,
        disk_full_reason,
    )
    from std3_jax.sweep import parse_sweep, points

    def log(message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    try:
        best = _int_flag("--summary-best", args.summary_best)
        last = _fraction_flag("--summary-last", args.summary_last)
        try:
            summary.validate_protocol(best, last)
        except ValueError as err:
            raise ConfigError(str(err)) from None
        runtime.use_all_cores()
        runtime.use_xla_cpu_flags()
        process = _join_processes(args)
        runtime.enable_compilation_cache()

        if args.resume is not None:
            if not args.resume.strip():
                raise ConfigError("--resume must be a non-empty path")
            _check_resume_flags(args)  # --summary-* may change: they only read metrics.csv
            total_steps = _int_flag("--total-steps", args.total_steps)
            prepared = experiment.prepare_resume(args.resume, total_steps)
        else:
            config, variants, seeds, first_seed, out = resolve(args)
            sweep = parse_sweep(args.sweep)
            prepared = experiment.prepare(
                config,
                variants,
                seeds,
                out,
                overwrite=args.overwrite,
                sweep=sweep,
                exact=args.exact,
                retention=_retention(args),
                first_seed=first_seed,
            )
        spec = prepared.spec
        config = spec.config
        on = config.env if config.backend is None else f"{config.env} ({config.backend})"
        verb = "resuming" if prepared.resume else "training"
        swept = ""
        if spec.sweep:  # a variant is trained once per setting it reads, so count the runs
            swept = f" over {len(points(spec.sweep))} sweep points ({len(spec.runs)} runs)"
        print(
            f"{verb} {','.join(spec.variant_names)} × {len(spec.seeds)} "
            f"{'seed' if len(spec.seeds) == 1 else 'seeds'}{swept} on {on} "
            f"for {config.total_steps} steps → {prepared.run_dir.path}",
            flush=True,
        )
        t0 = time.time()
        _signals_raise_keyboard_interrupt()
        result = experiment.run(
            prepared,
            progress=not args.no_progress,
            log=log,
            summary_best=best,
            summary_last_fraction=last,
            tensorboard=(
                os.path.join(prepared.run_dir.path, "tensorboard") if args.tensorboard else None
            ),
            program_cache=runtime.program_cache_dir(),
        )
    except experiment.Interrupted as err:
        print(f"\n{err}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Std3Error as err:
        print(f"error: {err}", file=sys.stderr)
        return err.exit_code
    except OSError as err:  # the disk, not the code: full, read-only, permissions
        print(f"error: {err.strerror or err}: {err.filename or ''}".rstrip(": "), file=sys.stderr)
        return ResourceError.exit_code if disk_full_reason(err) else RunDirError.exit_code
    if "variants" in result:
        print(summary.format_table(result, config.env))
    if process != 0:
        print(f"process {process}: trained its share; process 0 wrote {prepared.run_dir.path}")
        return 0
    print(f"wall time {time.time() - t0:.0f} s; results in {prepared.run_dir.path}")
    return 0


def _join_processes(args: argparse.Namespace) -> int:
    """With --distributed, join the job and return this process's index; else 0."""
    from std3_jax import runtime
    from std3_jax.errors import ConfigError

    flags = (
        ("--coordinator", args.coordinator),
        ("--num-processes", args.num_processes),
        ("--process-id", args.process_id),
    )
    given = [flag for flag, value in flags if value is not None]
    if args.distributed_timeout is not None and not args.distributed:
        raise ConfigError("--distributed-timeout needs --distributed")
    if not args.distributed:
        if given:
            raise ConfigError(f"{given[0]} needs --distributed")
        return 0
    if given and len(given) < 3:
        raise ConfigError("--coordinator, --num-processes and --process-id go together")
    count = index = None
    if given:
        count = _int_flag("--num-processes", args.num_processes)
        try:
            index = int(args.process_id)
        except ValueError:
            raise ConfigError(f"--process-id expects an integer, got {args.process_id!r}") from None
        if not 0 <= index < count:
            raise ConfigError(f"--process-id must be in [0, {count}), got {index}")
    timeout = _int_flag("--distributed-timeout", args.distributed_timeout)
    index, _ = runtime.initialize_processes(
        args.coordinator, count, index, timeout or runtime.DISTRIBUTED_TIMEOUT_S
    )
    return index


if __name__ == "__main__":
    import signal

    # Until training starts nothing is written, so SIGINT and SIGTERM end the process at
    # once (raising inside an import can crash a C extension or be swallowed by it); the
    # training loop's own handler takes over in `experiment.run` (`interrupts.StopFlag`).
    for each in (signal.SIGINT, signal.SIGTERM):
        signal.signal(each, _exit_before_training)
    code = main()
    from std3_jax import runtime

    runtime.exit_process(code)
