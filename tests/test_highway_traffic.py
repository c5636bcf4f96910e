"""IDM, MOBIL, the rule-based policy and the neighbour search against their formulas."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax_envs.highway.road import make_stadium
from std3_jax_envs.highway.traffic import (
    BIG,
    IDMConfig,
    LaneView,
    MOBILConfig,
    RuleConfig,
    find_neighbours,
    idm_acceleration,
    idm_equilibrium_gap,
    mobil_target_lane,
    rule_based_target_lane,
    safe_following_speed,
)
from std3_jax_envs.highway.vehicle import VehicleConfig

IDM = IDMConfig()
MOBIL = MOBILConfig()
LENGTH = 5.0
JIT = pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])


def _maybe_jit(fn, jit):
    return jax.jit(fn) if jit else fn


def _params(v0: float):
    return IDM.params(jnp.float32(v0))


def idm_reference(v, v_lead, gap, v0, a_max=1.5, b=2.0, s0=2.0, T=1.5, delta=4.0):
    """Treiber et al. (2000), written out independently of the code under test."""
    s_star = s0 + max(0.0, v * T + v * (v - v_lead) / (2 * math.sqrt(a_max * b)))
    return a_max * (1 - (v / v0) ** delta - (s_star / gap) ** 2)


@JIT
def test_idm_free_road(jit):
    f = _maybe_jit(lambda v: idm_acceleration(v, 0.0, BIG, False, _params(30.0)), jit)
    assert float(f(jnp.float32(0.0))) == pytest.approx(IDM.a_max)
    assert float(f(jnp.float32(30.0))) == pytest.approx(0.0, abs=1e-6)


@JIT
@pytest.mark.parametrize("v", [5.0, 15.0, 25.0, 29.0])
def test_idm_equilibrium_gap_gives_zero_acceleration(v, jit):
    p = _params(30.0)
    gap = idm_equilibrium_gap(jnp.float32(v), p)
    expected = (IDM.min_gap + v * IDM.time_headway) / math.sqrt(1 - (v / 30.0) ** 4)
    assert float(gap) == pytest.approx(expected, rel=1e-6)
    f = _maybe_jit(lambda g: idm_acceleration(jnp.float32(v), jnp.float32(v), g, True, p), jit)
    assert float(f(gap)) == pytest.approx(0.0, abs=1e-4)


@pytest.mark.parametrize(
    "v, v_lead, gap", [(25.0, 20.0, 25.0), (10.0, 15.0, 8.0), (30.0, 0.0, 60.0)]
)
def test_idm_matches_the_published_formula(v, v_lead, gap):
    got = idm_acceleration(jnp.float32(v), jnp.float32(v_lead), jnp.float32(gap), True, _params(30))
    assert float(got) == pytest.approx(idm_reference(v, v_lead, gap, 30.0), rel=1e-5)


def test_safe_following_speed_closes_the_braking_budget():
    t_r, b, s0 = 0.6, 4.0, 2.0
    for gap, v_lead in [(40.0, 20.0), (10.0, 30.0), (100.0, 0.0)]:
        v = float(safe_following_speed(jnp.float32(gap), jnp.float32(v_lead), t_r, b, s0))
        assert gap - s0 == pytest.approx(v * t_r + (v**2 - v_lead**2) / (2 * b), rel=1e-5)
    # A leader at standstill, s0 away: no speed is safe.
    assert float(safe_following_speed(jnp.float32(s0), jnp.float32(0.0), t_r, b, s0)) <= 0.0


def _view(lanes: dict[int, dict[str, float]], n_lanes: int = 3) -> LaneView:
    """A `LaneView` from {lane: {lead_gap, lead_v, follow_gap, follow_v}}; bumper gaps."""
    lead_ds, lead_v = np.full(n_lanes, BIG), np.zeros(n_lanes)
    follow_ds, follow_v = np.full(n_lanes, -BIG), np.zeros(n_lanes)
    for k, spec in lanes.items():
        if "lead_gap" in spec:
            lead_ds[k], lead_v[k] = spec["lead_gap"] + LENGTH, spec["lead_v"]
        if "follow_gap" in spec:
            follow_ds[k], follow_v[k] = -(spec["follow_gap"] + LENGTH), spec["follow_v"]
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return LaneView(f32(lead_ds), f32(lead_v), f32(follow_ds), f32(follow_v), _params(30.0))


def _mobil(lane: int, v: float, view: LaneView, jit: bool = False, cfg: MOBILConfig = MOBIL):
    fn = lambda lane, v, view: mobil_target_lane(lane, v, _params(30.0), view, cfg, 3, LENGTH)  # noqa: E731
    return int(_maybe_jit(fn, jit)(jnp.int32(lane), jnp.float32(v), view))


@JIT
def test_mobil_accepts_overtaking_a_slow_leader(jit):
    # c at 25 m/s behind a 20 m/s leader 25 m ahead in lane 0; lane 1 is empty.
    # a_c = 1.5 (1 − (25/30)⁴ − (75.58/25)²) = −12.93;  ã_c = 1.5 (1 − (25/30)⁴) = 0.78
    # gain 13.71 > Δa_th + a_bias = 0.4 → change left.
    a_c = idm_reference(25.0, 20.0, 25.0, 30.0)
    assert a_c == pytest.approx(-12.935, abs=1e-3)
    view = _view({0: {"lead_gap": 25.0, "lead_v": 20.0}})
    assert _mobil(0, 25.0, view, jit) == 1


def test_mobil_rejects_when_the_new_follower_would_brake_hard():
    # Same, but a 30 m/s car 3 m behind in lane 1: ã_n = 1.5 (1 − 1 − (90.3/3)²) ≈ −1359 < −4.
    at_n = idm_reference(30.0, 25.0, 3.0, 30.0)
    assert at_n < -MOBIL.b_safe
    view = _view({0: {"lead_gap": 25.0, "lead_v": 20.0}, 1: {"follow_gap": 3.0, "follow_v": 30.0}})
    assert _mobil(0, 25.0, view) == 0
    # A follower far back (60 m, ã_n ≈ −0.5 > −4) makes the change safe again.
    assert idm_reference(30.0, 25.0, 60.0, 30.0) > -MOBIL.b_safe
    far = _view({0: {"lead_gap": 25.0, "lead_v": 20.0}, 1: {"follow_gap": 60.0, "follow_v": 30.0}})
    assert _mobil(0, 25.0, far) == 1


def test_mobil_rejects_a_too_small_incentive():
    # c at 28 m/s, leader at 27 m/s 150 m ahead: a_c − ã_c = 1.5 (52.08/150)² = 0.181 < 0.4.
    s_star = 2.0 + 28.0 * 1.5 + 28.0 * 1.0 / (2 * math.sqrt(3.0))
    gain = 1.5 * (s_star / 150.0) ** 2
    assert gain == pytest.approx(0.181, abs=1e-3)
    view = _view({0: {"lead_gap": 150.0, "lead_v": 27.0}})
    assert _mobil(0, 28.0, view) == 0
    # …but 100 m ahead the gain is 0.407 > 0.4: change.
    assert 1.5 * (s_star / 100.0) ** 2 > 0.4
    assert _mobil(0, 28.0, _view({0: {"lead_gap": 100.0, "lead_v": 27.0}})) == 1


def test_mobil_keep_right_bias_is_asymmetric():
    # c in the middle lane with the same 0.181 gain to either side: the right move needs
    # gain > Δa_th − a_bias = 0 (accepted), the left move gain > 0.4 (rejected).
    view = _view({1: {"lead_gap": 150.0, "lead_v": 27.0}})
    assert _mobil(1, 28.0, view) == 0
    # Without the bias neither side passes Δa_th = 0.2.
    unbiased = MOBILConfig(keep_right_bias=0.0)
    assert _mobil(1, 28.0, view, cfg=unbiased) == 1


def test_mobil_politeness_counts_the_old_follower():
    # c at 22 m/s holds up a 30 m/s follower 20 m behind. With a free left lane and no leader,
    # c's own gain is 0, so only p(ã_o − a_o) can pay for the change.
    view = _view({0: {"follow_gap": 20.0, "follow_v": 30.0}})
    a_o = idm_reference(30.0, 22.0, 20.0, 30.0)
    at_o = 1.5 * (1 - 1.0)  # free road at v = v0
    assert MOBIL.politeness * (at_o - a_o) > MOBIL.threshold + MOBIL.keep_right_bias
    assert _mobil(0, 22.0, view) == 1
    assert _mobil(0, 22.0, view, cfg=MOBILConfig(politeness=0.0)) == 0


def _rule(lane: int, v: float, v0: float, view: LaneView) -> int:
    cfg = RuleConfig()
    return int(rule_based_target_lane(jnp.int32(lane), v, v0, view, cfg, 3, LENGTH))


def test_rule_based_overtakes_then_keeps_right():
    slow = {"lead_gap": 40.0, "lead_v": 22.0}
    assert _rule(0, 28.0, 30.0, _view({0: slow})) == 1  # leader slower by 8 > Δv: go left
    assert _rule(0, 28.0, 30.0, _view({0: {"lead_gap": 40.0, "lead_v": 29.0}})) == 0  # Δv = 1
    blocked = _view({0: slow, 1: {"follow_gap": 5.0, "follow_v": 30.0}})
    assert _rule(0, 28.0, 30.0, blocked) == 0  # the gap in lane 1 is unsafe
    alongside = _view({0: slow, 1: {"follow_gap": -3.0, "follow_v": 20.0}})
    assert _rule(0, 28.0, 30.0, alongside) == 0  # overlapping a vehicle is never safe
    assert _rule(1, 28.0, 30.0, _view({})) == 0  # free right lane: keep right
    assert _rule(1, 28.0, 30.0, _view({0: slow})) == 1  # …unless it holds a slow leader


def _reference_neighbours(s, d, active, length, n_lanes=3, w=4.0, width=2.0):
    n = len(s)
    lead = np.full((n, n_lanes), -1)
    follow = np.full((n, n_lanes), -1)
    lead_ds = np.full((n, n_lanes), BIG)
    follow_ds = np.full((n, n_lanes), -BIG)
    for i in range(n):
        for k in range(n_lanes):
            for j in range(n):
                if j == i or not active[j] or abs(d[j] - k * w) >= 0.5 * (w + width):
                    continue
                ds = (s[j] - s[i] + length / 2) % length - length / 2
                if ds > 0 and ds < lead_ds[i, k]:
                    lead[i, k], lead_ds[i, k] = j, ds
                if ds <= 0 and ds > follow_ds[i, k]:
                    follow[i, k], follow_ds[i, k] = j, ds
    return lead, lead_ds, follow, follow_ds


@JIT
def test_neighbour_search_matches_brute_force(jit):
    road = make_stadium()
    rng = np.random.default_rng(0)
    n = 24
    s = rng.uniform(0, road.total_length, n).astype(np.float32)
    s[:4] = [3569.0, 1.0, 5.0, 1784.0]  # wrap-around neighbours and a half-circuit gap
    d = rng.choice([0.0, 1.7, 4.0, 6.2, 8.0], n).astype(np.float32)  # some mid-change
    active = rng.uniform(size=n) < 0.8
    active[:4] = True
    fn = _maybe_jit(lambda s, d, a: find_neighbours(road, s, d, a, VehicleConfig()), jit)
    nb = jax.tree.map(np.asarray, fn(jnp.asarray(s), jnp.asarray(d), jnp.asarray(active)))
    lead, lead_ds, follow, follow_ds = _reference_neighbours(s, d, active, road.total_length)
    has_lead, has_follow = lead >= 0, follow >= 0
    rows = active[:, None]
    np.testing.assert_array_equal(
        np.where(has_lead & rows, nb.lead_idx, -1), np.where(rows, lead, -1)
    )
    np.testing.assert_array_equal(
        np.where(has_follow & rows, nb.follow_idx, -1), np.where(rows, follow, -1)
    )
    np.testing.assert_allclose(nb.lead_ds[rows[:, 0]], lead_ds[rows[:, 0]], atol=2e-3)
    np.testing.assert_allclose(nb.follow_ds[rows[:, 0]], follow_ds[rows[:, 0]], atol=2e-3)
