"""The TD3 critic loss and the STD3 actor loss of eq. (6) against hand-computed values.

Probe networks linear in their inputs (an actor μ(s) = s W + b, twin critics
Q_j(s, a) = c_j + s u_j + a v_j) make every term computable in numpy; the real `Actor` and
`TwinCritic` are checked with zero kernels and known biases. Every kernel runs with and
without jit.
"""

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import linen as nn

from std3_jax.buffer import Transition
from std3_jax.config import TrainConfig
from std3_jax.losses import make_losses
from std3_jax.networks import Actor, TwinCritic
from std3_jax.variants import (
    REGULARIZER_CONTRASTIVE,
    REGULARIZER_NONE,
    REGULARIZER_SUPERVISED,
    make_hyperparams,
)

RTOL = 1e-5
ATOL = 1e-6


class LinearActor(nn.Module):
    """μ(s) = s W + b (no tanh, so its outputs and gradients are linear algebra)."""

    action_size: int

    @nn.compact
    def __call__(self, obs):
        w = self.param("w", nn.initializers.zeros_init(), (obs.shape[-1], self.action_size))
        b = self.param("b", nn.initializers.zeros_init(), (self.action_size,))
        return obs @ w + b


class LinearTwinCritic(nn.Module):
    """Q_j(s, a) = c_j + s u_j + a v_j, j = 1, 2, returned as [..., 2]."""

    @nn.compact
    def __call__(self, obs, action):
        c = self.param("c", nn.initializers.zeros_init(), (2,))
        u = self.param("u", nn.initializers.zeros_init(), (obs.shape[-1], 2))
        v = self.param("v", nn.initializers.zeros_init(), (action.shape[-1], 2))
        return c + obs @ u + action @ v

    def q1(self, obs, action):
        return self(obs, action)[..., 0]


def actor_params(w, b):
    return {"params": {"w": jnp.asarray(w, jnp.float32), "b": jnp.asarray(b, jnp.float32)}}


def critic_params(c, u, v):
    return {
        "params": {
            "c": jnp.asarray(c, jnp.float32),
            "u": jnp.asarray(u, jnp.float32),
            "v": jnp.asarray(v, jnp.float32),
        }
    }


def np_actor(params, obs):
    p = params["params"]
    return np.asarray(obs, np.float64) @ np.asarray(p["w"], np.float64) + np.asarray(p["b"])


def np_critic(params, obs, action):
    p = params["params"]
    f = lambda x: np.asarray(x, np.float64)  # noqa: E731
    return f(p["c"]) + f(obs) @ f(p["u"]) + f(action) @ f(p["v"])


def np_rho(x0, x1, weights):
    """ρ(x0, x1) = Σ_i P_i (x0_i − x1_i)² per row."""
    return np.sum(np.asarray(weights) * np.square(np.asarray(x0) - np.asarray(x1)), axis=-1)


def hyperparams(**changes):
    hp = make_hyperparams(TrainConfig())
    return hp.replace(**{k: jnp.asarray(v, getattr(hp, k).dtype) for k, v in changes.items()})


def batch_of(obs, action, reward, next_obs, terminated, truncated):
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Transition(f(obs), f(action), f(reward), f(next_obs), f(terminated), f(truncated))


# --- critic loss ------------------------------------------------------------------------

N = 6  # batch size of the critic probes; the observations are one-hot (obs dim = N)
TERMINATED = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
TRUNCATED = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])  # truncation must keep bootstrapping


def critic_probe(seed=0, target_bias=0.0):
    """A batch with one-hot obs and target networks under which the twin minimum switches."""
    rng = np.random.default_rng(seed)
    next_obs = rng.normal(size=(N, 3))
    batch = batch_of(
        obs=np.eye(N),
        action=rng.uniform(-1, 1, size=(N, 1)),
        reward=rng.normal(size=N),
        next_obs=next_obs,
        terminated=TERMINATED,
        truncated=TRUNCATED,
    )
    # μ'(s') = s' W' + b' reaches outside [−1, 1] for some rows, so the clip matters.
    target_actor = actor_params(rng.normal(size=(3, 1)) * 1.5, [target_bias])
    # Q'_1 rises and Q'_2 falls with the action: their minimum switches with ã's sign.
    target_critic = critic_params([0.1, -0.2], rng.normal(size=(3, 2)), [[1.0, -1.0]])
    online = critic_params(rng.normal(size=2), rng.normal(size=(N, 2)), rng.normal(size=(1, 2)))
    return batch, target_actor, target_critic, online


