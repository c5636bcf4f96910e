"""The paper's summary protocol (sec. 5, SPEC §3) and its Table-2-style report."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def best_evaluations(
    steps: np.ndarray, returns: np.ndarray, total_steps: int, best: int, last_fraction: float
) -> np.ndarray:
    """Indices of the `best` evaluations by return within the last `last_fraction` of training.

    Args:
      steps: [K] env step of each evaluation.
      returns: [K] mean evaluation return R at each evaluation.
      total_steps: the run's total env steps T_M.
      best: B (5 in the paper, 20 on highway).
      last_fraction: T_B / T_M (0.2 in the paper, 0.5 on highway).
    """
    window = np.flatnonzero(steps > (1.0 - last_fraction) * total_steps - 1e-9)
    if window.size == 0:  # a run shorter than one window keeps its last evaluation
        window = np.array([len(steps) - 1])
    order = np.argsort(-returns[window], kind="stable")
    return window[order[:best]]


def summarize(
    rows: Sequence[dict[str, Any]],
    variants: Sequence[str],
    seeds: Sequence[int],
    total_steps: int,
    best: int = 5,
    last_fraction: float = 0.2,
) -> dict[str, Any]:
    """Pool each variant's B best late evaluations over seeds; report mean ± std and % vs TD3.

    `rows` are metrics.csv rows (dicts with step, variant, seed, eval_return,
    eval_roughness, ...). Returns a JSON-friendly dict with, per variant, the pooled
    statistics, the % change of the means relative to TD3 (when TD3 is among the
    variants), the median over seeds of each seed's pooled return, and per-seed finals.
    """
    out: dict[str, Any] = {
        "protocol": {"best": best, "last_fraction": last_fraction, "total_steps": total_steps},
        "variants": {},
    }
    for variant in variants:
        pooled_return, pooled_rough, per_seed = [], [], {}
        for seed in seeds:
            mine = [r for r in rows if r["variant"] == variant and int(r["seed"]) == seed]
            if not mine:
                continue
            steps = np.array([float(r["step"]) for r in mine])
            rets = np.array([float(r["eval_return"]) for r in mine])
            rough = np.array([float(r["eval_roughness"]) for r in mine])
            idx = best_evaluations(steps, rets, total_steps, best, last_fraction)
            pooled_return.extend(rets[idx])
            pooled_rough.extend(rough[idx])
            per_seed[str(seed)] = {
                "best_return_mean": float(np.mean(rets[idx])),
                "best_roughness_mean": float(np.mean(rough[idx])),
                "final_return": float(rets[-1]),
                "final_roughness": float(rough[-1]),
                "final_step": int(steps[-1]),
            }
        if not pooled_return:
            continue
        seed_returns = [v["best_return_mean"] for v in per_seed.values()]
        out["variants"][variant] = {
            "return_mean": float(np.mean(pooled_return)),
            "return_std": float(np.std(pooled_return)),
            "roughness_mean": float(np.mean(pooled_rough)),
            "roughness_std": float(np.std(pooled_rough)),
            "median_seed_return": float(np.median(seed_returns)),
            "num_points": len(pooled_return),
            "per_seed": per_seed,
        }
    reference = out["variants"].get("td3")
    if reference is not None:
        for stats in out["variants"].values():
            for metric in ("return", "roughness"):
                base = reference[f"{metric}_mean"]
                stats[f"{metric}_change_pct"] = (
                    100.0 * (stats[f"{metric}_mean"] - base) / abs(base) if base else float("nan")
                )
                stats[f"{metric}_std_pct"] = (
                    100.0 * stats[f"{metric}_std"] / abs(base) if base else float("nan")
                )
    return out


def format_table(summary: dict[str, Any], env: str) -> str:
    """A paper-style table: return and roughness (mean ± std) with % change vs TD3."""
    lines = [
        f"{env}: best {summary['protocol']['best']} evaluations in the last "
        f"{summary['protocol']['last_fraction']:.0%} of training, pooled over seeds",
        f"{'variant':<14} {'return':>20} {'Δ vs TD3':>10} {'roughness':>22} {'Δ vs TD3':>10}",
    ]
    for name, s in summary["variants"].items():
        d_ret = s.get("return_change_pct")
        d_rough = s.get("roughness_change_pct")
        fmt = lambda d: "" if d is None else f"{d:+.1f}%"  # noqa: E731
        lines.append(
            f"{name:<14} {s['return_mean']:>11.1f} ± {s['return_std']:<6.1f} {fmt(d_ret):>10} "
            f"{s['roughness_mean']:>12.5f} ± {s['roughness_std']:<7.5f} {fmt(d_rough):>10}"
        )
    return "\n".join(lines)
