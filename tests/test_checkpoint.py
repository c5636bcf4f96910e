"""Checkpoints: state pytrees round-trip through orbax as host arrays, zero-size leaves and
the fingerprint included; unreadable ones are moved aside."""

import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from std3_jax import experiment, trainer
from std3_jax.config import TrainConfig
from std3_jax.errors import RunDirError
from std3_jax.rundir import CheckpointStore
from std3_jax.variants import make_hyperparams, stack


@struct.dataclass
class _State:
    weights: jax.Array
    activations: jax.Array  # zero-size, like an MJX pipeline state's `act`
    nested: dict


def _state(offset: float = 0.0) -> _State:
    return _State(
        weights=jnp.arange(6.0).reshape(2, 3) + offset,
        activations=jnp.zeros((2, 0), jnp.float32),
        nested={"count": jnp.array([3, 4], jnp.int32), "empty": jnp.zeros((0, 5), jnp.int32)},
    )


def _store(tmp_path) -> CheckpointStore:
    return CheckpointStore(str(tmp_path / "ckpt"), str(tmp_path / "corrupt"))


def test_zero_size_leaves_round_trip_as_host_arrays(tmp_path):
    state = _state()
    store = _store(tmp_path)
    store.save(1, state, "abc")
    step, restored = store.restore_latest(jax.eval_shape(lambda: state), "abc")
    assert step == 1
    assert jax.tree.structure(restored) == jax.tree.structure(state)
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(state)):
        assert isinstance(got, np.ndarray)  # no device placement: any device count reads it
        assert got.shape == want.shape and got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)


def test_steps_wait_for_the_write_and_the_checkpoint_holds_the_state_as_saved(tmp_path):
    """`save` returns while orbax writes; `steps` waits for the write, and the checkpoint
    holds the state as it was when `save` was called."""
    state = {"weights": np.arange(4_000_000, dtype=np.float32)}  # 16 MB: a write that takes time
    store = _store(tmp_path)
    store.save(1, state, "abc")
    state["weights"][:] = -1.0  # the caller's arrays change while the write goes on
    assert store.steps() == [1]
    assert os.listdir(tmp_path / "ckpt") == ["1"]  # complete: not orbax's temporary name
    like = jax.eval_shape(lambda: {"weights": jnp.zeros(4_000_000, jnp.float32)})
    step, restored = store.restore_latest(like, "abc")
    assert step == 1
    np.testing.assert_array_equal(restored["weights"], np.arange(4_000_000, dtype=np.float32))
    store.close()


def test_a_checkpoint_of_another_config_is_refused(tmp_path):
    store = _store(tmp_path)
    store.save(1, _state(), "abc")
    with pytest.raises(RunDirError, match="belongs to another config"):
        store.restore_latest(jax.eval_shape(_state), "xyz")


