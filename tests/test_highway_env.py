"""The highway envs behind `envs.make`: interface, wrappers, properties and scripted drives."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training as brax_training
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import std3_jax_envs as envs
from std3_jax_envs.highway import make_driving, make_overtaking
from std3_jax_envs.highway.agent import OBS_SIZE
from std3_jax_envs.highway.road import signed_gap

TERMS = ("r_F", "r_V", "r_C", "r_R", "r_S")
INFO = ("requested_action", "executed_action", "safe_low", "safe_high")


@pytest.fixture(scope="module")
def driving():
    return make_driving()


@pytest.mark.parametrize("name", ["highway_overtaking", "highway_driving"])
def test_make_gives_a_brax_env(name):
    env = envs.make(name)
    assert env.observation_size == OBS_SIZE == 38 and env.action_size == 2
    low, high = envs.action_bounds(env)
    np.testing.assert_array_equal(low, [-1, -1])
    np.testing.assert_array_equal(high, [1, 1])
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert state.obs.shape == (38,) and state.obs.dtype == jnp.float32
    nxt = jax.jit(env.step)(state, jnp.zeros(2))
    assert nxt.obs.shape == (38,) and nxt.reward.shape == () and nxt.done.shape == ()
    assert set(TERMS) <= set(nxt.metrics) and set(INFO) <= set(nxt.info)
    assert jax.tree.structure(state) == jax.tree.structure(nxt)  # scan/AutoReset-compatible
    assert np.all(np.isfinite(np.asarray(nxt.obs)))


def test_unknown_options_are_rejected():
    with pytest.raises(TypeError, match="unknown highway option"):
        make_driving(n_trafic=3)
    with pytest.raises(ValueError, match="exactly one"):
        make_overtaking(n_traffic=4)
    with pytest.raises(ValueError, match="do not fit"):
        make_driving(n_traffic=500)


def test_overrides_reach_the_config():
    env = make_driving(n_traffic=50, w_S=1.0, safety=False)
    assert env.n_slots == 56 and env.config.reward.w_S == 1.0 and not env.config.safety
    active = jax.jit(lambda k: env.reset(k).pipeline_state.traffic.active)(jax.random.PRNGKey(0))
    assert int(active.sum()) == 51


def test_vmap_scan_and_brax_wrappers():
    env = envs.make("highway_driving", n_traffic=6, episode_length=20)
    env = brax_training.AutoResetWrapper(brax_training.VmapWrapper(env))
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (30, 3, 2), minval=-1, maxval=1)

    def body(s, a):
        s = env.step(s, a)
        return s, (s.done, s.info["truncation"], s.reward)

    _, (done, trunc, reward) = jax.jit(lambda s: jax.lax.scan(body, s, actions))(state)
    assert done.shape == (30, 3)
    np.testing.assert_array_equal(np.asarray(trunc[19]), 1.0)  # the 20-step time limit
    assert np.all(np.isfinite(np.asarray(reward)))


# ----- property test ---------------------------------------------------------------------

T_FUZZ = 12


def _fuzz_rollout(env):
    def rollout(key, n_active, actions):
        state = env.reset_with(key, n_active)
        hs = state.pipeline_state
        fr, active = hs.frenet, hs.traffic.active
        ds = signed_gap(env.road, fr.s[:, None], fr.s[None, :])
        dd = fr.d[:, None] - fr.d[None, :]
        pair = active[:, None] & active[None, :] & ~jnp.eye(env.n_slots, dtype=bool)
        overlap = jnp.any(pair & (jnp.abs(ds) < 5.0) & (jnp.abs(dd) < 2.0))

        def body(s, a):
            s = env.step(s, a)
            out = {k: s.metrics[k] for k in TERMS}
            out.update({k: s.info[k] for k in INFO}, reward=s.reward, obs=s.obs)
            return s, out

        return overlap, jax.lax.scan(body, state, actions)[1]

    return jax.jit(rollout)


@pytest.fixture(scope="module")
def fuzz_rollout(driving):
    return _fuzz_rollout(driving)


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_active=st.integers(0, 20),
    actions=hnp.arrays(np.float32, (T_FUZZ, 2), elements=st.floats(-1.5, 1.5, width=32)),
)
def test_property_fuzzed_actions_and_traffic(fuzz_rollout, seed, n_active, actions):
    overlap, out = fuzz_rollout(jax.random.PRNGKey(seed), jnp.int32(n_active), actions)
    out = jax.tree.map(np.asarray, out)
    assert not bool(overlap), "vehicles overlap at reset"
    assert all(np.all(np.isfinite(v)) for v in out.values()), "NaN or inf"
    for k in (*TERMS, "reward"):
        assert np.all((out[k] >= -1.0) & (out[k] <= 0.0)), k
    low, high, req, exe = (out[k] for k in ("safe_low", "safe_high", *INFO[:2]))
    assert np.all(low <= high) and np.all(low >= -1) and np.all(high <= 1)
    assert np.all((exe >= low) & (exe <= high)), "executed action outside the safe box"
    np.testing.assert_array_equal(exe, np.clip(req, low, high))  # the nearest safe action
    # (XLA on CPU flushes float32 subnormals to zero, hence the tiny atol.)
    np.testing.assert_allclose(req, np.clip(actions, -1, 1), rtol=0, atol=1e-37)


# ----- scripted drives -------------------------------------------------------------------


OVERTAKE, STAY_BEHIND, FULL_SPEED = 0, 1, 2


def _scripted(state, policy):
    """0: middle lane at 30 m/s, back right once 40 m past the lead vehicle;
    1: stay behind at 20 m/s in the right lane; 2: 30 m/s in the right lane (rear-ends)."""
    fr = state.pipeline_state.frenet
    past = fr.s[0] - fr.s[1] > 40.0
    overtake = jnp.where(past, jnp.array([1.0, -1.0]), jnp.array([1.0, 0.0]))
    behind = jnp.array([2 * 20.0 / 30.0 - 1.0, -1.0])
    full = jnp.array([1.0, -1.0])
    return jnp.select([policy == OVERTAKE, policy == STAY_BEHIND], [overtake, behind], full)


@pytest.fixture(scope="module", params=[False, True], ids=["unsafe", "safety"])
def overtaking_runs(request):
    """600-step episodes of the three scripted policies × 3 seeds, one compiled program."""
    env = envs.make("highway_overtaking", safety=request.param)

    def one(policy, key):
        def body(s, _):
            s = env.step(s, _scripted(s, policy))
            fr = s.pipeline_state.frenet
            return s, (s.reward, s.done, s.metrics["collision"], fr.s[0] - fr.s[1], fr.d[0])

        return jax.lax.scan(body, env.reset(key), None, length=600)[1]

    policies = jnp.repeat(jnp.arange(3), 3)
    keys = jnp.tile(jax.random.split(jax.random.PRNGKey(7), 3), (3, 1))
    out = jax.tree.map(np.asarray, jax.jit(jax.vmap(one))(policies, keys))
    runs = {p: jax.tree.map(lambda x, p=p: x[3 * p : 3 * p + 3], out) for p in range(3)}
    return request.param, runs


def test_scripted_overtaking_beats_staying_behind(overtaking_runs):
    _, runs = overtaking_runs
    r, done, col, ahead, d = runs[OVERTAKE]
    assert col.sum() == 0 and not done[:, :-1].any()  # only the time limit ends it
    assert np.all(ahead[:, -1] > 100.0) and np.all(np.abs(d[:, -1]) < 0.1)  # past, back right
    assert np.all(d.max(axis=1) > 3.5)  # it did use the middle lane
    r_behind, done_behind, col_behind, ahead_behind, _ = runs[STAY_BEHIND]
    assert col_behind.sum() == 0 and np.all(ahead_behind < 0)
    ret, ret_behind = r.sum(axis=1), r_behind.sum(axis=1)
    assert np.all(ret > ret_behind + 50.0), (ret, ret_behind)


def test_safety_check_prevents_a_rear_end_collision(overtaking_runs):
    safety, runs = overtaking_runs
    r, done, col, ahead, _ = runs[FULL_SPEED]
    if safety:
        assert col.sum() == 0 and not done[:, :-1].any() and np.all(ahead < -5.0)
    else:
        first = done.argmax(axis=1)
        rows = np.arange(first.shape[0])
        assert np.all(first < 599) and np.all(col[rows, first] == 1)
        np.testing.assert_array_equal(r[rows, first], -1.0)  # terminal r = −1


def test_leaving_the_road_terminates():
    env = make_overtaking()

    def run(key):
        state = env.reset(key)
        hs = state.pipeline_state
        moved = hs.vehicles.replace(y=hs.vehicles.y.at[0].set(11.0))  # straight road: y = d
        state = state.replace(pipeline_state=hs.replace(vehicles=moved))
        return env.step(state, jnp.array([0.0, 1.0]))

    nxt = jax.jit(run)(jax.random.PRNGKey(0))
    assert float(nxt.done) == 1.0 and float(nxt.metrics["offroad"]) == 1.0
    assert float(nxt.reward) == -1.0


def test_smoothness_term_uses_the_executed_actions():
    env = make_overtaking(w_S=1.0)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    s1 = step(state, jnp.array([0.2, -1.0]))
    s2 = step(s1, jnp.array([0.2, -1.0]))
    assert float(s2.metrics["r_S"]) == 0.0
    s3 = step(s2, jnp.array([-0.8, 0.0]))  # Δa = (−1, +1): ρ_norm = 0.25 + 0.25
    assert float(s3.metrics["r_S"]) == pytest.approx(-0.5)
    s4 = step(s3, jnp.array([1.0, -1.0]))  # Δa = (1.8, −1): ρ_norm = 0.81 + 0.25 → clipped
    assert float(s4.metrics["r_S"]) == -1.0
    terms = {k: float(s3.metrics[k]) for k in TERMS}
    expected = (0.75 * terms["r_V"] + 0.25 * terms["r_R"] + terms["r_S"]) / 2.0
    assert float(s3.reward) == pytest.approx(expected, abs=1e-6)
    assert float(s3.metrics["performance"]) == pytest.approx(
        0.75 * terms["r_V"] + 0.25 * terms["r_R"], abs=1e-6
    )


def test_driving_5000_steps_of_a_constant_action(driving):
    action = jnp.array([0.6, -1.0])  # 24 m/s, right lane

    def one(key):
        state = driving.reset(key)

        def body(s, _):
            s = driving.step(s, action)
            ok = jnp.all(jnp.isfinite(s.obs)) & jnp.isfinite(s.reward)
            return s, (ok, s.metrics["lane_changes"], s.metrics["collision"])

        final, out = jax.lax.scan(body, state, None, length=5000)
        return state.pipeline_state, final.pipeline_state, out

    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    first, last, (ok, changes, col) = jax.tree.map(np.asarray, jax.jit(jax.vmap(one))(keys))
    assert ok.all(), "NaN or inf in 5000 steps"
    assert np.all(np.isfinite(last.vehicles.x)) and np.all(np.isfinite(last.vehicles.v))
    active = first.traffic.active[:, 1:]
    travelled = (
        np.abs(last.vehicles.x - first.vehicles.x)[:, 1:]
        + np.abs(last.vehicles.y - first.vehicles.y)[:, 1:]
    )
    assert np.all(travelled[active] > 1.0) and np.all(last.vehicles.v[:, 1:][active] > 10.0)
    assert np.all(changes.sum(axis=1) >= 10), changes.sum(axis=1)  # traffic changes lanes
    lanes_used = {int(k) for k in np.round(last.frenet.d[:, 1:][active] / 4.0)}
    assert len(lanes_used) >= 2
    assert col.sum() == 0


def test_reward_with_a_traced_smoothness_weight_equals_the_env_built_with_it():
    """`reward_with_smoothness_weight(state, w)` (the td3_reward_penalty reward) is the
    reward of the env built with w_S = w, step by step, and keeps −1 for a crash."""
    plain, weighted = make_overtaking(), make_overtaking(w_S=0.4)
    actions = jnp.array([[0.2, -1.0], [-0.8, 0.0], [1.0, -1.0], [0.0, 0.5]])

    def run(env, key):
        def body(state, action):
            state = env.step(state, action)
            return state, (state.reward, plain.reward_with_smoothness_weight(state, 0.4))

        return jax.lax.scan(body, env.reset(key), actions)[1]

    key = jax.random.PRNGKey(3)
    own_plain, traced = jax.jit(lambda k: run(plain, k))(key)
    own_weighted, _ = jax.jit(lambda k: run(weighted, k))(key)
    np.testing.assert_allclose(traced, own_weighted, rtol=1e-6, atol=1e-7)
    assert np.any(np.abs(np.asarray(own_weighted) - np.asarray(own_plain)) > 1e-3)
    crashed = make_overtaking().reset(key)
    crashed = crashed.replace(metrics={**crashed.metrics, "collision": jnp.float32(1.0)})
    assert float(plain.reward_with_smoothness_weight(crashed, 0.4)) == -1.0


def test_the_safe_overtaking_env_is_overtaking_with_the_safety_check():
    safe, plain = envs.make("highway_overtaking_safe"), envs.make("highway_overtaking")
    assert safe.unwrapped.config.safety and not plain.unwrapped.config.safety
    assert safe.unwrapped.config == plain.unwrapped.config.__class__(
        **{**plain.unwrapped.config.__dict__, "safety": True}
    )
    assert safe.episode_length == plain.episode_length == 600
