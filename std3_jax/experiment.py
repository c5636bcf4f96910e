"""Host loop: trains every (variant, seed) run in one vmapped program, chunk by chunk.

Between jitted chunks it only logs, shows progress, writes metrics and checkpoints.
On Ctrl-C or SIGTERM the last finished chunk is checkpointed and `--resume` continues.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import os
import signal
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from std3_jax import checkpoint, plots, summary
from std3_jax.config import TrainConfig, to_dict
from std3_jax.machine import machine_info
from std3_jax.trainer import TrainState, make_env, make_train
from std3_jax.variants import (
    Variant,
    make_hyperparams,
    needs_next_action,
    parse_variants,
    stack,
)

# orbax logs every save at INFO/WARNING through absl; the progress bar says enough.
logging.getLogger("absl").setLevel(logging.ERROR)

METRIC_COLUMNS = (
    "step",
    "variant",
    "seed",
    "eval_return",
    "eval_reward_per_step",
    "eval_roughness",
    "eval_smoothness",
    "smoothing_weight",
    "eval_fft_smoothness",
    "critic_loss",
    "actor_loss",
)


class NonFiniteLossError(RuntimeError):
    """A loss became NaN or inf; the message names the step, variant and seed."""


@dataclasses.dataclass(frozen=True)
class RunSet:
    """The (variant, seed) runs trained together, in their order on the run axis."""

    variants: tuple[Variant, ...]
    seeds: tuple[int, ...]

    @property
    def runs(self) -> list[tuple[str, int]]:
        return [(v.name, s) for v in self.variants for s in self.seeds]


def make_run_set(variants: str | Sequence[str], num_seeds: int, first_seed: int = 0) -> RunSet:
    """Validate the variant names and the seed count (before anything compiles)."""
    if isinstance(num_seeds, bool) or not isinstance(num_seeds, int) or num_seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {num_seeds!r}")
    return RunSet(parse_variants(variants), tuple(range(first_seed, first_seed + num_seeds)))


MIN_RUNS_PER_DEVICE = 2


def padded_run_count(num_runs: int, num_devices: int) -> int:
    """Runs on the run axis: a multiple of the device count, ≥ 2 runs per device."""
    per_device = max(MIN_RUNS_PER_DEVICE, -(-num_runs // num_devices))
    return per_device * num_devices


def initial_inputs(
    config: TrainConfig, run_set: RunSet, devices: Sequence[jax.Device] | None = None
) -> tuple[jax.Array, Any]:
    """Stacked PRNG keys and hyperparameters of the runs, sharded over `devices`.

    Seed s uses `PRNGKey(s)` in every variant, so variants start from the same networks
    and warm-up data. The run axis is split over the devices (on a CPU, one device per
    core: see `std3_jax.train.use_all_cores`) and padded, by repeating the last run, to
    `padded_run_count`: XLA compiles a size-1 batch axis away, and the unbatched program
    may round differently from the batched one on CPU. With at least two runs per device,
    a run alone is bit for bit the same as that run inside any larger run set (on the same
    devices). Padded runs are dropped from every output.
    """
    devices = list(devices if devices is not None else jax.devices())
    runs = list(run_set.runs)
    runs += [runs[-1]] * (padded_run_count(len(runs), len(devices)) - len(runs))
    keys = jnp.stack([jax.random.PRNGKey(seed) for _, seed in runs])
    hparams = stack([make_hyperparams(config, name) for name, _ in runs])
    if len(devices) > 1:
        mesh = jax.sharding.Mesh(np.array(devices), ("runs",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("runs"))
        keys, hparams = jax.device_put((keys, hparams), sharding)
    return keys, hparams


def _append_rows(path: str, rows: list[dict[str, Any]]) -> None:
    new = not os.path.exists(path)
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=METRIC_COLUMNS)
        if new:
            writer.writeheader()
        writer.writerows(rows)


def read_metrics(path: str) -> list[dict[str, Any]]:
    """Rows of a metrics.csv, numbers converted."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in METRIC_COLUMNS:
            if k not in ("variant",):
                r[k] = float(r[k]) if k not in ("step", "seed") else int(float(r[k]))
    return rows


