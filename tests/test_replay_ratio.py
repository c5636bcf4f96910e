"""The replay ratio: `num_envs` envs per run and `updates_per_step` critic updates per env
step. The defaults (1, 1) are TD3's and keep every earlier result; other values change the
counts exactly as documented and train through the same host loop."""

import os

import chex
import jax
import numpy as np
import pytest

from std3_jax import experiment
from std3_jax.config import TrainConfig
from std3_jax.errors import ConfigError
from std3_jax.trainer import make_train
from std3_jax.variants import make_hyperparams

TINY = dict(
    eval_episodes=1, batch_size=16, buffer_size=1000, actor_hidden=(16,), critic_hidden=(16,)
)


@pytest.mark.parametrize(
    ("env", "extra", "variant"),
    [
        ("pendulum", {}, "std3_c_lin"),
        ("mountain_car_continuous", dict(noise_type="ou"), "td3"),  # OU noise per env
        ("pendulum", dict(use_reward_penalty=True, reward_penalty_weight=0.5),
         "td3_reward_penalty"),
    ],
)  # fmt: skip
def test_counts_of_several_envs_and_updates_per_step(env, extra, variant):
    """4 envs, 3 critic updates per env step, policy delay 2: a chunk of 80 env steps is 10
    training steps of 2 × 4 transitions, 60 critic updates and 30 actor updates."""
    config = TrainConfig(
        env=env, total_steps=200, warmup_steps=40, eval_every=80, num_envs=4,
        updates_per_step=3, **TINY, **extra,
    )  # fmt: skip
    trainer = make_train(config)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), make_hyperparams(config, variant))
    obs_size = 3 if env == "pendulum" else 2
    chex.assert_shape(state.env_state.obs, (4, obs_size))
    chex.assert_shape((state.prev_action, state.exploration_state), (4, 1))
    assert int(state.env_steps) == int(state.buffer.size) == 40
    # Four envs reset from four keys: four different starts.
    assert len({tuple(np.round(np.asarray(o), 6)) for o in state.env_state.obs}) == 4
    state, metrics = jax.jit(trainer.train_round)(state)
    assert int(state.env_steps) == int(state.buffer.size) == 120
    assert (int(state.critic_steps), int(state.actor_steps)) == (60, 30)
    assert np.isfinite(float(metrics.train.critic_loss)) and not bool(metrics.train.nonfinite)
    assert np.isfinite(float(metrics.eval.episode_return))


def test_a_run_set_with_several_envs_trains_through_the_host_loop(tmp_path):
    config = TrainConfig(
        total_steps=440, warmup_steps=120, eval_every=160, num_envs=2, updates_per_step=2,
        **TINY,
    )  # fmt: skip
    out = str(tmp_path / "ratio")
    result = experiment.run(
        experiment.prepare(config, "td3,std3_s_fix", 2, out), progress=False, make_plots=False
    )
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    assert [r["step"] for r in rows] == [280] * 4 + [440] * 4
    assert set(result["variants"]) == {"td3", "std3_s_fix"}


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        (dict(num_envs=0), "num_envs must be"),
        (dict(updates_per_step=0), "updates_per_step must be"),
        (dict(num_envs=3), r"eval_every = 100 must be a multiple of policy_delay × num_envs = 6"),
        (
            dict(num_envs=4, warmup_steps=502, total_steps=702, eval_every=200),
            "warmup_steps = 502 must be a multiple",
        ),
        (dict(num_envs=50, buffer_size=40, batch_size=16), "buffer_size = 40 must be >= num_envs"),
    ],
)
def test_bad_replay_ratio_settings_are_refused_with_the_reason(changes, match):
    values = dict(total_steps=700, warmup_steps=500, eval_every=100) | changes
    with pytest.raises(ConfigError, match=match):
        TrainConfig(**values)


def test_the_defaults_train_with_one_env_and_one_update_per_step():
    config = TrainConfig()
    assert (config.num_envs, config.updates_per_step) == (1, 1)
