"""Host side of training: every (variant, seed) run in one vmapped program, round by round.

`prepare` checks everything (config, devices, memory, the run directory) and changes
nothing; `run` then writes the directory and calls `train_loop`, which only calls the
jitted `train_round` and hands each round's report to its hooks (brax's `progress_fn`
idea): the CSV writer, the checkpointer and the progress bar are such hooks, and so can be
TensorBoard or a notebook plot. A signal only sets a flag the loop reads between rounds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

import jax
import numpy as np

from std3_jax import plots, runtime, summary
from std3_jax import sweep as sweep_lib
from std3_jax.config import TrainConfig
from std3_jax.errors import (
    ConfigError,
    DiskFullError,
    ResourceError,
    RunDirError,
    Std3Error,
    disk_full_reason,
)
from std3_jax.host_loop import (
    Hook,
    RoundReport,
    check_finite_hook,
    checkpoint_hook,
    csv_hook,
    pad_runs,
    progress_hook,
    tensorboard_hook,
    train_loop,
    unpad_runs,
)
from std3_jax.interrupts import StopFlag, overlapped, wait
from std3_jax.metrics_file import MetricsCheck
from std3_jax.programs import ProgramCache
from std3_jax.provenance import library_versions, machine_info
from std3_jax.rundir import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    DEFAULT_RETENTION,
    METRIC_COLUMNS,
    METRICS_FILE,
    CheckpointStore,
    Retention,
    RunDir,
    RunSpec,
    check_eval_stream,
    read_metrics,
)
from std3_jax.runlock import RunLock
from std3_jax.trainer import TrainSetup, TrainState, init, make_setup, train_round
from std3_jax.variants import Variant, make_hyperparams, parse_variants
from std3_jax_envs.registry import factory_path, get_spec

T = TypeVar("T")

__all__ = [
    "METRIC_COLUMNS",
    "Hook",
    "Interrupted",
    "Prepared",
    "RoundReport",
    "StopFlag",
    "make_spec",
    "prepare",
    "prepare_resume",
    "read_metrics",
    "run",
    "train_loop",
]

MAX_RUNS = 65_536
SEED_LIMIT = 2**32  # seeds are 0 … SEED_LIMIT − 1 (`jax.random.PRNGKey` without x64)


# ----- the run spec and its inputs ----------------------------------------------------------
def make_spec(
    config: TrainConfig,
    variants: str | Sequence[str],
    seeds: int,
    setup: TrainSetup | None = None,
    first_seed: int = 0,
    sweep: sweep_lib.SweepLike = None,
    exact: bool = False,
    retention: Retention = DEFAULT_RETENTION,
) -> RunSpec:
    """Check the variants, sweep and seed count against `config` and record the env's
    facts (`exact`: the padded run-axis layout, `runtime.run_layout`; `retention`: which
    checkpoints the run directory keeps)."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_RUNS:
        raise ConfigError(f"seeds must be an integer in [1, {MAX_RUNS}], got {seeds!r}")
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise ConfigError(f"first_seed must be a non-negative integer, got {first_seed!r}")
    if first_seed + seeds > SEED_LIMIT:
        # jax.random.PRNGKey keeps the low 32 bits: seed 2**32 would train seed 0 again
        raise ConfigError(
            f"seeds {first_seed}..{first_seed + seeds - 1} pass {SEED_LIMIT - 1}, the largest "
            "seed a 32-bit PRNG key holds (first_seed + seeds must be at most 2**32)"
        )
    parsed: tuple[Variant, ...] = parse_variants(variants)
    grid = sweep_lib.as_sweep(sweep)
    grid_points = sweep_lib.points(grid)
    if len(parsed) * len(grid_points) * seeds > MAX_RUNS:
        raise ConfigError(
            f"{len(parsed)} variants × {len(grid_points)} sweep points × {seeds} seeds is more "
            f"than {MAX_RUNS} runs"
        )
    for key in sweep_lib.keys(grid):
        if all(variant.ignores(key) for variant in parsed):
            raise ConfigError(
                f"the sweep over {key} changes no run: none of the variants "
                f"{', '.join(v.name for v in parsed)} reads {key}; add a variant that does "
                "or drop the sweep"
            )
    for variant in parsed:
        for point in grid_points:
            # a value out of range, or a variant the static switches cannot train, is an
            # error now, before anything compiles
            variant.apply(config.replace(**point))
    setup = setup or make_setup(config)
    info = setup.info
    env = {
        "name": config.env,
        "backend": info.backend,
        "observation_size": info.observation_size,
        "action_low": np.asarray(info.action_low).tolist(),
        "action_high": np.asarray(info.action_high).tolist(),
        "episode_length": info.episode_length,
    }
    factory = factory_path(config.env)
    if factory is not None:  # a registered user env: how a fresh process finds it
        env["factory"] = factory
    seed_range = tuple(range(first_seed, first_seed + seeds))
    return RunSpec(config, parsed, seed_range, env, grid, exact=exact, retention=retention)


