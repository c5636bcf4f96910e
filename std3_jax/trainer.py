"""The STD3 trainer as module-level pure functions over a static `TrainSetup`.

Every function takes the setup (networks, optimisers, env facts: nothing traced) and the
whole `TrainState`, and has no Python branch on traced values, so `jax.vmap` over seeds and
variants (stacked `HyperParams`) turns any of them into one program for all runs.
`make_train(config)` binds them into the `Trainer` the host loop (`experiment.py`) and
`make_train_fn` call.

The algorithm is TD3 or SAC (`config.algorithm`, static): SAC differs only where it must,
in `explore` (a draw of its policy), the two losses (`losses.make_losses`), and the actor
update (its temperature α takes a step; it has no target policy). The regulariser, the
schedules, evaluation (of the deterministic action) and everything around them are shared.

One training round is `train_chunk` (`eval_every` env steps, TD3 updates), then
`evaluate` (E deterministic episodes; pure, the state is untouched), then
`adapt_smoothing` (the adaptive schedule's λ_k from ρ̃).

Evaluation draws its keys from a stream of its own (`evaluation_key`: the run's key and the
env step alone), so how often a run is evaluated does not change how it trains: two runs
that differ only in `eval_every` hold the same parameters at every step both reach (the
adaptive variants aside, whose λ_k is updated at each evaluation by definition).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax
from brax.envs.base import Env
from brax.envs.base import State as EnvState
from flax import linen as nn
from flax import struct

import std3_jax_envs as envs
from std3_jax import buffer, exploration, normalization, roughness, schedules
from std3_jax.config import TrainConfig
from std3_jax.episodes import EpisodeMetrics, make_episode_runner
from std3_jax.errors import ConfigError
from std3_jax.losses import ActorLossInfo, Losses, entropy_coef_loss, make_losses
from std3_jax.networks import TwinCritic, make_actor, squashed_sample, to_env_units
from std3_jax.variants import SCHEDULE_ADAPTIVE, SCHEDULE_LINEAR, HyperParams
from std3_jax_envs import EnvInfo
from std3_jax_envs.registry import PHYSICS_BACKENDS
from std3_jax_envs.wrappers import FreshAutoResetWrapper

Params = chex.ArrayTree


@struct.dataclass
class SmoothingState:
    """Adaptive-schedule state: λ_k and the (optionally averaged) roughness estimate."""

    adaptive_weight: jax.Array
    roughness_ema: schedules.RoughnessEMA


@struct.dataclass
class EntropyState:
    """SAC's entropy temperature: log α and its Adam state (learning rate: the actor's)."""

    log_coef: jax.Array
    opt_state: optax.OptState


@struct.dataclass
class TrainState:
    """The whole state of one training run (one seed, one variant)."""

    actor_params: Params
    critic_params: Params
    target_actor_params: Params  # TD3's μ'; None for SAC, which has no target policy
    target_critic_params: Params
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    buffer: buffer.ReplayBufferState
    normalizer: normalization.NormalizerState
    env_state: EnvState
    exploration_state: jax.Array  # OU noise x_t (the last draw, unused, for Gaussian noise)
    prev_action: jax.Array  # a_{t−1} in agent units, for the reward-penalty baseline
    smoothing: SmoothingState
    hparams: HyperParams
    env_steps: jax.Array
    critic_steps: jax.Array  # critic (gradient) updates
    actor_steps: jax.Array  # actor and target updates, one per policy_delay critic updates
    key: jax.Array  # the training stream: exploration, batches, target noise
    eval_key: jax.Array  # the evaluation stream, fixed at `init` (`evaluation_key`)
    entropy: EntropyState | None = None  # SAC's α; None for TD3


class StepMetrics(NamedTuple):
    """One training step: `policy_delay` critic updates, then one actor update."""

    critic_loss: jax.Array  # mean over the critic updates
    actor_loss: jax.Array
    q_value: jax.Array  # mean Q(s_t, a_t) over the critic batches
    smoothness_penalty: jax.Array  # R_smooth of the run's regulariser
    spatial_penalty: jax.Array  # CAPS spatial term (0 unless use_spatial)
    smoothing_weight: jax.Array  # λ_s(f) of the actor update
    nonfinite: jax.Array  # True if a loss was NaN/inf


class ChunkMetrics(NamedTuple):
    """Means over one `train_chunk` (per run)."""

    critic_loss: jax.Array
    actor_loss: jax.Array
    q_value: jax.Array
    smoothness_penalty: jax.Array
    spatial_penalty: jax.Array  # CAPS spatial term (0 unless use_spatial)
    smoothing_weight: jax.Array  # λ_s of the chunk's last actor update
    nonfinite: jax.Array  # True if any loss in the chunk was NaN/inf
    entropy_coef: jax.Array | None = None  # SAC's α at the chunk's end; None for TD3


class EvalMetrics(NamedTuple):
    """Evaluation results (means over the E episodes), eq. (7) and sec. 5.3."""

    episode_return: jax.Array
    reward_per_step: jax.Array  # R̃_π
    roughness: jax.Array  # ρ̃_π
    smoothness: jax.Array  # s̃
    fft_smoothness: jax.Array
    smoothing_weight: jax.Array  # λ_s in force during the chunk just evaluated
    episode_returns: jax.Array  # [E]
    episode_roughness: jax.Array  # [E]
    actions: jax.Array  # [T, A] the first episode's actions, env units


class RoundMetrics(NamedTuple):
    """One training round: the chunk's training metrics and the evaluation after it."""

    train: ChunkMetrics
    eval: EvalMetrics


