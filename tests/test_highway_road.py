"""Road geometry: segment tables, Frenet ↔ global round trips, periodic gaps."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax_envs.highway.road import (
    ARC,
    STRAIGHT,
    atan2,
    heading_at,
    lane_index,
    lane_occupancy,
    make_road,
    make_stadium,
    make_straight,
    signed_gap,
    to_frenet,
    to_global,
)

JIT = pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])


def _maybe_jit(fn, jit):
    return jax.jit(fn) if jit else fn


@JIT
def test_fast_atan2_matches_numpy(jit):
    rng = np.random.default_rng(0)
    y, x = rng.normal(size=(2, 10_000)).astype(np.float32) * rng.choice([1e-3, 1.0, 1e3], 10_000)
    y[:6], x[:6] = [0.0, 0.0, 1.0, -1.0, 0.0, 2.0], [1.0, -1.0, 0.0, 0.0, 0.0, 2.0]
    got = np.asarray(_maybe_jit(atan2, jit)(jnp.asarray(y), jnp.asarray(x)))
    np.testing.assert_allclose(got, np.arctan2(y, x), atol=1e-6)


def test_stadium_layout():
    road = make_stadium()
    assert road.total_length == pytest.approx(2000 + 2 * math.pi * 250, rel=1e-12)  # ≈ 3570.8
    assert road.periodic and road.n_segments == 4
    np.testing.assert_allclose(road.x0, [0.0, 1000.0, 1000.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(road.y0, [0.0, 0.0, 500.0, 500.0], atol=1e-9)
    np.testing.assert_allclose(road.theta0, [0.0, 0.0, math.pi, math.pi], atol=1e-12)


def test_a_periodic_road_must_close():
    with pytest.raises(ValueError, match="must end where it starts"):
        make_road([(STRAIGHT, 100.0, 0.0), (ARC, 100.0, 0.01)], periodic=True)


@JIT
@pytest.mark.parametrize("which", ["stadium", "straight"])
def test_frenet_round_trip(which, jit):
    road = make_stadium() if which == "stadium" else make_straight()
    rng = np.random.default_rng(1)
    length = road.total_length if road.periodic else 5000.0
    s = jnp.asarray(rng.uniform(0, length, 500), jnp.float32)
    d = jnp.asarray(rng.uniform(-2.0, 10.0, 500), jnp.float32)
    fwd = _maybe_jit(lambda s, d: to_global(road, s, d), jit)
    back = _maybe_jit(jax.vmap(lambda x, y: to_frenet(road, x, y)), jit)
    x, y, theta = fwd(s, d)
    s2, d2, theta2 = back(x, y)
    ds = np.asarray(signed_gap(road, s, s2))
    np.testing.assert_allclose(ds, 0.0, atol=5e-3)
    np.testing.assert_allclose(np.asarray(d2), np.asarray(d), atol=5e-3)
    np.testing.assert_allclose(np.cos(theta2 - theta), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(heading_at(road, s)), np.asarray(theta), atol=1e-5)


def test_stadium_points_by_hand():
    road = make_stadium()
    # Halfway round the first arc: the reference line is at x = 1250, heading π/2.
    x, y, theta = to_global(road, jnp.float32(1000 + 0.5 * math.pi * 250), jnp.float32(4.0))
    assert (float(x), float(y), float(theta)) == pytest.approx((1246.0, 250.0, math.pi / 2), 1e-5)
    # d > 0 is to the left: on a left-turning arc that is towards the centre (radius 250 − d).
    s, d, _ = to_frenet(road, jnp.float32(500.0), jnp.float32(-1.5))
    assert (float(s), float(d)) == pytest.approx((500.0, -1.5), abs=1e-4)
    s, d, _ = to_frenet(road, jnp.float32(500.0), jnp.float32(506.0))  # top straight, heading π
    assert (float(s), float(d)) == pytest.approx((1500 + math.pi * 250, -6.0), abs=1e-3)


def test_signed_gap_is_periodic_on_a_circuit_only():
    circuit, straight = make_stadium(), make_straight()
    c = circuit.total_length
    assert float(signed_gap(circuit, jnp.float32(c - 2.0), jnp.float32(3.0))) == pytest.approx(
        5.0, abs=1e-3
    )
    assert float(signed_gap(circuit, jnp.float32(3.0), jnp.float32(c - 2.0))) == pytest.approx(
        -5.0, abs=1e-3
    )
    assert float(signed_gap(straight, jnp.float32(9000.0), jnp.float32(3.0))) == -8997.0


def test_lanes():
    road = make_stadium()
    d = jnp.array([-1.9, 0.0, 1.9, 2.1, 4.0, 8.0, 9.9])
    np.testing.assert_array_equal(np.asarray(lane_index(road, d)), [0, 0, 0, 1, 1, 2, 2])
    occ = np.asarray(lane_occupancy(road, jnp.array([0.0, 1.5, 4.0, 6.5]), 2.0))
    np.testing.assert_array_equal(occ, [[1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 1, 1]])