def memory_estimate_bytes(config: TrainConfig, setup: TrainSetup, num_runs: int) -> int:
    """Device memory of the training state: buffer, 4 copies of the parameters (params,
    targets and Adam's two moments), for every run on the padded run axis, twice (a
    round's input and output)."""
    info = setup.info
    per_transition = 2 * info.observation_size + info.action_size + 3
    buffer_bytes = config.buffer_size * per_transition * 4

    def mlp_params(sizes: Sequence[int]) -> int:
        return sum((a + 1) * b for a, b in zip(sizes[:-1], sizes[1:]))

    actor = mlp_params([info.observation_size, *config.actor_hidden, info.action_size])
    critic = 2 * mlp_params([info.observation_size + info.action_size, *config.critic_hidden, 1])
    params_bytes = 4 * (actor + critic) * 4
    return 2 * num_runs * (buffer_bytes + params_bytes)


def check_memory(
    config: TrainConfig, setup: TrainSetup, num_runs: int, devices: Sequence[jax.Device]
) -> None:
    """A ResourceError, naming the fields that size it, when the state cannot fit."""
    need = memory_estimate_bytes(config, setup, num_runs)
    have = runtime.available_memory_bytes(devices)
    if have is not None and need > have:
        raise ResourceError(
            f"{num_runs} runs need about {need / 2**30:.1f} GiB for their buffers and networks "
            f"(buffer_size={config.buffer_size}, actor_hidden={config.actor_hidden}, "
            f"critic_hidden={config.critic_hidden}); this machine has {have / 2**30:.1f} GiB "
            "available"
        )


def initial_inputs(spec: RunSpec) -> tuple[np.ndarray, Any]:
    """Unpadded PRNG keys and stacked hyperparameters of the runs, as host arrays.

    Seed s uses `PRNGKey(s)` in every variant and sweep point, so they all start from the
    same networks and warm-up data, and a swept run equals the same settings run alone.
    """
    keys = np.stack([np.asarray(jax.random.PRNGKey(seed)) for _, seed in spec.runs])
    per_group = {
        name: make_hyperparams(spec.config.replace(**point), variant)
        for name, variant, point in spec.groups
    }
    hparams = jax.tree.map(
        lambda *xs: np.stack([np.asarray(x) for x in xs]),
        *[per_group[name] for name, _ in spec.runs],
    )
    return keys, hparams


class Interrupted(Exception):
    """Training stopped on a signal; the message says what was saved."""


