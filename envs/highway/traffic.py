"""Traffic: IDM, MOBIL, the rule-based policy and the masked neighbour search.

Vehicles live in N fixed slots with an `active` mask. Neighbours come from a signed periodic
gap Δs_ij = s_j − s_i and a lane-occupancy mask (a vehicle counts in every lane its body
overlaps), reduced with a masked min/max over j of packed (Δs, j) keys: O(N²·K) per env,
which is the cheap route below ~64 vehicles (docs/highway.md). "No vehicle" is a gap of ±BIG.

Kernels are written for one vehicle `i` and `vmap`ped over the slots.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from std3_jax_envs.highway.road import Road, lane_index, lane_occupancy, signed_gap
from std3_jax_envs.highway.vehicle import VehicleConfig, speed_control

BIG = 1.0e4  # sentinel |Δs| (m) for "no vehicle"; larger than half of any circuit used

# Vehicle kinds (one int per slot).
AGENT = 0  # driven by the env's action
CONSTANT = 1  # constant desired speed, holds its lane (the overtaking lead vehicle)
RULE_BASED = 2  # constant desired speed, overtakes slower leaders, keeps right
IDM_MOBIL = 3  # IDM longitudinal + MOBIL lane changes


@struct.dataclass
class IDMParams:
    """Intelligent Driver Model parameters (Treiber et al. 2000).

    In a `TrafficState` each field is either [N] (per vehicle) or a scalar shared by all.

    v0: desired speed; time_headway: T; min_gap: s0; a_max: maximum acceleration;
    b_comfort: comfortable deceleration b; delta: the free-road exponent δ, a static
    Python float shared by all vehicles (an integer δ becomes multiplications, not pow).
    """

    v0: jax.Array
    time_headway: jax.Array
    min_gap: jax.Array
    a_max: jax.Array
    b_comfort: jax.Array
    delta: float = struct.field(pytree_node=False, default=4.0)


@dataclasses.dataclass(frozen=True)
class IDMConfig:
    """IDM defaults (docs/highway.md); v0 is each vehicle's own desired speed."""

    time_headway: float = 1.5
    min_gap: float = 2.0
    a_max: float = 1.5
    b_comfort: float = 2.0
    delta: float = 4.0

    def params(self, v0: jax.Array) -> IDMParams:
        """Parameters with per-vehicle desired speeds v0 ([N]) and shared defaults (scalars).

        Any field may be given per vehicle instead (shape [N]); kernels broadcast.
        """
        scalar = lambda x: jnp.asarray(x, dtype=jnp.float32)  # noqa: E731
        return IDMParams(
            v0=v0,
            time_headway=scalar(self.time_headway),
            min_gap=scalar(self.min_gap),
            a_max=scalar(self.a_max),
            b_comfort=scalar(self.b_comfort),
            delta=float(self.delta),
        )


@dataclasses.dataclass(frozen=True)
class MOBILConfig:
    """MOBIL (Kesting et al. 2007) lane-change parameters.

    Attributes:
      politeness: p.
      threshold: Δa_th (m/s²).
      b_safe: the new follower's deceleration limit (m/s²).
      keep_right_bias: a_bias (m/s²), added to the threshold for a move left and subtracted
        for a move right (Kesting's asymmetric, keep-right rule).
      decision_period: time between decisions (s); each vehicle has its own phase.
        Rounded to a whole number of steps (`decision_steps`).
      changing_tolerance: a vehicle farther than this from its target lane centre (m) is
        still changing lane and takes no new decision.
    """

    politeness: float = 0.2
    threshold: float = 0.2
    b_safe: float = 4.0
    keep_right_bias: float = 0.2
    decision_period: float = 1.0
    changing_tolerance: float = 0.5


