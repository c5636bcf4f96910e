"""The trainer: shapes, one trace per chunk, vmapped = alone bit for bit, TD3 ≡ STD3 at λ = 0."""

import json
import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax import experiment, load_policy
from std3_jax.config import TrainConfig
from std3_jax.trainer import make_train
from std3_jax.variants import make_hyperparams, stack

TINY = TrainConfig(
    env="pendulum",
    total_steps=700,
    warmup_steps=500,
    eval_every=100,
    eval_episodes=2,
    batch_size=32,
    buffer_size=1000,
    actor_hidden=(32, 32),
    critic_hidden=(32, 32),
)


def test_shapes_and_trace_count():
    trainer = make_train(TINY)
    traces = {"chunk": 0}

    def counted_chunk(state):
        traces["chunk"] += 1
        return trainer.train_chunk(state)

    hps = stack([make_hyperparams(TINY, v) for v in ("td3", "std3_s_fix", "std3_c_adapt")])
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    state = jax.jit(jax.vmap(trainer.init))(keys, hps)
    chunk = jax.jit(jax.vmap(counted_chunk))
    for _ in range(2):
        state, metrics = chunk(state)
    assert traces["chunk"] == 1  # three variants, two chunks: one trace, one compile
    chex.assert_shape(metrics.critic_loss, (3,))
    assert int(state.env_steps[0]) == 700 and int(state.gradient_steps[0]) == 200
    state, evals = jax.jit(jax.vmap(trainer.evaluate))(state)
    chex.assert_shape(evals.episode_returns, (3, 2))
    chex.assert_shape(evals.actions, (3, 200, 1))
    assert np.all(np.abs(evals.actions) <= 2.0)  # env units: pendulum torque in [-2, 2]
    assert np.all(np.isfinite(evals.episode_return))


def test_std3_with_zero_weight_equals_td3():
    trainer = make_train(TINY)
    td3 = make_hyperparams(TINY, "td3")
    c_fix = make_hyperparams(TINY.replace(smoothing_weight=0.0), "std3_c_fix")
    s_fix = make_hyperparams(TINY.replace(smoothing_weight=0.2), "std3_s_fix")
    keys = jnp.stack([jax.random.PRNGKey(3)] * 3)
    state = jax.jit(jax.vmap(trainer.init))(keys, stack([td3, c_fix, s_fix]))
    state, _ = jax.jit(jax.vmap(trainer.train_chunk))(state)
    for a, b, c in zip(
        *(jax.tree.leaves(jax.tree.map(lambda x, i=i: x[i], state.actor_params)) for i in range(3))
    ):
        np.testing.assert_array_equal(a, b)  # λ = 0: exactly TD3
        assert not np.array_equal(a, c)  # λ > 0 changes the actor


def _run(tmp_path, name, variants, seeds):
    out = os.path.join(tmp_path, name)
    experiment.run(TINY, variants, seeds, out, progress=False, make_plots=False)
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    return out, rows


def test_run_alone_equals_run_in_vmapped_set(tmp_path):
    # All experiment tests here share one program shape (two runs with the regulariser),
    # so they compile once. A run alone is padded to a run axis of two.
    alone_dir, alone = _run(tmp_path, "alone", "std3_c_lin", 1)
    set_dir, together = _run(tmp_path, "set", "std3_c_lin", 2)
    mine = [r for r in together if r["variant"] == "std3_c_lin" and r["seed"] == 0]
    assert len(mine) == len(alone) == 2
    for a, b in zip(alone, mine):
        for key in experiment.METRIC_COLUMNS:
            assert a[key] == b[key], key  # bit for bit, every metric
    obs = jnp.array([0.3, -0.9, 1.7])
    np.testing.assert_array_equal(
        load_policy(alone_dir, "std3_c_lin", 0)(obs), load_policy(set_dir, "std3_c_lin", 0)(obs)
    )


def test_outputs_and_policy(tmp_path):
    out = os.path.join(tmp_path, "full")
    result = experiment.run(TINY, "td3,std3_c_fix", 1, out, progress=False)
    for name in (
        "config.json",
        "metrics.csv",
        "summary.json",
        "learning_curves.png",
        "roughness.png",
        "smoothing_weight.png",
        "actions.png",
    ):
        assert os.path.exists(os.path.join(out, name)), name
    assert os.path.isdir(os.path.join(out, "checkpoints"))
    with open(os.path.join(out, "metrics.csv")) as f:
        header = f.readline().strip().split(",")
    assert header[:8] == [
        "step",
        "variant",
        "seed",
        "eval_return",
        "eval_reward_per_step",
        "eval_roughness",
        "eval_smoothness",
        "smoothing_weight",
    ]
    assert set(result["variants"]) == {"td3", "std3_c_fix"}
    assert result["variants"]["td3"]["return_change_pct"] == 0.0
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["config"]["total_steps"] == TINY.total_steps
    policy = jax.jit(load_policy(out, "std3_c_fix", 0))
    actions = policy(jnp.ones((7, 3)))
    chex.assert_shape(actions, (7, 1))
    assert np.all(np.abs(np.asarray(actions)) <= 2.0)
    with pytest.raises(ValueError, match="no run"):
        load_policy(out, "std3_c_fix", 5)


def test_resume_continues_from_checkpoint(tmp_path):
    out = os.path.join(tmp_path, "resume")
    full_dir = os.path.join(tmp_path, "uninterrupted")
    experiment.run(TINY, "std3_c_lin", 1, full_dir, progress=False, make_plots=False)
    experiment.run(TINY, "std3_c_lin", 1, out, progress=False, make_plots=False, max_chunks=1)
    assert len(experiment.read_metrics(os.path.join(out, "metrics.csv"))) == 1
    experiment.run(TINY, "std3_c_lin", 1, out, resume=True, progress=False, make_plots=False)
    a = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    b = experiment.read_metrics(os.path.join(full_dir, "metrics.csv"))
    assert [r["step"] for r in a] == [600, 700]
    assert a == b  # resuming reproduces the uninterrupted run bit for bit