# ----- a whole run --------------------------------------------------------------------------
@dataclasses.dataclass
class Prepared:
    """A checked run, ready to write and train: nothing on disk has changed yet."""

    run_dir: RunDir
    spec: RunSpec
    setup: TrainSetup
    devices: list[jax.Device]
    resume: bool
    overwrite: bool
    # A resume's metrics.csv as checked before anything is written (repairs included).
    metrics: MetricsCheck | None = None

    @property
    def layout(self) -> runtime.RunLayout:
        return runtime.run_layout(
            len(self.spec.runs), self.devices, self.spec.exact, every_device=self.processes > 1
        )

    def memory_share(self) -> tuple[int, list[jax.Device]]:
        """The runs whose state this process must hold, and its devices of the layout: on
        accelerators its own share of the run axis; on CPU every run, because each process
        gathers the whole state to its host memory at a checkpoint (`runtime.to_host`)."""
        layout = self.layout
        mine = [d for d in layout.devices if d.process_index == jax.process_index()]
        if not mine or mine[0].platform == "cpu":
            return layout.num_padded, mine or list(layout.devices)
        return layout.num_padded * len(mine) // len(layout.devices), mine

    @property
    def processes(self) -> int:
        """The processes of the `jax.distributed` job training this run set (1: this one)."""
        return jax.process_count()

    @property
    def num_padded(self) -> int:
        return self.layout.num_padded


def prepare(
    config: TrainConfig,
    variants: str | Sequence[str],
    seeds: int,
    out_dir: str,
    *,
    overwrite: bool = False,
    sweep: sweep_lib.SweepLike = None,
    exact: bool = False,
    first_seed: int = 0,
    retention: Retention = DEFAULT_RETENTION,
) -> Prepared:
    """Every check of a new run, in order; raises a `Std3Error` and writes nothing.

    `exact` pads the run axis to ≥ 2 runs per device so that each run equals itself in any
    larger set bit for bit (`runtime.run_layout`); by default a run set smaller than the
    device count trains unpadded on fewer devices."""
    run_dir = RunDir(out_dir)
    run_dir.check_new(overwrite)
    grid = sweep_lib.as_sweep(sweep)  # a bad sweep is refused before any device starts
    devices = runtime.start_devices()
    setup = make_setup(config)
    spec = make_spec(
        config, variants, seeds, setup, first_seed, sweep=grid, exact=exact, retention=retention
    )
    prepared = Prepared(run_dir, spec, setup, devices, resume=False, overwrite=overwrite)
    check_memory(config, setup, *prepared.memory_share())
    return prepared


def prepare_resume(out_dir: str, total_steps: int | None = None) -> Prepared:
    """Every check of a resume of `out_dir` (optionally extended to `total_steps`)."""
    run_dir = RunDir(out_dir)
    run_dir.check_resumable()
    spec = run_dir.read_spec()
    check_eval_stream(spec, run_dir.path)
    metrics = run_dir.check_metrics(spec)  # before the extended config is written
    if total_steps is not None and total_steps != spec.config.total_steps:
        if total_steps < spec.config.total_steps:
            raise ConfigError(
                f"--total-steps {total_steps} is less than the run's total_steps "
                f"{spec.config.total_steps}; a resume can only extend a run"
            )
        spec = dataclasses.replace(spec, config=spec.config.replace(total_steps=total_steps))
    devices = runtime.start_devices()
    setup = make_setup(spec.config)
    recorded = make_spec(
        spec.config,
        spec.variant_names,
        len(spec.seeds),
        setup,
        spec.seeds[0],
        spec.sweep,
        spec.exact,
    )
    if recorded.seeds != spec.seeds or recorded.env != spec.env:
        raise RunDirError(
            f"{run_dir.file('config.json')} does not match this version's env "
            f"{spec.config.env!r}: recorded {spec.env}, built {recorded.env}"
        )
    prepared = Prepared(
        run_dir, spec, setup, devices, resume=True, overwrite=False, metrics=metrics
    )
    check_memory(spec.config, setup, *prepared.memory_share())
    return prepared


