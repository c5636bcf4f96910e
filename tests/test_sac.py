"""Smoothed SAC in the engine: the squashed Gaussian's density, the losses' known values, the
entropy temperature's direction, the config's checks, and a vmapped SAC run set that resumes
bit for bit and whose policies load and act as the deterministic tanh(mean)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _suite import TINY

from std3_jax import experiment, trainer
from std3_jax.buffer import Transition
from std3_jax.errors import ConfigError
from std3_jax.networks import LOG_STD_MAX, LOG_STD_MIN, GaussianActor, squashed_sample
from std3_jax.policy import load_policy
from std3_jax.rundir import RunDir
from std3_jax.variants import get_variant, make_hyperparams, with_default_switches

SAC = TINY.replace(algorithm="sac", policy_delay=1)


def test_squashed_samples_log_density_is_the_change_of_variables():
    mean = jnp.array([[0.3, -1.0], [2.0, 0.0], [-25.0, 25.0]])
    log_std = jnp.array([[-1.0, 0.5], [0.0, -3.0], [1.0, 1.0]])
    action, log_prob = squashed_sample(mean, log_std, jax.random.PRNGKey(3))
    noise = np.asarray(jax.random.normal(jax.random.PRNGKey(3), mean.shape), np.float64)
    m, s = np.asarray(mean, np.float64), np.exp(np.asarray(log_std, np.float64))
    u = m + s * noise
    gaussian = -0.5 * noise**2 - np.log(s) - 0.5 * math.log(2 * math.pi)
    expected = np.sum(gaussian[:2] - np.log1p(-(np.tanh(u[:2]) ** 2)), axis=-1)  # finite rows
    np.testing.assert_allclose(np.asarray(action), np.tanh(u), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(log_prob[:2]), expected, rtol=1e-5)
    # saturated tanh: 1 − tanh² underflows in float32, the softplus form stays finite
    assert np.isfinite(np.asarray(log_prob[2])) and float(log_prob[2]) > 40


def test_the_gaussian_actor_acts_as_tanh_of_its_mean_and_clips_log_std():
    actor = GaussianActor((8,), 2)
    obs = 100.0 * jax.random.normal(jax.random.PRNGKey(0), (5, 3))
    params = actor.init(jax.random.PRNGKey(1), obs)
    mean, log_std = actor.apply(params, obs, method="distribution")
    assert mean.shape == log_std.shape == (5, 2)
    np.testing.assert_array_equal(actor.apply(params, obs), jnp.tanh(mean))
    assert float(log_std.min()) >= LOG_STD_MIN and float(log_std.max()) <= LOG_STD_MAX


def _batch(key, size=6, obs=3, act=1, terminated=0.0):
    k = jax.random.split(key, 4)
    return Transition(
        obs=jax.random.normal(k[0], (size, obs)),
        action=jax.random.uniform(k[1], (size, act), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], (size,)),
        next_obs=jax.random.normal(k[3], (size, obs)),
        terminated=jnp.full((size,), terminated),
        truncated=jnp.zeros(size),
    )


def test_sac_critic_loss_regresses_on_the_reward_at_a_terminal_step():
    setup = trainer.make_setup(SAC)
    keys = jax.random.split(jax.random.PRNGKey(2), 4)
    actor = setup.actor.init(keys[0], jnp.zeros((1, 3)))
    critic = setup.critic.init(keys[1], jnp.zeros((1, 3)), jnp.zeros((1, 1)))
    batch = _batch(keys[2], terminated=1.0)
    hp = make_hyperparams(SAC, "sac")
    loss, q_mean = setup.losses.critic_loss(
        critic, actor, critic, batch, hp, keys[3], jnp.float32(0.7)
    )
    q = setup.critic.apply(critic, batch.obs, batch.action)
    expected = 0.5 * np.sum(np.mean((np.asarray(q) - np.asarray(batch.reward)[:, None]) ** 2, 0))
    np.testing.assert_allclose(float(loss), expected, rtol=1e-6)
    np.testing.assert_allclose(float(q_mean), float(jnp.mean(q)), rtol=1e-6)
    # not terminal: the target adds γ (min Q' − α log π'), so a larger α lowers it
    batch = batch._replace(terminated=jnp.zeros(6))
    low, _ = setup.losses.critic_loss(critic, actor, critic, batch, hp, keys[3], jnp.float32(0))
    high, _ = setup.losses.critic_loss(critic, actor, critic, batch, hp, keys[3], jnp.float32(9))
    assert float(low) != float(high)


@pytest.mark.parametrize("log_prob, direction", [(-5.0, -1), (3.0, +1)])
def test_the_temperature_falls_above_the_target_entropy_and_rises_below(log_prob, direction):
    setup = trainer.make_setup(SAC)  # H̄ = −|A| = −1
    assert setup.target_entropy == -1.0
    state = trainer.init(setup, jax.random.PRNGKey(0), make_hyperparams(SAC, "sac"))
    assert float(state.entropy.log_coef) == 0.0  # α₀ = init_entropy_coef = 1
    after = trainer.update_entropy_coef(setup, state, jnp.float32(log_prob))
    assert np.sign(float(after.entropy.log_coef)) == direction  # −log π = entropy > H̄: α falls


def test_the_config_keeps_the_two_algorithms_apart():
    with pytest.raises(ConfigError, match="one run trains one algorithm: td3 trains TD3; sac"):
        with_default_switches({}, [get_variant("td3"), get_variant("sac")])
    assert with_default_switches({}, [get_variant("ssac_c_lin")])["policy_delay"] == 1
    with pytest.raises(ConfigError, match=r"config.replace\(algorithm='sac'\)"):
        get_variant("ssac_s_fix").apply(TINY)
    with pytest.raises(ConfigError, match="trains TD3"):
        get_variant("std3_c_lin").apply(SAC)
    with pytest.raises(ConfigError, match="SAC explores by sampling its own policy"):
        SAC.replace(noise_type="ou")
    with pytest.raises(ConfigError, match="SAC's warm-up is uniform"):
        SAC.replace(warmup_actions="noise")
    with pytest.raises(ConfigError, match="td3 has none"):
        TINY.replace(init_entropy_coef=0.5)
    with pytest.raises(ConfigError, match="init_entropy_coef must be > 0"):
        SAC.replace(init_entropy_coef=0.0)
    # SAC reads no TD3 noise: a sweep over it changes no SAC run
    assert get_variant("sac").ignores("target_noise") and not get_variant("td3").ignores(
        "target_noise"
    )


def test_a_vmapped_sac_run_set_resumes_bit_for_bit_and_its_policies_act_deterministically(
    tmp_path,
):
    variants = "sac,ssac_c_lin,ssac_s_adapt"
    full, stopped = str(tmp_path / "full"), str(tmp_path / "stopped")
    result = experiment.run(
        experiment.prepare(SAC, variants, 2, full), progress=False, make_plots=False
    )
    experiment.run(
        experiment.prepare(SAC, variants, 2, stopped),
        progress=False,
        make_plots=False,
        max_chunks=1,
    )
    experiment.run(experiment.prepare_resume(stopped), progress=False, make_plots=False)
    rows = experiment.read_metrics(full + "/metrics.csv")
    assert rows == experiment.read_metrics(stopped + "/metrics.csv")  # α restored, not reset
    assert len(rows) == 2 * 3 * 2 and all(np.isfinite(r["eval_return"]) for r in rows)
    # SAC's α in metrics.csv: from 1 (init_entropy_coef), learned by each run on its own
    alphas = [r["entropy_coef"] for r in rows]
    assert all(0 < a < 1 for a in alphas) and len(set(alphas)) == len(alphas)
    summary = result["variants"]
    base, mine = summary["sac"]["roughness_mean"], summary["ssac_c_lin"]["roughness_mean"]
    assert summary["sac"]["roughness_change_pct"] == 0.0  # % vs SAC, its own baseline
    assert summary["ssac_c_lin"]["roughness_change_pct"] == pytest.approx(
        100 * (mine - base) / abs(base)
    )
    a = jax.tree.leaves(RunDir(full).load_policy_tree())
    b = jax.tree.leaves(RunDir(stopped).load_policy_tree())
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    policy = load_policy(full, "ssac_c_lin", 1)
    obs = jax.random.normal(jax.random.PRNGKey(0), (4, 3))
    action = np.asarray(jax.jit(policy)(obs))
    assert action.shape == (4, 1) and np.all(np.abs(action) <= 2.0)  # pendulum's torque box
    np.testing.assert_array_equal(action, np.asarray(policy(obs)))  # deterministic


def test_a_sac_sweep_trains_sac_once_and_each_point_of_its_smoothed_variant(tmp_path, capsys):
    from std3_jax import evaluate

    out = str(tmp_path / "swept")
    prepared = experiment.prepare(SAC, "sac,ssac_c_fix", 1, out, sweep={"fix_weight": [0.1, 1.0]})
    assert prepared.spec.labels == [
        "sac",
        "ssac_c_fix[fix_weight=0.1]",
        "ssac_c_fix[fix_weight=1]",
    ]
    result = experiment.run(prepared, progress=False, make_plots=False)
    assert set(result["variants"]) == set(prepared.spec.labels)
    with pytest.raises(ConfigError, match="none of the variants sac reads target_noise"):
        experiment.prepare(SAC, "sac", 1, str(tmp_path / "x"), sweep={"target_noise": [0.1, 0.2]})
    assert evaluate.main([out, "--variant", "ssac_c_fix[fix_weight=1]", "--episodes", "2"]) == 0
    assert "ssac_c_fix[fix_weight=1]" in capsys.readouterr().out
