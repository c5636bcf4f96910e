"""`make_train(config) -> (init, train_chunk, evaluate)`: the jitted STD3 trainer.

Every function is pure, takes and returns the whole `TrainState`, and contains no Python
branch on traced values, so `jax.vmap` over seeds and variants (stacked `HyperParams`)
turns any of them into one program for all runs. The host loop (see `experiment.py`)
only calls them between chunks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.envs.base import Env
from brax.envs.base import State as EnvState
from flax import struct

import envs
from envs.wrappers import FreshAutoResetWrapper
from std3_jax import buffer, networks, normalization, roughness, schedules
from std3_jax.config import TrainConfig
from std3_jax.evaluation import EpisodeMetrics, make_episode_runner
from std3_jax.losses import make_losses
from std3_jax.networks import Actor, TwinCritic
from std3_jax.variants import SCHEDULE_ADAPTIVE, SCHEDULE_LINEAR, HyperParams

Params = chex.ArrayTree


@struct.dataclass
class SmoothingState:
    """Adaptive-schedule state: λ_k and the (optionally averaged) roughness estimate."""

    adaptive_weight: jax.Array
    roughness_ema: schedules.RoughnessEMA


@struct.dataclass
class TrainState:
    """The whole state of one training run (one seed, one variant)."""

    actor_params: Params
    critic_params: Params
    target_actor_params: Params
    target_critic_params: Params
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    buffer: buffer.ReplayBufferState
    normalizer: normalization.NormalizerState
    env_state: EnvState
    exploration_state: jax.Array  # OU noise x_t (zeros for Gaussian noise)
    prev_action: jax.Array  # a_{t−1} in agent units, for the reward-penalty baseline
    smoothing: SmoothingState
    hparams: HyperParams
    env_steps: jax.Array
    gradient_steps: jax.Array
    key: jax.Array


class ChunkMetrics(NamedTuple):
    """Means over one `train_chunk` (per run)."""

    critic_loss: jax.Array
    actor_loss: jax.Array
    q_value: jax.Array
    smoothness_penalty: jax.Array
    smoothing_weight: jax.Array
    nonfinite: jax.Array  # True if any loss in the chunk was NaN/inf


class EvalMetrics(NamedTuple):
    """Evaluation results (means over the E episodes), eq. (7) and sec. 5.3."""

    episode_return: jax.Array
    reward_per_step: jax.Array
    roughness: jax.Array
    smoothness: jax.Array
    fft_smoothness: jax.Array
    smoothing_weight: jax.Array  # λ_s in force during the chunk just evaluated
    episode_returns: jax.Array  # [E]
    episode_roughness: jax.Array  # [E]
    actions: jax.Array  # [T, A] the first episode's actions, env units


class Trainer(NamedTuple):
    """The pure functions of a trainer; `jit`/`vmap` them at the call site."""

    init: Callable[[jax.Array, HyperParams], TrainState]
    train_chunk: Callable[[TrainState], tuple[TrainState, ChunkMetrics]]
    evaluate: Callable[[TrainState], tuple[TrainState, EvalMetrics]]


class EnvInfo(NamedTuple):
    """Static facts about the training environment."""

    observation_size: int
    action_size: int
    action_low: np.ndarray
    action_high: np.ndarray
    episode_length: int
    backend: str  # the physics backend in use ("jax" for the pure-JAX envs)


def make_env(config: TrainConfig) -> tuple[Env, EnvInfo]:
    """The time-limited env of `config` and its static sizes and action bounds."""
    overrides = {} if config.backend is None else {"backend": config.backend}
    env = envs.make(config.env, episode_length=config.episode_length, **overrides)
    low, high = envs.action_bounds(env)
    return env, EnvInfo(
        observation_size=int(env.observation_size),
        action_size=int(env.action_size),
        action_low=low,
        action_high=high,
        episode_length=int(env.episode_length),
        backend=str(env.backend),
    )


def agent_roughness_weights(config: TrainConfig, info: EnvInfo) -> np.ndarray:
    """Diagonal P for actions in agent units [−1, 1], equal to the env-unit P of
    `config.roughness_norm` (ρ_norm: Δa⁻² with Δa the env range; unscaled: P = I)."""
    half_range = (info.action_high - info.action_low) / 2.0
    if config.roughness_norm == "normalized":
        return np.full(info.action_size, 0.25, np.float32)
    return np.square(half_range).astype(np.float32)


def env_roughness_weights(config: TrainConfig, info: EnvInfo) -> jax.Array | None:
    """P for actions in env units (None = identity)."""
    if config.roughness_norm == "normalized":
        return roughness.normalized_weights(info.action_low, info.action_high)
    return None


def smoothing_weight(hp: HyperParams, smoothing: SmoothingState, progress: jax.Array) -> jax.Array:
    """λ_s(f) of the run's schedule: fixed λ, the linear ramp, or the adaptive λ_k."""
    linear = schedules.linear_value(progress, hp.f_p1, hp.lin_max_weight)
    return jnp.where(
        hp.schedule_kind == SCHEDULE_LINEAR,
        linear,
        jnp.where(
            hp.schedule_kind == SCHEDULE_ADAPTIVE, smoothing.adaptive_weight, hp.fixed_weight
        ),
    )