def run(
    prepared: Prepared | TrainConfig | None = None,
    *legacy_args: Any,
    progress: bool = True,
    hooks: Sequence[Hook] = (),
    log: Callable[[str], None] | None = None,
    make_plots: bool = True,
    max_chunks: int | None = None,
    tensorboard: str | None = None,
    summary_best: int | None = None,
    summary_last_fraction: float | None = None,
    program_cache: str | None = None,
    **legacy: Any,
) -> dict[str, Any]:
    """Train a prepared run: all its runs (variants × sweep points × seeds) in one compiled
    program, writing its run directory.

    What is trained is `prepared`, from `prepare(config, variants, seeds, out_dir, …)` (a new
    run) or `prepare_resume(out_dir, total_steps)` (continue or extend one); the other
    arguments say only how it is watched:

    Args:
      prepared: the checked run (nothing is written before this call).
      progress: show a progress bar over the rounds.
      hooks: extra `hook(report)` callables, called after the built-in ones every round.
      log: called with a line at each stage before training (warm-up, compiling).
      make_plots: write the PNG plots.
      max_chunks: stop (checkpointed, resumable) after this many chunks in total.
      tensorboard: also write TensorBoard scalars here (`host_loop.tensorboard_hook`).
      summary_best, summary_last_fraction: B and T_B/T_M of the summary protocol (sec. 5);
        None: the env's default (`summary.default_protocol`).
      program_cache: a folder to keep the exported training programs in (the CLI's is
        `runtime.program_cache_dir()`), so that a later process with the same code, versions
        and config skips tracing them (`programs`); None: trace them in this process.

    Returns:
      The summary dict (also written to summary.json).

    Raises:
      Interrupted: on SIGINT/SIGTERM, after saving what the message says.

    The 0.1 form `run(config, variants, seeds, out_dir, resume=…, overwrite=…, …)` still
    works with a DeprecationWarning until 0.3.
    """
    if not isinstance(prepared, Prepared):
        prepared = _prepare_the_01_way(prepared, *legacy_args, **legacy)
    elif legacy_args or legacy:
        raise TypeError(
            "run(prepared, …) takes only how the run is watched; what is trained (variants, "
            f"seeds, sweep, …) goes to prepare(): got {', '.join(legacy) or 'positional'} too"
        )
    protocol_given = summary_best is not None or summary_last_fraction is not None
    default_best, default_last = summary.default_protocol(prepared.spec.config.env)
    summary_best = default_best if summary_best is None else summary_best
    summary_last_fraction = default_last if summary_last_fraction is None else summary_last_fraction
    try:
        summary.validate_protocol(summary_best, summary_last_fraction)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    stop = StopFlag()
    with stop.installed(), _writer_lock(prepared, log), _disk_full_is_one_line(prepared):
        result = _run(
            prepared,
            stop,
            progress,
            summary_best,
            summary_last_fraction,
            make_plots,
            max_chunks,
            hooks,
            log or (lambda message: None),
            tensorboard,
            program_cache,
        )
        protocol = result.get("protocol", {})
        recorded = (protocol.get("best"), protocol.get("last_fraction"))
        if (
            protocol_given
            and runtime.is_primary()
            and "variants" in result
            and recorded != (summary_best, summary_last_fraction)
        ):  # a finished run, summarised again from its metrics.csv
            result = resummarize(prepared.run_dir, summary_best, summary_last_fraction)
        return result


def _prepare_the_01_way(
    config: TrainConfig | None = None,
    variants: str | Sequence[str] = ("td3", "std3_c_lin"),
    seeds: int = 3,
    out_dir: str = "runs/default",
    *,
    resume: bool = False,
    overwrite: bool = False,
    total_steps: int | None = None,
    prepared: Prepared | None = None,
    sweep: sweep_lib.SweepLike = None,
    exact: bool = False,
    first_seed: int = 0,
    retention: Retention = DEFAULT_RETENTION,
) -> Prepared:
    """`run`'s 0.1 arguments → `prepare`/`prepare_resume`, with a DeprecationWarning."""
    warnings.warn(
        "experiment.run(config, variants, seeds, out_dir, …) is deprecated and goes in 0.3: "
        "use experiment.run(experiment.prepare(config, variants, seeds, out_dir, …)) or "
        "experiment.run(experiment.prepare_resume(out_dir))",
        DeprecationWarning,
        stacklevel=3,
    )
    if prepared is not None:
        return prepared
    if resume:
        return prepare_resume(out_dir, total_steps)
    if config is None:
        raise ConfigError("run() needs a config unless resume=True")
    return prepare(
        config,
        variants,
        seeds,
        out_dir,
        overwrite=overwrite,
        sweep=sweep,
        exact=exact,
        first_seed=first_seed,
        retention=retention,
    )


