"""The host loop: `train_loop` calls the jitted round and hands each round's report to
its hooks, brax's `progress_fn` idea. The CSV writer, the checkpointer, the NaN check and
the progress bar are hooks; so can be TensorBoard or a notebook plot:

    def hook(report: RoundReport) -> None:
        print(report.step, report.metrics.eval.episode_return)

The loop only dispatches, waits and calls hooks: no host callback runs inside the jitted
code, and a signal (see `interrupts`) is read between rounds.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from std3_jax import runtime, sweep
from std3_jax.errors import NonFiniteLossError
from std3_jax.interrupts import StopFlag, wait
from std3_jax.rundir import CheckpointStore, RunDir, RunSpec
from std3_jax.trainer import RoundMetrics, TrainState


def pad_runs(tree: Any, num_padded: int) -> Any:
    """Repeat the last run along the leading axis up to `num_padded` runs."""

    def pad(x: np.ndarray) -> np.ndarray:
        extra = num_padded - x.shape[0]
        return x if extra == 0 else np.concatenate([x, np.repeat(x[-1:], extra, axis=0)])

    return jax.tree.map(pad, tree)


def unpad_runs(tree: Any, num_runs: int) -> Any:
    """The first `num_runs` runs of every leaf."""
    return jax.tree.map(lambda x: x[:num_runs], tree)


@dataclasses.dataclass(frozen=True)
class RoundReport:
    """What the loop hands each hook after a round."""

    chunk: int  # rounds done so far (1-based)
    step: int  # env steps per run at the end of the round
    metrics: RoundMetrics  # host arrays, padding runs removed
    rows: list[dict[str, Any]]  # one metrics.csv row per run
    state: TrainState  # on device, padded run axis; hooks must not keep it


Hook = Callable[[RoundReport], None]


def metrics_rows(spec: RunSpec, step: int, metrics: RoundMetrics) -> list[dict[str, Any]]:
    """One metrics.csv row per run of the spec."""
    ev, tr = metrics.eval, metrics.train
    sac = {} if tr.entropy_coef is None else {"entropy_coef": tr.entropy_coef}
    return [
        {
            "step": step,
            **record,  # variant, seed and the swept values
            "eval_return": float(ev.episode_return[i]),
            "eval_reward_per_step": float(ev.reward_per_step[i]),
            "eval_roughness": float(ev.roughness[i]),
            "eval_smoothness": float(ev.smoothness[i]),
            "smoothing_weight": float(ev.smoothing_weight[i]),
            "eval_fft_smoothness": float(ev.fft_smoothness[i]),
            "critic_loss": float(tr.critic_loss[i]),
            "actor_loss": float(tr.actor_loss[i]),
            **{name: float(values[i]) for name, values in sac.items()},  # SAC's α
        }
        for i, record in enumerate(spec.metric_keys())
    ]


def check_finite_hook(spec: RunSpec) -> Hook:
    """Stop with the step, variant and seed when a loss became NaN or inf."""

    def hook(report: RoundReport) -> None:
        bad = np.flatnonzero(np.asarray(report.metrics.train.nonfinite))
        if bad.size:
            who = ", ".join(f"{spec.runs[i][0]} seed {spec.runs[i][1]}" for i in bad)
            raise NonFiniteLossError(
                f"non-finite loss in the chunk ending at env step {report.step}: {who}"
            )

    return hook


def csv_hook(run_dir: RunDir) -> Hook:
    def hook(report: RoundReport) -> None:
        run_dir.append_metrics(report.rows)

    return hook


def checkpoint_hook(store: CheckpointStore, spec: RunSpec, write: bool = True) -> Hook:
    """Checkpoint every round (unpadded host arrays). In a multi-process job every process
    gathers the state and only the one with `write` (process 0) saves it."""
    num_runs = len(spec.runs)
    fingerprint = spec.fingerprint()

    def hook(report: RoundReport) -> None:
        # To the host first, then drop the padding runs: slicing on device dispatches a
        # small program per leaf.
        host_state = unpad_runs(wait(runtime.to_host, report.state), num_runs)
        if write:
            store.save(report.chunk, host_state, fingerprint)

    return hook


def progress_hook(spec: RunSpec, first_chunk: int) -> tuple[Hook, Callable[[], None]]:
    """A tqdm bar over training in env steps summed over the runs (so its rate is the
    env-steps/s of the whole program and its ETA the time left), with each variant's latest
    mean return R and roughness ρ̃; (hook, close)."""
    from tqdm.auto import tqdm

    config = spec.config
    bar = tqdm(
        total=config.num_chunks,
        initial=first_chunk,
        desc=f"{config.env} × {len(spec.runs)} runs",
        unit="env-step",
        unit_scale=len(spec.runs) * config.eval_every,
    )

    def hook(report: RoundReport) -> None:
        bar.set_postfix_str(progress_postfix(spec, report.rows), refresh=False)
        bar.update(1)

    return hook, bar.close


def progress_postfix(spec: RunSpec, rows: Sequence[dict[str, Any]]) -> str:
    """'td3 R -120 ρ 0.37 | std3_c_lin R -117 ρ 0.0018': each label's mean over its seeds."""
    swept = sweep.keys(spec.sweep)
    by_label: dict[str, list[dict[str, Any]]] = {name: [] for name in spec.labels}
    for row in rows:
        by_label[sweep.row_label(row, swept)].append(row)
    parts = []
    for name, mine in by_label.items():
        ret = np.mean([r["eval_return"] for r in mine])
        rough = np.mean([r["eval_roughness"] for r in mine])
        parts.append(f"{name} R {ret:.0f} ρ {rough:.2g}")
    return " | ".join(parts)


