"""Road geometry: a static table of straight and circular-arc segments, Frenet ↔ global.

Coordinates are Frenet (s, d) along a reference line, d positive to the left (docs/highway.md).
The reference line is the centre of lane 0 (the rightmost lane), so lane k has its centre at
d = k·w. A road is a static segment table (type, start s, length, curvature κ, start pose);
it is captured as constants by the jitted kernels, never traced.

On an arc the lanes are concentric circles (highway-env's `CircularLane`): the lane at
offset d has radius R − d on a left turn (κ > 0) and |R| + d on a right turn. s is always the
arc length of the reference line, so a vehicle on an inner lane covers ds = v dt / (1 − κ d).
Projecting a global point evaluates every segment at once and picks the nearest one with
`argmin`; there are no Python branches on traced values.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

STRAIGHT = 0
ARC = 1


@dataclasses.dataclass(frozen=True, eq=False)
class Road:
    """A road as a static segment table (all arrays have shape [S], float64 on the host).

    Attributes:
      kind: STRAIGHT or ARC per segment.
      start_s: s at the start of each segment.
      length: segment length along the reference line (m).
      curvature: κ = 1/R of the reference line, signed (κ > 0 turns left); 0 on straights.
      x0, y0, theta0: start pose of the segment's reference line.
      periodic: a closed circuit (s is taken modulo `total_length`) or an open road.
      n_lanes: number of lanes (lane 0 is the rightmost).
      lane_width: w (m).
    """

    kind: np.ndarray
    start_s: np.ndarray
    length: np.ndarray
    curvature: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    theta0: np.ndarray
    periodic: bool
    n_lanes: int = 3
    lane_width: float = 4.0

    @property
    def total_length(self) -> float:
        return float(self.start_s[-1] + self.length[-1])

    @property
    def n_segments(self) -> int:
        return int(self.kind.shape[0])

    @property
    def d_min(self) -> float:
        """Right road edge (d of the outer border of lane 0)."""
        return -0.5 * self.lane_width

    @property
    def d_max(self) -> float:
        """Left road edge."""
        return (self.n_lanes - 0.5) * self.lane_width


def make_road(
    segments: list[tuple[int, float, float]],
    *,
    periodic: bool,
    n_lanes: int = 3,
    lane_width: float = 4.0,
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Road:
    """Build a road from (kind, length, curvature) segments chained from `start_pose`.

    Args:
      segments: one (STRAIGHT|ARC, length, κ) per segment, in driving order.
      periodic: whether the road closes on itself (checked: the end pose must meet the start).
      n_lanes, lane_width: the cross-section.
      start_pose: (x, y, θ) of the reference line at s = 0.
    """
    if not segments:
        raise ValueError("a road needs at least one segment")
    kinds, starts, lengths, kappas, xs, ys, thetas = [], [], [], [], [], [], []
    x, y, theta, s = (*start_pose, 0.0)
    for kind, length, kappa in segments:
        if length <= 0:
            raise ValueError(f"segment length must be positive, got {length}")
        if kind == STRAIGHT and kappa != 0.0:
            raise ValueError("a straight segment has curvature 0")
        if kind == ARC and kappa == 0.0:
            raise ValueError("an arc segment needs a non-zero curvature")
        kinds.append(kind)
        starts.append(s)
        lengths.append(length)
        kappas.append(kappa)
        xs.append(x)
        ys.append(y)
        thetas.append(theta)
        if kind == STRAIGHT:
            x, y = x + length * np.cos(theta), y + length * np.sin(theta)
        else:
            radius = 1.0 / kappa
            cx, cy = x - radius * np.sin(theta), y + radius * np.cos(theta)
            theta = theta + kappa * length
            x, y = cx + radius * np.sin(theta), cy - radius * np.cos(theta)
        s += length
    if periodic and np.hypot(x - start_pose[0], y - start_pose[1]) > 1e-6 * s:
        raise ValueError("a periodic road must end where it starts")
    arr = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
    return Road(
        kind=np.asarray(kinds, dtype=np.int32),
        start_s=arr(starts),
        length=arr(lengths),
        curvature=arr(kappas),
        x0=arr(xs),
        y0=arr(ys),
        theta0=arr(thetas),
        periodic=periodic,
        n_lanes=n_lanes,
        lane_width=lane_width,
    )


def make_straight(length: float = 10_000.0, n_lanes: int = 3, lane_width: float = 4.0) -> Road:
    """One straight segment, open at both ends (points beyond it extrapolate the line)."""
    return make_road(
        [(STRAIGHT, length, 0.0)], periodic=False, n_lanes=n_lanes, lane_width=lane_width
    )


def make_stadium(
    straight_length: float = 1000.0,
    radius: float = 250.0,
    n_lanes: int = 3,
    lane_width: float = 4.0,
) -> Road:
    """The default circuit: two straights and two left-turning semicircles, ≈ 3571 m.

    Driven counter-clockwise, so the left lanes (d > 0) are the inner ones on the arcs.
    """
    arc = np.pi * radius
    return make_road(
        [
            (STRAIGHT, straight_length, 0.0),
            (ARC, arc, 1.0 / radius),
            (STRAIGHT, straight_length, 0.0),
            (ARC, arc, 1.0 / radius),
        ],
        periodic=True,
        n_lanes=n_lanes,
        lane_width=lane_width,
    )


def _floor_mod(x: jax.Array, period: float) -> jax.Array:
    """x mod period in [0, period), via floor: XLA's `%` (remainder) is ~8x slower on CPU."""
    return x - period * jnp.floor(x / period)