def resummarize(run_dir: RunDir, best: int, last_fraction: float) -> dict[str, Any]:
    """summary.json of a finished run recomputed with another protocol (B, T_B/T_M) from its
    metrics.csv; its timing and machine are kept."""
    result = run_dir.read_summary()
    result.update(_summarize(run_dir.read_spec(), run_dir.read_metrics(), best, last_fraction))
    run_dir.write_summary(result)
    print(f"{run_dir.file('summary.json')}: summarised again (best {best}, last {last_fraction})")
    return result


@contextlib.contextmanager
def _disk_full_is_one_line(prepared: Prepared) -> Iterator[None]:
    """A write that fails for a full disk anywhere (config, metrics, a checkpoint written in
    the background, the policy) becomes a `DiskFullError` that says what is still saved."""
    try:
        yield
    except Std3Error:
        raise
    except Exception as err:
        reason = disk_full_reason(err)
        if reason is None:
            raise
        run_dir = prepared.run_dir
        saved = sorted(int(n) for n in _listdir(run_dir.file(CHECKPOINT_DIR)) if n.isdigit())
        if not os.path.exists(run_dir.file(CONFIG_FILE)):
            then = "nothing was written: free space, then run the same command again"
        else:
            kept = f"its checkpoint of chunk {saved[-1]}" if saved else "no chunk's checkpoint"
            then = f"{kept} is kept: free space, then continue with --resume {run_dir.path}"
        raise DiskFullError(
            f"the disk is full ({reason}) while writing {run_dir.path}; {then}"
        ) from None


def _listdir(path: str) -> list[str]:
    try:
        return os.listdir(path)
    except OSError:
        return []


@contextlib.contextmanager
def _writer_lock(prepared: Prepared, log: Callable[[str], None] | None) -> Iterator[None]:
    """Hold the run directory's writer lock while the run trains (process 0 alone writes it,
    so it alone locks); a second writer gets a `RunDirError`, whatever the first is doing."""
    if not runtime.is_primary():
        yield
        return
    lock = RunLock(prepared.run_dir.path)
    took_over = lock.acquire("resume" if prepared.resume else "write")
    if took_over is not None:
        (log or print)(f"warning: {took_over}")
    try:
        yield
    finally:
        lock.release()


