"""Bicycle model, RK4 and low-level controllers against closed-form oracles (docs/highway.md)."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax_envs.highway.vehicle import (
    VehicleConfig,
    VehicleState,
    lateral_control,
    rk4_step,
    rk4_step_fast,
    speed_control,
    steering_to_slip,
    step_vehicle,
)

CFG = VehicleConfig()
JIT = pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])


# The generic RK4 (`bicycle_derivative` stages) and the env's trig-saving specialisation.
def _fast(state, accel, delta, dt, cfg):
    return rk4_step_fast(state, accel, steering_to_slip(delta, cfg), dt, cfg)


INTEGRATORS = pytest.mark.parametrize("rk4", [rk4_step, _fast], ids=["rk4", "fast"])


def _maybe_jit(fn, jit):
    return jax.jit(fn, static_argnums=()) if jit else fn


def _integrate(state: VehicleState, accel: float, delta: float, dt: float, n: int, rk4=rk4_step):
    """n RK4 steps with constant inputs; returns the stacked states (t = dt, …, n·dt)."""

    def body(s, _):
        s = rk4(s, accel, delta, dt, CFG)
        return s, s

    return jax.lax.scan(body, state, None, length=n)[1]


def _circle(p0, psi0, v0, accel, delta, t):
    """Closed-form constant-steering motion of the centre of gravity (docs/highway.md oracle)."""
    beta = math.atan(CFG.l_r / (CFG.l_f + CFG.l_r) * math.tan(delta))
    radius = CFG.l_r / math.sin(beta)
    theta0 = psi0 + beta
    centre = np.asarray(p0) + radius * np.array([-math.sin(theta0), math.cos(theta0)])
    arc = v0 * t + accel * t**2 / (2 * math.cos(beta))
    theta = theta0 + arc / radius
    pos = centre[:, None] + radius * np.stack([np.sin(theta), -np.cos(theta)])
    return pos, psi0 + arc / radius, centre, radius, v0 + accel * t / math.cos(beta)


@INTEGRATORS
def test_rk4_error_ratio_is_about_16_when_dt_halves(rk4):
    """Global RK4 error at a fixed end time shrinks ~2⁴ = 16x when dt is halved."""
    with jax.enable_x64(True):
        p0, psi0, v0, accel, delta, horizon = (1.0, -2.0), 0.3, 15.0, 1.0, 0.3, 2.0
        state = VehicleState(*(jnp.float64(x) for x in (*p0, psi0, v0)))
        errors = []
        for dt in (0.1, 0.05):
            n = round(horizon / dt)
            out = _integrate(state, jnp.float64(accel), jnp.float64(delta), dt, n, rk4)
            pos, psi, *_ = _circle(p0, psi0, v0, accel, delta, np.array([horizon]))
            err = math.hypot(float(out.x[-1]) - pos[0, 0], float(out.y[-1]) - pos[1, 0])
            errors.append(max(err, abs(float(out.psi[-1]) - psi[0])))
        ratio = errors[0] / errors[1]
        assert 14.0 < ratio < 18.0, (errors, ratio)


@JIT
@INTEGRATORS
def test_constant_steering_follows_the_circle(jit, rk4):
    p0, psi0, v0, accel, delta = (10.0, 5.0), 0.7, 12.0, 0.5, 0.2
    state = VehicleState(*(jnp.float32(x) for x in (*p0, psi0, v0)))
    run = _maybe_jit(lambda s: _integrate(s, 0.5, 0.2, CFG.dt, 40, rk4), jit)
    out = run(state)
    t = CFG.dt * np.arange(1, 41)
    pos, psi, centre, radius, speed = _circle(p0, psi0, v0, accel, delta, t)
    np.testing.assert_allclose(np.asarray(out.x), pos[0], atol=2e-3)
    np.testing.assert_allclose(np.asarray(out.y), pos[1], atol=2e-3)
    np.testing.assert_allclose(np.asarray(out.psi), psi, atol=1e-4)
    np.testing.assert_allclose(np.asarray(out.v), speed, rtol=1e-5)
    dist = np.hypot(np.asarray(out.x) - centre[0], np.asarray(out.y) - centre[1])
    np.testing.assert_allclose(dist, radius, rtol=1e-4)


@JIT
@INTEGRATORS
def test_zero_steering_is_an_exact_straight_line(jit, rk4):
    x0, y0, psi0, v0, accel = 3.0, -1.0, -0.4, 8.0, 1.5
    state = VehicleState(*(jnp.float32(x) for x in (x0, y0, psi0, v0)))
    run = _maybe_jit(lambda s: _integrate(s, accel, 0.0, CFG.dt, 30, rk4), jit)
    out = run(state)
    t = CFG.dt * np.arange(1, 31)
    dist = v0 * t + accel * t**2 / 2
    np.testing.assert_allclose(np.asarray(out.x), x0 + math.cos(psi0) * dist, rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(np.asarray(out.y), y0 + math.sin(psi0) * dist, rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(np.asarray(out.psi), psi0, atol=1e-7)


@pytest.mark.parametrize("v0, v_des", [(20.0, 21.5), (25.0, 22.0)])
def test_speed_controller_approaches_exponentially(v0, v_des):
    """v(t) = v_des + (v0 − v_des) e^(−t/τ_a) (no saturation: |Δv|/τ_a within the limits)."""

    def run(cfg: VehicleConfig, n: int):
        def body(s, _):
            s = step_vehicle(s, speed_control(s.v, v_des, cfg), 0.0, cfg)
            return s, s.v

        s0 = VehicleState(*(jnp.float32(x) for x in (0.0, 0.0, 0.0, v0)))
        return np.asarray(jax.jit(lambda s: jax.lax.scan(body, s, None, length=n)[1])(s0))

    # Continuous-time oracle: a fine step makes the zero-order hold negligible.
    fine = dataclasses.replace(CFG, dt=0.001)
    t = fine.dt * np.arange(1, 2001)
    expected = v_des + (v0 - v_des) * np.exp(-t / CFG.tau_a)
    np.testing.assert_allclose(run(fine, 2000), expected, atol=2e-3 * abs(v0 - v_des))
    # At the env's dt the held command gives the exact geometric sequence (1 − dt/τ_a)^k.
    k = np.arange(1, 31)
    geometric = v_des + (v0 - v_des) * (1 - CFG.dt / CFG.tau_a) ** k
    np.testing.assert_allclose(run(CFG, 30), geometric, atol=1e-4)


def test_fast_rk4_equals_the_generic_stages():
    rng = np.random.default_rng(0)
    n = 2000
    state = VehicleState(
        *(
            jnp.asarray(rng.uniform(lo, hi, n), jnp.float32)
            for lo, hi in [(-100, 100), (-100, 100), (-np.pi, np.pi), (0, 40)]
        )
    )
    accel = jnp.asarray(rng.uniform(-6, 3, n), jnp.float32)
    delta = jnp.asarray(rng.uniform(-np.pi / 3, np.pi / 3, n), jnp.float32)
    ref = jax.jit(jax.vmap(lambda s, a, d: rk4_step(s, a, d, CFG.dt, CFG)))(state, accel, delta)
    got = jax.jit(jax.vmap(lambda s, a, d: _fast(s, a, d, CFG.dt, CFG)))(state, accel, delta)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=2e-5)


def test_speed_controller_saturates():
    assert float(speed_control(jnp.float32(0.0), 30.0, CFG)) == CFG.acc_max
    assert float(speed_control(jnp.float32(30.0), 0.0, CFG)) == CFG.acc_min


@JIT
def test_step_vehicle_keeps_speed_and_steering_in_bounds(jit):
    step = _maybe_jit(lambda s, a, dl: step_vehicle(s, a, dl, CFG), jit)
    slow = VehicleState(*(jnp.float32(x) for x in (0.0, 0.0, 0.0, 0.2)))
    out = step(slow, jnp.float32(-6.0), jnp.float32(0.0))
    assert float(out.v) == 0.0 and float(out.x) >= 0.0  # no reversing within the step
    fast = VehicleState(*(jnp.float32(x) for x in (0.0, 0.0, 0.0, 39.9)))
    assert float(step(fast, jnp.float32(3.0), jnp.float32(0.0)).v) <= CFG.v_max
    # δ beyond ±π/3 acts as ±π/3.
    wide = step(fast, jnp.float32(0.0), jnp.float32(2.0))
    clipped = step(fast, jnp.float32(0.0), jnp.float32(math.pi / 3))
    np.testing.assert_allclose(float(wide.psi), float(clipped.psi), rtol=1e-6)


@JIT
def test_lateral_controller_converges_to_the_target(jit):
    """Closed loop on a straight road: d → d_des with heading back to the lane heading."""

    def body(s, _):
        delta = lateral_control(s.y, 4.0, s.psi, s.v, jnp.float32(0.0), CFG)
        s = step_vehicle(s, jnp.float32(0.0), delta, CFG)
        return s, s.y

    s0 = VehicleState(*(jnp.float32(x) for x in (0.0, 0.0, 0.0, 25.0)))
    roll = _maybe_jit(lambda s: jax.lax.scan(body, s, None, length=80), jit)
    final, ys = roll(s0)
    ys = np.asarray(ys)
    assert abs(ys[-1] - 4.0) < 0.02 and abs(float(final.psi)) < 1e-3
    assert ys.max() < 4.1  # no significant overshoot
    # Roughly the first-order lateral response with τ_lat = 0.6 s: about 63 % after ~0.6-1 s.
    assert 1.5 < ys[9] < 3.5


def test_lateral_controller_at_standstill_is_finite():
    delta = lateral_control(jnp.float32(0.0), 8.0, jnp.float32(0.0), jnp.float32(0.0), 0.0, CFG)
    assert np.isfinite(float(delta)) and abs(float(delta)) <= CFG.max_steer + 1e-6
    assert float(delta) > 0  # steers left, towards the target (no float32 tan-pole sign flip)
