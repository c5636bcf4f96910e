"""Smoothing schedules: exact values with and without jit, and argument validation."""

import chex
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax import schedules


class ScheduleTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_fixed(self):
        schedule = self.variant(schedules.fixed(0.2))
        for f in (0.0, 0.5, 1.0):
            np.testing.assert_allclose(schedule(jnp.float32(f)), 0.2, rtol=1e-7)

    @chex.variants(with_jit=True, without_jit=True)
    def test_linear(self):
        schedule = self.variant(schedules.linear(0.6, 0.4))
        for f, expected in [(0.0, 0.0), (0.3, 0.0), (0.6, 0.0), (0.8, 0.2), (1.0, 0.4)]:
            np.testing.assert_allclose(schedule(jnp.float32(f)), expected, atol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_adaptive_step(self):
        step = self.variant(
            lambda lam, rho: schedules.adaptive_step(
                lam, rho, lam_min=1e-6, lam_max=1.0, rho_min=0.08, rho_max=0.1
            )
        )
        np.testing.assert_allclose(step(0.01, 0.05), 0.005, rtol=1e-6)  # too smooth: s⁻λ
        np.testing.assert_allclose(step(0.01, 0.09), 0.01, rtol=1e-6)  # in band: keep
        np.testing.assert_allclose(step(0.01, 0.2), 0.02, rtol=1e-6)  # too rough: s⁺λ
        np.testing.assert_allclose(step(0.8, 0.2), 1.0, rtol=1e-6)  # capped at λ_M
        np.testing.assert_allclose(step(1.5e-6, 0.0), 1e-6, rtol=1e-6)  # floored at λ_m
        np.testing.assert_allclose(step(0.01, 0.08), 0.01, rtol=1e-6)  # ρ_m is in the band
        np.testing.assert_allclose(step(0.01, 0.1), 0.01, rtol=1e-6)  # ρ_M is in the band

    @chex.variants(with_jit=True, without_jit=True)
    def test_roughness_ema(self):
        update = self.variant(schedules.ema_update)
        ema = update(schedules.ema_init(), 1.0, 0.25)
        np.testing.assert_allclose(ema.value, 1.0)  # first estimate taken as is
        ema = update(ema, 0.0, 0.25)
        np.testing.assert_allclose(ema.value, 0.75)
        ema = update(ema, 2.0, 1.0)
        np.testing.assert_allclose(ema.value, 2.0)  # α = 1: no averaging (the paper)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(f_p1=1.0, lam_max=0.4), "f_p1"),
        (dict(f_p1=-0.1, lam_max=0.4), "f_p1"),
        (dict(f_p1=0.6, lam_max=-1.0), "lam_max"),
    ],
)
def test_linear_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        schedules.linear(**kwargs)


def test_fixed_validation():
    with pytest.raises(ValueError, match=">= 0"):
        schedules.fixed(-0.1)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(lam_min=0.5, lam_max=0.1), "lam_min <= lam_max"),
        (dict(lam_min=-1.0), "lam_min must be >= 0"),
        (dict(rho_min=0.2, rho_max=0.1), "rho_min <= rho_max"),
        (dict(s_up=1.0), "s_up"),
        (dict(s_down=1.0), "s_down"),
        (dict(s_down=0.0), "s_down"),
        (dict(lam_init=2.0), "lam_init"),
        (dict(ema=0.0), "ema"),
    ],
)
def test_adaptive_validation(kwargs, message):
    args = dict(lam_min=1e-6, lam_max=1.0, rho_min=0.08, rho_max=0.1)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        schedules.validate_adaptive(**args)