def _run(
    prepared: Prepared,
    stop: StopFlag,
    progress: bool,
    summary_best: int,
    summary_last_fraction: float,
    make_plots: bool,
    max_chunks: int | None,
    extra_hooks: Sequence[Hook],
    log: Callable[[str], None],
    tensorboard: str | None = None,
    program_cache: str | None = None,
) -> dict[str, Any]:
    run_dir, spec, setup = prepared.run_dir, prepared.spec, prepared.setup
    config = spec.config
    num_runs = len(spec.runs)
    # In a multi-process job only process 0 writes the directory, after every process has
    # checked it (`prepare`) and before any reads what process 0 wrote.
    primary = runtime.is_primary()
    runtime.barrier("std3_jax: prepared")
    sharding = runtime.run_sharding(prepared.layout.devices)
    keys, hparams = initial_inputs(spec)
    keys, hparams = jax.device_put(pad_runs((keys, hparams), prepared.num_padded), sharding)
    programs = _programs(spec, program_cache)
    init_program = programs.export(
        "init", jax.vmap(lambda k, h: init(setup, k, h)), (keys, hparams), sharding
    )
    init_shapes = init_program.out_shapes

    first_chunk, state = 0, None
    if prepared.resume:
        store = run_dir.checkpoints(spec.retention.keep)
        like = jax.tree.map(
            lambda x: jax.ShapeDtypeStruct((num_runs, *x.shape[1:]), x.dtype), init_shapes
        )
        check = prepared.metrics or run_dir.check_metrics(spec)
        restored, dropped = _restore_for_resume(run_dir, store, spec, like, check)
        if restored is not None:
            first_chunk, host_state = restored
            state = jax.device_put(pad_runs(host_state, prepared.num_padded), sharding)
        finished = run_dir.summary_readable() and not check.notes() and run_dir.policy_readable()
        if (
            finished
            and check.complete_through == config.total_steps
            and (restored is None or first_chunk == config.num_chunks)
        ):
            store.close()
            print(f"{run_dir.path} is already trained to {config.total_steps} steps")
            return run_dir.read_summary()
        if restored is None and check.rows:
            why = (
                "its checkpoints were dropped when it finished (drop_checkpoints_when_done)"
                if spec.retention.drop_when_done and finished
                else f"{run_dir.file(CHECKPOINT_DIR)} holds no readable checkpoint at or "
                f"before step {check.complete_through} (the last whole step of metrics.csv)"
            )
            log(f"warning: {why}; training again from the start, which recomputes its rows")
        restored_step = config.warmup_steps + first_chunk * config.eval_every
        for note in check.notes():
            log(f"repaired {note}")
        # Only now does the directory change: the extended config, the rows to recompute.
        with stop.critical():
            if primary:
                run_dir.remove_temporary()
                run_dir.write_spec(spec)
                run_dir.keep_metrics_through(restored_step, check.rows)
                if dropped:
                    store.delete_after(first_chunk)
                    log(
                        f"resuming from checkpoint {first_chunk} (env step {restored_step}): "
                        f"metrics.csv lacks rows past it; deleted the later checkpoints "
                        f"{', '.join(map(str, dropped))}, which are trained again"
                    )
    else:
        with stop.critical():
            if primary:
                run_dir.create(prepared.overwrite)
                run_dir.write_spec(spec)
        runtime.barrier("std3_jax: created")
        store = run_dir.checkpoints(spec.retention.keep)

    def append_log(message: str) -> None:
        if primary:
            run_dir.append_log(message)

    def log_line(message: str) -> None:  # to the caller and to run.log
        if primary:
            log(message)
        append_log(message)

    layout = prepared.layout
    processes = f" in {prepared.processes} processes" if prepared.processes > 1 else ""
    append_log(
        f"{f'resume after chunk {first_chunk}' if prepared.resume else 'start'}: "
        f"{num_runs} runs ({', '.join(spec.labels)} × seeds {list(spec.seeds)}), fingerprint "
        f"{spec.fingerprint()}, {len(layout.devices)} of {len(prepared.devices)} devices "
        f"({', '.join(str(d) for d in layout.devices)}){processes}, {layout.num_padded} runs on "
        f"the run axis{' (exact)' if spec.exact else ''}"
    )
    append_log(f"versions: {json.dumps(library_versions())}")
    t0 = time.time()
    close_bar = close_board = None
    stop.finish_writes = store.wait  # checkpoints are written in the background
    stop.saved_message = lambda: _saved_message(run_dir, store, spec)
    try:
        # Nothing in flight is worth finishing until training starts: exit at once.
        stop.exit_message = _saved_message(run_dir, store, spec)
        if stop.requested:
            raise _stopped(stop, run_dir, store, spec)

        traced = [] if init_program.stored else ["init"]

        def compile_round() -> Callable[..., Any]:
            program = programs.export(
                "round", jax.vmap(lambda s: train_round(setup, s)), (init_shapes,), sharding
            )
            traced.extend([] if program.stored else ["round"])
            return program.compile(sharding, donate_argnums=(0,))

        if make_plots and primary:
            plots.preload()  # in a thread, while the programs compile
        if state is None:
            # The training program needs only the state's shapes, so it compiles while the
            # warm-up compiles and runs.
            kind = "random" if config.warmup_actions == "uniform" else "exploration-noise"
            log_line(
                f"warm-up: {config.warmup_steps} {kind} steps × {num_runs} runs, "
                "compiling the training program meanwhile …"
            )
            (round_fn, compile_s), state = wait(
                overlapped,
                lambda: _timed(compile_round),
                lambda: jax.block_until_ready(init_program.compile(sharding)(keys, hparams)),
            )
        else:
            log_line("compiling the training program …")
            round_fn, compile_s = wait(_timed, compile_round)
        log_line(f"compiled in {compile_s:.1f} s")
        append_log(
            f"programs: {', '.join(traced)} traced"
            if traced
            else "programs: read from the program cache (not traced)"
        )
        stop.exit_message = None
        hooks: list[Hook] = [check_finite_hook(spec)]
        if primary:
            hooks.append(csv_hook(run_dir))
        hooks.append(checkpoint_hook(store, spec, write=primary))
        if progress and primary:
            bar_hook, close_bar = progress_hook(spec, first_chunk)
            hooks.append(bar_hook)
        if tensorboard is not None and primary:
            board_hook, close_board = tensorboard_hook(tensorboard, spec)
            hooks.append(board_hook)
        hooks.extend(extra_hooks)
        last_chunk = config.num_chunks if max_chunks is None else min(max_chunks, config.num_chunks)
        t_train = time.time()
        state, chunk, last = train_loop(round_fn, state, spec, first_chunk, last_chunk, hooks, stop)
        store.wait()  # the last checkpoint is part of training's time
        train_s = time.time() - t_train
        if chunk < last_chunk:  # a signal (to this or another process) stopped the loop
            raise _stopped(stop, run_dir, store, spec)
    finally:
        if close_bar is not None:
            close_bar()
        if close_board is not None:
            close_board()
        store.close()  # waits for the checkpoint being written
        stop.finish_writes = stop.saved_message = None
    elapsed = time.time() - t0
    timing = {
        "compile_s": round(compile_s, 2),
        "train_s": round(train_s, 2),  # the chunks and the host hooks between them
        # real runs only, not the padding
        "env_steps_per_s": round(num_runs * (chunk - first_chunk) * config.eval_every / train_s, 1)
        if train_s > 0
        else None,
        "devices": len(prepared.layout.devices),
        "padded_runs": prepared.num_padded,
    }
    append_log(
        f"trained chunks {first_chunk + 1}-{chunk} of {config.num_chunks} in {train_s:.1f} s "
        f"({timing['env_steps_per_s']} env-steps/s over the runs); wall {elapsed:.1f} s"
    )
    if chunk < config.num_chunks:  # max_chunks: a resumable partial run
        return {"chunks_done": chunk, "wall_time_s": elapsed, "timing": timing}
    with stop.critical():
        return finish(
            run_dir, spec, state, summary_best, summary_last_fraction, make_plots, elapsed,
            None if last is None else last.eval, timing,
        )  # fmt: skip


