"""The agent's interface: action mapping, safety check, observation and reward (A.3, A.4).

Action a ∈ [−1, 1]² maps linearly to (v_des ∈ [0, v_limit], d_des ∈ [0, (K − 1)·w]): a
desired longitudinal speed and an absolute desired lateral position.

Observation layout (float32, `OBS_SIZE` = 38 entries, each about in [−1, 1]):

| index | content |
| --- | --- |
| 0, 1 | ego road-frame velocity (v_s, v_d)/30, with v_s = v cos(ψ − θ), v_d = v sin(ψ − θ) |
| 2, 3, 4 | offsets d − d_lane to the current, left and right lane centres, / w |
| 5 | heading error ψ − θ (rad, wrapped) |
| 6, 7 | left lane exists, right lane exists (1/0) |
| 8 + 5m … 12 + 5m | neighbour slot m: [presence, Δs/150, Δd/w, Δv_s/30, Δv_d/30] |

Neighbour slots m = 0..5 are (right front, right rear, current front, current rear, left
front, left rear); lanes are relative to the ego's nearest lane. A slot is empty (presence 0,
Δs = ±1, zeros elsewhere) when the lane does not exist or its nearest vehicle is farther than
150 m. Δ = neighbour − ego; velocities ignore the slip angle, as highway-env's do.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from std3_jax_envs.highway.road import Road, lane_center, lane_index, lane_occupancy, signed_gap
from std3_jax_envs.highway.traffic import BIG, Neighbours, leader_over_lanes, safe_following_speed
from std3_jax_envs.highway.vehicle import VehicleConfig

OBS_EGO = 8
OBS_NEIGHBOUR = 5
N_NEIGHBOUR_SLOTS = 6
OBS_SIZE = OBS_EGO + OBS_NEIGHBOUR * N_NEIGHBOUR_SLOTS
OBS_RANGE = 150.0  # Δs scale and sensing range (m)
V_SCALE = 30.0


@dataclasses.dataclass(frozen=True)
class SafetyConfig:
    """The safety check's box of safe actions (paper A.3, after Nagesh Rao et al.).

    Longitudinal: v_des ≤ the safe following speed to the leader (`safe_following_speed`
    with reaction time t_r, deceleration b and standstill gap s0). Lateral: a vehicle
    alongside (its Δs inside a window of L + s0 plus the closing speed times
    `lane_change_time`) bounds d_des to at least one lane width w away from it, never closer
    than the ego's own current d (so the box is never empty).
    """

    enabled: bool = True
    reaction_time: float = 0.6
    decel: float = 4.0
    min_gap: float = 2.0
    lane_change_time: float = 1.5


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Reward weights and thresholds (A.4); r = Σ w_i r_i / Σ w_i lies in [−1, 0].

    Attributes:
      w_F, w_V, w_C, w_R, w_S: weights of the frontal, velocity, centre, right and
        smoothness terms.
      v_target: the speed limit the velocity term rewards (m/s).
      min_gap, time_headway: the frontal-distance threshold s0 + vT (also the gaps that make
        the lane to the right "free").
      crash_reward: r on a collision or when leaving the road (the episode terminates).
    """

    w_F: float = 1.0
    w_V: float = 1.0
    w_C: float = 1.0
    w_R: float = 1.0
    w_S: float = 0.0
    v_target: float = 30.0
    min_gap: float = 2.0
    time_headway: float = 1.5
    crash_reward: float = -1.0

    def __post_init__(self):
        weights = (self.w_F, self.w_V, self.w_C, self.w_R, self.w_S)
        if min(weights) < 0 or sum(weights) <= 0:
            raise ValueError(f"reward weights must be ≥ 0 with a positive sum, got {weights}")
        if self.w_F + self.w_V + self.w_C + self.w_R <= 0:
            raise ValueError("at least one of w_F, w_V, w_C, w_R must be positive")


def action_to_references(
    action: jax.Array, v_limit: float, d_max: float
) -> tuple[jax.Array, jax.Array]:
    """a ∈ [−1, 1]² → (v_des ∈ [0, v_limit], d_des ∈ [0, d_max])."""
    return 0.5 * (action[0] + 1.0) * v_limit, 0.5 * (action[1] + 1.0) * d_max


