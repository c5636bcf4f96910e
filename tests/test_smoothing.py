"""std3_jax.smoothing, the public regulariser: known values, any policy function under jit
and vmap, and the trainer's actor loss built from it, bit for bit, for every variant (TD3's
and SAC's)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax import smoothing, trainer
from std3_jax.buffer import Transition
from std3_jax.config import TrainConfig
from std3_jax.networks import squashed_sample
from std3_jax.variants import (
    REGULARIZER_CONTRASTIVE,
    REGULARIZER_SUPERVISED,
    VARIANTS,
    make_hyperparams,
)

CONFIG = TrainConfig(
    env="pendulum", total_steps=9, warmup_steps=5, eval_every=4, eval_episodes=1,
    episode_length=3, batch_size=4, buffer_size=32, actor_hidden=(4,), critic_hidden=(4,),
    use_smoothing=True, use_spatial=True, spatial_weight=0.3, use_reward_penalty=True,
    reward_penalty_weight=0.5,
)  # fmt: skip
SAC_CONFIG = CONFIG.replace(algorithm="sac", use_reward_penalty=False, reward_penalty_weight=0.0)
TD3_VARIANTS = [name for name, v in VARIANTS.items() if v.algorithm == "td3"]
SAC_VARIANTS = [name for name, v in VARIANTS.items() if v.algorithm == "sac"]


def test_known_values_of_the_two_regularisers_and_the_weights():
    weights = smoothing.roughness_weights(jnp.array([-2.0, 0.0]), jnp.array([2.0, 1.0]))
    np.testing.assert_array_equal(weights, [0.25, 0.25])  # ρ_norm in agent units
    unscaled = smoothing.roughness_weights(jnp.array([-2.0]), jnp.array([2.0]), "unscaled")
    np.testing.assert_array_equal(unscaled, [4.0])  # P = I in env units: (Δa / 2)²
    a = jnp.array([[0.0, 0.0], [1.0, -1.0]])
    b = jnp.array([[1.0, 1.0], [1.0, -1.0]])
    assert smoothing.contrastive(a, b, weights) == pytest.approx((0.25 * 2 + 0.0) / 2)
    assert smoothing.supervised(a, b, None) == pytest.approx(1.0)  # P = I: (2 + 0) / 2
    assert smoothing.fixed_weight(0.2) == pytest.approx(0.2)
    assert smoothing.linear_weight(jnp.float32(0.5), 0.6, 0.4) == 0.0  # phase 1
    assert smoothing.linear_weight(jnp.float32(0.8), 0.6, 0.4) == pytest.approx(0.2)
    band = dict(lam_min=1e-6, lam_max=1.0, rho_min=0.04, rho_max=0.05)
    assert smoothing.adaptive_weight(jnp.float32(0.1), 0.06, **band) == pytest.approx(0.2)
    assert smoothing.adaptive_weight(jnp.float32(0.1), 0.03, **band) == pytest.approx(0.05)
    assert smoothing.adaptive_weight(jnp.float32(0.1), 0.045, **band) == pytest.approx(0.1)


def test_any_policy_function_under_jit_and_vmap():
    def policy(params, obs):  # a plain function, no flax
        return jnp.tanh(obs @ params)

    def penalty(params, obs, next_obs):
        action, next_action = smoothing.actions_at(policy, params, obs, next_obs)
        return smoothing.contrastive(action, next_action, jnp.full((2,), 0.25))

    params = jax.random.normal(jax.random.PRNGKey(0), (3, 3, 2))  # three seeds' params
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, 3))
    batched = jax.jit(jax.vmap(penalty, in_axes=(0, None, None)))(params, obs, obs + 0.1)
    assert batched.shape == (3,) and np.all(np.asarray(batched) > 0)
    one = penalty(params[1], obs, obs + 0.1)
    np.testing.assert_allclose(batched[1], one, rtol=1e-6)
    grad = jax.grad(penalty)(params[0], obs, obs + 0.1)
    assert grad.shape == (3, 2) and np.any(np.asarray(grad) != 0)
    assert smoothing.contrastive(*smoothing.actions_at(policy, params[0], obs, obs), None) == 0


def _inputs(config):
    setup = trainer.make_setup(config)
    keys = jax.random.split(jax.random.PRNGKey(7), 8)
    actor_params = setup.actor.init(keys[0], jnp.zeros((1, 3)))
    critic_params = setup.critic.init(keys[1], jnp.zeros((1, 3)), jnp.zeros((1, 1)))
    batch = Transition(
        obs=jax.random.normal(keys[2], (4, 3)),
        action=jax.random.uniform(keys[3], (4, 1), minval=-1, maxval=1),
        reward=jax.random.normal(keys[4], (4,)),
        next_obs=jax.random.normal(keys[5], (4, 3)),
        terminated=jnp.zeros(4),
        truncated=jnp.zeros(4),
    )
    return setup, keys, actor_params, critic_params, batch


def _penalty(hp, batch, action, next_action, weights):
    return {
        int(REGULARIZER_SUPERVISED): smoothing.supervised(batch.action, next_action, weights),
        int(REGULARIZER_CONTRASTIVE): smoothing.contrastive(action, next_action, weights),
    }.get(int(hp.regularizer), jnp.float32(0.0))


@pytest.mark.parametrize("variant", TD3_VARIANTS)
def test_the_trainers_actor_loss_is_built_from_the_public_functions(variant):
    setup, keys, actor_params, critic_params, batch = _inputs(CONFIG)
    hp = make_hyperparams(CONFIG, variant)
    weight = jnp.float32(0.3)
    loss, info = setup.losses.actor_loss(actor_params, critic_params, batch, hp, weight, keys[6])

    # The same loss by hand from std3_jax.smoothing, eq. (6): L_μ + λ_s R_smooth (+ CAPS).
    weights = smoothing.roughness_weights(setup.info.action_low, setup.info.action_high)
    action, next_action = smoothing.actions_at(
        setup.actor.apply, actor_params, batch.obs, batch.next_obs
    )
    q_value = jnp.mean(setup.critic.apply(critic_params, batch.obs, action, method="q1"))
    penalty = _penalty(hp, batch, action, next_action, weights)
    expected = -q_value + weight * penalty
    caps = smoothing.spatial(
        setup.actor.apply, actor_params, batch.obs, action, keys[6], hp.spatial_sigma, weights
    )
    expected = expected + hp.spatial_weight * caps
    np.testing.assert_array_equal(info.smoothness_penalty, penalty)
    np.testing.assert_array_equal(info.spatial_penalty, caps)
    np.testing.assert_array_equal(loss, expected)


@pytest.mark.parametrize("variant", SAC_VARIANTS)
def test_sacs_actor_loss_adds_the_same_regulariser_on_its_deterministic_action(variant):
    setup, keys, actor_params, critic_params, batch = _inputs(SAC_CONFIG)
    hp = make_hyperparams(SAC_CONFIG, variant)
    weight, alpha = jnp.float32(0.3), jnp.float32(0.2)
    loss, info = setup.losses.actor_loss(
        actor_params, critic_params, batch, hp, weight, keys[6], alpha
    )

    # By hand: E[α log π(a|s) − min Q(s, a)], a ~ π(s), + λ_s R_smooth(μ) + λ_sp CAPS(μ),
    # μ(s) = tanh(mean(s)) the policy SAC is evaluated with, from std3_jax.smoothing.
    sample_key, spatial_key = jax.random.split(keys[6])
    mean, log_std = setup.actor.apply(actor_params, batch.obs, method="distribution")
    sampled, log_prob = squashed_sample(mean, log_std, sample_key)
    q = jnp.min(setup.critic.apply(critic_params, batch.obs, sampled), -1)
    weights = smoothing.roughness_weights(setup.info.action_low, setup.info.action_high)
    action, next_action = smoothing.actions_at(
        setup.actor.apply, actor_params, batch.obs, batch.next_obs
    )
    penalty = _penalty(hp, batch, action, next_action, weights)
    caps = smoothing.spatial(
        setup.actor.apply, actor_params, batch.obs, action, spatial_key, hp.spatial_sigma,
        weights,
    )  # fmt: skip
    expected = jnp.mean(alpha * log_prob - q) + weight * penalty + hp.spatial_weight * caps
    np.testing.assert_allclose(info.smoothness_penalty, penalty, rtol=1e-6)
    np.testing.assert_allclose(info.spatial_penalty, caps, rtol=1e-6)
    np.testing.assert_allclose(info.log_prob, jnp.mean(log_prob), rtol=1e-6)
    np.testing.assert_allclose(loss, expected, rtol=1e-6)
    assert (variant == "sac") == (float(penalty) == 0.0)
