"""A run's compiled programs, kept between processes as exported StableHLO.

JAX's persistent compilation cache (`runtime.enable_compilation_cache`) skips XLA's
compile of a program it has seen, but a process finds it there only after tracing and
lowering the program again: for a Brax mjx env that is 15–20 s of Python in every process
before it trains. `ProgramCache.export` stores each program once `jax.export`ed, under a
key of everything its code depends on: the source of std3_jax and of its envs, the library
versions, JAX's settings, the run's config, and the arguments' structure, shapes, dtypes
and shardings. A later process with the same key reads the program back and hands it to
XLA (and so to JAX's cache) without tracing it.

Every program takes the same path, stored or not (`Program.compile` compiles the exported
module), so a run computes the same bits whether its process traced or read it. A user's
own env (its code is not in the key) and a multi-process job export without storing.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import json
import logging
import os
import pickle
import re
from collections.abc import Callable, Sequence
from typing import Any

import jax
from jax import export

from std3_jax.provenance import library_versions
from std3_jax.rundir import write_atomic

log = logging.getLogger(__name__)

# Bump when the file layout below changes.
FORMAT = 1
# Source packages whose code a program is traced from.
PACKAGES = ("std3_jax", "std3_jax_envs")
# jax.config settings that cannot change a traced program (where caches live, logging).
_UNTRACED_SETTINGS = ("cache", "log", "explain", "debug_key_reuse", "traceback")


@functools.cache
def source_digest() -> str:
    """A hash of every Python file of std3_jax and std3_jax_envs, by relative path."""
    digest = hashlib.sha256()
    for package in PACKAGES:
        spec = importlib.util.find_spec(package)
        roots = [] if spec is None else list(spec.submodule_search_locations or [])
        for root in roots:
            for folder, dirs, files in os.walk(root):
                dirs.sort()
                for name in sorted(files):
                    if name.endswith(".py"):
                        path = os.path.join(folder, name)
                        digest.update(os.path.relpath(path, root).encode())
                        with open(path, "rb") as f:
                            digest.update(hashlib.sha256(f.read()).digest())
    return digest.hexdigest()


def _jax_settings() -> dict[str, str]:
    return {
        name: repr(value)
        for name, value in sorted(jax.config.values.items())
        if not any(part in name for part in _UNTRACED_SETTINGS)
    }


def _abstract(leaf: Any) -> jax.ShapeDtypeStruct:
    return jax.ShapeDtypeStruct(leaf.shape, leaf.dtype)


@dataclasses.dataclass(frozen=True)
class Program:
    """One exported program and the pytree structure of its arguments and results."""

    exported: export.Exported
    in_tree: Any
    out_tree: Any
    stored: bool  # read back from the cache, not traced in this process

    @property
    def out_shapes(self) -> Any:
        """The results' shapes and dtypes, as a pytree of `jax.ShapeDtypeStruct`."""
        return jax.tree.unflatten(self.out_tree, [_abstract(a) for a in self.exported.out_avals])

    def compile(
        self, sharding: Any = None, donate_argnums: Sequence[int] = ()
    ) -> Callable[..., Any]:
        """The program compiled for arguments placed with `sharding`; it takes and returns
        the original pytrees. `donate_argnums` counts the original (unflattened) arguments."""
        args = jax.tree.unflatten(self.in_tree, list(range(self.in_tree.num_leaves)))
        donated = tuple(i for n in donate_argnums for i in jax.tree.leaves(args[n]))
        flat = jax.jit(
            self.exported.call,
            in_shardings=sharding,
            out_shardings=sharding,
            donate_argnums=donated,
        )
        compiled = flat.lower(*self.exported.in_avals).compile()
        out_tree = self.out_tree

        def call(*args: Any) -> Any:
            return jax.tree.unflatten(out_tree, compiled(*jax.tree.leaves(args)))

        return call