class _StopRequested(Exception):
    pass


def run(
    config: TrainConfig,
    variants: str | Sequence[str] = ("td3", "std3_c_lin"),
    seeds: int = 3,
    out_dir: str = "runs/default",
    *,
    resume: bool = False,
    progress: bool = True,
    summary_best: int = 5,
    summary_last_fraction: float = 0.2,
    make_plots: bool = True,
    max_chunks: int | None = None,
) -> dict[str, Any]:
    """Train all runs of `variants` × `seeds` in one compiled program; write `out_dir`.

    Args:
      config: the run configuration.
      variants: variant names ("td3,std3_c_lin" or a list).
      seeds: number of seeds per variant (seeds 0..seeds-1).
      out_dir: where config.json, metrics.csv, summary.json, plots, checkpoints/ and the
        final policies go.
      resume: continue from the newest readable checkpoint in `out_dir`.
      progress: show a progress bar over the chunks.
      summary_best, summary_last_fraction: B and T_B/T_M of the summary protocol.
      make_plots: write the PNG plots.
      max_chunks: stop (checkpointed, resumable) after this many chunks in total.

    Returns:
      The summary dict (also written to summary.json).
    """
    run_set = make_run_set(variants, seeds)
    _, env_info = make_env(config)
    os.makedirs(out_dir, exist_ok=True)
    metrics_path = os.path.join(out_dir, "metrics.csv")
    meta = {
        "config": to_dict(config),
        "variants": [v.name for v in run_set.variants],
        "seeds": list(run_set.seeds),
        "runs": [{"variant": v, "seed": s} for v, s in run_set.runs],
        "env": {
            "name": config.env,
            "backend": env_info.backend,
            "observation_size": env_info.observation_size,
            "action_low": env_info.action_low.tolist(),
            "action_high": env_info.action_high.tolist(),
            "episode_length": env_info.episode_length,
        },
    }
    with open(os.path.join(out_dir, "config.json"), "w") as f:
        json.dump(meta, f, indent=2)

    trainer = make_train(config, with_smoothing=needs_next_action(run_set.variants))
    init = jax.jit(jax.vmap(trainer.init))
    keys, hparams = initial_inputs(config, run_set)
    train_chunk = jax.jit(jax.vmap(trainer.train_chunk), donate_argnums=0)
    evaluate = jax.jit(jax.vmap(trainer.evaluate), donate_argnums=0)

    t0 = time.time()
    manager = checkpoint.make_manager(os.path.join(out_dir, "checkpoints"))
    first_chunk = 0
    restored = None
    if resume:
        restored = checkpoint.restore_latest(manager, jax.eval_shape(init, keys, hparams))
    if restored is None:
        state: TrainState = init(keys, hparams)
    else:
        first_chunk, state = restored
    # Keep only the rows of chunks that are in the state we continue from.
    keep_steps = config.warmup_steps + first_chunk * config.eval_every
    rows = read_metrics(metrics_path) if os.path.exists(metrics_path) else []
    if os.path.exists(metrics_path):
        os.remove(metrics_path)
    kept = [r for r in rows if r["step"] <= keep_steps] if first_chunk else []
    if kept:
        _append_rows(metrics_path, kept)

    stop = {"requested": False}

    def request_stop(signum, frame):  # noqa: ARG001
        stop["requested"] = True
        raise _StopRequested()

    previous_handler = signal.signal(signal.SIGTERM, request_stop)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=config.num_chunks,
            initial=first_chunk,
            desc=f"{config.env} × {len(run_set.runs)} runs",
            unit="chunk",
        )
    last_eval = None
    chunk_index = first_chunk
    try:
        last_chunk = config.num_chunks if max_chunks is None else min(max_chunks, config.num_chunks)
        for chunk_index in range(first_chunk, last_chunk):
            state, chunk_metrics = train_chunk(state)
            state, eval_metrics = evaluate(state)
            chunk_metrics, eval_metrics = jax.device_get((chunk_metrics, eval_metrics))
            step = config.warmup_steps + (chunk_index + 1) * config.eval_every
            _check_finite(chunk_metrics, run_set, step)
            rows = []
            for i, (variant, seed) in enumerate(run_set.runs):
                rows.append(
                    {
                        "step": step,
                        "variant": variant,
                        "seed": seed,
                        "eval_return": float(eval_metrics.episode_return[i]),
                        "eval_reward_per_step": float(eval_metrics.reward_per_step[i]),
                        "eval_roughness": float(eval_metrics.roughness[i]),
                        "eval_smoothness": float(eval_metrics.smoothness[i]),
                        "smoothing_weight": float(eval_metrics.smoothing_weight[i]),
                        "eval_fft_smoothness": float(eval_metrics.fft_smoothness[i]),
                        "critic_loss": float(chunk_metrics.critic_loss[i]),
                        "actor_loss": float(chunk_metrics.actor_loss[i]),
                    }
                )
            _append_rows(metrics_path, rows)
            checkpoint.save(manager, chunk_index + 1, state)
            last_eval = eval_metrics
            if bar is not None:
                best = {
                    v.name: np.mean([r["eval_return"] for r in rows if r["variant"] == v.name])
                    for v in run_set.variants
                }
                bar.set_postfix({k: f"{x:.0f}" for k, x in best.items()})
                bar.update(1)
    except (KeyboardInterrupt, _StopRequested):
        # The state of the last finished chunk is already checkpointed; the chunk in flight
        # (if any) is lost and recomputed on --resume.
        if bar is not None:
            bar.close()
        print(
            f"\ninterrupted: checkpoint of chunk {chunk_index} is in {out_dir}; continue with"
            f" --resume {out_dir}"
        )
        raise
    finally:
        signal.signal(signal.SIGTERM, previous_handler)
        manager.close()
    if bar is not None:
        bar.close()
    elapsed = time.time() - t0

    num_runs = len(run_set.runs)
    checkpoint.save_tree(
        os.path.join(out_dir, "policy"),
        jax.tree.map(
            lambda x: x[:num_runs],
            {
                "actor_params": state.actor_params,
                "obs_mean": state.normalizer.obs_rms.mean,
                "obs_var": state.normalizer.obs_rms.var,
            },
        ),
    )
    rows = read_metrics(metrics_path)
    result = summary.summarize(
        rows,
        [v.name for v in run_set.variants],
        list(run_set.seeds),
        config.total_steps,
        best=summary_best,
        last_fraction=summary_last_fraction,
    )
    result["wall_time_s"] = elapsed
    result["env"] = config.env
    result["machine"] = machine_info()
    with open(os.path.join(out_dir, "summary.json"), "w") as f:
        json.dump(result, f, indent=2)
    if make_plots and last_eval is not None:
        traces = {
            variant: np.asarray(last_eval.actions[i])
            for i, (variant, seed) in enumerate(run_set.runs)
            if seed == run_set.seeds[0]
        }
        plots.write_plots(out_dir, rows, [v.name for v in run_set.variants], traces, config.env)
    return result


def _check_finite(chunk_metrics, run_set: RunSet, step: int) -> None:
    bad = np.flatnonzero(np.asarray(chunk_metrics.nonfinite)[: len(run_set.runs)])
    if bad.size:
        who = ", ".join(f"{run_set.runs[i][0]} seed {run_set.runs[i][1]}" for i in bad)
        raise NonFiniteLossError(f"non-finite loss in the chunk ending at env step {step}: {who}")
