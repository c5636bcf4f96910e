"""The networks: `dense`'s custom VJP against plain autodiff, `pairwise_sum`, the actor's
range, the twin critics' shape and independence, and `to_env_units`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax.networks import Actor, BatchDense, TwinCritic, dense, pairwise_sum, to_env_units

SHAPES = [  # (batch, in, out): single outputs and batches that are not powers of two
    (1, 3, 1),
    (3, 5, 1),
    (7, 4, 1),
    (100, 17, 1),
    (3, 6, 2),
    (100, 8, 8),
]


def plain_dense(x, kernel, bias):
    return x @ kernel + bias


def random_args(batch, n_in, n_out, seed=0):
    kx, kw, kb, kg = jax.random.split(jax.random.PRNGKey(seed), 4)
    x = jax.random.normal(kx, (batch, n_in))
    kernel = jax.random.normal(kw, (n_in, n_out))
    bias = jax.random.normal(kb, (n_out,))
    cotangent = jax.random.normal(kg, (batch, n_out))
    return x, kernel, bias, cotangent


@pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])
@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: "x".join(map(str, s)))
def test_dense_forward_and_vjp_match_plain_autodiff(shape, jit):
    x, kernel, bias, cotangent = random_args(*shape)
    wrap = jax.jit if jit else (lambda f: f)
    out, vjp = wrap(lambda *a: jax.vjp(dense, *a))(x, kernel, bias)
    ref_out, ref_vjp = jax.vjp(plain_dense, x, kernel, bias)
    np.testing.assert_allclose(out, ref_out, rtol=1e-6, atol=1e-6)
    grads = vjp(cotangent)
    ref = ref_vjp(cotangent)
    for name, g, r in zip(("x", "kernel", "bias"), grads, ref):
        assert g.shape == r.shape, name
        np.testing.assert_allclose(g, r, rtol=1e-5, atol=1e-5, err_msg=name)
    # Against numpy in float64 as well (not only jax against jax).
    xs, ws, gs = (np.asarray(a, np.float64) for a in (x, kernel, cotangent))
    np.testing.assert_allclose(grads[0], gs @ ws.T, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(grads[1], xs.T @ gs, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(grads[2], gs.sum(0), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("shape", [(1, 3, 1), (7, 4, 1), (100, 6, 3)])
def test_dense_grad_of_a_scalar_loss_and_second_use(shape):
    """jax.grad through a two-layer use of `dense` (the kernel's gradient feeds a tanh)."""
    x, kernel, bias, _ = random_args(*shape, seed=1)
    k2 = jax.random.normal(jax.random.PRNGKey(2), (shape[2], 1))

    def loss(f, x, kernel, bias):
        h = jnp.tanh(f(x, kernel, bias))
        return jnp.sum(jnp.square(f(h, k2, jnp.zeros(1))))

    got = jax.grad(lambda *a: loss(dense, *a), argnums=(0, 1, 2))(x, kernel, bias)
    want = jax.grad(lambda *a: loss(plain_dense, *a), argnums=(0, 1, 2))(x, kernel, bias)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("shape", [(37, 5, 1), (1000, 17, 1), (1000, 3, 3)], ids=str)
def test_dense_grads_vmapped_equal_alone_bit_for_bit(shape):
    """The reason for the custom VJP: seed i of a vmapped gradient equals seed i alone.

    (On XLA:CPU, jax 0.10, a plain `x @ W + b` gives a bias gradient that differs in the
    last bits between the two programs at shape 1000x3x3.)"""

    def grads(x, kernel, bias, cotangent):
        return jax.vjp(dense, x, kernel, bias)[1](cotangent)

    args = [random_args(*shape, seed=s) for s in range(4)]
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *args)
    batched = jax.jit(jax.vmap(grads))(*stacked)
    for i, a in enumerate(args):
        alone = jax.jit(grads)(*a)
        for name, g, b in zip(("x", "kernel", "bias"), alone, batched):
            np.testing.assert_array_equal(g, b[i], err_msg=f"{name} seed {i}")


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7, 8, 100, 1000])
def test_pairwise_sum_equals_sum(n):
    x = jax.random.normal(jax.random.PRNGKey(n), (n, 3, 2))
    got = pairwise_sum(x)
    assert got.shape == (3, 2)
    np.testing.assert_allclose(got, jnp.sum(x, axis=0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got, np.sum(np.asarray(x, np.float64), axis=0), rtol=1e-5, atol=1e-5)
    ints = jnp.arange(n, dtype=jnp.int32)
    assert int(pairwise_sum(ints)) == n * (n - 1) // 2  # exact, dtype kept
    assert pairwise_sum(ints).dtype == jnp.int32


def test_pairwise_sum_order_is_a_binary_tree():
    # (1e8 + −1e8) + (1 + 1) = 2 exactly; a left-to-right float32 sum gives 1.
    x = jnp.array([1e8, 1.0, -1e8, 1.0], jnp.float32)
    assert float(pairwise_sum(x)) == 2.0
    # The tree pairs x[i] with x[i + half]: [1e8, -1e8, 1, 1] → (1e8 + 1) + (−1e8 + 1) = 0.
    y = jnp.array([1e8, -1e8, 1.0, 1.0], jnp.float32)
    assert float(pairwise_sum(y)) == 0.0
    # Padding a length that is not a power of two changes nothing.
    np.testing.assert_array_equal(pairwise_sum(jnp.array([1.0, 2.0, 3.0])), 6.0)
    np.testing.assert_array_equal(pairwise_sum(jnp.zeros((0, 2))), [0.0, 0.0])  # empty: 0
    # Three rows sum as [a, b, c, 0]: (a + c) + b. 1e8 + 1 is 1e8 in float32, so a
    # left-to-right sum of [1e8, 1, −1e8] gives 0.
    assert float(pairwise_sum(jnp.array([1e8, 1.0, -1e8], jnp.float32))) == 1.0


def _padded_tree(x: np.ndarray) -> np.ndarray:
    """The reference order: zero-pad to a power of two, then halve with float32 adds."""
    size = 1 << max(len(x) - 1, 0).bit_length()
    x = np.concatenate([x, np.zeros((size - len(x), *x.shape[1:]), x.dtype)])
    while len(x) > 1:
        x = x[: len(x) // 2] + x[len(x) // 2 :]
    return x[0]


@pytest.mark.parametrize("n", [1, 3, 36, 100, 127, 129, 256])
def test_pairwise_sum_is_the_zero_padded_tree_without_building_the_pad(n):
    x = jax.random.normal(jax.random.PRNGKey(n), (n, 5)) * jnp.logspace(-4, 4, 5)
    np.testing.assert_array_equal(pairwise_sum(x), _padded_tree(np.asarray(x)))
    jitted = jax.jit(pairwise_sum)
    np.testing.assert_array_equal(jitted(x), _padded_tree(np.asarray(x)))
    # No intermediate has more rows than x: the padded copy is never made.
    eqns = jax.make_jaxpr(pairwise_sum)(x).jaxpr.eqns
    assert all(v.aval.shape[0] <= n for e in eqns for v in e.outvars if v.aval.ndim == 2)


def test_batch_dense_matches_flax_dense_semantics():
    layer = BatchDense(3)
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 5, 4))  # extra leading dims
    params = layer.init(jax.random.PRNGKey(1), x)
    p = params["params"]
    assert p["kernel"].shape == (4, 3) and p["bias"].shape == (3,)
    np.testing.assert_array_equal(p["bias"], 0.0)  # zero bias init
    params = {"params": {"kernel": p["kernel"], "bias": jnp.array([0.5, -1.0, 2.0])}}
    out = layer.apply(params, x)
    assert out.shape == (2, 5, 3)
    np.testing.assert_allclose(
        out, x @ params["params"]["kernel"] + params["params"]["bias"], rtol=1e-5, atol=1e-6
    )


