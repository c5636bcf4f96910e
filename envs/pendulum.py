"""Pendulum swing-up: an exact JAX port of gymnasium `Pendulum-v1` as a brax `Env`.

Dynamics, reward and initial-state distribution follow
`gymnasium/envs/classic_control/pendulum.py`; the 200-step time limit is applied by
`envs.make` (brax `EpisodeWrapper`) as a truncation. The env never terminates.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct


@struct.dataclass
class PendulumPhysics:
    """Physical state: angle θ (0 = upright) and angular velocity θ̇."""

    theta: jax.Array
    theta_dot: jax.Array


def angle_normalize(x: jax.Array) -> jax.Array:
    """Wrap an angle to [-π, π), as gymnasium does."""
    return ((x + jnp.pi) % (2 * jnp.pi)) - jnp.pi


class Pendulum(Env):
    """Gymnasium `Pendulum-v1`. Action: torque in [-max_torque, max_torque]."""

    def __init__(
        self,
        g: float = 10.0,
        mass: float = 1.0,
        length: float = 1.0,
        dt: float = 0.05,
        max_speed: float = 8.0,
        max_torque: float = 2.0,
        init_theta: float = np.pi,
        init_theta_dot: float = 1.0,
    ):
        self.g, self.mass, self.length, self.dt = g, mass, length, dt
        self.max_speed, self.max_torque = max_speed, max_torque
        self.init_high = np.array([init_theta, init_theta_dot], dtype=np.float32)

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        high = np.full((1,), self.max_torque, dtype=np.float32)
        return -high, high

    def _obs(self, physics: PendulumPhysics) -> jax.Array:
        return jnp.stack(
            [jnp.cos(physics.theta), jnp.sin(physics.theta), physics.theta_dot]
        ).astype(jnp.float32)

    def reset_to(self, theta: jax.Array, theta_dot: jax.Array) -> State:
        """A state with the given (θ, θ̇); used for transition-by-transition parity tests."""
        physics = PendulumPhysics(jnp.float32(theta), jnp.float32(theta_dot))
        zero = jnp.float32(0.0)
        return State(physics, self._obs(physics), zero, zero, {}, {})

    def reset(self, rng: jax.Array) -> State:
        high = jnp.asarray(self.init_high)
        theta, theta_dot = jax.random.uniform(rng, (2,), minval=-high, maxval=high)
        return self.reset_to(theta, theta_dot)

    def step(self, state: State, action: jax.Array) -> State:
        physics: PendulumPhysics = state.pipeline_state
        th, thdot = physics.theta, physics.theta_dot
        u = jnp.clip(action[0], -self.max_torque, self.max_torque)
        costs = angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * u**2
        new_thdot = (
            thdot
            + (
                3 * self.g / (2 * self.length) * jnp.sin(th)
                + 3.0 / (self.mass * self.length**2) * u
            )
            * self.dt
        )
        new_thdot = jnp.clip(new_thdot, -self.max_speed, self.max_speed)
        new_th = th + new_thdot * self.dt
        new_physics = PendulumPhysics(new_th, new_thdot)
        return state.replace(
            pipeline_state=new_physics,
            obs=self._obs(new_physics),
            reward=-costs.astype(jnp.float32),
            done=jnp.float32(0.0),
        )

    @property
    def observation_size(self) -> int:
        return 3

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"
