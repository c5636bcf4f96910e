"""Evaluation measures the action the env executed (the highway's safety clip), and the
replay buffer keeps the agent's own action."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from counter_env import ClippingEnv, CounterEnv

from std3_jax.episodes import make_episode_runner


def _bang_bang(obs: jax.Array) -> jax.Array:
    """+1 on even steps, −1 on odd ones: ρ = (2)² = 4 per requested pair."""
    return jnp.where(obs[0] % 2 == 0, 1.0, -1.0)[None]


def test_metrics_and_trace_use_the_executed_action_where_the_env_clips() -> None:
    run = jax.jit(make_episode_runner(ClippingEnv(limit=0.25), _bang_bang, 8, None))
    episode = run(jax.random.PRNGKey(0))
    np.testing.assert_allclose(episode.actions[:, 0], [0.25, -0.25] * 4)
    np.testing.assert_allclose(episode.roughness, 0.5**2, rtol=1e-6)  # not the requested 4
    assert float(episode.fft_smoothness) > 0


def test_an_env_without_executed_action_is_measured_on_the_policy_action() -> None:
    run = jax.jit(make_episode_runner(CounterEnv(terminate_at=0), _bang_bang, 8, None))
    episode = run(jax.random.PRNGKey(0))
    np.testing.assert_allclose(episode.actions[:, 0], [1.0, -1.0] * 4)
    np.testing.assert_allclose(episode.roughness, 4.0, rtol=1e-6)


@pytest.mark.parametrize(
    "old, new, name",
    [
        ("evaluation", "episodes", "make_episode_runner"),
        ("machine", "provenance", "machine_info"),
        ("loop", "host_loop", "train_loop"),
    ],
)
def test_a_renamed_module_still_imports_under_its_old_name_with_a_warning(old, new, name):
    import importlib
    import sys

    sys.modules.pop(f"std3_jax.{old}", None)
    with pytest.warns(DeprecationWarning, match=f"std3_jax.{old} is now std3_jax.{new}"):
        module = importlib.import_module(f"std3_jax.{old}")
    assert getattr(module, name) is getattr(importlib.import_module(f"std3_jax.{new}"), name)
