"""Running statistics and reward scaling match a NumPy re-implementation of SB3's VecNormalize."""

import jax
import jax.numpy as jnp
import numpy as np

from std3_jax import normalization


class NumpyRunningMeanStd:
    """SB3 `common/running_mean_std.py`, in plain NumPy float64."""

    def __init__(self, shape=(), epsilon=1e-4):
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = epsilon

    def update(self, arr):
        batch_mean, batch_var, batch_count = np.mean(arr, 0), np.var(arr, 0), arr.shape[0]
        delta = batch_mean - self.mean
        tot = self.count + batch_count
        new_mean = self.mean + delta * batch_count / tot
        m2 = self.var * self.count + batch_var * batch_count
        m2 = m2 + np.square(delta) * self.count * batch_count / tot
        self.mean, self.var, self.count = new_mean, m2 / tot, tot


def numpy_vecnormalize(observations, rewards, dones, gamma, clip_obs=10.0, clip_reward=10.0):
    """SB3 VecNormalize.step_wait for one env: returns normalised obs and rewards per step."""
    obs_rms, ret_rms, ret = (
        NumpyRunningMeanStd((observations.shape[1],)),
        NumpyRunningMeanStd(),
        0.0,
    )
    norm_obs, norm_rew = [], []
    for obs, reward, done in zip(observations, rewards, dones):
        obs_rms.update(obs[None])
        ret = ret * gamma + reward
        ret_rms.update(np.array([ret]))
        norm_obs.append(
            np.clip((obs - obs_rms.mean) / np.sqrt(obs_rms.var + 1e-8), -clip_obs, clip_obs)
        )
        norm_rew.append(np.clip(reward / np.sqrt(ret_rms.var + 1e-8), -clip_reward, clip_reward))
        if done:
            ret = 0.0
    return np.array(norm_obs), np.array(norm_rew), obs_rms, ret_rms


def test_matches_sb3_vecnormalize_stream():
    rng = np.random.default_rng(0)
    steps, gamma = 1500, 0.98
    observations = (rng.normal(size=(steps, 3)) * [1.0, 5.0, 0.1] + [0.0, 2.0, -1.0]).astype(
        np.float32
    )
    rewards = rng.normal(-3.0, 2.0, size=steps).astype(np.float32)
    dones = (np.arange(steps) % 200 == 199).astype(np.float32)
    ref_obs, ref_rew, ref_obs_rms, ref_ret_rms = numpy_vecnormalize(
        observations, rewards, dones, gamma
    )

    def step(state, inputs):
        obs, reward, done = inputs
        state = normalization.update(state, obs, reward, done, jnp.float32(gamma))
        out = (
            normalization.normalize_obs(state.obs_rms, obs, 10.0),
            normalization.normalize_reward(state.return_rms, reward, 10.0),
        )
        return state, out

    final, (got_obs, got_rew) = jax.jit(lambda s, xs: jax.lax.scan(step, s, xs))(
        normalization.init(3), (observations, rewards, dones)
    )
    np.testing.assert_allclose(final.obs_rms.mean, ref_obs_rms.mean, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(final.obs_rms.var, ref_obs_rms.var, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(final.return_rms.var, ref_ret_rms.var, rtol=1e-5)
    # float32 vs float64: a 1e-6 error in the mean of the σ = 0.1 component is 1e-5 after
    # dividing by σ, so the normalised observations get a slightly looser bound.
    np.testing.assert_allclose(got_obs, ref_obs, atol=5e-5)
    np.testing.assert_allclose(got_rew, ref_rew, atol=1e-5)


def test_initial_statistics_are_sb3s():
    state = normalization.init(2)
    np.testing.assert_array_equal(state.obs_rms.mean, [0.0, 0.0])
    np.testing.assert_array_equal(state.obs_rms.var, [1.0, 1.0])
    np.testing.assert_allclose(state.obs_rms.count, 1e-4)
    np.testing.assert_allclose(
        normalization.normalize_obs(state.obs_rms, jnp.array([50.0, -3.0]), 10.0),
        [10.0, -3.0],
        rtol=1e-6,
    )


def test_several_envs_match_sb3_vecnormalize_with_as_many_envs():
    """n envs stepped together: VecNormalize folds the n observations and the n discounted
    returns into the statistics as one batch per step, and resets each env's return at its
    own episode end."""
    rng = np.random.default_rng(1)
    steps, n, gamma = 300, 4, 0.98
    observations = rng.normal(size=(steps, n, 3)).astype(np.float32) * [1.0, 3.0, 0.2]
    rewards = rng.normal(-1.0, 2.0, size=(steps, n)).astype(np.float32)
    dones = (rng.random((steps, n)) < 0.05).astype(np.float32)
    obs_rms, ret_rms, ret = NumpyRunningMeanStd((3,)), NumpyRunningMeanStd(), np.zeros(n)
    for obs, reward, done in zip(observations, rewards, dones):
        obs_rms.update(obs)
        ret = ret * gamma + reward
        ret_rms.update(ret)
        ret[done > 0] = 0.0

    def step(state, inputs):
        return normalization.update(state, *inputs, jnp.float32(gamma)), None

    final, _ = jax.jit(lambda s, xs: jax.lax.scan(step, s, xs))(
        normalization.init(3, (n,)), (observations, rewards, dones)
    )
    assert final.discounted_return.shape == (n,)
    np.testing.assert_allclose(final.obs_rms.mean, obs_rms.mean, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(final.obs_rms.var, obs_rms.var, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(final.obs_rms.count, obs_rms.count, rtol=1e-6)
    np.testing.assert_allclose(final.return_rms.var, ret_rms.var, rtol=1e-5)
    np.testing.assert_allclose(final.discounted_return, ret, rtol=1e-5, atol=1e-6)
