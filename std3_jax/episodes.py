"""Deterministic evaluation episodes: return, per-step reward and roughness, eq. (7)."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from brax.envs.base import Env

from std3_jax import roughness


class EpisodeMetrics(NamedTuple):
    """Per-episode results of one deterministic evaluation episode."""

    # Σ r up to (and including) the first termination; Σ of `metrics["performance"]` for an
    # env that reports one (the highway: the reward without r_S, sec. 5.3's metric)
    episode_return: jax.Array
    reward_per_step: jax.Array  # R̃ term of eq. (7): return / N_e
    roughness: jax.Array  # ρ̄ of the episode's actions, eq. (3)
    smoothness: jax.Array  # s̃ (sec. 5.3)
    fft_smoothness: jax.Array  # CAPS Sm
    length: jax.Array  # N_e
    actions: jax.Array  # [T, A] executed, env units (masked steps hold the last action)


def make_episode_runner(
    env: Env,
    policy: Callable[[jax.Array], jax.Array],
    episode_length: int,
    roughness_weights: jax.Array | None,
) -> Callable[[jax.Array], EpisodeMetrics]:
    """`run(key) -> EpisodeMetrics` for one episode of the deterministic `policy`.

    `policy` maps a raw observation to an action in the env's units. The episode is a
    fixed-length scan; steps after the first `done` are masked with `jnp.where` (a
    terminated physics state that keeps being stepped may produce NaN, and NaN·0 = NaN).

    The metrics and the recorded trace use the action the env executed: an env that changes
    the requested action (the highway's safety check clips it to a safe box) reports it as
    `state.info["executed_action"]`; for every other env it is the policy's action. Which
    one is decided when tracing, so envs without the key compile the same program. In the
    same way the return sums `metrics["performance"]` where the env reports it: the
    performance the paper measures on the highway excludes the smoothness penalty r_S.
    """

    def run(key: jax.Array) -> EpisodeMetrics:
        state = env.reset(key)

        def step(carry, _):
            env_state, alive, last_action = carry
            requested = policy(env_state.obs)
            next_state = env.step(env_state, requested)
            action = next_state.info.get("executed_action", requested)
            performance = next_state.metrics.get("performance", next_state.reward)
            reward = jnp.where(alive, performance, 0.0)
            action = jnp.where(alive, action, last_action)
            still_alive = alive & (next_state.done == 0)
            return (next_state, still_alive, action), (reward, action, alive)

        init = (state, jnp.bool_(True), jnp.zeros(env.action_size, jnp.float32))
        _, (rewards, actions, alive) = jax.lax.scan(step, init, None, length=episode_length)
        mask = alive.astype(jnp.float32)
        length = jnp.sum(mask)
        total = jnp.sum(rewards)
        return EpisodeMetrics(
            episode_return=total,
            reward_per_step=total / jnp.maximum(length, 1.0),
            roughness=roughness.average_roughness(actions, roughness_weights, mask),
            smoothness=roughness.smoothness_score(actions, roughness_weights, mask),
            fft_smoothness=roughness.fft_smoothness(actions, mask),
            length=length,
            actions=actions,
        )

    return run
