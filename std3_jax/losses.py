"""TD3's critic loss and the STD3 actor loss, eq. (6); SAC's critic, actor and entropy
temperature losses, with the same regulariser on SAC's deterministic action tanh(mean)."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
from flax import linen as nn

from std3_jax import smoothing
from std3_jax.buffer import Transition
from std3_jax.networks import squashed_sample
from std3_jax.variants import REGULARIZER_CONTRASTIVE, REGULARIZER_SUPERVISED, HyperParams

Params = chex.ArrayTree


class ActorLossInfo(NamedTuple):
    """Parts of the actor loss, for logging."""

    q_value: jax.Array  # E[Q₁(s, μ(s))]
    smoothness_penalty: jax.Array  # R_smooth of the selected regulariser
    spatial_penalty: jax.Array  # CAPS spatial term (0 unless enabled)
    log_prob: jax.Array | None = None  # SAC: E[log π(a|s)], a ~ π(s), for α's loss


class Losses(NamedTuple):
    critic_loss: Callable[..., tuple[jax.Array, jax.Array]]
    actor_loss: Callable[..., tuple[jax.Array, ActorLossInfo]]


def entropy_coef_loss(
    log_entropy_coef: jax.Array, log_prob: jax.Array, target_entropy: float
) -> jax.Array:
    """SAC's temperature loss, −log α · (E[log π(a|s)] + H̄) with the policy's term fixed
    (SB3's and sbx's form): α grows while the policy's entropy is below H̄."""
    return -log_entropy_coef * jax.lax.stop_gradient(log_prob + target_entropy)