def expected_target(batch, target_actor, target_critic, hp, noise):
    next_action = np.clip(np_actor(target_actor, batch.next_obs) + noise, -1.0, 1.0)
    next_q = np_critic(target_critic, batch.next_obs, next_action)
    gamma = float(hp.gamma)
    return np.asarray(batch.reward) + gamma * (1 - np.asarray(batch.terminated)) * np.min(
        next_q, -1
    ), next_q


def clipped_noise(key, shape, sigma, clip):
    eps = np.asarray(jax.random.normal(key, shape), np.float64)
    return np.clip(sigma * eps, -clip, clip)


class CriticLossTest(chex.TestCase):
    def setUp(self):
        super().setUp()
        self.losses = make_losses(LinearActor(1), LinearTwinCritic(), jnp.array([0.25]))

    @chex.variants(with_jit=True, without_jit=True)
    def test_loss_value_without_target_noise(self):
        batch, target_actor, target_critic, online = critic_probe()
        hp = hyperparams(gamma=0.9, target_noise=0.0)
        loss, mean_q = self.variant(self.losses.critic_loss)(
            online, target_actor, target_critic, batch, hp, jax.random.PRNGKey(0)
        )
        y, next_q = expected_target(batch, target_actor, target_critic, hp, 0.0)
        # The probe must exercise the min: each twin is the smaller one for some row.
        assert set(np.argmin(next_q, -1)) == {0, 1}
        q = np_critic(online, batch.obs, batch.action)
        expected = np.sum(np.mean(np.square(q - y[:, None]), axis=0))
        np.testing.assert_allclose(loss, expected, rtol=RTOL)
        np.testing.assert_allclose(mean_q, np.mean(q), rtol=RTOL, atol=ATOL)

    @chex.variants(with_jit=True, without_jit=True)
    def test_per_sample_targets(self):
        """y_i read back exactly: with zero online params and one-hot obs,
        ∂L/∂u_{ij} = −(2/N) y_i for both twins."""
        batch, target_actor, target_critic, online = critic_probe(seed=1)
        zero = jax.tree.map(jnp.zeros_like, online)
        hp = hyperparams(gamma=0.9, target_noise=0.0)
        grad = self.variant(jax.grad(self.losses.critic_loss, has_aux=True))(
            zero, target_actor, target_critic, batch, hp, jax.random.PRNGKey(0)
        )[0]
        u_grad = np.asarray(grad["params"]["u"])
        got_y = -N / 2 * u_grad
        np.testing.assert_allclose(got_y[:, 0], got_y[:, 1], rtol=RTOL)
        y, next_q = expected_target(batch, target_actor, target_critic, hp, 0.0)
        np.testing.assert_allclose(got_y[:, 0], y, rtol=RTOL, atol=ATOL)
        reward = np.asarray(batch.reward)
        # Termination stops bootstrapping: y = r exactly.
        np.testing.assert_allclose(got_y[TERMINATED == 1, 0], reward[TERMINATED == 1], rtol=RTOL)
        # Truncation does not: y = r + γ min_j Q'_j.
        trunc = TRUNCATED == 1
        np.testing.assert_allclose(
            got_y[trunc, 0], reward[trunc] + 0.9 * np.min(next_q[trunc], -1), rtol=RTOL
        )
        assert np.all(np.abs(got_y[trunc, 0] - reward[trunc]) > 1e-3)
        # The min, not the mean or Q'_1, over the twin targets.
        with np.testing.assert_raises(AssertionError):
            np.testing.assert_allclose(
                got_y[:, 0], reward + 0.9 * (1 - TERMINATED) * next_q[:, 0], rtol=1e-3
            )

    @chex.variants(with_jit=True, without_jit=True)
    def test_target_policy_noise_is_scaled_and_clipped(self):
        key = jax.random.PRNGKey(5)
        loss_fn = self.variant(jax.grad(self.losses.critic_loss, has_aux=True))
        for sigma, clip, bias in [
            (0.2, 0.5, 0.0),  # noise mostly inside the clip
            (0.2, 0.05, 0.0),  # noise mostly clipped
            (1e4, 0.3, 0.0),  # huge noise: exactly ±clip
            (1e4, 0.3, 0.9),  # ±clip, then the action clip at 1
        ]:
            batch, target_actor, target_critic, online = critic_probe(seed=2, target_bias=bias)
            # Zero target actor weights: μ'(s') = b', so ã = clip(b' + noise, −1, 1).
            target_actor = actor_params(np.zeros((3, 1)), [bias])
            zero = jax.tree.map(jnp.zeros_like, online)
            hp = hyperparams(gamma=0.9, target_noise=sigma, target_noise_clip=clip)
            grad = loss_fn(zero, target_actor, target_critic, batch, hp, key)[0]
            got_y = -N / 2 * np.asarray(grad["params"]["u"])[:, 0]
            noise = clipped_noise(key, (N, 1), sigma, clip)
            y, _ = expected_target(batch, target_actor, target_critic, hp, noise)
            np.testing.assert_allclose(got_y, y, rtol=RTOL, atol=ATOL)
            if sigma > 1:
                np.testing.assert_allclose(np.abs(noise), clip)
                assert set(np.sign(noise[:, 0])) == {-1.0, 1.0}  # both signs drawn
                # Without the noise clip the targets would be far off.
                unclipped = np.asarray(jax.random.normal(key, (N, 1))) * sigma
                y_raw, _ = expected_target(batch, target_actor, target_critic, hp, unclipped)
                assert np.max(np.abs(y_raw - got_y)) > 0.1
        # The key is used: another key gives other targets (σ = 0.2, clip 0.5).
        hp = hyperparams(gamma=0.9, target_noise=0.2, target_noise_clip=0.5)
        batch, target_actor, target_critic, online = critic_probe(seed=2)
        a = loss_fn(online, target_actor, target_critic, batch, hp, key)[0]
        b = loss_fn(online, target_actor, target_critic, batch, hp, jax.random.PRNGKey(6))[0]
        assert not np.allclose(a["params"]["c"], b["params"]["c"])

    @chex.variants(with_jit=True, without_jit=True)
    def test_real_networks_constant_heads(self):
        """Real `Actor`/`TwinCritic` with zero kernels: μ = tanh(b), Q_j = c_j."""
        actor, critic = Actor((4,), 1), TwinCritic((4,))
        losses = make_losses(actor, critic, jnp.array([0.25]))
        a_params = zero_kernels(actor.init(jax.random.PRNGKey(0), jnp.zeros((1, 3))))
        a_params["params"]["MLP_0"]["BatchDense_1"]["bias"] = jnp.array([0.5])
        c_init = critic.init(jax.random.PRNGKey(1), jnp.zeros((1, 3)), jnp.zeros((1, 1)))
        online = set_heads(zero_kernels(c_init), [1.5, -0.5])
        target = set_heads(zero_kernels(c_init), [2.0, 3.0])
        rng = np.random.default_rng(3)
        batch = batch_of(
            rng.normal(size=(5, 3)),
            rng.uniform(-1, 1, size=(5, 1)),
            rng.normal(size=5),
            rng.normal(size=(5, 3)),
            [0, 1, 0, 0, 0],
            [0, 0, 1, 0, 0],
        )
        hp = hyperparams(gamma=0.5)
        loss, mean_q = self.variant(losses.critic_loss)(
            online, a_params, target, batch, hp, jax.random.PRNGKey(2)
        )
        y = np.asarray(batch.reward) + 0.5 * (1 - np.asarray(batch.terminated)) * 2.0
        expected = np.mean((1.5 - y) ** 2) + np.mean((-0.5 - y) ** 2)
        np.testing.assert_allclose(loss, expected, rtol=RTOL)
        np.testing.assert_allclose(mean_q, 0.5, rtol=RTOL)
        # The actor loss reads Q₁, the head at index 0.
        hp = hyperparams(regularizer=REGULARIZER_SUPERVISED)
        loss, info = self.variant(losses.actor_loss)(
            a_params, online, batch, hp, jnp.float32(2.0), jax.random.PRNGKey(0)
        )
        np.testing.assert_allclose(info.q_value, 1.5, rtol=RTOL)
        supervised = np.mean(np_rho(batch.action, np.tanh(0.5), [0.25]))
        np.testing.assert_allclose(info.smoothness_penalty, supervised, rtol=RTOL)
        np.testing.assert_allclose(loss, -1.5 + 2.0 * supervised, rtol=RTOL)


