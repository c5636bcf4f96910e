"""Actor μ(s; θ_μ) and twin critics Q_{1,2}(s, a; θ_Q) as flax modules (TD3, sec. 2)."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


def pairwise_sum(x: jax.Array) -> jax.Array:
    """Σ over axis 0 as a fixed binary tree of elementwise adds.

    Every add has two operands, so the result does not depend on how XLA vectorises or
    tiles the loop; a plain `sum` may be ordered differently in a vmapped and an
    unbatched program on CPU.

    The tree is that of `x` padded with zeros to the next power of two, but the pad is
    never built: the first level adds each row that has a partner in the padded half and
    passes the others on (x + 0 is x, up to the sign of a zero).
    """
    n = x.shape[0]
    if n == 0:
        return jnp.zeros(x.shape[1:], x.dtype)
    size = 1 << (n - 1).bit_length()
    if size != n:
        half = size // 2
        x = jnp.concatenate([x[: n - half] + x[half:], x[n - half : half]])
    while x.shape[0] > 1:
        half = x.shape[0] // 2
        x = x[:half] + x[half:]
    return x[0]


@jax.custom_vjp
def dense(x: jax.Array, kernel: jax.Array, bias: jax.Array) -> jax.Array:
    """y = x W + b for x [B, in]; its gradient reduces the batch with `pairwise_sum`.

    The custom VJP makes a run of seed i alone and seed i of a vmapped run equal bit for
    bit on CPU: the batch reductions of ∂L/∂b (and of ∂L/∂W when the layer has one output,
    where XLA turns the dot into a reduction) no longer depend on the batch layout.
    """
    return x @ kernel + bias


def _dense_fwd(x, kernel, bias):
    return dense(x, kernel, bias), (x, kernel)


def _dense_bwd(residuals, grad_out):
    x, kernel = residuals
    grad_x = grad_out @ kernel.T
    if kernel.shape[1] == 1:
        grad_kernel = pairwise_sum(x * grad_out)[:, None]
    else:
        grad_kernel = x.T @ grad_out
    return grad_x, grad_kernel, pairwise_sum(grad_out)


dense.defvjp(_dense_fwd, _dense_bwd)


class BatchDense(nn.Module):
    """`nn.Dense` (LeCun-normal kernel, zero bias) through `dense`."""

    features: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        flat = x.reshape(-1, x.shape[-1])
        return dense(flat, kernel, bias).reshape(*x.shape[:-1], self.features)


class MLP(nn.Module):
    """ReLU multilayer perceptron with a linear output layer."""

    hidden_sizes: Sequence[int]
    output_size: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden_sizes:
            x = nn.relu(BatchDense(width)(x))
        return BatchDense(self.output_size)(x)


class Actor(nn.Module):
    """Deterministic policy μ(s) ∈ [−1, 1]^A: an MLP with a tanh output."""

    hidden_sizes: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.tanh(MLP(self.hidden_sizes, self.action_size)(obs))


class TwinCritic(nn.Module):
    """Two independent Q-networks; returns [..., 2] with Q₁ at index 0.

    The two MLPs are one `nn.vmap`-ed module, so each layer is one batched matmul.
    """

    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs, action], axis=-1)
        twin = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=-1,
            axis_size=2,
        )
        return twin(self.hidden_sizes, 1)(x)[..., 0, :]

    def q1(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        """Q₁(s, a) alone, shape [...]: the actor loss (eq. 6) reads only the first critic,
        so it need not run the second (`critic.apply(params, s, a, method="q1")`)."""
        first = jax.tree.map(lambda p: p[0], self.variables["params"]["VmapMLP_0"])
        x = jnp.concatenate([obs, action], axis=-1)
        return MLP(self.hidden_sizes, 1, parent=None).apply({"params": first}, x)[..., 0]


def to_env_units(action: jax.Array, low: jax.Array, high: jax.Array) -> jax.Array:
    """Rescale an agent action in [−1, 1] linearly to the env's box [low, high]."""
    return low + (action + 1.0) * 0.5 * (high - low)