def _summarize(
    spec: RunSpec, rows: Sequence[dict[str, Any]], best: int, last_fraction: float
) -> dict[str, Any]:
    """The paper's summary of a run directory's metrics rows (`summary.summarize`)."""
    return summary.summarize(
        rows,
        spec.variant_names,
        list(spec.seeds),
        spec.config.total_steps,
        best=best,
        last_fraction=last_fraction,
        sweep=spec.sweep,
    )


def _programs(spec: RunSpec, directory: str | None) -> ProgramCache:
    """Where this run's programs are kept: `directory`, unless its env is a user's own (its
    code is not in the cache key) or the run is a multi-process job."""
    env = get_spec(spec.config.env)
    ours = isinstance(env.factory, str) and env.factory.startswith("std3_jax_envs.")
    keep = directory if ours and not env.user and jax.process_count() == 1 else None
    return ProgramCache(keep, {"config": repr(spec.config), "env": repr(env)})


def _restore_for_resume(
    run_dir: RunDir, store: CheckpointStore, spec: RunSpec, like: Any, check: MetricsCheck
) -> tuple[tuple[int, Any] | None, list[int]]:
    """The checkpoint a resume continues from: the newest readable one whose chunks all have
    their rows in metrics.csv (`check`), and the later checkpoints it supersedes."""
    config = spec.config
    through = (
        0
        if check.complete_through is None
        else (check.complete_through - config.warmup_steps) // config.eval_every
    )
    restored = store.restore_latest(like, spec.fingerprint(), through=through)
    if restored is not None and restored[0] > config.num_chunks:
        store.close()
        raise RunDirError(
            f"{run_dir.path} has a checkpoint of chunk {restored[0]}, past the "
            f"{config.num_chunks} chunks of total_steps={config.total_steps}"
        )
    later = [step for step in store.steps() if step > through]
    if later and restored is None and not check.rows:
        store.close()
        raise RunDirError(
            f"{run_dir.file(METRICS_FILE)} is missing or holds no whole chunk, but "
            f"{run_dir.file(CHECKPOINT_DIR)} holds checkpoints up to chunk {later[-1]}; "
            f"restore metrics.csv from a copy, or train afresh with --out {run_dir.path} "
            "--overwrite"
        )
    return restored, later