def test_actor_outputs_lie_in_the_unit_box():
    actor = Actor((8, 8), 3)
    obs = jax.random.normal(jax.random.PRNGKey(0), (50, 4))
    params = actor.init(jax.random.PRNGKey(1), obs)
    # Blow the kernels up so the tanh saturates.
    big = jax.tree.map(lambda x: 100.0 * x, params)
    for p, scale in ((params, 1.0), (big, 1e3)):
        out = actor.apply(p, scale * obs)
        assert out.shape == (50, 3)
        assert np.all(np.abs(np.asarray(out)) <= 1.0)
    saturated = np.asarray(actor.apply(big, 1e3 * obs))
    assert np.any(np.abs(saturated) == 1.0)  # the bounds are reached, not exceeded
    # Unbatched input works as well.
    assert actor.apply(params, obs[0]).shape == (3,)


def test_twin_critic_shape_and_independent_heads():
    critic = TwinCritic((8, 8))
    obs, act = jnp.ones((5, 3)), jnp.ones((5, 2))
    params = critic.init(jax.random.PRNGKey(0), obs, act)
    q = critic.apply(params, obs, act)
    assert q.shape == (5, 2)
    assert critic.apply(params, jnp.ones((2, 4, 3)), jnp.ones((2, 4, 2))).shape == (2, 4, 2)
    assert critic.apply(params, jnp.ones(3), jnp.ones(2)).shape == (2,)
    x = jax.random.normal(jax.random.PRNGKey(1), (20, 5))
    q = critic.apply(params, x[:, :3], x[:, 3:])
    assert not np.allclose(q[:, 0], q[:, 1])  # two different functions
    for leaf in jax.tree.leaves(params):
        assert leaf.shape[0] == 2  # one slice per head
    kernels = [leaf for leaf in jax.tree.leaves(params) if leaf.ndim == 3]
    for k in kernels:
        assert not np.allclose(k[0], k[1])  # independently initialised
    # Head j depends only on its own slice of the parameters.
    zeroed = jax.tree.map(lambda leaf: leaf.at[1].set(0.0), params)
    q0 = critic.apply(zeroed, x[:, :3], x[:, 3:])
    np.testing.assert_array_equal(q0[:, 0], q[:, 0])
    np.testing.assert_array_equal(q0[:, 1], 0.0)