def references_to_action(
    v_des: jax.Array, d_des: jax.Array, v_limit: float, d_max: float
) -> jax.Array:
    """Inverse of `action_to_references`."""
    return jnp.stack([2.0 * v_des / v_limit - 1.0, 2.0 * d_des / d_max - 1.0])


def safe_action_box(
    road: Road,
    s: jax.Array,
    d: jax.Array,
    v: jax.Array,
    active: jax.Array,
    ego_nb: Neighbours,
    cfg: SafetyConfig,
    vcfg: VehicleConfig,
    v_limit: float,
) -> tuple[jax.Array, jax.Array]:
    """(low, high), each [2], of the axis-aligned box of safe normalised actions for slot 0."""
    d_max = road.d_max - 0.5 * road.lane_width
    occupied = lane_occupancy(road, d[0], vcfg.width)
    lead, lead_ds = leader_over_lanes(occupied, ego_nb.lead_idx, ego_nb.lead_ds)
    v_safe = safe_following_speed(
        lead_ds - vcfg.length, v[lead], cfg.reaction_time, cfg.decel, cfg.min_gap
    )
    v_hi = jnp.clip(jnp.where(lead_ds < 0.5 * BIG, v_safe, v_limit), 0.0, v_limit)

    ds = signed_gap(road, s[0], s)
    dd = d - d[0]
    front_window = vcfg.length + cfg.min_gap + jnp.maximum(v[0] - v, 0.0) * cfg.lane_change_time
    rear_window = vcfg.length + cfg.min_gap + jnp.maximum(v - v[0], 0.0) * cfg.lane_change_time
    near = jnp.where(ds >= 0, ds < front_window, -ds < rear_window)
    others = active & (jnp.arange(s.shape[0]) > 0)
    alongside = others & near
    left_bound = jnp.min(jnp.where(alongside & (dd >= 0), d - road.lane_width, jnp.inf))
    right_bound = jnp.max(jnp.where(alongside & (dd <= 0), d + road.lane_width, -jnp.inf))
    d_ref = jnp.clip(d[0], 0.0, d_max)
    d_hi = jnp.clip(left_bound, d_ref, d_max)
    d_lo = jnp.clip(right_bound, 0.0, d_ref)
    low = references_to_action(jnp.float32(0.0), d_lo, v_limit, d_max)
    high = references_to_action(v_hi, d_hi, v_limit, d_max)
    return jnp.clip(low, -1.0, 1.0), jnp.clip(high, -1.0, 1.0)  # float32 round-off


