"""The highway environments: `highway_overtaking` and `highway_driving` (paper 3, 5.1, 5.3).

One `HighwayEnv` (a `brax.envs.Env`) serves both; the scenario only picks the road, the
traffic and the reward weights. The env is one instance without a time limit: `envs.make`
adds brax's `EpisodeWrapper` (600 / 5000 steps, a truncation), and the caller vmaps.

Per step: neighbour search on the current state → safety check of the agent's action →
traffic decisions (IDM/MOBIL, rule-based, constant) → low-level controllers → one RK4 step of
every vehicle → Frenet projection → termination, reward and observation of the new state.

`State.info` carries `requested_action`, `executed_action` (the one whose roughness is
measured), and the safe box `safe_low`, `safe_high` (all [2], normalised). `State.metrics`
carries the scalar reward terms r_F, r_V, r_C, r_R, r_S, `performance` (the reward without
r_S, the paper's sec. 5.3 metric), `collision`, `offroad`, `speed` and `lane_changes` (the
number of traffic vehicles that started a lane change this step).

Choices where docs/highway.md is silent (highway-env's conventions unless said otherwise):
- Collision: the agent's and another vehicle's bodies overlap as boxes aligned with the road
  (|Δs| < L and |Δd| < W), which ignores the small heading errors; highway-env intersects
  rotated rectangles. Traffic–traffic contacts are not simulated (the traffic models avoid
  them; the 5000-step test checks that none occur).
- Slots: the agent is slot 0; slots are padded to a multiple of 8 (`padded_slots`) for
  speed, and inactive slots are parked motionless at s = 0 and ignored everywhere.
- Reset: overtaking puts the agent at s = 0 in lane 0 and the lead vehicle `lead_gap_range`
  ahead in lane 0; driving puts the agent at s = 0 in lane 0 and the traffic in distinct
  random (cell, lane) slots no closer than `reset_clear` to the agent. Traffic starts at
  90–100 % of its desired speed, v0 ~ U(25.5, 31.5) m/s (slightly around the 30 m/s limit),
  half IDM+MOBIL and half rule-based.
- Lane change decisions are taken every 1 s, slot i at steps t ≡ i (mod 10); the slots are
  placed at random, so this acts as highway-env's per-vehicle `LANE_CHANGE_DELAY` timer.
- The overtaking scenario's safety check is off by default, as the paper only mentions it
  for the driving task; `safety=True` turns it on.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct

from std3_jax_envs.highway import agent as agent_lib
from std3_jax_envs.highway import traffic as traffic_lib
from std3_jax_envs.highway.road import (
    Road,
    heading_at,
    make_stadium,
    make_straight,
    signed_gap,
    to_frenet,
    to_global,
    wrap_angle,
    wrap_s,
)
from std3_jax_envs.highway.traffic import (
    AGENT,
    CONSTANT,
    IDM_MOBIL,
    RULE_BASED,
    IDMConfig,
    MOBILConfig,
    RuleConfig,
    TrafficState,
)
from std3_jax_envs.highway.vehicle import (
    VehicleConfig,
    VehicleState,
    lateral_slip,
    speed_control,
    step_vehicle_slip,
)


@struct.dataclass
class Frenet:
    """Road-frame pose of every slot: s, d and the lane heading θ at s ([N] each)."""

    s: jax.Array
    d: jax.Array
    theta: jax.Array


@struct.dataclass
class HighwayState:
    """The whole simulator state (brax `State.pipeline_state`). Slot 0 is the agent.

    Attributes:
      vehicles: global bicycle-model state, [N] per field.
      frenet: the same vehicles in road coordinates.
      traffic: kinds, active mask, target lanes and IDM parameters.
      prev_action: the executed action of the previous step, [2] (for r_S).
      step_count: steps since reset (int32).
    """

    vehicles: VehicleState
    frenet: Frenet
    traffic: TrafficState
    prev_action: jax.Array
    step_count: jax.Array


@dataclasses.dataclass(frozen=True)
class HighwayConfig:
    """Everything that defines a highway scenario (all static; `make_*` take overrides).

    Attributes:
      scenario: "overtaking" (straight road, one slow lead vehicle) or "driving" (circuit).
      n_traffic: traffic slots (overtaking: the lead vehicle only, so 1).
      safety: whether the safety check projects the action onto the safe box.
      v_limit: the speed limit, also the top of v_des (m/s).
      road_length: length of the straight road (overtaking).
      straight_length, arc_radius: the stadium circuit (driving).
      n_lanes, lane_width: the cross-section.
      idm_fraction: share of IDM+MOBIL vehicles (the rest are rule-based) in driving.
      desired_speed_range: traffic desired speeds v0 ~ U(range) (m/s), around the limit.
      ego_speed_range: initial agent speed ~ U(range).
      lead_speed: the overtaking lead vehicle's constant speed.
      lead_gap_range: its initial centre distance ahead of the agent ~ U(range) (m).
      reset_cell: traffic starts in distinct cells of this length per lane (m), jittered by
        ±(reset_cell − length − reset_min_gap)/2, so no two vehicles overlap at reset.
      reset_min_gap: the smallest bumper gap at reset (m).
      reset_clear: no traffic starts within this |Δs| of the agent (m).
      reward, safety_params, vehicle, idm, mobil, rule: the sub-configs.
    """

    scenario: str = "driving"
    n_traffic: int = 20
    safety: bool = True
    v_limit: float = 30.0
    road_length: float = 10_000.0
    straight_length: float = 1000.0
    arc_radius: float = 250.0
    n_lanes: int = 3
    lane_width: float = 4.0
    idm_fraction: float = 0.5
    desired_speed_range: tuple[float, float] = (25.5, 31.5)
    ego_speed_range: tuple[float, float] = (20.0, 25.0)
    lead_speed: float = 20.0
    lead_gap_range: tuple[float, float] = (40.0, 70.0)
    reset_cell: float = 30.0
    reset_min_gap: float = 5.0
    reset_clear: float = 60.0
    reward: agent_lib.RewardConfig = agent_lib.RewardConfig()
    safety_params: agent_lib.SafetyConfig = agent_lib.SafetyConfig()
    vehicle: VehicleConfig = VehicleConfig()
    idm: IDMConfig = IDMConfig()
    mobil: MOBILConfig = MOBILConfig()
    rule: RuleConfig = RuleConfig()

    def __post_init__(self):
        if self.scenario not in ("overtaking", "driving"):
            raise ValueError(f"scenario must be 'overtaking' or 'driving', got {self.scenario!r}")
        if self.n_traffic < 0:
            raise ValueError(f"n_traffic must be ≥ 0, got {self.n_traffic}")
        if self.scenario == "overtaking" and self.n_traffic != 1:
            raise ValueError("highway_overtaking has exactly one (lead) traffic vehicle")
        if self.reset_cell < self.vehicle.length + self.reset_min_gap:
            raise ValueError("reset_cell must exceed the vehicle length plus reset_min_gap")


def padded_slots(n: int) -> int:
    """Slot count for n vehicles: rounded up to a multiple of 8 above 4 vehicles.

    The neighbour search reduces over a minor axis of N slots; XLA:CPU vectorises it only
    when N is a multiple of the SIMD width, which makes 24 slots ~3x faster than 21.
    """
    return n if n <= 4 else -(-n // 8) * 8


class HighwayEnv(Env):
    """Vectorisable highway simulator behind the brax `Env` interface (see module doc)."""

    def __init__(self, config: HighwayConfig):
        self.config = config
        cfg = config
        if cfg.scenario == "overtaking":
            self.road: Road = make_straight(cfg.road_length, cfg.n_lanes, cfg.lane_width)
        else:
            self.road = make_stadium(
                cfg.straight_length, cfg.arc_radius, cfg.n_lanes, cfg.lane_width
            )
        self.n_slots = padded_slots(1 + cfg.n_traffic)
        self.d_max = (cfg.n_lanes - 1) * cfg.lane_width  # the top of d_des
        if cfg.scenario == "driving":
            n_long = int(self.road.total_length // cfg.reset_cell)
            cells = [
                (c, k)
                for c in range(n_long)
                for k in range(cfg.n_lanes)
                if min(c, n_long - c) * cfg.reset_cell >= cfg.reset_clear
            ]
            if len(cells) < cfg.n_traffic:
                raise ValueError(
                    f"{cfg.n_traffic} traffic vehicles do not fit on the circuit at reset "
                    f"({len(cells)} cells of {cfg.reset_cell} m); lower n_traffic or reset_cell"
                )
            self._cells = np.asarray(cells, dtype=np.int32)
            self._cell_length = self.road.total_length / n_long

    # ----- brax Env interface -------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        return agent_lib.OBS_SIZE

    @property
    def action_size(self) -> int:
        return 2

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        high = np.ones((2,), dtype=np.float32)
        return -high, high

    @property
    def backend(self) -> str:
        return "jax"

    def reset(self, rng: jax.Array) -> State:
        return self.reset_with(rng, jnp.int32(self.config.n_traffic))

    def reset_with(self, rng: jax.Array, n_active: jax.Array) -> State:
        """Reset with only the first `n_active` traffic slots active (traced, ≤ n_traffic)."""
        hs = self._initial_state(rng, n_active)
        return self._make_state(
            hs,
            agent_lib.references_to_action(
                hs.vehicles.v[0], hs.frenet.d[0], self.config.v_limit, self.d_max
            ),
        )

    def step(self, state: State, action: jax.Array) -> State:
        cfg, road, vcfg = self.config, self.road, self.config.vehicle
        chex.assert_shape(action, (2,))
        hs: HighwayState = state.pipeline_state
        veh, fr, tr = hs.vehicles, hs.frenet, hs.traffic
        active = tr.active

        nb = traffic_lib.find_neighbours(road, fr.s, fr.d, active, vcfg)
        ego_nb = jax.tree.map(lambda x: x[0], nb)

        requested = jnp.clip(action.astype(jnp.float32), -1.0, 1.0)
        if cfg.safety:
            low, high = agent_lib.safe_action_box(
                road, fr.s, fr.d, veh.v, active, ego_nb, cfg.safety_params, vcfg, cfg.v_limit
            )
        else:
            low, high = -jnp.ones(2), jnp.ones(2)
        executed = jnp.clip(requested, low, high)
        v_des, d_des = agent_lib.action_to_references(executed, cfg.v_limit, self.d_max)

        accel, target_lane = traffic_lib.traffic_commands(
            road, fr.d, veh.v, tr, nb, hs.step_count, vcfg, cfg.mobil, cfg.rule
        )
        is_agent = tr.kind == AGENT
        accel = jnp.where(is_agent, speed_control(veh.v, v_des, vcfg), accel)
        target_d = jnp.where(is_agent, d_des, target_lane * road.lane_width)
        heading_ahead = heading_at(road, fr.s + vcfg.lookahead_time * veh.v)
        # The steering goes from the lateral controller to RK4 as tan β (no atan/tan trip).
        tan_beta = jax.vmap(lateral_slip, in_axes=(0, 0, 0, 0, 0, None))(
            fr.d, target_d, veh.psi, veh.v, heading_ahead, vcfg
        )
        moved = jax.vmap(step_vehicle_slip, in_axes=(0, 0, 0, None))(veh, accel, tan_beta, vcfg)
        new_veh = jax.tree.map(lambda a, b: jnp.where(active, a, b), moved, veh)
        new_fr = Frenet(*jax.vmap(lambda x, y: to_frenet(road, x, y))(new_veh.x, new_veh.y))
        new_fr = jax.tree.map(lambda a, b: jnp.where(active, a, b), new_fr, fr)
        lane_changes = jnp.sum((target_lane != tr.target_lane) & ~is_agent)
        new_tr = tr.replace(target_lane=target_lane)
        new_hs = HighwayState(new_veh, new_fr, new_tr, executed, hs.step_count + 1)
        new_state = self._make_state(new_hs, hs.prev_action, lane_changes)
        info = {
            **state.info,
            **new_state.info,
            "requested_action": requested,
            "executed_action": executed,
            "safe_low": low.astype(jnp.float32),
            "safe_high": high.astype(jnp.float32),
        }
        return state.replace(
            pipeline_state=new_hs,
            obs=new_state.obs,
            reward=new_state.reward,
            done=new_state.done,
            metrics=new_state.metrics,
            info=info,
        )

    def reward_with_smoothness_weight(self, state: State, w_S: jax.Array) -> jax.Array:
        """The reward of the step that produced `state`, with r_S weighted by `w_S` (may be
        traced) inside App. A.4's normalised sum instead of the config's w_S: the reward of
        the `td3_reward_penalty` baseline. r_S is the env's own term, on executed actions
        and clipped to [−1, 0]; a collision or leaving the road stays `crash_reward`."""
        terms = {k: state.metrics[k] for k in ("r_F", "r_V", "r_C", "r_R", "r_S")}
        r, _ = agent_lib.combine_rewards(terms, self.config.reward, w_S)
        crashed = (state.metrics["collision"] + state.metrics["offroad"]) > 0
        return jnp.where(crashed, jnp.float32(self.config.reward.crash_reward), r).astype(
            jnp.float32
        )

    # ----- internals ----------------------------------------------------------------------

    def _make_state(
        self, hs: HighwayState, prev_action: jax.Array, lane_changes: jax.Array | int = 0
    ) -> State:
        """Observation, reward terms and termination of a simulator state.

        `hs.prev_action` holds the action executed to reach `hs`; `prev_action` the one
        before it (both equal at reset, so r_S = 0 there).
        """
        cfg, road, vcfg = self.config, self.road, self.config.vehicle
        veh, fr, tr = hs.vehicles, hs.frenet, hs.traffic
        n = self.n_slots
        chex.assert_shape([veh.x, fr.s, tr.active], (n,))
        ego_nb = traffic_lib.ego_neighbours(road, fr.s, fr.d, tr.active, vcfg)
        v_s, v_d = agent_lib.road_frame_velocity(veh.v, veh.psi, fr.theta)
        heading_error = wrap_angle(veh.psi[0] - fr.theta[0])
        obs = agent_lib.observe(road, fr.s, fr.d, v_s, v_d, heading_error, ego_nb)

        ds = signed_gap(road, fr.s[0], fr.s)
        dd = fr.d - fr.d[0]
        overlap = (jnp.abs(ds) < vcfg.length) & (jnp.abs(dd) < vcfg.width)
        collision = jnp.any(overlap & tr.active & (jnp.arange(n) > 0))
        offroad = (fr.d[0] < road.d_min) | (fr.d[0] > road.d_max)
        done = collision | offroad

        terms = agent_lib.reward_terms(
            road, fr.d, veh.v, v_s, ego_nb, prev_action, hs.prev_action, cfg.reward, vcfg
        )
        r, perf = agent_lib.combine_rewards(terms, cfg.reward)
        crash = jnp.float32(cfg.reward.crash_reward)
        reward = jnp.where(done, crash, r).astype(jnp.float32)
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        metrics = {k: f32(val) for k, val in terms.items()}
        metrics.update(
            performance=f32(jnp.where(done, crash, perf)),
            collision=f32(collision),
            offroad=f32(offroad),
            speed=f32(v_s[0]),
            lane_changes=f32(lane_changes),
        )
        zeros = jnp.zeros(2, jnp.float32)
        info = {
            "requested_action": hs.prev_action,
            "executed_action": hs.prev_action,
            "safe_low": zeros - 1.0,
            "safe_high": zeros + 1.0,
        }
        return State(hs, obs, reward, f32(done), metrics, info)

    def _initial_state(self, key: jax.Array, n_active: jax.Array) -> HighwayState:
        cfg, road, vcfg = self.config, self.road, self.config.vehicle
        n = self.n_slots
        k_ego, k_traffic, k_kind, k_v0, k_vinit = jax.random.split(key, 5)
        ego_v = jax.random.uniform(
            k_ego, (), minval=cfg.ego_speed_range[0], maxval=cfg.ego_speed_range[1]
        )
        slot = jnp.arange(n)
        if cfg.scenario == "overtaking":
            gap = jax.random.uniform(
                k_traffic, (), minval=cfg.lead_gap_range[0], maxval=cfg.lead_gap_range[1]
            )
            s = jnp.stack([jnp.float32(0.0), gap])
            lane = jnp.zeros(2, jnp.int32)
            v0 = jnp.array([cfg.v_limit, cfg.lead_speed])
            v = jnp.stack([ego_v, jnp.float32(cfg.lead_speed)])
            kind = jnp.array([AGENT, CONSTANT], jnp.int32)
        else:
            k_perm, k_jit = jax.random.split(k_traffic)
            n_tr = cfg.n_traffic
            chosen = jax.random.permutation(k_perm, self._cells.shape[0])[:n_tr]
            cells = jnp.asarray(self._cells)[chosen]
            jitter = 0.5 * (self._cell_length - vcfg.length - cfg.reset_min_gap)
            u = jax.random.uniform(k_jit, (n_tr,), minval=-1.0, maxval=1.0)
            s_tr = cells[:, 0] * self._cell_length + u * jitter
            s_tr = wrap_s(road, s_tr)
            s = jnp.concatenate([jnp.zeros(1), s_tr])
            lane = jnp.concatenate([jnp.zeros(1, jnp.int32), cells[:, 1]])
            v0_tr = jax.random.uniform(
                k_v0,
                (n_tr,),
                minval=cfg.desired_speed_range[0],
                maxval=cfg.desired_speed_range[1],
            )
            v0 = jnp.concatenate([jnp.full(1, cfg.v_limit), v0_tr])
            v_init = v0_tr * jax.random.uniform(k_vinit, (n_tr,), minval=0.9, maxval=1.0)
            v = jnp.concatenate([ego_v[None], v_init])
            is_idm = jax.random.uniform(k_kind, (n_tr,)) < cfg.idm_fraction
            kind_tr = jnp.where(is_idm, IDM_MOBIL, RULE_BASED).astype(jnp.int32)
            kind = jnp.concatenate([jnp.full(1, AGENT, jnp.int32), kind_tr])
        pad = n - s.shape[0]
        s, lane, v = (jnp.pad(x, (0, pad)) for x in (s, lane, v))
        v0 = jnp.pad(v0, (0, pad), constant_values=cfg.v_limit)
        kind = jnp.pad(kind, (0, pad), constant_values=CONSTANT)
        active = (slot == 0) | ((slot <= n_active) & (slot <= cfg.n_traffic))
        # Inactive slots are parked, motionless, at the origin of the road.
        s = jnp.where(active, s, 0.0).astype(jnp.float32)
        d = jnp.where(active, lane * road.lane_width, 0.0).astype(jnp.float32)
        v = jnp.where(active, v, 0.0).astype(jnp.float32)
        x, y, theta = to_global(road, s, d)
        vehicles = VehicleState(x=x, y=y, psi=theta, v=v)
        frenet = Frenet(*jax.vmap(lambda xx, yy: to_frenet(road, xx, yy))(x, y))
        traffic = TrafficState(
            kind=kind,
            active=active,
            target_lane=lane.astype(jnp.int32),
            idm=cfg.idm.params(v0.astype(jnp.float32)),
        )
        prev = agent_lib.references_to_action(v[0], d[0], cfg.v_limit, self.d_max)
        return HighwayState(vehicles, frenet, traffic, prev.astype(jnp.float32), jnp.int32(0))


_OVERTAKING = HighwayConfig(
    scenario="overtaking",
    n_traffic=1,
    safety=False,
    reward=agent_lib.RewardConfig(w_F=0.0, w_V=0.75, w_C=0.0, w_R=0.25, w_S=0.0),
)
_DRIVING = HighwayConfig(scenario="driving", n_traffic=20, safety=True)


def _build(base: HighwayConfig, overrides: dict[str, Any]) -> HighwayEnv:
    fields = {f.name for f in dataclasses.fields(HighwayConfig)}
    unknown = sorted(set(overrides) - fields - set(_REWARD_FIELDS))
    if unknown:
        raise TypeError(f"unknown highway option(s) {unknown}; valid: {sorted(fields)}")
    reward_kw = {k: overrides.pop(k) for k in list(overrides) if k in _REWARD_FIELDS}
    config = dataclasses.replace(base, **overrides)
    if reward_kw:
        config = dataclasses.replace(config, reward=dataclasses.replace(config.reward, **reward_kw))
    return HighwayEnv(config)


_REWARD_FIELDS = tuple(f.name for f in dataclasses.fields(agent_lib.RewardConfig))


def make_overtaking(**overrides: Any) -> HighwayEnv:
    """`highway_overtaking` (paper sec. 3, 5.1): a straight 3-lane road, one lead vehicle.

    The agent starts in lane 0 behind a lead vehicle holding lane 0 at `lead_speed`
    (20 m/s). r = 0.75 r_V + 0.25 r_R. The safety check is off by default (`safety=True`
    turns it on). Overrides are `HighwayConfig` fields or `RewardConfig` fields (w_F …
    crash_reward).
    """
    return _build(_OVERTAKING, dict(overrides))


def make_driving(**overrides: Any) -> HighwayEnv:
    """`highway_driving` (paper sec. 5.3): the stadium circuit with `n_traffic` (20) vehicles.

    Traffic mixes IDM+MOBIL and rule-based vehicles; the safety check is on; r is the
    weighted mean of r_F, r_V, r_C, r_R (weight 1 each) and r_S (weight 0).
    """
    return _build(_DRIVING, dict(overrides))
