"""Rendering on the host with matplotlib: a top-down frame, an episode GIF, a reference plot.

Nothing here is traced. States are `HighwayState` pytrees (device or numpy arrays); an
episode is a `HighwayState` whose leaves have a leading time axis (what `lax.scan` returns).
Uses matplotlib's object API (`Figure` + Agg canvas), so no pyplot global state.

Run `python -m std3_jax_envs.highway.render --out docs/highway_frame.png` to draw the example frame.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from std3_jax_envs.highway.road import Road
from std3_jax_envs.highway.scenarios import HighwayEnv, HighwayState
from std3_jax_envs.highway.traffic import AGENT, CONSTANT, IDM_MOBIL, RULE_BASED

KIND_COLOURS = {
    AGENT: "#f5c400",  # the agent: yellow, as in the paper's Fig. 1
    CONSTANT: "#1f5fbf",  # the overtaking lead vehicle: blue
    IDM_MOBIL: "#4a90d9",
    RULE_BASED: "#6aa84f",
}


def _numpy(tree):
    import jax

    return jax.tree.map(np.asarray, tree)


def _road_xy(road: Road, s: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Host-side Frenet → global for drawing (float64 numpy, same formulas as `road`)."""
    if road.periodic:
        s = np.mod(s, road.total_length)
    idx = np.clip(np.searchsorted(road.start_s, s, side="right") - 1, 0, road.n_segments - 1)
    s_loc = s - road.start_s[idx]
    th0, kappa = road.theta0[idx], road.curvature[idx]
    x0, y0 = road.x0[idx], road.y0[idx]
    theta = th0 + kappa * s_loc
    xs = x0 + s_loc * np.cos(th0) - d * np.sin(th0)
    ys = y0 + s_loc * np.sin(th0) + d * np.cos(th0)
    arc = road.kind[idx] == 1
    radius = np.where(arc, 1.0 / np.where(arc, kappa, 1.0), 0.0)
    cx, cy = x0 - radius * np.sin(th0), y0 + radius * np.cos(th0)
    xa = cx + (radius - d) * np.sin(theta)
    ya = cy - (radius - d) * np.cos(theta)
    return np.where(arc, xa, xs), np.where(arc, ya, ys)


def _vehicle_polygon(x: float, y: float, psi: float, length: float, width: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [0.5 * length, 0.5 * width]
    rot = np.array([[c, -s], [s, c]])
    return corners @ rot.T + [x, y]


def draw_state(ax, env: HighwayEnv, hs: HighwayState, *, window: float | None = 120.0) -> None:
    """Draw road, lane markings and vehicles of one state into a matplotlib Axes.

    Args:
      window: half-width (m) of the view around the agent; None shows the whole road.
    """
    hs = _numpy(hs)
    road, vcfg = env.road, env.config.vehicle
    ego_s = float(hs.frenet.s[0])
    if window is None:
        if road.periodic:
            s = np.linspace(0.0, road.total_length, 2000)
        else:
            far = float(np.max(np.abs(hs.frenet.s - ego_s))) + 50.0
            s = np.linspace(ego_s - far, ego_s + far, 400)
    else:
        s = np.linspace(ego_s - 1.6 * window, ego_s + 1.6 * window, 600)
    w = road.lane_width
    ax.set_facecolor("#7a9a6a")
    edge_r, edge_l = _road_xy(road, s, road.d_min), _road_xy(road, s, road.d_max)
    ax.fill(
        np.concatenate([edge_r[0], edge_l[0][::-1]]),
        np.concatenate([edge_r[1], edge_l[1][::-1]]),
        color="#555555",
        zorder=0,
    )
    for k in range(road.n_lanes + 1):
        x, y = _road_xy(road, s, (k - 0.5) * w)
        outer = k in (0, road.n_lanes)
        ax.plot(x, y, color="white", lw=1.5 if outer else 0.8, ls="-" if outer else "--", zorder=1)
    tr = hs.traffic
    for i in np.flatnonzero(tr.active):
        poly = _vehicle_polygon(
            float(hs.vehicles.x[i]),
            float(hs.vehicles.y[i]),
            float(hs.vehicles.psi[i]),
            vcfg.length,
            vcfg.width,
        )
        colour = KIND_COLOURS.get(int(tr.kind[i]), "#999999")
        ax.add_patch(Polygon(poly, closed=True, fc=colour, ec="black", lw=0.6, zorder=3))
    ax.set_aspect("equal")
    if window is not None:
        x0, y0 = float(hs.vehicles.x[0]), float(hs.vehicles.y[0])
        ax.set_xlim(x0 - window, x0 + window)
        ax.set_ylim(y0 - 0.35 * window, y0 + 0.35 * window)
    ax.set_xticks([])
    ax.set_yticks([])


def render_state(
    env: HighwayEnv,
    hs: HighwayState,
    path: str | Path | None = None,
    *,
    window: float | None = 120.0,
    title: str | None = None,
    size: tuple[float, float] = (8.0, 3.0),
    dpi: int = 100,
) -> Figure:
    """A top-down picture of a state (agent highlighted); saved as PNG when `path` is given."""
    fig = Figure(figsize=size if window is not None else (7.0, 4.5), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 0.9 if title else 1.0))
    draw_state(ax, env, hs, window=window)
    if title:
        fig.suptitle(title, fontsize=9)
    if path is not None:
        fig.savefig(path)
    return fig


