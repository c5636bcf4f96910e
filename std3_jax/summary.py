"""The paper's summary protocol (sec. 5, SPEC §3) and its Table-2-style report."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from std3_jax import sweep as sweep_lib
from std3_jax.sweep import Sweep
from std3_jax.variants import get_variant

# metrics.csv column → summary name, for every pooled metric.
POOLED = {
    "eval_reward_per_step": "reward_per_step",  # R̃_π of eq. (7): the ranking metric
    "eval_return": "return",
    "eval_roughness": "roughness",  # ρ̃_π of eq. (7)
    "eval_smoothness": "smoothness",  # s̃ (sec. 5.3)
    "eval_fft_smoothness": "fft_smoothness",  # CAPS Sm
}
# (B, T_B / T_M) of sec. 5: the highway experiments use 20 evaluations in the last half.
DEFAULT_PROTOCOL = (5, 0.2)
HIGHWAY_PROTOCOL = (20, 0.5)


def default_protocol(env: str) -> tuple[int, float]:
    """The paper's (B, T_B / T_M) for `env`: (20, 0.5) on highway, (5, 0.2) elsewhere."""
    return HIGHWAY_PROTOCOL if env.startswith("highway") else DEFAULT_PROTOCOL


def validate_protocol(best: int | None, last_fraction: float | None) -> None:
    """Raise ValueError unless B is a positive integer and T_B / T_M ∈ (0, 1] (None: not
    given, nothing to check)."""
    if best is not None and (isinstance(best, bool) or not isinstance(best, int) or best < 1):
        raise ValueError(f"--summary-best must be a positive integer (B), got {best!r}")
    if last_fraction is not None and not 0.0 < last_fraction <= 1.0:
        raise ValueError(f"--summary-last must be in (0, 1] (T_B / T_M), got {last_fraction!r}")


def best_evaluations(
    steps: np.ndarray, performance: np.ndarray, total_steps: int, best: int, last_fraction: float
) -> np.ndarray:
    """Indices of the `best` evaluations by `performance` within the last `last_fraction`
    of training (sec. 5: ranked by the average performance R̃_π only).

    Args:
      steps: [K] env step of each evaluation.
      performance: [K] the ranking metric, R̃_π (reward per step, eq. 7).
      total_steps: the run's total env steps T_M.
      best: B (5 in the paper, 20 on highway).
      last_fraction: T_B / T_M (0.2 in the paper, 0.5 on highway).
    """
    window = np.flatnonzero(steps > (1.0 - last_fraction) * total_steps - 1e-9)
    if window.size == 0:  # a run shorter than one window keeps its last evaluation
        window = np.array([len(steps) - 1])
    order = np.argsort(-performance[window], kind="stable")
    return window[order[:best]]


def summarize(
    rows: Sequence[dict[str, Any]],
    variants: Sequence[str],
    seeds: Sequence[int],
    total_steps: int,
    best: int = 5,
    last_fraction: float = 0.2,
    sweep: Sweep = (),
) -> dict[str, Any]:
    """The paper's summary of a run set (sec. 5, Table 2).

    Per seed, the B best evaluations by R̃_π within the last T_B of training; pooled over
    seeds, mean ± std of R̃_π, return, ρ̃_π, s̃ and the FFT score, and each mean's % change
    relative to its algorithm's baseline (TD3's, or SAC's for the SAC variants; when the
    baseline is among the variants). Also the median over seeds of each
    seed's pooled return, and per-seed finals. `rows` are metrics.csv rows.

    With a `sweep`, each variant × sweep point is summarised on its own, under its label
    (`sweep.label`), with its `variant` and swept values; the % change is relative to TD3
    at the same point if it was trained there, else to the plain baseline.
    """
    validate_protocol(best, last_fraction)
    swept = sweep_lib.keys(sweep)
    out: dict[str, Any] = {
        "protocol": {
            "best": best,
            "last_fraction": last_fraction,
            "total_steps": total_steps,
            "ranked_by": "eval_reward_per_step",
        },
        "variants": {},
    }
    if swept:
        out["sweep"] = {k: list(values) for k, values in sweep}
    by_run = rows_by_run([r for r in rows if r["variant"] in variants], swept)
    references = {}
    for variant in variants:
        baseline = get_variant(get_variant(variant).baseline)
        for point in sweep_lib.variant_points(sweep, get_variant(variant)):
            name = sweep_lib.label(variant, point)
            references[name] = (
                sweep_lib.label(
                    baseline.name, {k: v for k, v in point.items() if not baseline.ignores(k)}
                ),
                baseline.name,
            )
            per_seed_rows = {seed: by_run.get((name, seed), []) for seed in seeds}
            stats = _pooled_stats(per_seed_rows, total_steps, best, last_fraction)
            if stats is not None:
                out["variants"][name] = {"variant": variant, **point, **stats} if swept else stats
    for name, stats in out["variants"].items():
        at_point, plain = references[name]
        reference = out["variants"].get(at_point, out["variants"].get(plain))
        if reference is None:
            continue
        for metric in POOLED.values():
            base = reference[f"{metric}_mean"]
            stats[f"{metric}_change_pct"] = (
                100.0 * (stats[f"{metric}_mean"] - base) / abs(base) if base else float("nan")
            )
            stats[f"{metric}_std_pct"] = (
                100.0 * stats[f"{metric}_std"] / abs(base) if base else float("nan")
            )
    return out


