"""The agent's interface on hand-built scenes: safe box, observation layout, reward terms."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax_envs.highway.agent import (
    OBS_SIZE,
    RewardConfig,
    SafetyConfig,
    action_to_references,
    combine_rewards,
    observe,
    references_to_action,
    reward_terms,
    safe_action_box,
)
from std3_jax_envs.highway.road import make_straight
from std3_jax_envs.highway.traffic import ego_neighbours, safe_following_speed
from std3_jax_envs.highway.vehicle import VehicleConfig

ROAD = make_straight()
VCFG = VehicleConfig()
JIT = pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])


def _scene(vehicles):
    """[(s, d, v), ...] with the agent first → (s, d, v, active) arrays."""
    arr = np.asarray(vehicles, np.float32)
    return (*(jnp.asarray(arr[:, i]) for i in range(3)), jnp.ones(len(vehicles), bool))


def _box(vehicles, jit=False):
    s, d, v, active = _scene(vehicles)

    def fn(s, d, v, active):
        nb = ego_neighbours(ROAD, s, d, active, VCFG)
        return safe_action_box(ROAD, s, d, v, active, nb, SafetyConfig(), VCFG, 30.0)

    low, high = (jax.jit(fn) if jit else fn)(s, d, v, active)
    (v_lo, d_lo), (v_hi, d_hi) = (action_to_references(x, 30.0, 8.0) for x in (low, high))
    return float(v_lo), float(v_hi), float(d_lo), float(d_hi)


def test_action_mapping_round_trip():
    a = jnp.array([0.2, -0.5])
    v, d = action_to_references(a, 30.0, 8.0)
    assert (float(v), float(d)) == pytest.approx((18.0, 2.0))
    np.testing.assert_allclose(np.asarray(references_to_action(v, d, 30.0, 8.0)), a, atol=1e-6)


@JIT
def test_safe_box_on_an_empty_road_is_the_whole_box(jit):
    assert _box([(0.0, 0.0, 25.0)], jit) == pytest.approx((0.0, 30.0, 0.0, 8.0), abs=1e-5)


@JIT
def test_safe_box_caps_speed_behind_a_leader(jit):
    v_lo, v_hi, d_lo, d_hi = _box([(0.0, 0.0, 25.0), (35.0, 0.0, 15.0)], jit)
    cfg = SafetyConfig()
    expected = safe_following_speed(30.0, 15.0, cfg.reaction_time, cfg.decel, cfg.min_gap)
    assert v_hi == pytest.approx(float(expected), abs=1e-4) and v_lo == 0.0
    assert (d_lo, d_hi) == pytest.approx((0.0, 8.0), abs=1e-5)  # the leader is not alongside


def test_safe_box_blocks_a_lane_change_next_to_a_vehicle():
    # A car alongside in the middle lane: the agent (lane 0) may not move left at all.
    _, _, d_lo, d_hi = _box([(0.0, 0.0, 25.0), (3.0, 4.0, 25.0)])
    assert (d_lo, d_hi) == pytest.approx((0.0, 0.0), abs=1e-5)
    # One in the far-left lane: up to the middle lane centre, one lane width away.
    _, _, _, d_hi = _box([(0.0, 0.0, 25.0), (3.0, 8.0, 25.0)])
    assert d_hi == pytest.approx(4.0, abs=1e-5)
    # From the middle lane, a car alongside on the right bounds d_des from below.
    _, _, d_lo, d_hi = _box([(0.0, 4.0, 25.0), (-4.0, 0.0, 25.0)])
    assert (d_lo, d_hi) == pytest.approx((4.0, 8.0), abs=1e-5)
    # Far behind and slower: not alongside.
    _, _, _, d_hi = _box([(0.0, 0.0, 25.0), (-40.0, 4.0, 20.0)])
    assert d_hi == pytest.approx(8.0)
    # Far behind but closing fast (15 m/s × 1.5 s window): alongside.
    _, _, _, d_hi = _box([(0.0, 0.0, 20.0), (-25.0, 4.0, 35.0)])
    assert d_hi == pytest.approx(0.0, abs=1e-5)


def test_observation_layout():
    # Agent in the middle lane, 0.5 m left of its centre; a leader 30 m ahead in its lane,
    # a follower 20 m behind on the right, nobody on the left, one car 200 m ahead (unseen).
    s, d, v, active = _scene(
        [(100.0, 4.5, 25.0), (130.0, 4.0, 20.0), (80.0, 0.0, 28.0), (300.0, 8.0, 30.0)]
    )
    psi = jnp.array([0.05, 0.0, 0.0, 0.0])
    v_s, v_d = v * jnp.cos(psi), v * jnp.sin(psi)
    nb = ego_neighbours(ROAD, s, d, active, VCFG)
    obs = np.asarray(observe(ROAD, s, d, v_s, v_d, psi[0], nb))
    assert obs.shape == (OBS_SIZE,)
    ego_vs, ego_vd = 25 * np.cos(0.05), 25 * np.sin(0.05)
    np.testing.assert_allclose(
        obs[:8], [ego_vs / 30, ego_vd / 30, 0.125, -0.875, 1.125, 0.05, 1, 1], atol=1e-5
    )
    slots = obs[8:].reshape(6, 5)  # right front/rear, current front/rear, left front/rear
    np.testing.assert_allclose(slots[0], [0, 1, 0, 0, 0])
    np.testing.assert_allclose(
        slots[1], [1, -20 / 150, -4.5 / 4, (28 - ego_vs) / 30, -ego_vd / 30], atol=1e-5
    )
    np.testing.assert_allclose(
        slots[2], [1, 30 / 150, -0.5 / 4, (20 - ego_vs) / 30, -ego_vd / 30], atol=1e-5
    )
    np.testing.assert_allclose(slots[3], [0, -1, 0, 0, 0])
    np.testing.assert_allclose(slots[4], [0, 1, 0, 0, 0])  # 200 m ahead: beyond 150 m
    np.testing.assert_allclose(slots[5], [0, -1, 0, 0, 0])


def test_reward_terms_by_hand():
    cfg = RewardConfig()
    # Agent at 24 m/s in lane 1, 0.5 m off centre; a leader 20 m ahead (gap 15 m < 2 + 36);
    # lane 0 empty around it: a free lane to the right.
    s, d, v, active = _scene([(0.0, 4.5, 24.0), (20.0, 4.0, 24.0)])
    nb = ego_neighbours(ROAD, s, d, active, VCFG)
    prev, act = jnp.array([0.0, 0.0]), jnp.array([0.2, 0.4])
    terms = reward_terms(ROAD, d, v, v, nb, prev, act, cfg, VCFG)
    terms = {k: float(x) for k, x in terms.items()}
    assert terms["r_V"] == pytest.approx(-6 / 30)
    assert terms["r_F"] == pytest.approx(-(1 - 15 / 38))
    assert terms["r_C"] == pytest.approx(-0.25)
    assert terms["r_R"] == -1.0
    assert terms["r_S"] == pytest.approx(-(0.1**2 + 0.2**2))
    r, perf = combine_rewards(terms, cfg)
    assert float(perf) == pytest.approx(np.mean([terms[k] for k in ("r_F", "r_V", "r_C", "r_R")]))
    assert float(r) == float(perf)  # w_S = 0 by default
    # In the right lane there is no lane further right: r_R = 0.
    s, d, v, active = _scene([(0.0, 0.0, 30.0)])
    terms = reward_terms(
        ROAD, d, v, v, ego_neighbours(ROAD, s, d, active, VCFG), prev, prev, cfg, VCFG
    )
    assert float(terms["r_R"]) == 0.0 and float(terms["r_V"]) == 0.0 and float(terms["r_F"]) == 0.0


def test_reward_weights_are_validated():
    with pytest.raises(ValueError):
        RewardConfig(w_F=-1.0)
    with pytest.raises(ValueError):
        RewardConfig(w_F=0.0, w_V=0.0, w_C=0.0, w_R=0.0, w_S=1.0)
