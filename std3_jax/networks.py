"""Actor μ(s; θ_μ) and twin critics Q_{1,2}(s, a; θ_Q) as flax modules (TD3, sec. 2)."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class MLP(nn.Module):
    """ReLU multilayer perceptron with a linear output layer."""

    hidden_sizes: Sequence[int]
    output_size: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden_sizes:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.output_size)(x)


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
