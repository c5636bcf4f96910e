"""Checkpoints: state pytrees round-trip through orbax, zero-size leaves included."""

import os

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from std3_jax import checkpoint, experiment
from std3_jax.config import TrainConfig


@struct.dataclass
class _State:
    weights: jax.Array
    activations: jax.Array  # zero-size, like an MJX pipeline state's `act`
    nested: dict


def test_zero_size_leaves_round_trip(tmp_path):
    state = _State(
        weights=jnp.arange(6.0).reshape(2, 3),
        activations=jnp.zeros((2, 0), jnp.float32),
        nested={"count": jnp.array([3, 4], jnp.int32), "empty": jnp.zeros((0, 5), jnp.int32)},
    )
    manager = checkpoint.make_manager(str(tmp_path / "ckpt"))
    checkpoint.save(manager, 1, state)
    step, restored = checkpoint.restore_latest(manager, jax.eval_shape(lambda: state))
    assert step == 1
    assert jax.tree.structure(restored) == jax.tree.structure(state)
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(state)):
        assert got.shape == want.shape and got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)


def test_mjx_env_run_checkpoints_and_resumes(tmp_path):
    """The swing-up's default MJX backend has a zero-size leaf in its state; a run on it
    must checkpoint each chunk and resume from there (bit-exact resume is tested on
    pendulum in test_trainer.py)."""
    config = TrainConfig(
        env="inverted_pendulum_swingup",
        backend="mjx",
        episode_length=40,
        total_steps=160,
        warmup_steps=100,
        eval_every=30,
        eval_episodes=1,
        batch_size=16,
        buffer_size=200,
        actor_hidden=(16,),
        critic_hidden=(16,),
    )
    out = str(tmp_path / "run")
    experiment.run(config, "td3", 1, out, progress=False, make_plots=False, max_chunks=1)
    first = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    experiment.run(config, "td3", 1, out, resume=True, progress=False, make_plots=False)
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    assert [r["step"] for r in rows] == [130, 160]
    assert rows[0] == first[0]
