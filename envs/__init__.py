"""Environments for std3-jax, all behind the `brax.envs.Env` interface."""

from envs.registry import EnvSpec, action_bounds, get_spec, make, register, registered_names

__all__ = ["EnvSpec", "action_bounds", "get_spec", "make", "register", "registered_names"]