def test_to_env_units():
    low, high = jnp.array([-2.0, 0.0, 10.0]), jnp.array([2.0, 1.0, 30.0])
    np.testing.assert_allclose(to_env_units(-jnp.ones(3), low, high), low)
    np.testing.assert_allclose(to_env_units(jnp.ones(3), low, high), high)
    np.testing.assert_allclose(to_env_units(jnp.zeros(3), low, high), [0.0, 0.5, 20.0])
    np.testing.assert_allclose(
        to_env_units(jnp.array([0.5, -0.5, -1.0]), low, high), [1.0, 0.25, 10.0]
    )
    batch = to_env_units(jnp.array([[-1.0, 1.0, 0.0], [1.0, -1.0, 0.5]]), low, high)
    np.testing.assert_allclose(batch, [[-2.0, 1.0, 20.0], [2.0, 0.0, 25.0]])


@pytest.mark.parametrize("shape", [(1, 3, 1), (7, 11, 3)])  # batch, obs, action
def test_twin_critic_q1_is_the_first_head_bit_for_bit(shape):
    """`q1` runs the first critic alone: the same values and actor gradients as head 0 of
    the twin, so the TD3 actor loss skips Q₂ without changing a bit."""
    batch, obs_size, action_size = shape
    critic, actor = TwinCritic((32, 16)), Actor((16,), action_size)
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    obs = jax.random.normal(keys[0], (batch, obs_size))
    c_params = critic.init(keys[1], obs, jnp.zeros((batch, action_size)))
    a_params = actor.init(keys[2], obs)
    np.testing.assert_array_equal(
        critic.apply(c_params, obs, actor.apply(a_params, obs), method="q1"),
        critic.apply(c_params, obs, actor.apply(a_params, obs))[..., 0],
    )
    assert critic.apply(c_params, obs[0], jnp.zeros(action_size), method="q1").shape == ()

    def loss(head):
        return jax.jit(jax.grad(lambda p: -jnp.mean(head(c_params, obs, actor.apply(p, obs)))))(
            a_params
        )

    twin = loss(lambda c, s, a: critic.apply(c, s, a)[..., 0])
    first = loss(lambda c, s, a: critic.apply(c, s, a, method="q1"))
    jax.tree.map(np.testing.assert_array_equal, first, twin)