@dataclasses.dataclass(frozen=True)
class RuleConfig:
    """The rule-based policy (paper A.3; the paper gives no details, these are ours).

    A rule-based vehicle tracks its desired speed, capped by the safe following speed to its
    leader. It moves left when its leader (within `look_ahead`) is slower than its desired
    speed by more than `dv_threshold` and the left lane is free of such a leader and safe;
    otherwise it moves right whenever the right lane is free and safe (keep right).

    Attributes:
      dv_threshold: Δv (m/s).
      look_ahead: leaders farther than this (bumper gap, m) are ignored.
      reaction_time, decel, min_gap: the safe following speed (see `safe_following_speed`),
        used for car following and for judging a gap safe.
    """

    dv_threshold: float = 2.0
    look_ahead: float = 80.0
    reaction_time: float = 1.0
    decel: float = 4.0
    min_gap: float = 2.0


@struct.dataclass
class TrafficState:
    """Per-slot traffic data, each of shape [N]. Slot 0 is the agent."""

    kind: jax.Array  # int32, AGENT / CONSTANT / RULE_BASED / IDM_MOBIL
    active: jax.Array  # bool
    target_lane: jax.Array  # int32, the lane the lateral controller steers to
    idm: IDMParams  # per-vehicle parameters; idm.v0 is every kind's desired speed


@struct.dataclass
class Neighbours:
    """Per-vehicle, per-lane leader and follower ([N, K] each, or [K] for one vehicle).

    lead_ds > 0 and follow_ds < 0 are centre-to-centre Δs (±BIG when there is none).
    """

    lead_idx: jax.Array
    lead_ds: jax.Array
    follow_idx: jax.Array
    follow_ds: jax.Array


def _power(x: jax.Array, exponent: float) -> jax.Array:
    if float(exponent).is_integer():
        return jax.lax.integer_pow(x, int(exponent))
    return jnp.power(x, exponent)


def idm_free_term(v: jax.Array, p: IDMParams) -> jax.Array:
    """Free-road part of IDM: a_max [1 − (v/v0)^δ]."""
    return p.a_max * (1.0 - _power(jnp.maximum(v, 0.0) / p.v0, p.delta))


def idm_interaction(
    v: jax.Array, v_lead: jax.Array, gap: jax.Array, has_lead: jax.Array, p: IDMParams
) -> jax.Array:
    """Braking part of IDM: a_max (s*/s)², s* = s0 + max(0, vT + vΔv/(2√(a_max b))).

    `gap` is the bumper-to-bumper distance s; it is floored at 1 cm (highway-env's
    `not_zero`), so an overlapping leader gives a very large deceleration. 0 without leader.
    """
    s_star = p.min_gap + jnp.maximum(
        0.0, v * p.time_headway + v * (v - v_lead) / (2.0 * jnp.sqrt(p.a_max * p.b_comfort))
    )
    return jnp.where(has_lead, p.a_max * (s_star / jnp.maximum(gap, 1e-2)) ** 2, 0.0)


def idm_acceleration(
    v: jax.Array, v_lead: jax.Array, gap: jax.Array, has_lead: jax.Array, p: IDMParams
) -> jax.Array:
    """a_IDM = a_max [1 − (v/v0)^δ − (s*/s)²] (Treiber et al. 2000), not clipped."""
    return idm_free_term(v, p) - idm_interaction(v, v_lead, gap, has_lead, p)


def idm_equilibrium_gap(v: jax.Array, p: IDMParams) -> jax.Array:
    """s_e(v) = (s0 + vT)/√(1 − (v/v0)^δ): the gap at which a follower at the leader's speed
    has zero acceleration."""
    return (p.min_gap + v * p.time_headway) / jnp.sqrt(1.0 - _power(v / p.v0, p.delta))


def safe_following_speed(
    gap: jax.Array, v_lead: jax.Array, reaction_time: float, decel: float, min_gap: float
) -> jax.Array:
    """Largest v with a safe braking gap: gap − s0 ≥ v t_r + (v² − v_lead²)/(2b).

    Both vehicles brake at b (the leader from v_lead, the follower after t_r), and the
    follower stops at least s0 behind: v = −b t_r + √((b t_r)² + v_lead² + 2b(gap − s0)).
    Negative (−b t_r) when no speed is safe; callers clip to their speed range.
    """
    b_tr = decel * reaction_time
    arg = b_tr * b_tr + v_lead * v_lead + 2.0 * decel * (gap - min_gap)
    return -b_tr + jnp.sqrt(jnp.maximum(arg, 0.0))