@dataclasses.dataclass(frozen=True)
class TrainSetup:
    """The static half of a trainer: config, envs, networks, optimisers, roughness norm."""

    config: TrainConfig
    env: Env  # time-limited; evaluation episodes run on it
    train_env: Env  # `env` with fresh-key automatic resets
    info: EnvInfo
    actor: nn.Module  # `networks.Actor` (TD3) or `networks.GaussianActor` (SAC)
    critic: TwinCritic
    actor_optimizer: optax.GradientTransformation
    critic_optimizer: optax.GradientTransformation
    losses: Losses
    entropy_optimizer: optax.GradientTransformation | None = None  # SAC's α (log α's Adam)

    @property
    def is_sac(self) -> bool:
        return self.config.algorithm == "sac"

    @property
    def target_entropy(self) -> float:
        """SAC's H̄: `config.target_entropy`, by default −|A|."""
        target = self.config.target_entropy
        return -float(self.info.action_size) if target is None else target


class Trainer(NamedTuple):
    """The pure functions of a trainer bound to its setup; `jit`/`vmap` them at the call
    site. `train_round` is what training runs: chunk, evaluation, λ update."""

    init: Callable[[jax.Array, HyperParams], TrainState]
    train_chunk: Callable[[TrainState], tuple[TrainState, ChunkMetrics]]
    evaluate: Callable[[TrainState, jax.Array], EvalMetrics]
    adapt_smoothing: Callable[[TrainState, jax.Array], TrainState]
    train_round: Callable[[TrainState], tuple[TrainState, RoundMetrics]]


def make_env(config: TrainConfig) -> tuple[Env, EnvInfo]:
    """The time-limited env of `config` and its static facts."""
    overrides = {} if config.backend is None else {"backend": config.backend}
    try:
        env = envs.make(config.env, episode_length=config.episode_length, **overrides)
    except ValueError as err:  # a user env that is not what the trainer needs: one line
        raise ConfigError(str(err)) from None
    return env, envs.env_info(env)


def make_setup(config: TrainConfig) -> TrainSetup:
    """Build the env, the networks, the optimisers and the losses of `config`."""
    env, info = make_env(config)
    actor = make_actor(config.algorithm, config.actor_hidden, info.action_size)
    critic = TwinCritic(config.critic_hidden)
    weights = roughness.agent_weights(config.roughness_norm, info.action_low, info.action_high)
    return TrainSetup(
        config=config,
        env=env,
        train_env=FreshAutoResetWrapper(env),
        info=info,
        actor=actor,
        critic=critic,
        # The learning rate lives in the optimiser state, set per run from the HyperParams
        # at `init`, so it can differ between the runs of one program (a sweep).
        actor_optimizer=optax.inject_hyperparams(optax.adam)(learning_rate=config.actor_lr),
        critic_optimizer=optax.inject_hyperparams(optax.adam)(learning_rate=config.critic_lr),
        entropy_optimizer=(
            optax.inject_hyperparams(optax.adam)(learning_rate=config.actor_lr)
            if config.algorithm == "sac"
            else None
        ),
        losses=make_losses(
            actor,
            critic,
            weights,
            use_smoothing=config.use_smoothing,
            use_spatial=config.use_spatial,
            algorithm=config.algorithm,
        ),
    )


