"""Orbax checkpoints of the (vmapped) training state and of the final policies."""

from __future__ import annotations

import logging
import os
from typing import Any

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp

log = logging.getLogger(__name__)


def make_manager(directory: str, max_to_keep: int = 2) -> ocp.CheckpointManager:
    """A manager keeping the last `max_to_keep` chunk checkpoints under `directory`."""
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
    return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def _without_empty(tree: Any) -> Any:
    """`tree` with its zero-size leaves replaced by None.

    Orbax refuses to save arrays with zero size, and env states have them (an MJX
    pipeline state's `act` is [runs, 0] for a model without actuator activations). They
    carry no data, so they are left out on save and rebuilt from the template on restore.
    """
    return jax.tree.map(lambda x: None if x.size == 0 else x, tree)


def _with_empty(restored: Any, like: Any) -> Any:
    """Put back the zero-size leaves of `like` that `_without_empty` left out."""
    return jax.tree.map(
        lambda t, r: jnp.zeros(t.shape, t.dtype) if t.size == 0 else r,
        like,
        restored,
        is_leaf=lambda x: x is None,
    )


def save(manager: ocp.CheckpointManager, step: int, state: Any) -> None:
    """Save `state` as checkpoint `step` and wait until it is on disk."""
    manager.save(step, args=ocp.args.StandardSave(_without_empty(state)), force=True)
    manager.wait_until_finished()


def restore_latest(manager: ocp.CheckpointManager, like: Any) -> tuple[int, Any] | None:
    """Restore the newest readable checkpoint into the structure of `like`.

    A corrupt or partial checkpoint is reported and skipped, falling back to the one
    before it. Returns (step, state), or None when there is no readable checkpoint.
    """
    abstract = _without_empty(jax.tree.map(ocp.utils.to_shape_dtype_struct, like))
    for step in sorted(manager.all_steps(), reverse=True):
        try:
            restored = manager.restore(step, args=ocp.args.StandardRestore(abstract))
            return step, _with_empty(restored, like)
        except Exception as err:  # noqa: BLE001 - any unreadable checkpoint is skipped
            log.warning("checkpoint %s is unreadable (%s); trying the previous one", step, err)
    return None


def save_tree(path: str, tree: Any) -> None:
    """Write a pytree of arrays to `path` (a new directory)."""
    with ocp.StandardCheckpointer() as checkpointer:
        checkpointer.save(os.path.abspath(path), tree, force=True)


def load_tree(path: str) -> Any:
    """Read a pytree written by `save_tree` (as numpy/jax arrays)."""
    with ocp.StandardCheckpointer() as checkpointer:
        return checkpointer.restore(os.path.abspath(path))