def _timed(fn: Callable[[], T]) -> tuple[T, float]:
    """`fn()` and its wall time in seconds."""
    start = time.time()
    value = fn()
    return value, time.time() - start


def _stopped(stop: StopFlag, run_dir: RunDir, store: CheckpointStore, spec: RunSpec) -> Interrupted:
    by = stop.signal_name or "a signal to another process of the job"
    return Interrupted(f"interrupted by {by}: {_saved_message(run_dir, store, spec)}")


def _saved_message(run_dir: RunDir, store: CheckpointStore, spec: RunSpec) -> str:
    """What is on disk to continue from, read from the checkpoint store itself."""
    saved = store.steps()
    if saved:
        step = spec.config.warmup_steps + saved[-1] * spec.config.eval_every
        what = (
            f"checkpoint of chunk {saved[-1]}/{spec.config.num_chunks} (env step {step}) is in "
            f"{run_dir.file('checkpoints')}; continue with --resume {run_dir.path}"
        )
    else:
        what = (
            f"no chunk had finished, so no checkpoint was saved; --resume {run_dir.path} "
            "starts the run from the beginning"
        )
    return what


def finish(
    run_dir: RunDir,
    spec: RunSpec,
    state: TrainState,
    summary_best: int,
    summary_last_fraction: float,
    make_plots: bool,
    elapsed: float,
    last_eval: Any = None,
    timing: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write the final policies, summary.json and the plots (`last_eval`: the last round's
    `EvalMetrics`, for the action-trace plot; `timing`: this process's compile and training
    times and rate). In a multi-process job every process gathers the policies, process 0
    writes, and the others return only {"written_by_process": 0}."""
    num_runs = len(spec.runs)
    policy = {
        "actor_params": state.actor_params,
        "obs_mean": state.normalizer.obs_rms.mean,
        "obs_var": state.normalizer.obs_rms.var,
    }
    host_policy = unpad_runs(runtime.to_host(policy), num_runs)
    if not runtime.is_primary():
        return {"written_by_process": 0}
    run_dir.save_policy(host_policy)
    rows = run_dir.read_metrics()
    result = _summarize(spec, rows, summary_best, summary_last_fraction)
    result["wall_time_s"] = elapsed
    if timing is not None:
        result["timing"] = timing
    result["env"] = spec.config.env
    result["machine"] = machine_info()
    run_dir.write_summary(result)
    if make_plots:
        # The last evaluation's first episode, of the first seed of each variant (and point).
        traces = {}
        if last_eval is not None:
            for i, (name, seed) in enumerate(spec.runs):
                if seed == spec.seeds[0]:
                    traces[name] = np.asarray(last_eval.actions[i])
        swept = sweep_lib.keys(spec.sweep)
        labelled = [{**r, "variant": sweep_lib.row_label(r, swept)} for r in rows]
        plots.write_plots(run_dir.path, labelled, spec.labels, traces, spec.config.env)
    if spec.retention.drop_when_done:  # the store is closed: nothing is being written
        run_dir.drop_checkpoints()
    return result
