"""The program cache: exported programs read back without tracing, the same bits, keys that
change with what the program depends on, damaged entries exported again."""

import os
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _suite import TINY
from flax import struct

from std3_jax import experiment
from std3_jax.programs import ProgramCache


@struct.dataclass
class _State:
    weights: jax.Array
    steps: jax.Array


def _counted(traces: list[int]):
    def step(state: _State, scale: jax.Array) -> tuple[_State, jax.Array]:
        traces.append(1)
        weights = jnp.tanh(state.weights @ state.weights.T) * scale
        return state.replace(weights=weights, steps=state.steps + 1), weights.sum()

    return step


def _args() -> tuple[_State, jax.Array]:
    return _State(jnp.linspace(-1.0, 1.0, 12).reshape(3, 4)[:, :3], jnp.int32(0)), jnp.float32(0.7)


def test_a_stored_program_runs_without_tracing_and_computes_the_same_bits(tmp_path):
    traces: list[int] = []
    first = ProgramCache(str(tmp_path), {"config": "a"}).export("step", _counted(traces), _args())
    assert not first.stored and len(traces) == 1
    again = ProgramCache(str(tmp_path), {"config": "a"}).export("step", _counted(traces), _args())
    assert again.stored and len(traces) == 1  # read back: not traced
    assert jax.tree.structure(again.out_shapes) == jax.tree.structure(first.out_shapes)
    want = jax.jit(_counted([]))(*_args())
    for program in (first, again):
        got = program.compile(donate_argnums=(0,))(*_args())
        assert isinstance(got[0], _State)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_the_key_changes_with_the_context_and_the_argument_shapes(tmp_path):
    traces: list[int] = []
    ProgramCache(str(tmp_path), {"config": "a"}).export("step", _counted(traces), _args())
    ProgramCache(str(tmp_path), {"config": "b"}).export("step", _counted(traces), _args())
    state, scale = _args()
    wider = state.replace(weights=jnp.zeros((3, 5)))
    ProgramCache(str(tmp_path), {"config": "a"}).export("step", _counted(traces), (wider, scale))
    assert len(traces) == 3
    assert len(os.listdir(tmp_path)) == 3


class _Contacts:
    """A static field compared by value whose repr names its address, as mjx's contact
    arrays (`_NumPyArrayHashWrapper`) are."""

    def __init__(self, ids: tuple[int, ...]) -> None:
        self.ids = ids

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Contacts) and other.ids == self.ids

    def __hash__(self) -> int:
        return hash(self.ids)


@struct.dataclass
class _WithStatic:
    weights: jax.Array
    contacts: _Contacts = struct.field(pytree_node=False)


def test_a_static_field_s_address_is_not_part_of_the_key(tmp_path):
    traces: list[int] = []

    def step(state: _WithStatic) -> _WithStatic:
        traces.append(1)
        return state.replace(weights=state.weights * 2.0)

    for _ in range(2):  # a new object each time, as in a new process
        state = _WithStatic(jnp.ones(3), _Contacts((1, 2)))
        assert " at 0x" in str(jax.tree.structure(state))
        program = ProgramCache(str(tmp_path), {}).export("step", step, (state,))
    assert program.stored and len(traces) == 1
    out = program.compile()(state)
    assert out.contacts == _Contacts((1, 2))
    np.testing.assert_array_equal(np.asarray(out.weights), [2.0, 2.0, 2.0])


def test_without_a_directory_nothing_is_stored(tmp_path):
    traces: list[int] = []
    for _ in range(2):
        program = ProgramCache(None, {}).export("step", _counted(traces), _args())
        assert not program.stored
    assert len(traces) == 2


def test_a_damaged_entry_is_exported_again_and_replaced(tmp_path):
    traces: list[int] = []
    ProgramCache(str(tmp_path), {}).export("step", _counted(traces), _args())
    (entry,) = tmp_path.iterdir()
    entry.write_bytes(entry.read_bytes()[:100])
    program = ProgramCache(str(tmp_path), {}).export("step", _counted(traces), _args())
    assert not program.stored and len(traces) == 2
    assert ProgramCache(str(tmp_path), {}).export("step", _counted(traces), _args()).stored


def _train(out: str, cache: str) -> None:
    prepared = experiment.prepare(TINY, "td3,std3_c_lin", 2, out)
    experiment.run(prepared, progress=False, make_plots=False, program_cache=cache)


def test_a_second_run_reads_its_programs_and_writes_the_same_metrics(tmp_path, monkeypatch):
    cache = str(tmp_path / "programs")
    _train(str(tmp_path / "first"), cache)
    assert sorted(name.split("-")[0] for name in os.listdir(cache)) == ["init", "round"]

    def not_traced(*_):
        pytest.fail("traced a program the cache holds")

    monkeypatch.setattr(experiment, "init", not_traced)
    monkeypatch.setattr(experiment, "train_round", not_traced)
    _train(str(tmp_path / "second"), cache)
    first, second = (tmp_path / run / "metrics.csv" for run in ("first", "second"))
    assert first.read_bytes() == second.read_bytes()
    assert "read from the program cache" in (tmp_path / "second" / "run.log").read_text()


def test_a_users_own_env_is_not_stored():
    def spec(env: str) -> SimpleNamespace:
        return SimpleNamespace(config=TINY.replace(env=env))

    assert experiment._programs(spec("std3_jax_envs.pendulum:Pendulum"), "d").directory is None
    assert experiment._programs(spec("pendulum"), "d").directory == "d"


def test_a_program_export_cannot_hold_is_traced_in_each_process(tmp_path):
    """A host callback (as a user's env may have) has no serialisable form: the program is
    traced and compiled directly, with the same interface, and nothing is stored."""

    def with_callback(x: jax.Array) -> jax.Array:
        host = jax.pure_callback(
            lambda v: np.asarray(v) * 3.0, jax.ShapeDtypeStruct(x.shape, x.dtype), x
        )
        return host + 1.0

    program = ProgramCache(str(tmp_path), {}).export("callback", with_callback, (jnp.ones(2),))
    assert not program.stored and not list(tmp_path.iterdir())
    assert program.out_shapes == jax.ShapeDtypeStruct((2,), jnp.float32)
    np.testing.assert_array_equal(np.asarray(program.compile()(jnp.ones(2))), [4.0, 4.0])