def progress(setup: TrainSetup, state: TrainState) -> jax.Array:
    """Training progress f = env_steps / total_steps ∈ [0, 1] (warm-up included)."""
    return state.env_steps.astype(jnp.float32) / setup.config.total_steps


def smoothing_weight(hp: HyperParams, smoothing: SmoothingState, progress: jax.Array) -> jax.Array:
    """λ_s(f) of the run's schedule: the fixed λ, the linear ramp or the adaptive λ_k."""
    linear = schedules.linear_value(progress, hp.f_p1, hp.lin_max_weight)
    return jnp.where(
        hp.schedule == SCHEDULE_LINEAR,
        linear,
        jnp.where(hp.schedule == SCHEDULE_ADAPTIVE, smoothing.adaptive_weight, hp.fix_weight),
    )


def normalized_obs(setup: TrainSetup, state: TrainState, obs: jax.Array) -> jax.Array:
    """`obs` normalised with the run's current statistics (unchanged if normalize_obs is off)."""
    if not setup.config.normalize_obs:
        return obs
    return normalization.normalize_obs(state.normalizer.obs_rms, obs, state.hparams.obs_clip)


def env_units(setup: TrainSetup, action: jax.Array) -> jax.Array:
    """An agent action in [−1, 1] in the env's units."""
    return to_env_units(action, setup.info.action_low, setup.info.action_high)


def exploration_noise(
    setup: TrainSetup, state: TrainState, key: jax.Array, shape: tuple[int, ...]
) -> tuple[TrainState, jax.Array]:
    """The next exploration noise ε of shape `shape` (Gaussian, or the OU step from the
    state's x_t); returns the state holding it as x_{t+1}, and ε."""
    hp = state.hparams
    if setup.config.noise_type == "ou":
        noise = exploration.ou_noise(
            state.exploration_state, key, hp.exploration_noise, hp.ou_theta
        )
    else:
        noise = exploration.gaussian_noise(key, shape, hp.exploration_noise)
    return state.replace(exploration_state=noise), noise


def explore(setup: TrainSetup, state: TrainState, key: jax.Array) -> tuple[TrainState, jax.Array]:
    """Behaviour policy β(s) = clip(μ(s) + ε, −1, 1), ε Gaussian or Ornstein-Uhlenbeck;
    SAC's is a draw a ~ π(s) of its own policy.

    Returns the state with the new noise x_t (SAC: unchanged) and the agent-unit action.
    """
    obs = normalized_obs(setup, state, state.env_state.obs)
    if setup.is_sac:
        mean, log_std = setup.actor.apply(state.actor_params, obs, method="distribution")
        return state, squashed_sample(mean, log_std, key)[0]
    mean = setup.actor.apply(state.actor_params, obs)
    state, noise = exploration_noise(setup, state, key, mean.shape)
    return state, jnp.clip(mean + noise, -1.0, 1.0)


def reward_penalty(setup: TrainSetup, state: TrainState, action: jax.Array) -> jax.Array:
    """r_S = −ρ_norm(a_{t−1}, a_t) of the executed pair, 0 at an episode's first step."""
    low, high = setup.info.action_low, setup.info.action_high
    r_s = -roughness.immediate_roughness(
        env_units(setup, state.prev_action),
        env_units(setup, action),
        roughness.normalized_weights(low, high),
    )
    first = state.env_state.info["steps"] == 0
    return jnp.where(first, 0.0, r_s)