@dataclasses.dataclass(frozen=True)
class TracedProgram:
    """A program `jax.export` cannot hold (a host callback, a custom call without a
    stability guarantee, as a user's env may have): traced and compiled directly, in every
    process, with the same interface as `Program`."""

    fn: Callable[..., Any]
    args: tuple[Any, ...]
    stored: bool = False

    @property
    def out_shapes(self) -> Any:
        return jax.eval_shape(self.fn, *self.args)

    def compile(
        self, sharding: Any = None, donate_argnums: Sequence[int] = ()
    ) -> Callable[..., Any]:
        jitted = jax.jit(
            self.fn,
            in_shardings=sharding,
            out_shardings=sharding,
            donate_argnums=tuple(donate_argnums),
        )
        return jitted.lower(*self.args).compile()


class ProgramCache:
    """Exported programs under `directory` (None: export without storing), keyed by
    `context` (what the programs depend on beyond their arguments: the config, the env)."""

    def __init__(self, directory: str | None, context: dict[str, Any]) -> None:
        self.directory = directory
        self._context = context

    @functools.cached_property
    def context(self) -> dict[str, Any]:
        """Everything the key holds besides the program's own arguments; computed only for
        a cache that stores (the source digest reads every file of both packages)."""
        return {
            "format": FORMAT,
            "source": source_digest(),
            "versions": library_versions(),
            "jax": _jax_settings(),
            "devices": [d.device_kind for d in jax.devices()],
            "processes": jax.process_count(),
            **self._context,
        }

    def key(self, name: str, args: Any, sharding: Any) -> str:
        leaves, tree = jax.tree.flatten(args)
        payload = {
            **self.context,
            "program": name,
            # Static fields print their objects' addresses (mjx's contact arrays): not a key.
            "tree": re.sub(r" at 0x[0-9a-fA-F]+", "", str(tree)),
            "args": [f"{leaf.shape}{leaf.dtype}" for leaf in leaves],
            "sharding": repr(sharding),
        }
        text = json.dumps(payload, sort_keys=True, default=repr)
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def export(
        self, name: str, fn: Callable[..., Any], args: Sequence[Any], sharding: Any = None
    ) -> Program | TracedProgram:
        """`fn(*args)` as a Program: read from the cache, or traced, exported and stored.
        `args` may be arrays or `jax.ShapeDtypeStruct`s; only their shapes are used."""
        leaves, in_tree = jax.tree.flatten(tuple(args))
        abstract = [_abstract(leaf) for leaf in leaves]
        path = None
        if self.directory is not None:
            path = os.path.join(self.directory, f"{name}-{self.key(name, args, sharding)}.bin")
            program = _read(path, in_tree, abstract)
            if program is not None:
                return program
        out_trees: list[Any] = []

        def flat(*flat_args: Any) -> list[Any]:
            out, out_tree = jax.tree.flatten(fn(*jax.tree.unflatten(in_tree, flat_args)))
            out_trees.append(out_tree)
            return out

        jitted = jax.jit(flat, in_shardings=sharding, out_shardings=sharding)
        try:
            exported = export.export(jitted)(*abstract)
        except (ValueError, NotImplementedError) as err:  # what export cannot serialise
            log.info("program %s is traced in each process: %s", name, err)
            return TracedProgram(fn, jax.tree.unflatten(in_tree, abstract))
        program = Program(exported, in_tree, out_trees[-1], stored=False)
        if path is not None:
            _write(path, program)
        return program


def _read(path: str, in_tree: Any, abstract: list[jax.ShapeDtypeStruct]) -> Program | None:
    """The program stored at `path`, or None if there is none or it cannot be used."""
    try:
        with open(path, "rb") as f:
            blob, stored_in_tree, out_tree = pickle.load(f)
        exported = export.deserialize(blob)
    except FileNotFoundError:
        return None
    except Exception as err:  # noqa: BLE001 - a damaged entry is exported again
        log.info("program cache entry %s is unreadable (%s); exporting again", path, err)
        return None
    if stored_in_tree != in_tree or [_abstract(a) for a in exported.in_avals] != abstract:
        return None
    return Program(exported, in_tree, out_tree, stored=True)


def _write(path: str, program: Program) -> None:
    """Store `program` at `path` atomically; a cache that cannot be written is skipped."""
    try:
        blob = pickle.dumps((program.exported.serialize(), program.in_tree, program.out_tree))
        os.makedirs(os.path.dirname(path), exist_ok=True)
        write_atomic(path, blob)
    except (OSError, pickle.PicklingError, TypeError, AttributeError) as err:
        log.info("program cache entry %s not written (%s)", path, err)