def _key_layout(n: int) -> tuple[int, float]:
    """(index bits, Δs quantum) of the packed (Δs, j) int32 keys used by `neighbours_row`."""
    bits = max(1, (n - 1).bit_length())
    quantum = max(1e-3, 2.0 * BIG * (1 << bits) / 2**31)
    return bits, quantum


def _reduce_minor(x: jax.Array, reduce, combine, fill) -> jax.Array:
    """Reduce the last axis in chunks of 32: XLA:CPU vectorises a minor-axis reduction only
    up to 32 elements (beyond that it is ~7x slower per element), so longer rows are first
    folded elementwise, chunk by chunk, with `combine`."""
    n = x.shape[-1]
    if n <= 32:
        return reduce(x, axis=-1)
    padded = -(-n // 32) * 32
    x = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, padded - n)], constant_values=fill)
    acc = x[..., :32]
    for c in range(1, padded // 32):
        acc = combine(acc, x[..., 32 * c : 32 * (c + 1)])
    return reduce(acc, axis=-1)


def neighbours_row(
    i: jax.Array,
    ds_row: jax.Array,
    occupancy: jax.Array,
    valid: jax.Array,
    clamp: bool = True,
) -> Neighbours:
    """Leader and follower of vehicle i in every lane (one vehicle's kernel).

    Each candidate is packed into one int32 key, round(Δs/q)·2^b + j (q = 1 mm up to 64
    slots), so a single integer min/max gives both the nearest Δs and its slot; XLA's float
    argmin is several times slower on CPU. Returned Δs are therefore quantised to q.

    Args:
      i: the vehicle's slot (ties Δs = 0 count as ahead when j > i).
      ds_row: [N] signed Δs from vehicle i to every vehicle j.
      occupancy: [N, K] lanes each vehicle overlaps.
      valid: [N] the candidates (active and j ≠ i).
      clamp: clip Δs to ±BIG before packing (needed when |Δs| can exceed BIG, e.g. on an
        open road). Off for circuits shorter than 2·BIG: the clip, fused into the
        reductions, makes them ~4x slower on XLA:CPU.
    """
    n = ds_row.shape[0]
    bits, quantum = _key_layout(n)
    j = jnp.arange(n, dtype=jnp.int32)
    ahead = (ds_row > 0) | ((ds_row == 0) & (j > i))
    ds_q = jnp.clip(ds_row, -BIG, BIG) if clamp else ds_row
    q = jnp.floor(ds_q * (1.0 / quantum) + 0.5).astype(jnp.int32)
    key = q * (1 << bits) + j  # [N]
    cand = valid[None, :] & occupancy.T  # [K, N]
    none = jnp.int32(2**31 - 1)
    lead_key = _reduce_minor(jnp.where(cand & ahead, key, none), jnp.min, jnp.minimum, none)
    follow_key = _reduce_minor(jnp.where(cand & ~ahead, key, -none), jnp.max, jnp.maximum, -none)
    mask = (1 << bits) - 1

    def decode(k: jax.Array, absent: float) -> tuple[jax.Array, jax.Array]:
        present = jnp.abs(k) != none
        ds = jnp.where(present, (k >> bits).astype(jnp.float32) * quantum, absent)
        return (k & mask).astype(jnp.int32), ds

    lead_idx, lead_ds = decode(lead_key, BIG)
    follow_idx, follow_ds = decode(follow_key, -BIG)
    return Neighbours(lead_idx, lead_ds, follow_idx, follow_ds)


def _needs_clamp(road: Road) -> bool:
    """Whether |Δs| can exceed BIG on this road (then `neighbours_row` must clip it)."""
    return not road.periodic or 0.5 * road.total_length >= BIG


def find_neighbours(
    road: Road, s: jax.Array, d: jax.Array, active: jax.Array, vcfg: VehicleConfig
) -> Neighbours:
    """Neighbours of every slot ([N, K] fields) from the masked N×N gap matrix."""
    n = s.shape[0]
    occupancy = lane_occupancy(road, d, vcfg.width) & active[:, None]
    idx = jnp.arange(n)

    def row(i: jax.Array, s_i: jax.Array) -> Neighbours:
        ds_row = signed_gap(road, s_i, s)
        return neighbours_row(i, ds_row, occupancy, active & (idx != i), _needs_clamp(road))

    return jax.vmap(row)(idx, s)


def ego_neighbours(
    road: Road, s: jax.Array, d: jax.Array, active: jax.Array, vcfg: VehicleConfig, i: int = 0
) -> Neighbours:
    """Neighbours of slot i alone ([K] fields): one row of the gap matrix."""
    occupancy = lane_occupancy(road, d, vcfg.width) & active[:, None]
    valid = active & (jnp.arange(s.shape[0]) != i)
    ds_row = signed_gap(road, s[i], s)
    return neighbours_row(jnp.int32(i), ds_row, occupancy, valid, _needs_clamp(road))


def leader_over_lanes(
    occupied: jax.Array, lead_idx: jax.Array, lead_ds: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The nearest leader in any lane the vehicle occupies: (slot, Δs). Inputs are [K]."""
    ds = jnp.where(occupied, lead_ds, BIG)
    k = jnp.argmin(ds)
    return lead_idx[k], ds[k]


@struct.dataclass
class LaneView:
    """What one vehicle sees of lane k's leader and follower ([K] per field).

    Gathered once per step from `Neighbours` so that the decision kernels below are pure
    arithmetic (no gathers). Absent vehicles have Δs = ±BIG.
    """

    lead_ds: jax.Array
    lead_v: jax.Array
    follow_ds: jax.Array
    follow_v: jax.Array
    follow_idm: IDMParams


def lane_view(nb: Neighbours, v: jax.Array, params: IDMParams) -> LaneView:
    """Gather leader/follower speeds and the followers' IDM parameters ([N, K] fields).

    IDM parameters that are scalars (shared by all vehicles) are passed through ungathered;
    per-vehicle ones ([N]) are gathered. Gathers dominate this step's cost on CPU.
    """
    follow_idm = jax.tree.map(lambda x: x[nb.follow_idx] if x.ndim else x, params)
    return LaneView(
        lead_ds=nb.lead_ds,
        lead_v=v[nb.lead_idx],
        follow_ds=nb.follow_ds,
        follow_v=v[nb.follow_idx],
        follow_idm=follow_idm,
    )


def _lane(view: LaneView, k: jax.Array) -> LaneView:
    return jax.tree.map(lambda x: x[k] if x.ndim else x, view)


def mobil_target_lane(
    lane: jax.Array,
    v_i: jax.Array,
    p_i: IDMParams,
    view: LaneView,
    cfg: MOBILConfig,
    n_lanes: int,
    length: float,
) -> jax.Array:
    """MOBIL decision of one vehicle c: the lane to change to (or its own lane).

    Change to lane k' when ã_c − a_c + p[(ã_n − a_n) + (ã_o − a_o)] > Δa_th ± a_bias and the
    new follower's ã_n ≥ −b_safe (Kesting et al. 2007); n is the new follower in k', o the
    old follower, and ã the accelerations after the change. When both sides qualify, the
    larger margin over the threshold wins.

    Args:
      lane: the vehicle's lane; v_i, p_i: its speed and IDM parameters.
      view: its `LaneView` ([K] fields).
      cfg: MOBIL parameters; n_lanes: K; length: vehicle length (gap = Δs − length).
    """
    # ã − a of one vehicle only changes its braking term (its speed, so its free-road term,
    # is the same before and after), so only the interaction terms are evaluated.
    cur = _lane(view, lane)
    has_lc, has_fc = cur.lead_ds < 0.5 * BIG, cur.follow_ds > -0.5 * BIG
    b_c = idm_interaction(v_i, cur.lead_v, cur.lead_ds - length, has_lc, p_i)
    b_o = idm_interaction(cur.follow_v, v_i, -cur.follow_ds - length, True, cur.follow_idm)
    bt_o = idm_interaction(
        cur.follow_v, cur.lead_v, cur.lead_ds - cur.follow_ds - length, has_lc, cur.follow_idm
    )
    old_term = jnp.where(has_fc, b_o - bt_o, 0.0)  # ã_o − a_o

    def side(direction: int) -> jax.Array:
        k = lane + direction
        new = _lane(view, jnp.clip(k, 0, n_lanes - 1))
        has_ln, has_fn = new.lead_ds < 0.5 * BIG, new.follow_ds > -0.5 * BIG
        bt_c = idm_interaction(v_i, new.lead_v, new.lead_ds - length, has_ln, p_i)
        b_n = idm_interaction(
            new.follow_v, new.lead_v, new.lead_ds - new.follow_ds - length, has_ln, new.follow_idm
        )
        bt_n = idm_interaction(new.follow_v, v_i, -new.follow_ds - length, True, new.follow_idm)
        at_n = idm_free_term(new.follow_v, new.follow_idm) - bt_n
        new_term = jnp.where(has_fn, b_n - bt_n, 0.0)  # ã_n − a_n
        gain = b_c - bt_c + cfg.politeness * (new_term + old_term)  # ã_c − a_c + p(...)
        safe = ~has_fn | (at_n >= -cfg.b_safe)
        margin = gain - (cfg.threshold + direction * cfg.keep_right_bias)
        ok = (k >= 0) & (k < n_lanes) & safe & (margin > 0)
        return jnp.where(ok, margin, -jnp.inf)

    m_l, m_r = side(+1), side(-1)
    go_left = m_l > jnp.maximum(m_r, 0.0)
    go_right = ~go_left & (m_r > 0)
    return jnp.where(go_left, lane + 1, jnp.where(go_right, lane - 1, lane)).astype(jnp.int32)


def rule_based_target_lane(
    lane: jax.Array,
    v_i: jax.Array,
    v0_i: jax.Array,
    view: LaneView,
    cfg: RuleConfig,
    n_lanes: int,
    length: float,
) -> jax.Array:
    """Rule-based lane decision of one vehicle (see `RuleConfig`); inputs as in MOBIL."""

    def lane_state(k: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(lane k is free of a slow leader, moving into lane k is safe)."""
        exists = (k >= 0) & (k < n_lanes)
        other = _lane(view, jnp.clip(k, 0, n_lanes - 1))
        front_gap, rear_gap = other.lead_ds - length, -other.follow_ds - length
        has_l, has_f = other.lead_ds < 0.5 * BIG, other.follow_ds > -0.5 * BIG
        slow = has_l & (front_gap < cfg.look_ahead) & (v0_i - other.lead_v > cfg.dv_threshold)
        v_front = safe_following_speed(
            front_gap, other.lead_v, cfg.reaction_time, cfg.decel, cfg.min_gap
        )
        v_rear = safe_following_speed(rear_gap, v_i, cfg.reaction_time, cfg.decel, cfg.min_gap)
        safe_front = (front_gap > cfg.min_gap) & (v_front >= v_i)
        safe_rear = (rear_gap > cfg.min_gap) & (v_rear >= other.follow_v)
        safe = (~has_l | safe_front) & (~has_f | safe_rear)
        return exists & ~slow, exists & safe

    free_c, _ = lane_state(lane)
    free_l, safe_l = lane_state(lane + 1)
    free_r, safe_r = lane_state(lane - 1)
    go_left = ~free_c & free_l & safe_l
    go_right = ~go_left & free_r & safe_r
    return jnp.where(go_left, lane + 1, jnp.where(go_right, lane - 1, lane)).astype(jnp.int32)


def decision_steps(mobil: MOBILConfig, vcfg: VehicleConfig) -> int:
    """Steps between two lane decisions of one vehicle."""
    return max(1, round(mobil.decision_period / vcfg.dt))


def traffic_commands(
    road: Road,
    d: jax.Array,
    v: jax.Array,
    traffic: TrafficState,
    nb: Neighbours,
    step_count: jax.Array,
    vcfg: VehicleConfig,
    mobil: MOBILConfig,
    rule: RuleConfig,
) -> tuple[jax.Array, jax.Array]:
    """Acceleration commands and target lanes of every slot ([N] each).

    The agent's slot gets placeholders (the env overrides them). Each vehicle takes a lane
    decision every `decision_period`, slot i at the steps t ≡ i (mod period) (the slots are
    randomly placed, so the phases are random, like highway-env's per-vehicle timers), and
    never while changing lane.
    """
    lane = lane_index(road, d)
    occupied = lane_occupancy(road, d, vcfg.width)
    lead, lead_ds = jax.vmap(leader_over_lanes)(occupied, nb.lead_idx, nb.lead_ds)
    has_lead = lead_ds < 0.5 * BIG
    gap, v_lead = lead_ds - vcfg.length, v[lead]
    p = traffic.idm

    a_idm = idm_acceleration(v, v_lead, gap, has_lead, p)
    v_follow = safe_following_speed(gap, v_lead, rule.reaction_time, rule.decel, rule.min_gap)
    a_rule = speed_control(v, jnp.minimum(p.v0, v_follow), vcfg)
    a_const = speed_control(v, p.v0, vcfg)
    is_idm, is_rule = traffic.kind == IDM_MOBIL, traffic.kind == RULE_BASED
    accel = jnp.where(is_idm, a_idm, jnp.where(is_rule, a_rule, a_const))
    accel = jnp.clip(accel, vcfg.acc_min, vcfg.acc_max)

    # Slot i decides at the steps t ≡ i (mod period): only ⌈N/period⌉ slots per step, so
    # MOBIL and the rule-based policy are evaluated for those rows alone.
    n = d.shape[0]
    period = decision_steps(mobil, vcfg)
    rows = step_count % period + period * jnp.arange(-(-n // period))
    valid = rows < n
    rows_c = jnp.minimum(rows, n - 1)
    nb_rows = jax.tree.map(lambda x: x[rows_c], nb)
    p_rows = jax.tree.map(lambda x: x[rows_c] if x.ndim else x, p)
    view = lane_view(nb_rows, v, p)
    lane_r, v_r, d_r, kind_r = lane[rows_c], v[rows_c], d[rows_c], traffic.kind[rows_c]
    old_r = traffic.target_lane[rows_c]
    kw = {"n_lanes": road.n_lanes, "length": vcfg.length}
    axes = lambda tree: jax.tree.map(lambda x: 0 if x.ndim else None, tree)  # noqa: E731
    lane_mobil = jax.vmap(
        lambda *a: mobil_target_lane(*a, mobil, **kw), in_axes=(0, 0, axes(p_rows), axes(view))
    )(lane_r, v_r, p_rows, view)
    lane_rule = jax.vmap(
        lambda *a: rule_based_target_lane(*a, rule, **kw), in_axes=(0, 0, 0, axes(view))
    )(lane_r, v_r, p_rows.v0 if p.v0.ndim else jnp.full_like(v_r, p.v0), view)
    changing = jnp.abs(d_r - old_r * road.lane_width) > mobil.changing_tolerance
    decides = (kind_r == IDM_MOBIL) | (kind_r == RULE_BASED)
    decide = valid & traffic.active[rows_c] & decides & ~changing
    new_lane = jnp.where(kind_r == IDM_MOBIL, lane_mobil, lane_rule)
    new_r = jnp.where(decide, new_lane, old_r)
    target = traffic.target_lane.at[jnp.where(valid, rows, n)].set(new_r, mode="drop")
    return accel, target.astype(jnp.int32)