def zero_kernels(params):
    return jax.tree_util.tree_map_with_path(
        lambda path, x: jnp.zeros_like(x) if path[-1].key == "kernel" else x, params
    )


def set_heads(params, values):
    """Output biases of the two critic heads (shape [2, 1])."""
    params = jax.tree.map(lambda x: x, params)
    params["params"]["VmapMLP_0"]["BatchDense_1"]["bias"] = jnp.asarray(values)[:, None]
    return params


# --- actor loss -------------------------------------------------------------------------

P = np.array([0.25, 1.0])  # roughness weights of the actor probes (A = 2)
B = 5


def actor_probe(seed=0):
    rng = np.random.default_rng(seed)
    batch = batch_of(
        obs=rng.normal(size=(B, 3)),
        action=rng.uniform(-1, 1, size=(B, 2)),
        reward=rng.normal(size=B),
        next_obs=rng.normal(size=(B, 3)),
        terminated=np.zeros(B),
        truncated=np.zeros(B),
    )
    actor = actor_params(rng.normal(size=(3, 2)), rng.normal(size=2))
    critic = critic_params(rng.normal(size=2), rng.normal(size=(3, 2)), rng.normal(size=(2, 2)))
    return batch, actor, critic


def expected_actor_terms(batch, actor, critic):
    mu, mu_next = np_actor(actor, batch.obs), np_actor(actor, batch.next_obs)
    q1 = np.mean(np_critic(critic, batch.obs, mu)[:, 0])
    supervised = np.mean(np_rho(batch.action, mu_next, P))
    contrastive = np.mean(np_rho(mu, mu_next, P))
    return q1, supervised, contrastive