def penalized_reward(
    setup: TrainSetup, state: TrainState, env_state: EnvState, action: jax.Array
) -> jax.Array:
    """The reward of the reward-penalty baseline, w_S = `reward_penalty_weight` (0 for every
    variant but `td3_reward_penalty`).

    An env that defines its reward as a normalised weighted sum with a smoothness term (the
    highway, App. A.4) puts w_S r_S inside that sum (`reward_with_smoothness_weight`).
    Elsewhere the trainer adds w_S r_S to the env reward, r_S from `reward_penalty`.
    """
    weight = state.hparams.reward_penalty_weight
    in_env = getattr(setup.train_env.unwrapped, "reward_with_smoothness_weight", None)
    if in_env is not None:
        return in_env(env_state, weight)
    return env_state.reward + weight * reward_penalty(setup, state, action)


def _env_transition(
    setup: TrainSetup, state: TrainState, action: jax.Array
) -> tuple[EnvState, buffer.Transition]:
    """Step one env of the run (`state.env_state`, `state.prev_action` unbatched)."""
    env_state = setup.train_env.step(state.env_state, env_units(setup, action))
    truncated = env_state.info["truncation"]
    reward = env_state.reward
    if setup.config.use_reward_penalty:
        reward = penalized_reward(setup, state, env_state, action)
    transition = buffer.Transition(
        obs=state.env_state.obs,
        action=action,
        reward=reward,
        next_obs=env_state.info["final_obs"],
        terminated=env_state.done * (1.0 - truncated),
        truncated=truncated,
    )
    return env_state, transition


def _per_env_axes(state: TrainState) -> Any:
    """`vmap` axes of a state whose env fields carry a leading `num_envs` axis."""
    axes = jax.tree.map(lambda _: None, state)
    return axes.replace(env_state=0, prev_action=0, exploration_state=0)


def env_step(setup: TrainSetup, state: TrainState, action: jax.Array) -> TrainState:
    """Step the run's training env(s) with agent-unit actions ([A], or [num_envs, A]),
    store the transitions, update the normalisation statistics.

    The buffer keeps the agent's own action, not the one an env with a safety check
    executes (`info["executed_action"]`, the highway's clip to its safe box): the critic
    learns Q(s, a) of what the policy asked for, and the clip is part of the dynamics.
    Evaluation measures roughness on the executed action (`evaluation`)."""
    num_envs = setup.config.num_envs
    if num_envs == 1:
        env_state, transition = _env_transition(setup, state, action)
        stored = buffer.insert(state.buffer, transition)
    else:
        chex.assert_shape(action, (num_envs, setup.info.action_size))
        env_state, transition = jax.vmap(
            lambda s, a: _env_transition(setup, s, a), in_axes=(_per_env_axes(state), 0)
        )(state, action)
        stored = buffer.insert_many(state.buffer, transition)
    done = env_state.done
    normalizer = normalization.update(
        state.normalizer, transition.next_obs, transition.reward, done, state.hparams.gamma
    )
    return state.replace(
        buffer=stored,
        normalizer=normalizer,
        env_state=env_state,
        exploration_state=jnp.where(done[..., None] > 0, 0.0, state.exploration_state),
        prev_action=action,
        env_steps=state.env_steps + num_envs,
    )


def _with_learning_rate(opt_state: Any, learning_rate: jax.Array) -> Any:
    """An `optax.inject_hyperparams` state with its learning rate set to a traced value."""
    return opt_state._replace(hyperparams={**opt_state.hyperparams, "learning_rate": learning_rate})


EVAL_STREAM_TAG = 0x45564C  # fold_in(run key, tag): the evaluation stream's root ("EVL")