def atan2(y: jax.Array, x: jax.Array) -> jax.Array:
    """atan2 from one `arctan` of min/max plus octant fixes: ~3x faster than XLA:CPU's."""
    ax, ay = jnp.abs(x), jnp.abs(y)
    a = jnp.arctan(jnp.minimum(ax, ay) / jnp.maximum(jnp.maximum(ax, ay), 1e-30))
    a = jnp.where(ay > ax, 0.5 * jnp.pi - a, a)
    a = jnp.where(x < 0, jnp.pi - a, a)
    return jnp.where(y < 0, -a, a)


def wrap_angle(angle: jax.Array) -> jax.Array:
    """Wrap to [-π, π)."""
    return _floor_mod(angle + jnp.pi, 2 * jnp.pi) - jnp.pi


def _tables(road: Road) -> list[dict[str, float]]:
    """Per-segment constants as Python floats, so kernels unroll over the (few) segments.

    A static loop over segments with `jnp.where` chains is several times faster on CPU than
    gathers from a segment table followed by `argmin`.
    """
    rows = []
    for i in range(road.n_segments):
        arc = bool(road.kind[i] == ARC)
        radius = 1.0 / float(road.curvature[i]) if arc else 0.0
        x0, y0, th0 = float(road.x0[i]), float(road.y0[i]), float(road.theta0[i])
        cx, cy = x0 - radius * np.sin(th0), y0 + radius * np.cos(th0)
        rows.append(
            {
                "arc": arc,
                "start_s": float(road.start_s[i]),
                "length": float(road.length[i]),
                "curvature": float(road.curvature[i]),
                "radius": radius,
                "x0": x0,
                "y0": y0,
                "theta0": th0,
                "cos0": float(np.cos(th0)),
                "sin0": float(np.sin(th0)),
                "cx": float(cx),
                "cy": float(cy),
                "half_sweep": 0.5 * float(road.curvature[i] * road.length[i]),
                "phi_mid": (float(np.arctan2(y0 - cy, x0 - cx)) if arc else 0.0)
                + 0.5 * float(road.curvature[i] * road.length[i]),
                # bounds for the nearest-segment score; an open road extrapolates its ends
                "lo": -np.inf if (i == 0 and not road.periodic) else 0.0,
                "hi": np.inf
                if (i == road.n_segments - 1 and not road.periodic)
                else float(road.length[i]),
            }
        )
    return rows


def wrap_s(road: Road, s: jax.Array) -> jax.Array:
    """s modulo the circuit length on a periodic road; unchanged on an open road."""
    return _floor_mod(s, road.total_length) if road.periodic else s


def signed_gap(road: Road, s_from: jax.Array, s_to: jax.Array) -> jax.Array:
    """Signed longitudinal distance s_to − s_from, taken in [−C/2, C/2) on a circuit."""
    ds = s_to - s_from
    if road.periodic:
        c = road.total_length
        ds = ds - c * jnp.floor(ds / c + 0.5)
    return ds