def expected_actor_grads(batch, actor, critic, regularizer, lam):
    """Closed-form ∂L/∂(W, b) of −mean Q₁(s, sW + b) + λ R_smooth for the linear probes."""
    s, s1 = np.asarray(batch.obs, np.float64), np.asarray(batch.next_obs, np.float64)
    a = np.asarray(batch.action, np.float64)
    v1 = np.asarray(critic["params"]["v"], np.float64)[:, 0]
    mu, mu_next = np_actor(actor, s), np_actor(actor, s1)
    grad_w = -np.outer(np.mean(s, 0), v1)
    grad_b = -v1.copy()
    if regularizer == REGULARIZER_SUPERVISED:
        r = P * (a - mu_next)  # ∂/∂μ(s') of ρ(a, μ(s')) = −2 P (a − μ(s'))
        grad_w += lam * (-2 / B) * s1.T @ r
        grad_b += lam * (-2 / B) * np.sum(r, 0)
    elif regularizer == REGULARIZER_CONTRASTIVE:
        ds = s - s1  # μ(s) − μ(s') = (s − s') W: b cancels
        grad_w += lam * (2 / B) * ds.T @ (P * (mu - mu_next))
    return grad_w, grad_b


NAMES = {REGULARIZER_NONE: "none", REGULARIZER_SUPERVISED: "S", REGULARIZER_CONTRASTIVE: "C"}


class ActorLossTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_value_and_parts_per_regularizer(self):
        losses = make_losses(LinearActor(2), LinearTwinCritic(), jnp.asarray(P))
        batch, actor, critic = actor_probe()
        q1, supervised, contrastive = expected_actor_terms(batch, actor, critic)
        assert abs(supervised - contrastive) > 0.1  # the probe tells them apart
        loss_fn = self.variant(losses.actor_loss)
        for code, penalty in [
            (REGULARIZER_NONE, 0.0),
            (REGULARIZER_SUPERVISED, supervised),
            (REGULARIZER_CONTRASTIVE, contrastive),
        ]:
            for lam in (0.0, 0.7, 3.0):
                hp = hyperparams(regularizer=code)
                loss, info = loss_fn(
                    actor, critic, batch, hp, jnp.float32(lam), jax.random.PRNGKey(0)
                )
                msg = f"{NAMES[code]} λ={lam}"
                np.testing.assert_allclose(info.q_value, q1, rtol=RTOL, err_msg=msg)
                np.testing.assert_allclose(
                    info.smoothness_penalty, penalty, rtol=RTOL, atol=ATOL, err_msg=msg
                )
                np.testing.assert_array_equal(info.spatial_penalty, 0.0)
                np.testing.assert_allclose(loss, -q1 + lam * penalty, rtol=RTOL, err_msg=msg)
                if code == REGULARIZER_NONE:  # TD3: −mean Q₁ whatever λ
                    np.testing.assert_array_equal(loss, -info.q_value)

    @chex.variants(with_jit=True, without_jit=True)
    def test_gradients_closed_form(self):
        losses = make_losses(LinearActor(2), LinearTwinCritic(), jnp.asarray(P))
        batch, actor, critic = actor_probe(seed=1)
        grad_fn = self.variant(jax.grad(losses.actor_loss, has_aux=True))
        grads = {}
        for code in (REGULARIZER_NONE, REGULARIZER_SUPERVISED, REGULARIZER_CONTRASTIVE):
            hp = hyperparams(regularizer=code)
            grad = grad_fn(actor, critic, batch, hp, jnp.float32(1.3), jax.random.PRNGKey(0))[0]
            grad_w, grad_b = expected_actor_grads(batch, actor, critic, code, 1.3)
            np.testing.assert_allclose(grad["params"]["w"], grad_w, rtol=1e-4, atol=1e-5)
            np.testing.assert_allclose(grad["params"]["b"], grad_b, rtol=1e-4, atol=1e-5)
            grads[code] = grad
        # The regulariser's gradient is there (through both μ(s) and μ(s') for C).
        for code in (REGULARIZER_SUPERVISED, REGULARIZER_CONTRASTIVE):
            assert not np.allclose(
                grads[code]["params"]["w"], grads[REGULARIZER_NONE]["params"]["w"]
            )

    @chex.variants(with_jit=True, without_jit=True)
    def test_contrastive_gradient_finite_difference(self):
        losses = make_losses(LinearActor(2), LinearTwinCritic(), jnp.asarray(P))
        batch, actor, critic = actor_probe(seed=2)
        critic = jax.tree.map(jnp.zeros_like, critic)  # loss = λ R_contrastive only
        hp = hyperparams(regularizer=REGULARIZER_CONTRASTIVE)
        loss = lambda p: losses.actor_loss(p, critic, batch, hp, 1.0, jax.random.PRNGKey(0))[0]  # noqa: E731
        grad = self.variant(jax.grad(loss))(actor)["params"]["w"]
        w = np.asarray(actor["params"]["w"], np.float64)
        b = np.asarray(actor["params"]["b"])
        s, s1 = np.asarray(batch.obs, np.float64), np.asarray(batch.next_obs, np.float64)

        def r_contrastive(w):
            return np.mean(np_rho(s @ w + b, s1 @ w + b, P))

        eps = 1e-6
        numeric = np.zeros_like(w)
        for idx in np.ndindex(*w.shape):
            dw = np.zeros_like(w)
            dw[idx] = eps
            numeric[idx] = (r_contrastive(w + dw) - r_contrastive(w - dw)) / (2 * eps)
        np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(
            self.variant(jax.grad(loss))(actor)["params"]["b"], 0.0, atol=1e-6
        )

    @chex.variants(with_jit=True, without_jit=True)
    def test_use_smoothing_false_is_plain_td3(self):
        losses = make_losses(
            LinearActor(2), LinearTwinCritic(), jnp.asarray(P), use_smoothing=False
        )
        batch, actor, critic = actor_probe()
        q1, _, _ = expected_actor_terms(batch, actor, critic)
        loss_fn = self.variant(losses.actor_loss)
        for code in (REGULARIZER_NONE, REGULARIZER_SUPERVISED, REGULARIZER_CONTRASTIVE):
            hp = hyperparams(regularizer=code)
            loss, info = loss_fn(actor, critic, batch, hp, jnp.float32(5.0), jax.random.PRNGKey(0))
            np.testing.assert_allclose(loss, -q1, rtol=RTOL)
            np.testing.assert_array_equal(info.smoothness_penalty, 0.0)


class SpatialTermTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_spatial_term_with_the_same_key(self):
        losses = make_losses(LinearActor(2), LinearTwinCritic(), jnp.asarray(P), use_spatial=True)
        batch, actor, critic = actor_probe(seed=3)
        q1, _, contrastive = expected_actor_terms(batch, actor, critic)
        key = jax.random.PRNGKey(11)
        sigma = 0.3
        eps = np.asarray(jax.random.normal(key, batch.obs.shape), np.float64)
        mu = np_actor(actor, batch.obs)
        perturbed = np_actor(actor, np.asarray(batch.obs, np.float64) + sigma * eps)
        spatial = np.mean(np_rho(mu, perturbed, P))
        # Linear actor: μ(s + σε) − μ(s) = σ ε W.
        w = np.asarray(actor["params"]["w"], np.float64)
        np.testing.assert_allclose(spatial, np.mean(np_rho(sigma * eps @ w, 0.0, P)), rtol=1e-9)
        loss_fn = self.variant(losses.actor_loss)
        for weight in (0.0, 0.5):
            hp = hyperparams(
                regularizer=REGULARIZER_CONTRASTIVE, spatial_weight=weight, spatial_sigma=sigma
            )
            loss, info = loss_fn(actor, critic, batch, hp, jnp.float32(0.7), key)
            np.testing.assert_allclose(info.spatial_penalty, spatial, rtol=RTOL)
            np.testing.assert_allclose(info.smoothness_penalty, contrastive, rtol=RTOL)
            np.testing.assert_allclose(
                loss, -q1 + 0.7 * contrastive + weight * spatial, rtol=RTOL, atol=ATOL
            )
        # Another key, another perturbation.
        _, other = loss_fn(actor, critic, batch, hp, jnp.float32(0.7), jax.random.PRNGKey(12))
        assert abs(float(other.spatial_penalty) - spatial) > 1e-4

    @chex.variants(with_jit=True, without_jit=True)
    def test_spatial_expectation_and_gradient(self):
        """E[ρ(μ(s), μ(s + σε))] = σ² Σ_k P_k Σ_d W_dk² for a linear actor, and its gradient
        w.r.t. W is (2σ²/N) Σ_i ε_iᵀ (P ⊙ ε_i W)."""
        losses = make_losses(
            LinearActor(2), LinearTwinCritic(), jnp.asarray(P), use_smoothing=False,
            use_spatial=True,
        )  # fmt: skip
        n = 20_000
        rng = np.random.default_rng(4)
        batch = batch_of(
            rng.normal(size=(n, 3)), np.zeros((n, 2)), np.zeros(n), rng.normal(size=(n, 3)),
            np.zeros(n), np.zeros(n),
        )  # fmt: skip
        actor = actor_params(rng.normal(size=(3, 2)), rng.normal(size=2))
        critic = jax.tree.map(jnp.zeros_like, actor_probe()[2])  # loss = λ_sp · spatial
        sigma, key = 0.2, jax.random.PRNGKey(9)
        hp = hyperparams(spatial_weight=1.0, spatial_sigma=sigma)
        (loss, info), grad = self.variant(jax.value_and_grad(losses.actor_loss, has_aux=True))(
            actor, critic, batch, hp, jnp.float32(0.0), key
        )
        w = np.asarray(actor["params"]["w"], np.float64)
        expectation = sigma**2 * np.sum(P * np.sum(w**2, axis=0))
        np.testing.assert_allclose(info.spatial_penalty, expectation, rtol=0.05)
        np.testing.assert_allclose(loss, info.spatial_penalty, rtol=RTOL)
        eps = np.asarray(jax.random.normal(key, (n, 3)), np.float64)
        grad_w = 2 * sigma**2 / n * eps.T @ (P * (eps @ w))
        np.testing.assert_allclose(grad["params"]["w"], grad_w, rtol=1e-3, atol=1e-6)
        np.testing.assert_allclose(grad["params"]["b"], 0.0, atol=1e-6)  # b cancels
