"""Vehicles: the kinematic bicycle model (paper A.2), RK4 integration, low-level controllers.

Every kernel here is written for one vehicle (scalar inputs) and is `vmap`ped over the
vehicle slots by the caller. The controllers follow highway-env's `vehicle/controller.py`
with the time constants of docs/highway.md.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import struct

from std3_jax_envs.highway.road import wrap_angle


@dataclasses.dataclass(frozen=True)
class VehicleConfig:
    """Vehicle geometry, integration and low-level controller constants (docs/highway.md).

    Attributes:
      length, width: body size (m); every vehicle has the same body.
      l_f, l_r: distances from the centre of gravity to the front and rear axles.
      dt: integration step Δt (s), one RK4 step per environment step.
      max_steer: |δ| limit (rad).
      v_min, v_max: speed limits of the integrator (m/s).
      tau_a: speed-controller time constant τ_a (s).
      acc_min, acc_max: acceleration command limits (m/s²).
      tau_lat: lateral-position time constant τ_lat (s).
      tau_heading: heading time constant τ_ψ (s).
      max_heading_cmd: |ψ_cmd| limit (rad).
      lookahead_time: the lane heading is read 0.1·v metres ahead (s).
    """

    length: float = 5.0
    width: float = 2.0
    l_f: float = 2.5
    l_r: float = 2.5
    dt: float = 0.1
    max_steer: float = math.pi / 3
    v_min: float = 0.0
    v_max: float = 40.0
    tau_a: float = 0.6
    acc_min: float = -6.0
    acc_max: float = 3.0
    tau_lat: float = 0.6
    tau_heading: float = 0.2
    max_heading_cmd: float = math.pi / 4
    lookahead_time: float = 0.1


@struct.dataclass
class VehicleState:
    """Global state of a vehicle's centre of gravity: position (x, y), heading ψ, speed v."""

    x: jax.Array
    y: jax.Array
    psi: jax.Array
    v: jax.Array


def slip_angle(delta: jax.Array, cfg: VehicleConfig) -> jax.Array:
    """β = arctan(l_r/(l_f + l_r) · tan δ)."""
    return jnp.arctan(cfg.l_r / (cfg.l_f + cfg.l_r) * jnp.tan(delta))


def bicycle_derivative(
    state: VehicleState, accel: jax.Array, delta: jax.Array, cfg: VehicleConfig
) -> VehicleState:
    """Kinematic bicycle model (paper A.2): (ẋ, ẏ, ψ̇, v̇)."""
    beta = slip_angle(delta, cfg)
    return VehicleState(
        x=state.v * jnp.cos(state.psi + beta),
        y=state.v * jnp.sin(state.psi + beta),
        psi=state.v / cfg.l_r * jnp.sin(beta),
        v=accel / jnp.cos(beta),
    )


def rk4_step(
    state: VehicleState, accel: jax.Array, delta: jax.Array, dt: float, cfg: VehicleConfig
) -> VehicleState:
    """One classical RK4 step of the bicycle model with (a, δ) held constant over dt."""

    def f(s: VehicleState) -> VehicleState:
        return bicycle_derivative(s, accel, delta, cfg)

    def axpy(h: float, k: VehicleState, s: VehicleState) -> VehicleState:
        return jax.tree.map(lambda a, b: b + h * a, k, s)

    k1 = f(state)
    k2 = f(axpy(0.5 * dt, k1, state))
    k3 = f(axpy(0.5 * dt, k2, state))
    k4 = f(axpy(dt, k3, state))
    return jax.tree.map(
        lambda s, a, b, c, d: s + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d), state, k1, k2, k3, k4
    )


_SIN_SERIES = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(7))
_COS_SERIES = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(8))


