"""Continuous mountain car: an exact JAX port of gymnasium `MountainCarContinuous-v0`.

Dynamics, reward (+100 on reaching the goal, −0.1·a² every step on the *unclipped*
action) and the initial-state distribution (position ~ U[−0.6, −0.4), velocity 0) follow
`gymnasium/envs/classic_control/continuous_mountain_car.py`. Reaching the goal is a true
termination (`done = 1`); the 999-step time limit is applied by `envs.make` (brax
`EpisodeWrapper`) as a truncation.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct


@struct.dataclass
class MountainCarPhysics:
    """Physical state: the car's position x and velocity ẋ."""

    position: jax.Array
    velocity: jax.Array


class MountainCarContinuous(Env):
    """Gymnasium `MountainCarContinuous-v0`. Action: force in [-1, 1] (scaled by `power`)."""

    def __init__(
        self,
        goal_velocity: float = 0.0,
        min_action: float = -1.0,
        max_action: float = 1.0,
        min_position: float = -1.2,
        max_position: float = 0.6,
        max_speed: float = 0.07,
        goal_position: float = 0.45,
        power: float = 0.0015,
        init_low: float = -0.6,
        init_high: float = -0.4,
    ):
        if not min_action < max_action:
            raise ValueError(f"need min_action < max_action, got {min_action}, {max_action}")
        if not min_position <= init_low <= init_high <= max_position:
            raise ValueError("initial positions must lie inside [min_position, max_position]")
        self.goal_velocity, self.goal_position = goal_velocity, goal_position
        self.min_action, self.max_action = min_action, max_action
        self.min_position, self.max_position = min_position, max_position
        self.max_speed, self.power = max_speed, power
        self.init_low, self.init_high = init_low, init_high

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low = np.full((1,), self.min_action, dtype=np.float32)
        high = np.full((1,), self.max_action, dtype=np.float32)
        return low, high

    def _obs(self, physics: MountainCarPhysics) -> jax.Array:
        return jnp.stack([physics.position, physics.velocity]).astype(jnp.float32)

    def reset_to(self, position: jax.Array, velocity: jax.Array) -> State:
        """A state with the given (x, ẋ); used for transition-by-transition parity tests."""
        physics = MountainCarPhysics(jnp.float32(position), jnp.float32(velocity))
        zero = jnp.float32(0.0)
        return State(physics, self._obs(physics), zero, zero, {}, {})

    def reset(self, rng: jax.Array) -> State:
        position = jax.random.uniform(rng, (), minval=self.init_low, maxval=self.init_high)
        return self.reset_to(position, 0.0)

    def step(self, state: State, action: jax.Array) -> State:
        chex.assert_shape(action, (1,))
        physics: MountainCarPhysics = state.pipeline_state
        position, velocity = physics.position, physics.velocity
        force = jnp.clip(action[0], self.min_action, self.max_action)

        velocity = velocity + force * self.power - 0.0025 * jnp.cos(3 * position)
        velocity = jnp.clip(velocity, -self.max_speed, self.max_speed)
        position = jnp.clip(position + velocity, self.min_position, self.max_position)
        # Inelastic left wall: a car pressed against it stops.
        velocity = jnp.where((position == self.min_position) & (velocity < 0), 0.0, velocity)

        terminated = (position >= self.goal_position) & (velocity >= self.goal_velocity)
        reward = jnp.where(terminated, 100.0, 0.0) - 0.1 * action[0] ** 2
        new_physics = MountainCarPhysics(position.astype(jnp.float32), velocity.astype(jnp.float32))
        return state.replace(
            pipeline_state=new_physics,
            obs=self._obs(new_physics),
            reward=reward.astype(jnp.float32),
            done=terminated.astype(jnp.float32),
        )

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"
