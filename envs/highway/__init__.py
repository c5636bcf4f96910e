"""A vectorised pure-JAX highway simulator (paper Appendix A; spec in docs/highway.md).

Modules, one per concern: `road` (geometry, Frenet ↔ global), `vehicle` (kinematic bicycle
model, RK4, low-level controllers), `traffic` (IDM, MOBIL, rule-based, neighbour search),
`agent` (action, safety check, observation, reward), `scenarios` (the brax envs) and
`render` (matplotlib pictures, GIFs, reference plots; imported on demand).
"""

from std3_jax_envs.highway.scenarios import (
    HighwayConfig,
    HighwayEnv,
    HighwayState,
    make_driving,
    make_overtaking,
)

__all__ = ["HighwayConfig", "HighwayEnv", "HighwayState", "make_driving", "make_overtaking"]
