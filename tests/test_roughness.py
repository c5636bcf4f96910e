"""Exact values of the roughness metrics (eq. 3, 4, sec. 5.3, CAPS), with and without jit."""

import chex
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax import roughness


class RoughnessTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_immediate_roughness_identity_and_diagonal(self):
        rho = self.variant(roughness.immediate_roughness)
        x0, x1 = jnp.array([1.0, -2.0]), jnp.array([0.5, 1.0])
        np.testing.assert_allclose(rho(x0, x1), 0.25 + 9.0, rtol=1e-6)
        np.testing.assert_allclose(rho(x0, x1, jnp.array([4.0, 0.5])), 1.0 + 4.5, rtol=1e-6)
        full = jnp.array([[2.0, 1.0], [1.0, 2.0]])
        d = np.array([0.5, -3.0])
        np.testing.assert_allclose(rho(x0, x1, full), d @ np.asarray(full) @ d, rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_normalized_weights(self):
        weights = self.variant(roughness.normalized_weights)(
            jnp.array([-2.0, 0.0]), jnp.array([2.0, 0.5])
        )
        np.testing.assert_allclose(weights, [1 / 16, 4.0], rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_average_roughness_and_mask(self):
        xs = jnp.array([[0.0], [1.0], [3.0], [3.0], [100.0]])
        avg = self.variant(roughness.average_roughness)
        # pairs: 1, 4, 0, 9409 -> mean over 4 pairs
        np.testing.assert_allclose(avg(xs), (1 + 4 + 0 + 9409) / 4, rtol=1e-6)
        mask = jnp.array([1.0, 1.0, 1.0, 1.0, 0.0])  # last sample is past the episode end
        np.testing.assert_allclose(avg(xs, None, mask), (1 + 4 + 0) / 3, rtol=1e-6)
        np.testing.assert_allclose(avg(xs, jnp.array([0.25]), mask), 5 / 12, rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_smoothness_score(self):
        xs = jnp.array([[0.0], [1.0], [1.0]])
        score = self.variant(roughness.smoothness_score)(xs)
        np.testing.assert_allclose(score, ((np.exp(-1.0) - 1) + 0.0) / 2, rtol=1e-6)
        constant = self.variant(roughness.smoothness_score)(jnp.ones((10, 2)))
        np.testing.assert_allclose(constant, 0.0, atol=1e-7)

    @chex.variants(with_jit=True, without_jit=True)
    def test_fft_smoothness_matches_numpy_reference(self):
        rng = np.random.default_rng(0)
        xs = rng.normal(size=(64, 2)).astype(np.float32)
        n = xs.shape[0]
        amps = np.abs(np.fft.rfft(xs, axis=0)) / n
        freqs = np.fft.rfftfreq(n)
        expected = np.mean(2.0 / len(freqs) * np.sum(amps * freqs[:, None], axis=0))
        got = self.variant(roughness.fft_smoothness)(jnp.asarray(xs))
        np.testing.assert_allclose(got, expected, rtol=1e-5)
        # A constant signal has all its energy at f = 0: score 0. A sign-alternating one is
        # all at the Nyquist frequency 0.5: score 2/n_bins · 0.5 · |amp| with amp = 1.
        np.testing.assert_allclose(roughness.fft_smoothness(jnp.ones((64, 1))), 0.0, atol=1e-7)
        alternating = jnp.asarray((-1.0) ** np.arange(64))[:, None]
        np.testing.assert_allclose(roughness.fft_smoothness(alternating), 2.0 / 33 * 0.5, rtol=1e-5)


def test_shape_checks():
    with pytest.raises(AssertionError):
        roughness.immediate_roughness(jnp.zeros((2,)), jnp.zeros((3,)))
    with pytest.raises(AssertionError):
        roughness.average_roughness(jnp.zeros((4,)))
