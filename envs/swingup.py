"""Inverted-pendulum swing-up (the paper's IPS) on Brax's `inverted_pendulum` model.

Like PyBullet's `InvertedPendulumSwingupBulletEnv`:
- the pole starts hanging down, θ = π + U(−0.1, 0.1) (θ = 0 is upright), so |θ| > 3.04;
- the reward is cos θ of the new state each step (upright = +1, hanging = −1);
- there is no early termination (`done` stays 0); the 1000-step limit is a truncation
  applied by `envs.make`.

Model changes from Brax `inverted_pendulum`: the hinge is made unlimited (Brax limits it
to ±90°, which would make swinging up impossible). Because θ is then unbounded, the
observation carries cos θ and sin θ instead of θ, in PyBullet's order
`[x, ẋ, cos θ, sin θ, θ̇]`. The env step is 0.04 s on every backend (see `PHYSICS_STEPS`).
The cart, its ±1 m rail and the actuator (agent action in [-1, 1] → ctrl ∈ [-3, 3],
gear 100, i.e. up to 300 N; PyBullet uses 100 N) are Brax's.

Backends: mjx (MuJoCo) is the default. Spring is not recommended: its soft rail limit
lets the cart run up to ~1 m past the rail end under random actions.
"""

from __future__ import annotations

import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
from brax import base
from brax.envs.base import PipelineEnv, State
from brax.io import mjcf
from etils import epath

from std3_jax_envs.brax_envs import default_backend

HANG_DOWN = np.pi
INIT_ANGLE_NOISE = 0.1
INIT_NOISE = 0.01

# (physics time step, substeps per env step) per backend: every backend has the same env
# step of 0.04 s (Brax's own inverted_pendulum uses 0.04 s on generalized/mjx and 0.02 s on
# positional/spring). Generalized needs 0.01 s substeps: at Brax's 0.02 s the cart hitting
# the rail end while the pole spins diverges to NaN within a few hundred random actions.
PHYSICS_STEPS: dict[str, tuple[float, int]] = {
    "generalized": (0.01, 4),
    "mjx": (0.02, 2),
    "positional": (0.005, 8),
    "spring": (0.005, 8),
}


def _swingup_system() -> base.System:
    """Brax's inverted-pendulum model with the hinge limit removed."""
    xml = (epath.resource_path("brax") / "envs/assets/inverted_pendulum.xml").read_text()
    hinge = re.compile(r'(<joint [^>]*name="hinge"[^>]*?)\s*range="[^"]*"')
    xml, count = hinge.subn(r'\1 limited="false"', xml)
    if count != 1:
        raise RuntimeError("could not find the hinge joint in Brax's inverted_pendulum.xml")
    return mjcf.loads(xml)


class InvertedPendulumSwingup(PipelineEnv):
    """Cart-pole swing-up: start hanging down, reward cos θ, never terminate."""

    def __init__(self, backend: str | None = None, **kwargs):
        backend = default_backend("inverted_pendulum_swingup") if backend is None else backend
        if backend not in PHYSICS_STEPS:
            raise ValueError(f"unknown backend {backend!r}; valid: {sorted(PHYSICS_STEPS)}")
        timestep, n_frames = PHYSICS_STEPS[backend]
        sys = _swingup_system().tree_replace({"opt.timestep": timestep})
        kwargs["n_frames"] = kwargs.get("n_frames", n_frames)
        super().__init__(sys=sys, backend=backend, **kwargs)

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        ones = np.ones((1,), dtype=np.float32)
        return -ones, ones

    def reset(self, rng: jax.Array) -> State:
        key_q, key_theta, key_qd = jax.random.split(rng, 3)
        q = self.sys.init_q + jax.random.uniform(
            key_q, (self.sys.q_size(),), minval=-INIT_NOISE, maxval=INIT_NOISE
        )
        theta = HANG_DOWN + jax.random.uniform(
            key_theta, (), minval=-INIT_ANGLE_NOISE, maxval=INIT_ANGLE_NOISE
        )
        q = q.at[1].set(theta)
        qd = jax.random.uniform(
            key_qd, (self.sys.qd_size(),), minval=-INIT_NOISE, maxval=INIT_NOISE
        )
        pipeline_state = self.pipeline_init(q, qd)
        zero = jnp.float32(0.0)
        return State(pipeline_state, self._get_obs(pipeline_state), zero, zero, {}, {})

    def step(self, state: State, action: jax.Array) -> State:
        chex.assert_shape(action, (1,))
        # As in Brax's inverted_pendulum: map [-1, 1] onto the actuator's ctrl range.
        ctrl_low = self.sys.actuator.ctrl_range[:, 0]
        ctrl_high = self.sys.actuator.ctrl_range[:, 1]
        ctrl = (action + 1) * (ctrl_high - ctrl_low) * 0.5 + ctrl_low
        pipeline_state = self.pipeline_step(state.pipeline_state, ctrl)
        return state.replace(
            pipeline_state=pipeline_state,
            obs=self._get_obs(pipeline_state),
            reward=jnp.cos(pipeline_state.q[1]).astype(jnp.float32),
            done=jnp.float32(0.0),
        )

    @property
    def observation_size(self) -> int:
        return 5

    @property
    def action_size(self) -> int:
        return 1

    def _get_obs(self, pipeline_state: base.State) -> jax.Array:
        x, theta = pipeline_state.q[0], pipeline_state.q[1]
        x_dot, theta_dot = pipeline_state.qd[0], pipeline_state.qd[1]
        return jnp.stack([x, x_dot, jnp.cos(theta), jnp.sin(theta), theta_dot])


def make_swingup(backend: str | None = None, **kwargs) -> InvertedPendulumSwingup:
    """The IPS swing-up env (un-time-limited; `envs.make` adds the 1000-step limit).

    Args:
      backend: Brax physics backend; defaults to the fastest measured one.
      **kwargs: forwarded to `brax.envs.base.PipelineEnv` (e.g. `n_frames`, `debug`).
    """
    return InvertedPendulumSwingup(backend=backend, **kwargs)