def make_train(config: TrainConfig, *, with_smoothing: bool = True) -> Trainer:
    """Build the trainer for `config`.

    Args:
      config: the run configuration (validated on construction).
      with_smoothing: compile the STD3 regularisers (μ(s_{t+1}) in the actor loss). With
        False the program is plain TD3 whatever the hyperparameters say; use it only when
        every run is `td3` (as `experiment.run` does), to benchmark TD3 fairly.

    Returns:
      `Trainer(init, train_chunk, evaluate)`:
        - `init(key, hparams)` builds networks, optimisers and buffer and runs the
          warm-up: its own scan of `warmup_steps` uniformly random actions;
        - `train_chunk(state)` runs `eval_every` env steps, each with one critic update,
          and an actor + target update every `policy_delay` steps (TD3);
        - `evaluate(state)` runs `eval_episodes` deterministic episodes on separate envs
          and updates the adaptive λ_k from the roughness estimate ρ̃, eq. (7).
    """
    env, info = make_env(config)
    train_env = FreshAutoResetWrapper(env)
    action_low = jnp.asarray(info.action_low)
    action_high = jnp.asarray(info.action_high)
    actor = Actor(config.actor_hidden, info.action_size)
    critic = TwinCritic(config.critic_hidden)
    actor_opt = optax.adam(config.actor_lr)
    critic_opt = optax.adam(config.critic_lr)
    losses = make_losses(
        actor,
        critic,
        jnp.asarray(agent_roughness_weights(config, info)),
        with_next_action=with_smoothing,
        with_spatial=config.spatial_weight > 0,
    )
    env_weights = env_roughness_weights(config, info)
    penalty_weights = roughness.normalized_weights(action_low, action_high)

    def to_env_units(action: jax.Array) -> jax.Array:
        return networks.to_env_units(action, action_low, action_high)

    def normalized_obs(state: TrainState, obs: jax.Array) -> jax.Array:
        if not config.normalize_obs:
            return obs
        return normalization.normalize_obs(state.normalizer.obs_rms, obs, state.hparams.obs_clip)

    def env_step(state: TrainState, action: jax.Array) -> TrainState:
        """Step the training env with an agent-unit action and store the transition."""
        hp = state.hparams
        env_state = train_env.step(state.env_state, to_env_units(action))
        done = env_state.done
        truncated = env_state.info["truncation"]
        reward = env_state.reward
        if config.reward_penalty_weight > 0:
            # r_S: normalized roughness of the executed pair, 0 at an episode's first step.
            first = state.env_state.info["steps"] == 0
            r_s = -roughness.immediate_roughness(
                to_env_units(state.prev_action), to_env_units(action), penalty_weights
            )
            reward = reward + hp.reward_penalty_weight * jnp.where(first, 0.0, r_s)
        final_obs = env_state.info["final_obs"]
        transition = buffer.Transition(
            obs=state.env_state.obs,
            action=action,
            reward=reward,
            next_obs=final_obs,
            terminated=done * (1.0 - truncated),
            truncated=truncated,
        )
        normalizer = normalization.update(state.normalizer, final_obs, reward, done, hp.gamma)
        return state.replace(
            buffer=buffer.insert(state.buffer, transition),
            normalizer=normalizer,
            env_state=env_state,
            exploration_state=jnp.where(done > 0, 0.0, state.exploration_state),
            prev_action=action,
            env_steps=state.env_steps + 1,
        )

    def explore(state: TrainState, key: jax.Array) -> tuple[TrainState, jax.Array]:
        """Behaviour policy β(s) = clip(μ(s) + ε, −1, 1), ε Gaussian or Ornstein-Uhlenbeck."""
        hp = state.hparams
        mean = actor.apply(state.actor_params, normalized_obs(state, state.env_state.obs))
        white = jax.random.normal(key, mean.shape)
        if config.noise_type == "ou":
            # SB3's OrnsteinUhlenbeckActionNoise with dt = 1e-2: x ← x − θ x dt + σ √dt ε.
            dt = 1e-2
            noise = state.exploration_state * (1.0 - hp.ou_theta * dt)
            noise = noise + hp.exploration_noise * np.sqrt(dt) * white
        else:
            noise = hp.exploration_noise * white
        state = state.replace(exploration_state=noise)
        return state, jnp.clip(mean + noise, -1.0, 1.0)

    def init(key: jax.Array, hparams: HyperParams) -> TrainState:
        key, actor_key, critic_key, env_key, warmup_key = jax.random.split(key, 5)
        obs = jnp.zeros((1, info.observation_size))
        act = jnp.zeros((1, info.action_size))
        actor_params = actor.init(actor_key, obs)
        critic_params = critic.init(critic_key, obs, act)
        state = TrainState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_actor_params=actor_params,
            target_critic_params=critic_params,
            actor_opt_state=actor_opt.init(actor_params),
            critic_opt_state=critic_opt.init(critic_params),
            buffer=buffer.init(config.buffer_size, info.observation_size, info.action_size),
            normalizer=normalization.init(info.observation_size),
            env_state=train_env.reset(env_key),
            exploration_state=jnp.zeros(info.action_size),
            prev_action=jnp.zeros(info.action_size),
            smoothing=SmoothingState(
                adaptive_weight=jnp.asarray(hparams.adapt_init_weight, jnp.float32),
                roughness_ema=schedules.ema_init(),
            ),
            hparams=hparams,
            env_steps=jnp.int32(0),
            gradient_steps=jnp.int32(0),
            key=key,
        )

        def warmup_step(state: TrainState, key: jax.Array) -> tuple[TrainState, None]:
            action = jax.random.uniform(key, (info.action_size,), minval=-1.0, maxval=1.0)
            return env_step(state, action), None

        keys = jax.random.split(warmup_key, config.warmup_steps)
        state, _ = jax.lax.scan(warmup_step, state, keys)
        return state

    def sample_batch(state: TrainState, key: jax.Array) -> buffer.Transition:
        """A batch normalised with the current statistics (raw data stays in the buffer)."""
        batch = buffer.sample(state.buffer, key, config.batch_size)
        if config.normalize_obs:
            rms, clip = state.normalizer.obs_rms, state.hparams.obs_clip
            batch = batch._replace(
                obs=normalization.normalize_obs(rms, batch.obs, clip),
                next_obs=normalization.normalize_obs(rms, batch.next_obs, clip),
            )
        if config.normalize_reward:
            reward = normalization.normalize_reward(
                state.normalizer.return_rms, batch.reward, state.hparams.reward_clip
            )
            batch = batch._replace(reward=reward)
        return batch

    def critic_update(state: TrainState, batch: buffer.Transition, key: jax.Array):
        (loss, q), grads = jax.value_and_grad(losses.critic_loss, has_aux=True)(
            state.critic_params,
            state.target_actor_params,
            state.target_critic_params,
            batch,
            state.hparams,
            key,
        )
        updates, opt_state = critic_opt.update(grads, state.critic_opt_state, state.critic_params)
        state = state.replace(
            critic_params=optax.apply_updates(state.critic_params, updates),
            critic_opt_state=opt_state,
            gradient_steps=state.gradient_steps + 1,
        )
        return state, loss, q

    def actor_update(
        state: TrainState, batch: buffer.Transition, weight: jax.Array, key: jax.Array
    ):
        (loss, parts), grads = jax.value_and_grad(losses.actor_loss, has_aux=True)(
            state.actor_params, state.critic_params, batch, state.hparams, weight, key
        )
        updates, opt_state = actor_opt.update(grads, state.actor_opt_state, state.actor_params)
        actor_params = optax.apply_updates(state.actor_params, updates)
        tau = state.hparams.tau
        return (
            state.replace(
                actor_params=actor_params,
                actor_opt_state=opt_state,
                target_actor_params=optax.incremental_update(
                    actor_params, state.target_actor_params, tau
                ),
                target_critic_params=optax.incremental_update(
                    state.critic_params, state.target_critic_params, tau
                ),
            ),
            loss,
            parts,
        )

    def collect_and_update_critic(state: TrainState) -> tuple[TrainState, tuple]:
        key, explore_key, sample_key, noise_key = jax.random.split(state.key, 4)
        state, action = explore(state.replace(key=key), explore_key)
        state = env_step(state, action)
        batch = sample_batch(state, sample_key)
        state, loss, q = critic_update(state, batch, noise_key)
        return state, (loss, q)

    def training_step(state: TrainState, _) -> tuple[TrainState, tuple]:
        """policy_delay env steps and critic updates, then one actor and target update."""

        def critic_only(state, _):
            return collect_and_update_critic(state)

        state, (critic_losses, qs) = jax.lax.scan(
            critic_only, state, None, length=config.policy_delay
        )
        key, sample_key, spatial_key = jax.random.split(state.key, 3)
        state = state.replace(key=key)
        progress = state.env_steps.astype(jnp.float32) / config.total_steps
        weight = smoothing_weight(state.hparams, state.smoothing, progress)
        batch = sample_batch(state, sample_key)
        state, actor_loss, parts = actor_update(state, batch, weight, spatial_key)
        metrics = (
            jnp.mean(critic_losses),
            actor_loss,
            jnp.mean(qs),
            parts.smoothness_penalty,
            weight,
            ~(jnp.all(jnp.isfinite(critic_losses)) & jnp.isfinite(actor_loss)),
        )
        return state, metrics

    def train_chunk(state: TrainState) -> tuple[TrainState, ChunkMetrics]:
        num_steps = config.eval_every // config.policy_delay
        state, per_step = jax.lax.scan(training_step, state, None, length=num_steps)
        critic_loss, actor_loss, q, penalty, weight, nonfinite = per_step
        return state, ChunkMetrics(
            critic_loss=jnp.mean(critic_loss),
            actor_loss=jnp.mean(actor_loss),
            q_value=jnp.mean(q),
            smoothness_penalty=jnp.mean(penalty),
            smoothing_weight=weight[-1],
            nonfinite=jnp.any(nonfinite),
        )

    def evaluate(state: TrainState) -> tuple[TrainState, EvalMetrics]:
        key, eval_key = jax.random.split(state.key)

        def policy(obs: jax.Array) -> jax.Array:
            return to_env_units(actor.apply(state.actor_params, normalized_obs(state, obs)))

        run = make_episode_runner(env, policy, info.episode_length, env_weights)
        episodes: EpisodeMetrics = jax.vmap(run)(jax.random.split(eval_key, config.eval_episodes))
        rho_estimate = jnp.mean(episodes.roughness)  # ρ̃, eq. (7)
        hp = state.hparams
        progress = state.env_steps.astype(jnp.float32) / config.total_steps
        weight = smoothing_weight(hp, state.smoothing, progress)
        ema = schedules.ema_update(state.smoothing.roughness_ema, rho_estimate, hp.roughness_ema)
        next_weight = schedules.adaptive_step(
            state.smoothing.adaptive_weight,
            ema.value,
            lam_min=hp.adapt_min_weight,
            lam_max=hp.adapt_max_weight,
            rho_min=hp.rho_min,
            rho_max=hp.rho_max,
            s_up=hp.s_up,
            s_down=hp.s_down,
        )
        state = state.replace(
            key=key, smoothing=SmoothingState(adaptive_weight=next_weight, roughness_ema=ema)
        )
        return state, EvalMetrics(
            episode_return=jnp.mean(episodes.episode_return),
            reward_per_step=jnp.mean(episodes.reward_per_step),
            roughness=rho_estimate,
            smoothness=jnp.mean(episodes.smoothness),
            fft_smoothness=jnp.mean(episodes.fft_smoothness),
            smoothing_weight=weight,
            episode_returns=episodes.episode_return,
            episode_roughness=episodes.roughness,
            actions=episodes.actions[0],
        )

    return Trainer(init=init, train_chunk=train_chunk, evaluate=evaluate)


def make_train_fn(
    config: TrainConfig, *, with_smoothing: bool = True
) -> Callable[[jax.Array, HyperParams], tuple[TrainState, EvalMetrics]]:
    """PureJaxRL-style `train(key, hparams) -> (final_state, evals)`: the whole run as one
    pure function (init + scan over chunks of train + evaluate), so that
    `jax.jit(jax.vmap(train))(keys, stacked_hparams)` trains many runs in one program.
    `evals` has a leading axis of `config.num_chunks` evaluations."""
    trainer = make_train(config, with_smoothing=with_smoothing)

    def train(key: jax.Array, hparams: HyperParams) -> tuple[TrainState, EvalMetrics]:
        state = trainer.init(key, hparams)

        def round_(state, _):
            state, _ = trainer.train_chunk(state)
            return trainer.evaluate(state)

        return jax.lax.scan(round_, state, None, length=config.num_chunks)

    return train