def _segment_lookup(
    road: Road, s: jax.Array, fields: tuple[str, ...]
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """(s local to the segment holding s, that segment's `fields`), elementwise in s."""
    rows = _tables(road)
    s = wrap_s(road, s)
    start = jnp.full_like(s, rows[0]["start_s"])
    vals = {f: jnp.full_like(s, float(rows[0][f])) for f in fields}
    for row in rows[1:]:
        inside = s >= row["start_s"]
        start = jnp.where(inside, row["start_s"], start)
        vals = {f: jnp.where(inside, float(row[f]), vals[f]) for f in fields}
    return s - start, vals


def heading_at(road: Road, s: jax.Array) -> jax.Array:
    """Heading θ(s) of the reference line (and of every lane: the lanes are parallel)."""
    s_loc, v = _segment_lookup(road, s, ("theta0", "curvature"))
    return v["theta0"] + v["curvature"] * s_loc


def to_global(road: Road, s: jax.Array, d: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Frenet (s, d) → global (x, y) and the lane heading θ there. Elementwise in s, d."""
    fields = ("theta0", "curvature", "x0", "y0", "cos0", "sin0", "cx", "cy", "radius", "arc")
    s_loc, v = _segment_lookup(road, s, fields)
    theta = v["theta0"] + v["curvature"] * s_loc
    # straight: p0 + s t + d n
    xs = v["x0"] + s_loc * v["cos0"] - d * v["sin0"]
    ys = v["y0"] + s_loc * v["sin0"] + d * v["cos0"]
    # arc: c + (R − d)(sin θ, −cos θ)
    r = v["radius"] - d
    xa = v["cx"] + r * jnp.sin(theta)
    ya = v["cy"] - r * jnp.cos(theta)
    arc = v["arc"] > 0.5
    return jnp.where(arc, xa, xs), jnp.where(arc, ya, ys), theta


def to_frenet(road: Road, x: jax.Array, y: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Global (x, y) → (s, d, lane heading θ), elementwise.

    Every segment proposes a local (s, d); the one whose clipped reference point is nearest
    (score (s_loc − clip(s_loc))² + d²) wins, by a `where` chain over the static segments.
    """
    best = None
    for row in _tables(road):
        if row["arc"]:
            rx, ry = x - row["cx"], y - row["cy"]
            rho = jnp.sqrt(rx * rx + ry * ry)
            # angle of (rx, ry) from the arc's mid direction, in (−π, π]
            c, s = math.cos(row["phi_mid"]), math.sin(row["phi_mid"])
            phi = atan2(ry * c - rx * s, rx * c + ry * s)
            s_loc = row["radius"] * (phi + row["half_sweep"])
            d = row["radius"] - np.sign(row["radius"]) * rho
        else:
            dx, dy = x - row["x0"], y - row["y0"]
            s_loc = dx * row["cos0"] + dy * row["sin0"]
            d = -dx * row["sin0"] + dy * row["cos0"]
        score = (s_loc - jnp.clip(s_loc, row["lo"], row["hi"])) ** 2 + d * d
        cand = (score, row["start_s"] + s_loc, d, row["theta0"] + row["curvature"] * s_loc)
        if best is None:
            best = cand
        else:
            better = cand[0] < best[0]
            best = tuple(jnp.where(better, c, b) for c, b in zip(cand, best, strict=True))
    _, s, d, theta = best
    return wrap_s(road, s), d, theta


def lane_index(road: Road, d: jax.Array) -> jax.Array:
    """Index of the nearest lane centre, clipped to the road (int32)."""
    k = jnp.round(d / road.lane_width).astype(jnp.int32)
    return jnp.clip(k, 0, road.n_lanes - 1)


def lane_center(road: Road, lane: jax.Array) -> jax.Array:
    """d of lane `lane`'s centre."""
    return lane.astype(jnp.float32) * road.lane_width


def lane_occupancy(road: Road, d: jax.Array, vehicle_width: float) -> jax.Array:
    """[..., n_lanes] bool: the lanes a vehicle body [d − W/2, d + W/2] overlaps.

    A vehicle mid-change is therefore counted in both lanes (docs/highway.md, Traffic).
    """
    centres = jnp.arange(road.n_lanes, dtype=jnp.float32) * road.lane_width
    reach = 0.5 * (road.lane_width + vehicle_width)
    return jnp.abs(d[..., None] - centres) < reach