TENSORBOARD_SCALARS = (
    "eval_return",
    "eval_reward_per_step",
    "eval_roughness",
    "eval_smoothness",
    "eval_fft_smoothness",
    "smoothing_weight",
    "critic_loss",
    "actor_loss",
    "entropy_coef",  # SAC runs only
)


def tensorboard_hook(log_dir: str, spec: RunSpec) -> tuple[Hook, Callable[[], None]]:
    """TensorBoard scalars of every metrics.csv column, one event directory per run
    (`log_dir/LABEL/seed_S`), so TensorBoard overlays the runs in one chart per metric;
    written with tensorboardX (a dependency of brax); (hook, close)."""
    import os

    from tensorboardX import SummaryWriter

    swept = sweep.keys(spec.sweep)
    writers = {
        (name, seed): SummaryWriter(os.path.join(log_dir, name, f"seed_{seed}"))
        for name, seed in spec.runs
    }

    def hook(report: RoundReport) -> None:
        for row in report.rows:
            writer = writers[(sweep.row_label(row, swept), row["seed"])]
            for key in TENSORBOARD_SCALARS:
                if key in row:
                    writer.add_scalar(key, row[key], report.step)
        for writer in writers.values():
            writer.flush()

    def close() -> None:
        for writer in writers.values():
            writer.close()

    return hook, close


def train_loop(
    round_fn: Callable[[TrainState], tuple[TrainState, RoundMetrics]],
    state: TrainState,
    spec: RunSpec,
    first_chunk: int,
    last_chunk: int,
    hooks: Sequence[Hook],
    stop: StopFlag | None = None,
) -> tuple[TrainState, int, RoundMetrics | None]:
    """Run rounds `first_chunk + 1 … last_chunk`, calling every hook after each.

    Returns (state, chunks done, the last round's host metrics or None if no round ran).
    Stops early, with the chunks done so far, when `stop` is set; the caller says what
    that means.
    """
    config = spec.config
    num_runs = len(spec.runs)
    chunk = first_chunk
    metrics = None
    # A signal to any process stops them all after the same round.
    while chunk < last_chunk and not runtime.any_process(bool(stop and stop.requested)):
        state, metrics = round_fn(state)  # dispatched; the device works on
        chunk += 1
        metrics = unpad_runs(wait(runtime.to_host, metrics), num_runs)
        step = config.warmup_steps + chunk * config.eval_every
        report = RoundReport(chunk, step, metrics, metrics_rows(spec, step, metrics), state)
        with stop.critical() if stop else contextlib.nullcontext():
            for hook in hooks:
                hook(report)
    return state, chunk, metrics
