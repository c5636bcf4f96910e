"""The circular replay buffer: wrap-around, sampling only from the filled part."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax import buffer


def _transition(i):
    return buffer.Transition(
        obs=jnp.full((2,), float(i)),
        action=jnp.full((1,), float(i)),
        reward=jnp.float32(i),
        next_obs=jnp.full((2,), float(i + 1)),
        terminated=jnp.float32(0),
        truncated=jnp.float32(i % 2),
    )


def test_insert_wraps_and_overwrites_oldest():
    state = buffer.init(4, 2, 1)
    insert = jax.jit(buffer.insert)
    for i in range(6):
        state = insert(state, _transition(i))
    assert int(state.size) == 4
    assert int(state.insert_position) == 2
    np.testing.assert_array_equal(state.data.reward, [4, 5, 2, 3])
    np.testing.assert_array_equal(state.data.next_obs[:, 0], [5, 6, 3, 4])
    np.testing.assert_array_equal(state.data.truncated, [0, 1, 0, 1])


def test_sample_only_filled_part():
    state = buffer.init(100, 2, 1)
    for i in range(3):
        state = buffer.insert(state, _transition(i + 1))
    batch = jax.jit(buffer.sample, static_argnums=2)(state, jax.random.PRNGKey(0), 256)
    assert batch.obs.shape == (256, 2) and batch.action.shape == (256, 1)
    assert set(np.unique(batch.reward).tolist()) == {1.0, 2.0, 3.0}
    np.testing.assert_array_equal(batch.next_obs[:, 0], batch.reward + 1)


def test_insert_many_writes_in_order_and_wraps_like_single_inserts():
    many, single = buffer.init(5, 2, 1), buffer.init(5, 2, 1)
    insert_many = jax.jit(buffer.insert_many)
    for start in (0, 3, 6):  # 3 transitions at a time: the second and third wrap around
        batch = jax.tree.map(lambda *xs: jnp.stack(xs), *[_transition(start + i) for i in range(3)])
        many = insert_many(many, batch)
        for i in range(3):
            single = buffer.insert(single, _transition(start + i))
    assert int(many.size) == 5 and int(many.insert_position) == 9 % 5
    np.testing.assert_array_equal(many.data.reward, [5, 6, 7, 8, 4])
    for got, want in zip(jax.tree.leaves(many), jax.tree.leaves(single)):
        np.testing.assert_array_equal(got, want)


def test_insert_many_refuses_more_than_the_capacity():
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *[_transition(i) for i in range(3)])
    with pytest.raises(ValueError, match="cannot insert 3 transitions into a buffer of 2"):
        buffer.insert_many(buffer.init(2, 2, 1), batch)