def make_losses(
    actor: nn.Module,
    critic: nn.Module,
    roughness_weights: jax.Array,
    *,
    use_smoothing: bool = True,
    use_spatial: bool = False,
    algorithm: str = "td3",
) -> Losses:
    """Bind the networks and the roughness norm P into the loss closures of `algorithm`
    (TD3/STD3, or SAC and its smoothed variants).

    Args:
      actor: μ(s; θ_μ), outputs in [−1, 1]^A (SAC: a `GaussianActor`, whose `distribution`
        method gives the policy's mean and log σ and whose call gives tanh(mean)).
      critic: twin Q(s, a; θ_Q), outputs [..., 2]; its `q1` method gives Q₁ alone, [...].
      roughness_weights: diagonal of P in the agent's action units (ρ of eq. 4).
      use_smoothing: compute μ(s_{t+1}) for the S/C regularisers; False compiles the
        plain TD3 actor loss (no extra forward pass).
      use_spatial: compute the CAPS spatial term.
    """

    def regularized(
        loss: jax.Array,
        actor_params: Params,
        batch: Transition,
        hp: HyperParams,
        smoothing_weight: jax.Array,
        action: jax.Array,
        next_action: jax.Array | None,
        key: jax.Array,
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """`loss` + λ_s R_smooth + λ_sp times the CAPS spatial term, each if compiled
        (eq. 6), and the two terms. R_smooth is the run's regulariser, selected by the traced
        `hp.regularizer`: E[ρ(a_t, μ(s_{t+1}))] (supervised) or E[ρ(μ(s_t), μ(s_{t+1}))]
        (contrastive), μ(s_t) = `action`, μ(s_{t+1}) = `next_action`."""
        penalty = jnp.float32(0.0)
        if use_smoothing:
            supervised = smoothing.supervised(batch.action, next_action, roughness_weights)
            contrastive = smoothing.contrastive(action, next_action, roughness_weights)
            is_supervised = (hp.regularizer == REGULARIZER_SUPERVISED).astype(jnp.float32)
            is_contrastive = (hp.regularizer == REGULARIZER_CONTRASTIVE).astype(jnp.float32)
            penalty = is_supervised * supervised + is_contrastive * contrastive
            loss = loss + smoothing_weight * penalty
        spatial = jnp.float32(0.0)
        if use_spatial:
            spatial = smoothing.spatial(
                actor.apply, actor_params, batch.obs, action, key, hp.spatial_sigma,
                roughness_weights,
            )  # fmt: skip
            loss = loss + hp.spatial_weight * spatial
        return loss, penalty, spatial

    def twin_td_loss(
        critic_params: Params, batch: Transition, target: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """Σ_i E[(Q_i(s_t, a_t) − y_t)²] of the twin critics with `target` y_t held fixed,
        and the mean Q."""
        target = jax.lax.stop_gradient(target)
        q = critic.apply(critic_params, batch.obs, batch.action)
        chex.assert_shape(q, (*batch.reward.shape, 2))
        return jnp.sum(jnp.mean(jnp.square(q - target[:, None]), axis=0)), jnp.mean(q)

    def critic_loss(
        critic_params: Params,
        target_actor_params: Params,
        target_critic_params: Params,
        batch: Transition,
        hp: HyperParams,
        key: jax.Array,
    ) -> tuple[jax.Array, jax.Array]:
        """L_Q = Σ_i E[(Q_i(s_t, a_t) − y_t)²], y_t = r_t + γ(1 − term) min_j Q'_j(s', ã')."""
        noise = hp.target_noise * jax.random.normal(key, batch.action.shape)
        noise = jnp.clip(noise, -hp.target_noise_clip, hp.target_noise_clip)
        next_action = jnp.clip(actor.apply(target_actor_params, batch.next_obs) + noise, -1, 1)
        next_q = jnp.min(critic.apply(target_critic_params, batch.next_obs, next_action), -1)
        target = batch.reward + hp.gamma * (1.0 - batch.terminated) * next_q
        return twin_td_loss(critic_params, batch, target)

    def actor_loss(
        actor_params: Params,
        critic_params: Params,
        batch: Transition,
        hp: HyperParams,
        smoothing_weight: jax.Array,
        key: jax.Array,
    ) -> tuple[jax.Array, ActorLossInfo]:
        """L_μ,smooth = −E[Q₁(s, μ(s))] + λ_s R_smooth, eq. (6).

        R_smooth = E[ρ(a_t, μ(s_{t+1}))] (supervised) or E[ρ(μ(s_t), μ(s_{t+1}))]
        (contrastive), selected by the traced `hp.regularizer`; μ(s_t) is shared with L_μ.
        The terms are `std3_jax.smoothing`'s.
        """
        if use_smoothing:
            action, next_action = smoothing.actions_at(
                actor.apply, actor_params, batch.obs, batch.next_obs
            )
        else:
            action, next_action = actor.apply(actor_params, batch.obs), None
        q_value = jnp.mean(critic.apply(critic_params, batch.obs, action, method="q1"))
        loss, penalty, spatial = regularized(
            -q_value, actor_params, batch, hp, smoothing_weight, action, next_action, key
        )
        return loss, ActorLossInfo(q_value, penalty, spatial)

    def sac_critic_loss(
        critic_params: Params,
        actor_params: Params,
        target_critic_params: Params,
        batch: Transition,
        hp: HyperParams,
        key: jax.Array,
        entropy_coef: jax.Array,
    ) -> tuple[jax.Array, jax.Array]:
        """L_Q = ½ Σ_i E[(Q_i(s_t, a_t) − y_t)²], y_t = r_t + γ(1 − term)
        (min_j Q'_j(s', a') − α log π(a'|s')), a' ~ π(s') of the current policy."""
        mean, log_std = actor.apply(actor_params, batch.next_obs, method="distribution")
        next_action, next_log_prob = squashed_sample(mean, log_std, key)
        next_q = jnp.min(critic.apply(target_critic_params, batch.next_obs, next_action), -1)
        next_value = next_q - entropy_coef * next_log_prob
        target = batch.reward + hp.gamma * (1.0 - batch.terminated) * next_value
        loss, q_mean = twin_td_loss(critic_params, batch, target)
        return 0.5 * loss, q_mean

    def sac_actor_loss(
        actor_params: Params,
        critic_params: Params,
        batch: Transition,
        hp: HyperParams,
        smoothing_weight: jax.Array,
        key: jax.Array,
        entropy_coef: jax.Array,
    ) -> tuple[jax.Array, ActorLossInfo]:
        """L_π = E[α log π(a|s) − min_i Q_i(s, a)], a ~ π(s) reparameterised, + λ_s R_smooth
        (+ λ_sp of the spatial term), the regulariser on the deterministic action
        μ(s) = tanh(mean(s)) as in eq. (6): supervised E[ρ(a_t, μ(s_{t+1}))], contrastive
        E[ρ(μ(s_t), μ(s_{t+1}))]."""
        sample_key, spatial_key = jax.random.split(key)
        size = batch.obs.shape[0]
        obs = jnp.concatenate([batch.obs, batch.next_obs]) if use_smoothing else batch.obs
        mean, log_std = actor.apply(actor_params, obs, method="distribution")
        sampled, log_prob = squashed_sample(mean[:size], log_std[:size], sample_key)
        q = jnp.min(critic.apply(critic_params, batch.obs, sampled), -1)
        q_value = jnp.mean(q)
        mean_log_prob = jnp.mean(log_prob)
        loss = jnp.mean(entropy_coef * log_prob - q)
        deterministic = jnp.tanh(mean)
        action, next_action = deterministic[:size], deterministic[size:]
        loss, penalty, spatial = regularized(
            loss, actor_params, batch, hp, smoothing_weight, action, next_action, spatial_key
        )
        return loss, ActorLossInfo(q_value, penalty, spatial, mean_log_prob)

    if algorithm == "sac":
        return Losses(critic_loss=sac_critic_loss, actor_loss=sac_actor_loss)
    return Losses(critic_loss=critic_loss, actor_loss=actor_loss)