def init(setup: TrainSetup, key: jax.Array, hparams: HyperParams) -> TrainState:
    """Networks, optimisers, an empty buffer and a reset env, then the warm-up."""
    info = setup.info
    eval_key = jax.random.fold_in(key, EVAL_STREAM_TAG)
    key, actor_key, critic_key, env_key, warmup_key = jax.random.split(key, 5)
    num_envs = setup.config.num_envs
    per_env = () if num_envs == 1 else (num_envs,)  # the env fields' leading axis
    if num_envs == 1:
        env_state = setup.train_env.reset(env_key)
    else:
        env_state = jax.vmap(setup.train_env.reset)(jax.random.split(env_key, num_envs))
    obs = jnp.zeros((1, info.observation_size))
    act = jnp.zeros((1, info.action_size))
    actor_params = setup.actor.init(actor_key, obs)
    critic_params = setup.critic.init(critic_key, obs, act)
    entropy = None
    if setup.is_sac:
        log_coef = jnp.log(jnp.float32(setup.config.init_entropy_coef))
        entropy = EntropyState(
            log_coef=log_coef,
            opt_state=_with_learning_rate(setup.entropy_optimizer.init(log_coef), hparams.actor_lr),
        )
    state = TrainState(
        actor_params=actor_params,
        critic_params=critic_params,
        target_actor_params=None if setup.is_sac else actor_params,
        target_critic_params=critic_params,
        actor_opt_state=_with_learning_rate(
            setup.actor_optimizer.init(actor_params), hparams.actor_lr
        ),
        critic_opt_state=_with_learning_rate(
            setup.critic_optimizer.init(critic_params), hparams.critic_lr
        ),
        buffer=buffer.init(setup.config.buffer_size, info.observation_size, info.action_size),
        normalizer=normalization.init(info.observation_size, per_env),
        env_state=env_state,
        exploration_state=jnp.zeros((*per_env, info.action_size)),
        prev_action=jnp.zeros((*per_env, info.action_size)),
        smoothing=SmoothingState(
            adaptive_weight=jnp.asarray(hparams.adapt_init_weight, jnp.float32),
            roughness_ema=schedules.ema_init(),
        ),
        hparams=hparams,
        env_steps=jnp.int32(0),
        critic_steps=jnp.int32(0),
        actor_steps=jnp.int32(0),
        key=key,
        eval_key=eval_key,
        entropy=entropy,
    )
    return warmup(setup, state, warmup_key)


