"""PNG plots of a run set: learning and roughness curves with seed bands, λ_s, action trace."""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np


def _figure(**kwargs: Any) -> Any:
    """A matplotlib `Figure` on its own Agg canvas: files only, without pyplot, so the
    caller's backend (a notebook's inline one) and its open figures are left alone."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def preload() -> None:
    """Import matplotlib in a background thread now (it takes seconds), so that the plots
    at the end of training do not wait for it."""
    threading.Thread(target=_figure, name="std3-matplotlib", daemon=True).start()


def _curves(rows: Sequence[dict[str, Any]], variant: str, column: str):
    mine = [r for r in rows if r["variant"] == variant]
    steps = sorted({int(r["step"]) for r in mine})
    seeds = sorted({int(r["seed"]) for r in mine})
    table = np.full((len(seeds), len(steps)), np.nan)
    for r in mine:
        table[seeds.index(int(r["seed"])), steps.index(int(r["step"]))] = float(r[column])
    return np.array(steps), table


def write_plots(
    out_dir: str,
    rows: Sequence[dict[str, Any]],
    variants: Sequence[str],
    action_traces: dict[str, np.ndarray],
    env: str,
) -> list[str]:
    """Write learning_curves.png, roughness.png, smoothing_weight.png and, given traces,
    actions.png."""
    written = []
    for column, fname, ylabel, log in [
        ("eval_return", "learning_curves.png", "evaluation return", False),
        ("eval_roughness", "roughness.png", "roughness ρ̃ (eq. 7)", True),
        ("smoothing_weight", "smoothing_weight.png", "smoothing weight λ_s", False),
    ]:
        fig = _figure(figsize=(6, 4))
        ax = fig.subplots()
        for variant in variants:
            steps, table = _curves(rows, variant, column)
            if not steps.size:
                continue
            mean = np.nanmean(table, axis=0)
            ax.plot(steps, mean, label=variant)
            ax.fill_between(steps, np.nanmin(table, 0), np.nanmax(table, 0), alpha=0.2)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(ylabel)
        if log:
            ax.set_yscale("log")
        ax.set_title(f"{env} (mean, band = min–max over seeds)")
        ax.legend()
        fig.tight_layout()
        path = os.path.join(out_dir, fname)
        fig.savefig(path, dpi=100)
        written.append(path)
    if not action_traces:  # no chunk trained in this process: keep the traces drawn before
        return written
    path = os.path.join(out_dir, "actions.png")
    write_action_traces(
        path,
        {variant: np.asarray(trace)[:, 0] for variant, trace in action_traces.items()},
        f"{env}: final evaluation episode, seed 0",
        "action (component 0, env units)",
    )
    written.append(path)
    return written


def write_action_traces(path: str, traces: dict[str, np.ndarray], title: str, ylabel: str) -> None:
    """One line per trace [T] over the time step, saved as a PNG at `path`."""
    fig = _figure(figsize=(6, 4))
    ax = fig.subplots()
    for label, trace in traces.items():
        ax.plot(trace, label=label)
    ax.set_xlabel("time step")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def exponential_smoothing(values: np.ndarray, alpha: float = 0.1) -> np.ndarray:
    """s_0 = x_0, s_k = α x_k + (1 − α) s_{k−1} along the last axis (Fig. 5: α = 0.1)."""
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    values = np.asarray(values, dtype=np.float64)
    out = np.empty_like(values)
    out[..., 0] = values[..., 0]
    for k in range(1, values.shape[-1]):
        out[..., k] = alpha * values[..., k] + (1.0 - alpha) * out[..., k - 1]
    return out


def _save_beside_roughness(fig: Any, axes: Any, suptitle: str, path: str) -> str:
    """Finish a two-panel figure over environment steps whose right panel is ρ̃ (log
    scale), and write it to `path`."""
    axes[1].set_ylabel("roughness ρ̃ (eq. 7)")
    axes[1].set_yscale("log")
    for ax in axes:
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def write_smoothed_curves(
    path: str,
    rows: Sequence[dict[str, Any]],
    variants: Sequence[str],
    title: str,
    alpha: float = 0.1,
) -> str:
    """Fig. 5 of the paper: exponentially smoothed (α) evaluation return (left) and roughness
    ρ̃ (right) per variant, the mean over seeds with a min–max band; written to `path`."""
    fig = _figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    for variant in variants:
        for ax, column in zip(axes, ("eval_return", "eval_roughness")):
            steps, table = _curves(rows, variant, column)
            if not steps.size:
                continue
            smoothed = exponential_smoothing(table, alpha)
            (line,) = ax.plot(steps, smoothed.mean(axis=0), label=variant, lw=1.2)
            low, high = smoothed.min(axis=0), smoothed.max(axis=0)
            ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.15)
    axes[0].set_ylabel("evaluation return")
    axes[0].legend(fontsize=8)
    suptitle = f"{title} (α = {alpha} smoothing; mean, band = min–max over seeds)"
    return _save_beside_roughness(fig, axes, suptitle, path)


def write_adaptive_weights(
    path: str,
    rows: Sequence[dict[str, Any]],
    variants: Sequence[str],
    rho_band: tuple[float, float],
    title: str,
) -> str:
    """λ_k (left, log scale) and ρ̃ (right) of each seed of the adaptive `variants` over
    training, with the band [ρ_m, ρ_M] that the schedule steers ρ̃ into (sec. 4.2)."""
    fig = _figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    from matplotlib import rcParams

    colors = rcParams["axes.prop_cycle"].by_key()["color"]
    for color, variant in zip(colors, variants):
        for ax, column in zip(axes, ("smoothing_weight", "eval_roughness")):
            steps, table = _curves(rows, variant, column)
            for i, seed_values in enumerate(table):
                label = variant if i == 0 else None
                ax.plot(steps, seed_values, color=color, lw=0.9, alpha=0.8, label=label)
    rho_min, rho_max = rho_band
    axes[1].axhspan(rho_min, rho_max, color="grey", alpha=0.25, label="[ρ_m, ρ_M]")
    axes[0].set_ylabel("smoothing weight λ_k")
    axes[0].set_yscale("log")
    for ax in axes:
        ax.legend(fontsize=8)
    return _save_beside_roughness(fig, axes, f"{title}: adaptive schedule, one line per seed", path)


def write_budget_curves(
    path: str,
    rows: Sequence[dict[str, Any]],
    floor: float,
    candidates: Sequence[int],
    title: str,
    last_fraction: float = 0.2,
) -> str:
    """TD3's evaluation return per seed over training, with the return floor a budget must
    reach and, per candidate budget N, its protocol window (the last T_B of N) shaded."""
    fig = _figure(figsize=(8, 4))
    ax = fig.subplots()
    steps, table = _curves(rows, "td3", "eval_return")
    for i, seed_values in enumerate(table):
        ax.plot(steps, seed_values, lw=1.0, label=f"seed {i}")
    ax.axhline(floor, color="k", ls="--", lw=1, label=f"floor {floor:g}")
    for n in candidates:
        ax.axvspan((1.0 - last_fraction) * n, n, color="grey", alpha=0.12)
        ax.axvline(n, color="grey", lw=0.8)
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return")
    ax.set_title(f"{title} (shaded: each candidate's last {last_fraction:.0%})", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def write_violins(
    path: str,
    panels: Sequence[tuple[str, dict[str, dict[str, np.ndarray]]]],
    metrics: Sequence[tuple[str, str]],
    suptitle: str,
) -> str:
    """Violin plots of pooled evaluations (the paper's Fig. 6): one row per panel, one
    column per metric; each violin is one run group, with its mean as a white dot.

    Args:
      panels: (title, {group label: {metric key: values}}) per row.
      metrics: (metric key, axis label) per column.
    """
    fig = _figure(figsize=(5.5 * len(metrics), 3.2 * len(panels)))
    axes = fig.subplots(len(panels), len(metrics), squeeze=False)
    for row, (title, groups) in enumerate(panels):
        labels = list(groups)
        for col, (key, axis_label) in enumerate(metrics):
            ax = axes[row][col]
            data = [np.asarray(groups[g][key], dtype=float) for g in labels]
            parts = ax.violinplot(data, showextrema=True, showmedians=False)
            for body in parts["bodies"]:
                body.set_alpha(0.4)
            positions = np.arange(1, len(data) + 1)
            ax.scatter(
                positions, [np.mean(d) for d in data], color="white", edgecolor="k", zorder=3
            )
            ax.set_xticks(positions)
            ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=7)
            ax.set_ylabel(axis_label)
            ax.set_title(title, fontsize=9)
    fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