def _sin_cos_small(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """sin x and cos x by Taylor series (Horner in x²); error < 1e-10 for |x| ≤ 1.2."""
    x2 = x * x
    sin = jnp.full_like(x, _SIN_SERIES[-1])
    for c in reversed(_SIN_SERIES[:-1]):
        sin = sin * x2 + c
    cos = jnp.full_like(x, _COS_SERIES[-1])
    for c in reversed(_COS_SERIES[:-1]):
        cos = cos * x2 + c
    return x * sin, cos


def rk4_step_fast(
    state: VehicleState, accel: jax.Array, tan_beta: jax.Array, dt: float, cfg: VehicleConfig
) -> VehicleState:
    """`rk4_step` specialised to the bicycle model: the same four stages, fewer sin/cos.

    With a, δ held, v̇ = a/cos β is constant, so the stage speeds are v, v + h/2·v̇ (twice)
    and v + h·v̇, and the stage headings are ψ + Δ_i with Δ_i = (0, h/2·ωv, h/2·ωv₂, h·ωv₂),
    ω = sin β / l_r. cos(ψ + β + Δ_i) then follows from one sin/cos pair of ψ + β by the
    angle-addition formula, with sin Δ_i, cos Δ_i from a short series (|Δ_i| ≤ h ω v_max).
    The steering enters as tan β = l_r/(l_f + l_r) · tan δ (`steering_to_slip`), which the
    lateral controller produces directly. The result equals `rk4_step` up to float rounding;
    the env uses this one (trigonometry is the costliest part of a step on CPU). Falls back
    to `rk4_step` if the bound on |Δ_i| exceeds the series' range.
    """
    tan_b = tan_beta
    max_tan_b = _max_tan_beta(cfg)
    max_turn = dt * cfg.v_max * max_tan_b / math.sqrt(1 + max_tan_b**2) / cfg.l_r
    if max_turn > 1.2:
        delta = jnp.arctan(tan_b * (cfg.l_f + cfg.l_r) / cfg.l_r)
        return rk4_step(state, accel, delta, dt, cfg)
    cos_b = jax.lax.rsqrt(1.0 + tan_b * tan_b)
    sin_b = tan_b * cos_b
    v_dot = accel / cos_b
    omega = sin_b / cfg.l_r
    v1, v2, v4 = state.v, state.v + 0.5 * dt * v_dot, state.v + dt * v_dot
    sin_p, cos_p = jnp.sin(state.psi), jnp.cos(state.psi)
    c0 = cos_p * cos_b - sin_p * sin_b  # cos(ψ + β)
    s0 = sin_p * cos_b + cos_p * sin_b  # sin(ψ + β)
    x_dot = v1 * c0
    y_dot = v1 * s0
    for weight, v_i, turn in (
        (2.0, v2, 0.5 * dt * omega * v1),
        (2.0, v2, 0.5 * dt * omega * v2),
        (1.0, v4, dt * omega * v2),
    ):
        sin_d, cos_d = _sin_cos_small(turn)
        x_dot = x_dot + weight * v_i * (c0 * cos_d - s0 * sin_d)
        y_dot = y_dot + weight * v_i * (s0 * cos_d + c0 * sin_d)
    psi_dot = omega * (v1 + 4.0 * v2 + v4)
    return VehicleState(
        x=state.x + dt / 6.0 * x_dot,
        y=state.y + dt / 6.0 * y_dot,
        psi=state.psi + dt / 6.0 * psi_dot,
        v=v4,
    )


def _max_tan_beta(cfg: VehicleConfig) -> float:
    return cfg.l_r / (cfg.l_f + cfg.l_r) * math.tan(cfg.max_steer)


def steering_to_slip(delta: jax.Array, cfg: VehicleConfig) -> jax.Array:
    """tan β = l_r/(l_f + l_r) · tan δ, with δ first clipped to ±max_steer."""
    delta = jnp.clip(delta, -cfg.max_steer, cfg.max_steer)
    return cfg.l_r / (cfg.l_f + cfg.l_r) * jnp.tan(delta)


def step_vehicle_slip(
    state: VehicleState, accel: jax.Array, tan_beta: jax.Array, cfg: VehicleConfig
) -> VehicleState:
    """`step_vehicle` with the steering given as tan β (the env's fast path)."""
    max_tan_b = _max_tan_beta(cfg)
    tan_beta = jnp.clip(tan_beta, -max_tan_b, max_tan_b)
    cos_beta = jax.lax.rsqrt(1.0 + tan_beta * tan_beta)
    accel = jnp.clip(
        accel,
        (cfg.v_min - state.v) * cos_beta / cfg.dt,
        (cfg.v_max - state.v) * cos_beta / cfg.dt,
    )
    new = rk4_step_fast(state, accel, tan_beta, cfg.dt, cfg)
    return new.replace(psi=wrap_angle(new.psi), v=jnp.clip(new.v, cfg.v_min, cfg.v_max))


def step_vehicle(
    state: VehicleState, accel: jax.Array, delta: jax.Array, cfg: VehicleConfig
) -> VehicleState:
    """Advance one vehicle by cfg.dt: clip δ to ±max_steer, keep v in [v_min, v_max].

    With a and δ constant, v is linear in t over the step, so limiting a to the value that
    reaches the speed bound exactly at t = dt keeps v inside the bounds for the whole step
    (highway-env instead clips v afterwards, letting the position overshoot slightly).
    """
    return step_vehicle_slip(state, accel, steering_to_slip(delta, cfg), cfg)


def speed_control(v: jax.Array, v_des: jax.Array, cfg: VehicleConfig) -> jax.Array:
    """Speed controller a = (v_des − v)/τ_a, clipped to [acc_min, acc_max]."""
    return jnp.clip((v_des - v) / cfg.tau_a, cfg.acc_min, cfg.acc_max)


def lateral_slip(
    d: jax.Array,
    d_des: jax.Array,
    psi: jax.Array,
    v: jax.Array,
    lane_heading_ahead: jax.Array,
    cfg: VehicleConfig,
) -> jax.Array:
    """The lateral controller's command as tan β (see `lateral_control`; the env's path)."""
    v_safe = jnp.maximum(v, 1e-2)  # highway-env's `not_zero`
    v_lat = -(d - d_des) / cfg.tau_lat
    max_sin_cmd = math.sin(cfg.max_heading_cmd)
    psi_cmd = jnp.arcsin(jnp.clip(v_lat / v_safe, -max_sin_cmd, max_sin_cmd))
    psi_dot = wrap_angle(lane_heading_ahead + psi_cmd - psi) / cfg.tau_heading
    max_sin_b = math.sin(math.atan(_max_tan_beta(cfg)))
    u = jnp.clip(cfg.l_r * psi_dot / v_safe, -max_sin_b, max_sin_b)
    return u * jax.lax.rsqrt(1.0 - u * u)


def lateral_control(
    d: jax.Array,
    d_des: jax.Array,
    psi: jax.Array,
    v: jax.Array,
    lane_heading_ahead: jax.Array,
    cfg: VehicleConfig,
) -> jax.Array:
    """Steering δ that tracks the lateral target d_des (highway-env `steering_control`).

    1. v_lat = −(d − d_des)/τ_lat; 2. ψ_ref = θ_lane(s + 0.1 v) + clip(asin(v_lat/v), ±π/4);
    3. ψ̇ = wrap(ψ_ref − ψ)/τ_ψ; 4. β = asin(l_r ψ̇/v); 5. δ = atan(L/l_r · tan β), ±π/3.
    Steps 4-5 use tan β = u/√(1 − u²) with u = sin β, limited first to the slip that
    ±max_steer produces: the result is unchanged and stays clear of tan's pole at π/2.
    Step 2's ±π/4 clip is applied to the asin argument (asin is monotonic).
    """
    tan_beta = lateral_slip(d, d_des, psi, v, lane_heading_ahead, cfg)
    delta = jnp.arctan((cfg.l_f + cfg.l_r) / cfg.l_r * tan_beta)
    return jnp.clip(delta, -cfg.max_steer, cfg.max_steer)