def test_a_truncated_newest_checkpoint_is_moved_aside(tmp_path):
    store = _store(tmp_path)
    store.save(1, _state(0.0), "abc")
    store.save(2, _state(1.0), "abc")
    store.wait()  # written in the background: complete it before damaging it
    newest = tmp_path / "ckpt" / "2"
    truncated = 0
    for root, _, files in os.walk(newest):  # truncate every data file of checkpoint 2
        for name in files:
            with open(os.path.join(root, name), "r+b") as f:
                f.truncate(max(0, os.path.getsize(os.path.join(root, name)) // 3))
            truncated += 1
    assert truncated > 0
    step, restored = store.restore_latest(jax.eval_shape(_state), "abc")
    assert step == 1
    np.testing.assert_array_equal(restored.weights, np.arange(6.0).reshape(2, 3))
    assert store.steps() == [1]
    assert len(os.listdir(tmp_path / "corrupt")) == 1  # moved, not left in the way
    store.save(2, _state(2.0), "abc")  # the step can be written again
    assert store.restore_latest(jax.eval_shape(_state), "abc")[0] == 2


@struct.dataclass
class _StateWithEntropy:
    """`_State` with a field that is None for this run: TrainState's `entropy` (SAC's α),
    added after TD3 runs had written checkpoints without it."""

    weights: jax.Array
    activations: jax.Array
    nested: dict
    entropy: dict | None = None


def test_a_checkpoint_written_before_a_new_empty_field_resumes(tmp_path, capsys):
    """The fault of the first hopper row: a state field added as None (no leaves) made orbax
    refuse the older checkpoints as another tree, and the resume set them aside as damaged
    and trained from step 0. Same leaves, same run: it restores, with nothing set aside."""
    store = _store(tmp_path)
    store.save(1, _state(1.0), "abc")
    like = jax.eval_shape(lambda: _StateWithEntropy(**vars(_state())))
    step, restored = store.restore_latest(like, "abc")
    assert step == 1 and restored.entropy is None
    np.testing.assert_array_equal(restored.weights, np.arange(6.0).reshape(2, 3) + 1.0)
    np.testing.assert_array_equal(restored.nested["count"], [3, 4])
    assert restored.nested["empty"].shape == (0, 5)
    assert not (tmp_path / "corrupt").exists() and store.steps() == [1]
    assert "unreadable" not in capsys.readouterr().out


def test_a_leaf_this_version_no_longer_has_is_dropped_with_a_note(tmp_path, capsys):
    old = _StateWithEntropy(**vars(_state(2.0)), entropy={"log_coef": jnp.zeros(2)})
    store = _store(tmp_path)
    store.save(1, old, "abc")
    step, restored = store.restore_latest(jax.eval_shape(_state), "abc")
    assert step == 1
    np.testing.assert_array_equal(restored.weights, np.arange(6.0).reshape(2, 3) + 2.0)
    assert "entropy/log_coef" in capsys.readouterr().out
    assert store.steps() == [1]


@pytest.mark.parametrize("change", ["added", "reshaped", "retyped"])
def test_a_checkpoint_lacking_a_leaf_of_this_state_is_refused_and_kept(tmp_path, change):
    """A leaf today's state has and the checkpoint lacks (or holds at another shape or dtype)
    cannot be filled in honestly: one line, and the checkpoint stays where it is."""
    store = _store(tmp_path)
    store.save(1, _state(), "abc")
    like = {
        "added": lambda: _StateWithEntropy(**vars(_state()), entropy={"log_coef": jnp.zeros(2)}),
        "reshaped": lambda: _state().replace(weights=jnp.zeros((2, 4))),
        "retyped": lambda: _state().replace(weights=jnp.zeros((2, 3), jnp.int32)),
    }[change]
    want = "lacks entropy/log_coef" if change == "added" else "holds at .* weights"
    with pytest.raises(RunDirError, match="written by a version of std3_jax whose") as err:
        store.restore_latest(jax.eval_shape(like), "abc")
    assert re.search(want, str(err.value))
    assert "\n" not in str(err.value) and "--overwrite" in str(err.value)
    assert store.steps() == [1] and not (tmp_path / "corrupt").exists()


BACKENDS = ["mjx", "generalized", "spring", "positional"]


def _tiny_brax_config(backend: str) -> TrainConfig:
    return TrainConfig(
        env="inverted_pendulum",
        backend=backend,
        episode_length=40,
        total_steps=160,
        warmup_steps=100,
        eval_every=30,
        eval_episodes=1,
        batch_size=16,
        buffer_size=200,
        actor_hidden=(16,),
        critic_hidden=(16,),
        use_smoothing=False,
    )


# mjx's state traces MuJoCo's model (seconds): end to end, as the MJX run below.
@pytest.mark.parametrize(
    "backend", [pytest.param(b, marks=pytest.mark.e2e) if b == "mjx" else b for b in BACKENDS]
)
def test_the_training_state_of_every_brax_backend_round_trips(tmp_path, backend):
    """Each backend family's pipeline state, as a resume restores it: mjx's has zero-size
    leaves, generalized, spring and positional carry `contact=None` (shapes from tracing
    `init` alone, no compile)."""
    setup = trainer.make_setup(_tiny_brax_config(backend))
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (0, 1)])
    hparams = stack([make_hyperparams(setup.config, "td3")] * 2)
    like = jax.eval_shape(jax.vmap(lambda k, h: trainer.init(setup, k, h)), keys, hparams)
    leaves, treedef = jax.tree.flatten(like)
    state = jax.tree.unflatten(
        treedef, [np.arange(x.size).reshape(x.shape).astype(x.dtype) for x in leaves]
    )
    store = _store(tmp_path)
    store.save(3, state, "fp")
    store.wait()
    step, restored = store.restore_latest(like, "fp")
    assert step == 3
    assert jax.tree.structure(restored) == treedef
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_run_on_every_brax_backend_checkpoints_and_resumes(tmp_path, backend):
    """Each backend family's pipeline state: mjx's has a zero-size leaf (orbax does not save
    it), generalized, spring and positional carry `contact=None`. A run on each must
    checkpoint each chunk, resume from there and end as the uninterrupted run, row for row
    (slow: four compiles of a Brax training program; the fast suite resumes the swing-up
    on mjx end to end and round-trips every backend's state)."""
    config = _tiny_brax_config(backend)
    straight = str(tmp_path / "straight")
    experiment.run(experiment.prepare(config, "td3", 1, straight), progress=False, make_plots=False)
    rows = _stopped_after_one_chunk_and_resumed(config, str(tmp_path / "run"))
    assert rows == experiment.read_metrics(os.path.join(straight, "metrics.csv"))


def _stopped_after_one_chunk_and_resumed(config: TrainConfig, out: str) -> list[dict]:
    """The metrics rows of a run stopped after its first chunk, then resumed to the end."""
    experiment.run(
        experiment.prepare(config, "td3", 1, out), progress=False, make_plots=False, max_chunks=1
    )
    first = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    experiment.run(experiment.prepare_resume(out), progress=False, make_plots=False)
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    assert [r["step"] for r in rows] == [130, 160]
    assert rows[0] == first[0]
    return rows


@pytest.mark.e2e
def test_mjx_env_run_checkpoints_and_resumes(tmp_path):
    """The swing-up's default MJX backend has a zero-size leaf in its state; a run on it
    must checkpoint each chunk and resume from there (bit-exact resume is tested on
    pendulum in test_trainer.py)."""
    config = _tiny_brax_config("mjx").replace(env="inverted_pendulum_swingup")
    _stopped_after_one_chunk_and_resumed(config, str(tmp_path / "run"))
