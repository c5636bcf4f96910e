"""Actor μ(s; θ_μ) and twin critics Q_{1,2}(s, a; θ_Q) as flax modules (TD3, sec. 2), and
SAC's tanh-squashed Gaussian policy."""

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


# SAC's log σ is clipped to this range (SB3's and sbx's LOG_STD_MIN, LOG_STD_MAX).
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class GaussianActor(nn.Module):
    """SAC's policy π(a|s) = tanh(N(m(s), σ(s)²)): one MLP with outputs m and log σ.

    Called, it gives the deterministic action tanh(m(s)) ∈ [−1, 1]^A, as `Actor` does: the
    action that evaluation, `load_policy` and the regulariser R_smooth read.
    `distribution` gives (m, log σ), log σ clipped to [LOG_STD_MIN, LOG_STD_MAX].
    """

    hidden_sizes: Sequence[int]
    action_size: int

    def setup(self) -> None:
        self.mlp = MLP(self.hidden_sizes, 2 * self.action_size)

    def distribution(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = self.mlp(obs)
        mean, log_std = out[..., : self.action_size], out[..., self.action_size :]
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)

    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.tanh(self.distribution(obs)[0])


def squashed_sample(
    mean: jax.Array, log_std: jax.Array, key: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """a = tanh(m + σ ε), ε ~ N(0, I), and log π(a|s) summed over the action's dimensions,
    with the tanh's change of variables: log N(u; m, σ²) − Σ log(1 − tanh²(u)), the latter
    as 2 (log 2 − u − softplus(−2u)) (exact, and finite for large |u|)."""
    noise = jax.random.normal(key, mean.shape)
    pre_tanh = mean + jnp.exp(log_std) * noise
    gaussian = -0.5 * jnp.square(noise) - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    log_det = 2.0 * (jnp.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh))
    return jnp.tanh(pre_tanh), jnp.sum(gaussian - log_det, axis=-1)


def make_actor(algorithm: str, hidden_sizes: Sequence[int], action_size: int) -> nn.Module:
    """The actor of `algorithm`: TD3's deterministic `Actor` or SAC's `GaussianActor`; both
    map observations to the deterministic action in [−1, 1]^A when called."""
    if algorithm == "sac":
        return GaussianActor(tuple(hidden_sizes), action_size)
    return Actor(tuple(hidden_sizes), action_size)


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