def road_frame_velocity(
    v: jax.Array, psi: jax.Array, theta: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """(v_s, v_d): speed along and across the lane, ignoring the slip angle."""
    return v * jnp.cos(psi - theta), v * jnp.sin(psi - theta)


def observe(
    road: Road,
    s: jax.Array,
    d: jax.Array,
    v_s: jax.Array,
    v_d: jax.Array,
    heading_error: jax.Array,
    ego_nb: Neighbours,
) -> jax.Array:
    """The agent's observation (layout in the module docstring); inputs are [N] slot arrays."""
    w = road.lane_width
    lane = lane_index(road, d[0])
    d_lane = lane_center(road, lane)
    has_left = lane + 1 < road.n_lanes
    has_right = lane > 0
    ego = jnp.stack(
        [
            v_s[0] / V_SCALE,
            v_d[0] / V_SCALE,
            (d[0] - d_lane) / w,
            (d[0] - d_lane - w) / w,
            (d[0] - d_lane + w) / w,
            heading_error,
            has_left.astype(jnp.float32),
            has_right.astype(jnp.float32),
        ]
    )

    def slot(k: jax.Array, idx: jax.Array, ds: jax.Array, sign: float) -> jax.Array:
        exists = (k >= 0) & (k < road.n_lanes)
        present = exists & (jnp.abs(ds) < OBS_RANGE)
        feat = jnp.stack(
            [
                jnp.float32(1.0),
                ds / OBS_RANGE,
                (d[idx] - d[0]) / w,
                (v_s[idx] - v_s[0]) / V_SCALE,
                (v_d[idx] - v_d[0]) / V_SCALE,
            ]
        )
        empty = jnp.array([0.0, sign, 0.0, 0.0, 0.0], dtype=jnp.float32)
        return jnp.where(present, feat, empty)

    slots = []
    for offset in (-1, 0, 1):  # right, current, left
        k = lane + offset
        kc = jnp.clip(k, 0, road.n_lanes - 1)
        slots.append(slot(k, ego_nb.lead_idx[kc], ego_nb.lead_ds[kc], 1.0))
        slots.append(slot(k, ego_nb.follow_idx[kc], ego_nb.follow_ds[kc], -1.0))
    return jnp.concatenate([ego, *slots]).astype(jnp.float32)


def reward_terms(
    road: Road,
    d: jax.Array,
    v: jax.Array,
    v_s: jax.Array,
    ego_nb: Neighbours,
    prev_action: jax.Array,
    action: jax.Array,
    cfg: RewardConfig,
    vcfg: VehicleConfig,
) -> dict[str, jax.Array]:
    """The reward components of A.4, each in [−1, 0], for slot 0 after a step.

    r_V = −clip(|v_s − v_target|/v_target, 0, 1); r_F = −clip(1 − gap/(s0 + vT), 0, 1) to the
    leader in any lane the ego overlaps; r_C = −min(1, |d − d_lane|/(w/2)); r_R = −1 when a
    lane to the right exists and is free (front gap > s0 + vT, rear gap > s0 + v_rear T);
    r_S = −clip(ρ_norm(a_{t−1}, a_t), 0, 1) with ρ_norm = Σ_i ((a_{t−1,i} − a_{t,i})/Δa_i)² and
    Δa_i = 2 (eq. 4, normalised P), on the executed actions.
    """
    w = road.lane_width
    v0 = v[0]
    r_v = -jnp.clip(jnp.abs(v_s[0] - cfg.v_target) / cfg.v_target, 0.0, 1.0)

    occupied = lane_occupancy(road, d[0], vcfg.width)
    _, lead_ds = leader_over_lanes(occupied, ego_nb.lead_idx, ego_nb.lead_ds)
    threshold = cfg.min_gap + v0 * cfg.time_headway
    r_f = -jnp.clip(1.0 - (lead_ds - vcfg.length) / threshold, 0.0, 1.0)

    lane = lane_index(road, d[0])
    r_c = -jnp.minimum(1.0, jnp.abs(d[0] - lane_center(road, lane)) / (0.5 * w))

    right = jnp.maximum(lane - 1, 0)
    front_gap = ego_nb.lead_ds[right] - vcfg.length
    rear_gap = -ego_nb.follow_ds[right] - vcfg.length
    v_rear = v[ego_nb.follow_idx[right]]
    free = (front_gap > threshold) & (rear_gap > cfg.min_gap + v_rear * cfg.time_headway)
    r_r = -jnp.where((lane > 0) & free, 1.0, 0.0)

    rho = jnp.sum(((prev_action - action) / 2.0) ** 2)
    r_s = -jnp.clip(rho, 0.0, 1.0)
    return {"r_F": r_f, "r_V": r_v, "r_C": r_c, "r_R": r_r, "r_S": r_s}


def combine_rewards(
    terms: dict[str, jax.Array], cfg: RewardConfig, w_S: jax.Array | float | None = None
) -> tuple[jax.Array, jax.Array]:
    """(r, performance): r = Σ w_i r_i / Σ w_i (App. A.4), and the same without r_S
    (sec. 5.3). `w_S` (may be traced) replaces `cfg.w_S`: the reward-penalty baseline."""
    w_S = cfg.w_S if w_S is None else w_S
    weights = {"r_F": cfg.w_F, "r_V": cfg.w_V, "r_C": cfg.w_C, "r_R": cfg.w_R}
    perf_total = sum(weights.values())
    perf_sum = sum(weights[k] * terms[k] for k in weights)
    r = (perf_sum + w_S * terms["r_S"]) / (perf_total + w_S)
    return r, perf_sum / perf_total