def _episode_frames(episode: HighwayState) -> list[HighwayState]:
    import jax

    episode = _numpy(episode)
    n = int(episode.step_count.shape[0])
    return [jax.tree.map(lambda x, t=t: x[t], episode) for t in range(n)]


def render_episode_gif(
    env: HighwayEnv,
    episode: HighwayState,
    path: str | Path,
    *,
    every: int = 1,
    fps: float | None = None,
    window: float | None = 120.0,
    dpi: int = 60,
) -> int:
    """Write an animated GIF of an episode (states with a leading time axis).

    Args:
      every: keep one frame in `every`; fps defaults to real time (1/(dt·every)).
    Returns:
      The number of frames written.
    """
    from PIL import Image

    frames = []
    for t, hs in enumerate(_episode_frames(episode)):
        if t % every:
            continue
        fig = render_state(
            env, hs, window=window, dpi=dpi, title=f"t = {t * env.config.vehicle.dt:.1f} s"
        )
        canvas = fig.canvas
        canvas.draw()
        frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3]))
    if not frames:
        raise ValueError("the episode has no frames")
    fps = fps or 1.0 / (env.config.vehicle.dt * every)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return len(frames)


def plot_references(
    actions: Sequence[np.ndarray] | np.ndarray,
    env: HighwayEnv,
    path: str | Path | None = None,
    *,
    labels: Sequence[str] | None = None,
) -> Figure:
    """Lateral reference d_des and velocity reference v_des over time (the paper's Fig. 2).

    Args:
      actions: one [T, 2] array of executed (normalised) actions, or a list of them (one
        line per policy, e.g. TD3 vs STD3).
      labels: legend entries, one per action array.
    """
    arrays = [np.asarray(actions)] if np.ndim(actions) == 2 else [np.asarray(a) for a in actions]
    v_limit, d_max = env.config.v_limit, env.d_max
    fig = Figure(figsize=(7.0, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax_d, ax_v = fig.subplots(2, 1, sharex=True)
    for n, a in enumerate(arrays):
        t = np.arange(a.shape[0]) * env.config.vehicle.dt
        label = labels[n] if labels else None
        ax_d.plot(t, 0.5 * (a[:, 1] + 1.0) * d_max, lw=1.0, label=label)
        ax_v.plot(t, 0.5 * (a[:, 0] + 1.0) * v_limit, lw=1.0, label=label)
    for k in range(env.road.n_lanes):
        ax_d.axhline(k * env.road.lane_width, color="grey", lw=0.5, ls=":")
    ax_d.set_ylabel("lateral reference d_des (m)")
    ax_v.set_ylabel("velocity reference v_des (m/s)")
    ax_v.set_xlabel("time (s)")
    if labels:
        ax_d.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path)
    return fig


def render_overview(
    env: HighwayEnv,
    hs: HighwayState,
    path: str | Path | None = None,
    *,
    window: float = 80.0,
    dpi: int = 100,
) -> Figure:
    """The whole road with every vehicle marked (top) and a zoom around the agent (bottom)."""
    hs_np = _numpy(hs)
    fig = Figure(figsize=(8.0, 4.4), dpi=dpi)
    FigureCanvasAgg(fig)
    ax_full = fig.add_axes((0.01, 0.31, 0.98, 0.68))
    ax_zoom = fig.add_axes((0.01, 0.01, 0.98, 0.28))
    draw_state(ax_full, env, hs_np, window=None)
    tr = hs_np.traffic
    for i in np.flatnonzero(tr.active):
        ax_full.plot(
            hs_np.vehicles.x[i],
            hs_np.vehicles.y[i],
            marker="*" if tr.kind[i] == AGENT else "o",
            ms=14 if tr.kind[i] == AGENT else 5,
            color=KIND_COLOURS.get(int(tr.kind[i]), "#999999"),
            mec="black",
            mew=0.5,
            zorder=4,
        )
    draw_state(ax_zoom, env, hs_np, window=window)
    y0 = float(hs_np.vehicles.y[0])
    half_height = window * (4.4 * 0.28) / (8.0 * 0.98)  # match the axes' aspect
    ax_zoom.set_ylim(y0 - half_height, y0 + half_height)
    if path is not None:
        fig.savefig(path)
    return fig


def _main() -> None:
    import jax
    import jax.numpy as jnp

    from std3_jax_envs.highway.road import signed_gap
    from std3_jax_envs.highway.scenarios import make_driving

    parser = argparse.ArgumentParser(description="Draw an example highway_driving frame.")
    parser.add_argument("--out", default="docs/highway_frame.png")
    parser.add_argument("--steps", type=int, default=1200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = make_driving()
    action = jnp.array([0.8, -1.0])  # 27 m/s, keep right

    def body(state, _):
        state = env.step(state, action)
        return state, state.pipeline_state

    state = jax.jit(env.reset)(jax.random.PRNGKey(args.seed))
    _, episode = jax.jit(lambda s: jax.lax.scan(body, s, None, length=args.steps))(state)
    # Show the moment with the most traffic around the agent.
    fr = episode.frenet
    near = jnp.abs(signed_gap(env.road, fr.s[:, :1], fr.s)) < 60.0
    t = int(jnp.argmax(jnp.sum(near & episode.traffic.active, axis=1)))
    frame = jax.tree.map(lambda x: x[t], episode)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    render_overview(env, frame, args.out)
    print(f"wrote {args.out} (step {t})")


if __name__ == "__main__":
    _main()