def warmup(setup: TrainSetup, state: TrainState, key: jax.Array) -> TrainState:
    """`warmup_steps` random actions, as its own scan (no per-seed `lax.cond`): uniform in
    [−1, 1], or with `warmup_actions="noise"` the exploration noise alone, clip(ε, −1, 1)
    (an OU process then runs on into training, reset at each episode end)."""
    num_envs = setup.config.num_envs
    shape = (setup.info.action_size,) if num_envs == 1 else (num_envs, setup.info.action_size)

    def warmup_step(state: TrainState, key: jax.Array) -> tuple[TrainState, None]:
        if setup.config.warmup_actions == "noise":
            state, noise = exploration_noise(setup, state, key, shape)
            action = jnp.clip(noise, -1.0, 1.0)
        else:
            action = jax.random.uniform(key, shape, minval=-1.0, maxval=1.0)
        return env_step(setup, state, action), None

    keys = jax.random.split(key, setup.config.warmup_steps // num_envs)
    state, _ = jax.lax.scan(warmup_step, state, keys)
    return state


def sample_batch(setup: TrainSetup, state: TrainState, key: jax.Array) -> buffer.Transition:
    """A batch normalised with the current statistics (raw data stays in the buffer)."""
    config = setup.config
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


def critic_update(
    setup: TrainSetup, state: TrainState, batch: buffer.Transition, key: jax.Array
) -> tuple[TrainState, jax.Array, jax.Array]:
    """One Adam step on the twin-critic loss (TD3's, or SAC's with the run's α); returns
    (state, loss, mean Q)."""
    if setup.is_sac:  # SAC's target reads the current policy π, with its entropy term
        policy_params, extra = state.actor_params, (entropy_coef(state),)
    else:
        policy_params, extra = state.target_actor_params, ()
    (loss, q), grads = jax.value_and_grad(setup.losses.critic_loss, has_aux=True)(
        state.critic_params,
        policy_params,
        state.target_critic_params,
        batch,
        state.hparams,
        key,
        *extra,
    )
    updates, opt_state = setup.critic_optimizer.update(
        grads, state.critic_opt_state, state.critic_params
    )
    state = state.replace(
        critic_params=optax.apply_updates(state.critic_params, updates),
        critic_opt_state=opt_state,
        critic_steps=state.critic_steps + 1,
    )
    return state, loss, q


def actor_update(
    setup: TrainSetup,
    state: TrainState,
    batch: buffer.Transition,
    weight: jax.Array,
    key: jax.Array,
) -> tuple[TrainState, jax.Array, ActorLossInfo]:
    """One Adam step on the STD3 actor loss of eq. (6) with λ_s = `weight`, then the Polyak
    updates of both targets (τ). SAC: its actor loss with the same regulariser, then one
    Adam step on α's loss, then the critics' Polyak update (it has no target policy)."""
    extra = (entropy_coef(state),) if setup.is_sac else ()
    (loss, parts), grads = jax.value_and_grad(setup.losses.actor_loss, has_aux=True)(
        state.actor_params, state.critic_params, batch, state.hparams, weight, key, *extra
    )
    updates, opt_state = setup.actor_optimizer.update(
        grads, state.actor_opt_state, state.actor_params
    )
    actor_params = optax.apply_updates(state.actor_params, updates)
    tau = state.hparams.tau
    target_actor_params = None
    if setup.is_sac:
        state = update_entropy_coef(setup, state, parts.log_prob)
    else:
        target_actor_params = optax.incremental_update(actor_params, state.target_actor_params, tau)
    state = state.replace(
        actor_params=actor_params,
        actor_opt_state=opt_state,
        target_actor_params=target_actor_params,
        target_critic_params=optax.incremental_update(
            state.critic_params, state.target_critic_params, tau
        ),
        actor_steps=state.actor_steps + 1,
    )
    return state, loss, parts


def entropy_coef(state: TrainState) -> jax.Array:
    """SAC's α = exp(log α), held fixed in the losses that read it."""
    return jax.lax.stop_gradient(jnp.exp(state.entropy.log_coef))


def update_entropy_coef(setup: TrainSetup, state: TrainState, log_prob: jax.Array) -> TrainState:
    """One Adam step on SAC's temperature loss (`losses.entropy_coef_loss`), from the actor
    batch's E[log π(a|s)] before the actor's step (as SB3 and sbx)."""
    entropy = state.entropy
    grad = jax.grad(entropy_coef_loss)(entropy.log_coef, log_prob, setup.target_entropy)
    updates, opt_state = setup.entropy_optimizer.update(grad, entropy.opt_state, entropy.log_coef)
    log_coef = optax.apply_updates(entropy.log_coef, updates)
    return state.replace(entropy=EntropyState(log_coef=log_coef, opt_state=opt_state))


def collect_and_update_critic(
    setup: TrainSetup, state: TrainState
) -> tuple[TrainState, tuple[jax.Array, jax.Array]]:
    """One env step with the behaviour policy (in each of the run's envs), then one critic
    update."""
    key, explore_key, sample_key, noise_key = jax.random.split(state.key, 4)
    state, action = explore(setup, state.replace(key=key), explore_key)
    state = env_step(setup, state, action)
    batch = sample_batch(setup, state, sample_key)
    state, loss, q = critic_update(setup, state, batch, noise_key)
    return state, (loss, q)


def update_critic(
    setup: TrainSetup, state: TrainState
) -> tuple[TrainState, tuple[jax.Array, jax.Array]]:
    """One critic update on a fresh batch, no env step (`updates_per_step` > 1)."""
    key, sample_key, noise_key = jax.random.split(state.key, 3)
    state = state.replace(key=key)
    batch = sample_batch(setup, state, sample_key)
    state, loss, q = critic_update(setup, state, batch, noise_key)
    return state, (loss, q)


UNROLLED_CRITIC_UPDATES = 4  # policy_delay up to which an update block is straight-line code


def unrolls_critic_updates(setup: TrainSetup, collect: bool) -> bool:
    """Whether an update block's `policy_delay` critic updates are straight-line code.

    Unrolled up to UNROLLED_CRITIC_UPDATES: as a rolled loop, XLA:CPU copies the twin
    critics' parameters at each iteration (the old ones are still read when the new ones
    are written); past it, the program's size would grow with `policy_delay`. Not where
    each update follows a step of a Brax physics env: unrolled, the step and its reset
    would be compiled `policy_delay` times, and they are most of the program (hopper on
    mjx: a cold compile of the training chunk in `benchmarks/compile_time.py --env`), while
    the copy is a small part of a physics step's time.
    """
    if setup.config.policy_delay > UNROLLED_CRITIC_UPDATES:
        return False
    return not (collect and setup.info.backend in PHYSICS_BACKENDS)


def update_block(
    setup: TrainSetup, state: TrainState, collect: bool
) -> tuple[TrainState, StepMetrics]:
    """`policy_delay` critic updates (each after an env step if `collect`), then one actor
    and target update."""

    def critic_only(state: TrainState, _) -> tuple[TrainState, tuple[jax.Array, jax.Array]]:
        if collect:
            return collect_and_update_critic(setup, state)
        return update_critic(setup, state)

    delay = setup.config.policy_delay
    state, (critic_losses, qs) = jax.lax.scan(
        critic_only, state, None, length=delay, unroll=unrolls_critic_updates(setup, collect)
    )
    key, sample_key, spatial_key = jax.random.split(state.key, 3)
    state = state.replace(key=key)
    weight = smoothing_weight(state.hparams, state.smoothing, progress(setup, state))
    batch = sample_batch(setup, state, sample_key)
    state, actor_loss, parts = actor_update(setup, state, batch, weight, spatial_key)
    return state, StepMetrics(
        critic_loss=jnp.mean(critic_losses),
        actor_loss=actor_loss,
        q_value=jnp.mean(qs),
        smoothness_penalty=parts.smoothness_penalty,
        spatial_penalty=parts.spatial_penalty,
        smoothing_weight=weight,
        nonfinite=~(jnp.all(jnp.isfinite(critic_losses)) & jnp.isfinite(actor_loss)),
    )


def training_step(setup: TrainSetup, state: TrainState) -> tuple[TrainState, StepMetrics]:
    """`policy_delay` env steps, each followed by a critic update, then one actor and
    target update (TD3's update); with `updates_per_step` = U > 1, then U − 1 more blocks
    of `policy_delay` critic updates and an actor update, on the same data. So U critic
    updates per env step, one actor update every `policy_delay` of them."""
    state, first = update_block(setup, state, collect=True)
    extra = setup.config.updates_per_step - 1
    if extra == 0:
        return state, first
    state, more = jax.lax.scan(
        lambda state, _: update_block(setup, state, collect=False), state, None, length=extra
    )
    mean = lambda x, xs: (x + jnp.sum(xs)) / (extra + 1)  # noqa: E731
    return state, StepMetrics(
        critic_loss=mean(first.critic_loss, more.critic_loss),
        actor_loss=mean(first.actor_loss, more.actor_loss),
        q_value=mean(first.q_value, more.q_value),
        smoothness_penalty=mean(first.smoothness_penalty, more.smoothness_penalty),
        spatial_penalty=mean(first.spatial_penalty, more.spatial_penalty),
        smoothing_weight=more.smoothing_weight[-1],
        nonfinite=first.nonfinite | jnp.any(more.nonfinite),
    )


def train_chunk(setup: TrainSetup, state: TrainState) -> tuple[TrainState, ChunkMetrics]:
    """`eval_every` env steps: a scan of `eval_every / (policy_delay · num_envs)` training
    steps."""
    config = setup.config
    num_steps = config.eval_every // (config.policy_delay * config.num_envs)
    state, per_step = jax.lax.scan(
        lambda state, _: training_step(setup, state), state, None, length=num_steps
    )
    return state, ChunkMetrics(
        critic_loss=jnp.mean(per_step.critic_loss),
        actor_loss=jnp.mean(per_step.actor_loss),
        q_value=jnp.mean(per_step.q_value),
        smoothness_penalty=jnp.mean(per_step.smoothness_penalty),
        spatial_penalty=jnp.mean(per_step.spatial_penalty),
        smoothing_weight=per_step.smoothing_weight[-1],
        nonfinite=jnp.any(per_step.nonfinite),
        entropy_coef=entropy_coef(state) if setup.is_sac else None,
    )


def deterministic_policy(setup: TrainSetup, state: TrainState) -> Callable[[jax.Array], jax.Array]:
    """μ(s) of the run's current actor: raw observation → env-unit action."""

    def policy(obs: jax.Array) -> jax.Array:
        action = setup.actor.apply(state.actor_params, normalized_obs(setup, state, obs))
        return env_units(setup, action)

    return policy


def evaluate(setup: TrainSetup, state: TrainState, key: jax.Array) -> EvalMetrics:
    """E deterministic episodes of μ on separate envs: R̃, ρ̃ of eq. (7), s̃ and the FFT
    score. Pure: the training state is not changed."""
    info = setup.info
    weights = roughness.env_weights(setup.config.roughness_norm, info.action_low, info.action_high)
    run = make_episode_runner(
        setup.env, deterministic_policy(setup, state), info.episode_length, weights
    )
    keys = jax.random.split(key, setup.config.eval_episodes)
    episodes: EpisodeMetrics = jax.vmap(run)(keys)
    weight = smoothing_weight(state.hparams, state.smoothing, progress(setup, state))
    return EvalMetrics(
        episode_return=jnp.mean(episodes.episode_return),
        reward_per_step=jnp.mean(episodes.reward_per_step),
        roughness=jnp.mean(episodes.roughness),  # ρ̃, eq. (7)
        smoothness=jnp.mean(episodes.smoothness),
        fft_smoothness=jnp.mean(episodes.fft_smoothness),
        smoothing_weight=weight,
        episode_returns=episodes.episode_return,
        episode_roughness=episodes.roughness,
        actions=episodes.actions[0],
    )


def adapt_smoothing(state: TrainState, rho_estimate: jax.Array) -> TrainState:
    """The adaptive schedule's update λ_k → λ_{k+1} from ρ̃ (sec. 4.2), through the EMA of
    ρ̃ (α = 1: the paper). Runs for every run; only the adaptive schedule reads λ_k."""
    hp = state.hparams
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
    return state.replace(smoothing=SmoothingState(adaptive_weight=next_weight, roughness_ema=ema))


def evaluation_key(state: TrainState) -> jax.Array:
    """The key of the evaluation at the state's env step: fold_in(eval_key, env_steps).
    It depends on the run's key and the step alone, never on the training stream, so an
    evaluation neither draws from training's keys nor depends on how many came before."""
    return jax.random.fold_in(state.eval_key, state.env_steps)


def train_round(setup: TrainSetup, state: TrainState) -> tuple[TrainState, RoundMetrics]:
    """One round of training: `train_chunk`, `evaluate` with `evaluation_key`, then
    `adapt_smoothing`."""
    state, chunk_metrics = train_chunk(setup, state)
    eval_metrics = evaluate(setup, state, evaluation_key(state))
    state = adapt_smoothing(state, eval_metrics.roughness)
    return state, RoundMetrics(train=chunk_metrics, eval=eval_metrics)


def make_train(config: TrainConfig) -> Trainer:
    """Build the trainer for `config`.

    Args:
      config: the run configuration (validated on construction). Its static fields shape
        the program; its traced fields are only defaults, each run's come from `hparams`.

    Returns:
      `Trainer` of pure, vmappable functions:
        - `init(key, hparams)`: networks, optimisers, buffer, then the warm-up scan of
          `warmup_steps` random actions (`warmup_actions`);
        - `train_chunk(state)`: `eval_every` env steps, each with one critic update, and an
          actor + target update every `policy_delay` steps (TD3);
        - `evaluate(state, key)`: `eval_episodes` deterministic episodes, eq. (7); the
          state is not changed;
        - `adapt_smoothing(state, rho_estimate)`: the adaptive λ_k update;
        - `train_round(state)`: chunk, evaluation and λ update, as training runs them.
    """
    setup = make_setup(config)
    return Trainer(
        init=lambda key, hparams: init(setup, key, hparams),
        train_chunk=lambda state: train_chunk(setup, state),
        evaluate=lambda state, key: evaluate(setup, state, key),
        adapt_smoothing=adapt_smoothing,
        train_round=lambda state: train_round(setup, state),
    )


def make_train_fn(
    config: TrainConfig,
) -> Callable[[jax.Array, HyperParams], tuple[TrainState, RoundMetrics]]:
    """PureJaxRL-style `train(key, hparams) -> (final_state, metrics)`: the whole run as
    one pure function (init, then a scan of `train_round`), so that
    `jax.jit(jax.vmap(train))(keys, stacked_hparams)` trains many runs in one program.
    Every leaf of `metrics` has a leading axis of `config.num_chunks` rounds."""
    setup = make_setup(config)

    def train(key: jax.Array, hparams: HyperParams) -> tuple[TrainState, RoundMetrics]:
        state = init(setup, key, hparams)
        return jax.lax.scan(
            lambda state, _: train_round(setup, state), state, None, length=config.num_chunks
        )

    return train