def rows_by_run(
    rows: Sequence[dict[str, Any]], swept: Sequence[str] = ()
) -> dict[tuple[str, int], list[dict[str, Any]]]:
    """metrics.csv rows by run: (label, seed) → its rows in order (`sweep.row_label`)."""
    by_run: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in rows:
        by_run.setdefault((sweep_lib.row_label(r, swept), int(r["seed"])), []).append(r)
    return by_run


def pool_best(
    per_seed_rows: Mapping[int, Sequence[dict[str, Any]]],
    total_steps: int,
    best: int,
    last_fraction: float,
) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
    """The protocol's evaluations of one run group: per seed (its metrics.csv rows), the
    `best` by R̃ in the last `last_fraction` of training, pooled over the seeds.

    Returns (pooled values of every `POOLED` metric by its summary name, per-seed means
    and finals); seeds without rows are left out.
    """
    pooled: dict[str, list[float]] = {name: [] for name in POOLED.values()}
    per_seed = {}
    for seed, mine in per_seed_rows.items():
        if not mine:
            continue
        steps = np.array([float(r["step"]) for r in mine])
        values = {
            name: np.array([float(r[column]) for r in mine]) for column, name in POOLED.items()
        }
        idx = best_evaluations(steps, values["reward_per_step"], total_steps, best, last_fraction)
        for name, series in values.items():
            pooled[name].extend(series[idx])
        per_seed[str(seed)] = {
            "best_return_mean": float(np.mean(values["return"][idx])),
            "best_reward_per_step_mean": float(np.mean(values["reward_per_step"][idx])),
            "best_roughness_mean": float(np.mean(values["roughness"][idx])),
            "final_return": float(values["return"][-1]),
            "final_roughness": float(values["roughness"][-1]),
            "final_step": int(steps[-1]),
            "num_selected": int(idx.size),  # < best when the window holds fewer evaluations
        }
    return {name: np.asarray(v) for name, v in pooled.items()}, per_seed


def _pooled_stats(
    per_seed_rows: Mapping[int, Sequence[dict[str, Any]]],
    total_steps: int,
    best: int,
    last_fraction: float,
) -> dict[str, Any] | None:
    """Mean ± std of the pooled evaluations of one run group (None: no rows)."""
    pooled, per_seed = pool_best(per_seed_rows, total_steps, best, last_fraction)
    if not per_seed:
        return None
    stats: dict[str, Any] = {}
    for name, values in pooled.items():
        stats[f"{name}_mean"] = float(np.mean(values))
        stats[f"{name}_std"] = float(np.std(values))
    seed_returns = [v["best_return_mean"] for v in per_seed.values()]
    stats["median_seed_return"] = float(np.median(seed_returns))
    stats["num_points"] = int(pooled["return"].size)
    stats["per_seed"] = per_seed
    return stats


def format_table(summary: dict[str, Any], env: str) -> str:
    """A paper-style table: return and roughness (mean ± std) with % change vs the
    algorithm's baseline (TD3, or SAC for the SAC variants)."""
    best, last = summary["protocol"]["best"], summary["protocol"]["last_fraction"]
    lines = [
        f"{env}: best {_count(best, 'evaluation')} in the last {last:.0%} of training "
        "(ranked by reward per step), pooled over seeds",
    ]
    width = max([14, *(len(name) for name in summary["variants"])])
    baselines = {
        get_variant(s.get("variant", name)).baseline for name, s in summary["variants"].items()
    }
    delta = f"Δ vs {baselines.pop().upper()}" if len(baselines) == 1 else "Δ"
    lines.append(f"{'variant':<{width}} {'return':>20} {delta:>10} {'roughness':>22} {delta:>10}")
    for name, s in summary["variants"].items():
        d_ret = s.get("return_change_pct")
        d_rough = s.get("roughness_change_pct")
        fmt = lambda d: "" if d is None else f"{d:+.1f}%"  # noqa: E731
        lines.append(
            f"{name:<{width}} {s['return_mean']:>11.1f} ± {s['return_std']:<6.1f} {fmt(d_ret):>10} "
            f"{s['roughness_mean']:>12.5f} ± {s['roughness_std']:<7.5f} {fmt(d_rough):>10}"
        )
    selected = [
        seed["num_selected"]
        for stats in summary["variants"].values()
        for seed in stats["per_seed"].values()
        if "num_selected" in seed
    ]
    if selected and min(selected) < best:
        fewest = min(selected)
        taken = "it is" if fewest == 1 else "they are"
        lines.append(
            f"note: a seed has only {_count(fewest, 'evaluation')} in the last {last:.0%} of "
            f"training, fewer than the {best} the protocol ranks, so {taken} all taken; "
            "evaluate more often (--eval-every) for a selection"
        )
    return "\n".join(lines)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"
