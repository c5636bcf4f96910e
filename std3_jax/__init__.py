"""std3-jax: smoothed TD3 (STD3) in pure JAX, jitted end to end and vmapped over runs.

The public names load on first use (PEP 562), so that `python -m std3_jax.train --help`
and a signal during start-up reach the command line's own handling before JAX is imported.
"""

from __future__ import annotations

import importlib
from typing import Any

# public name → the module that defines it
_EXPORTS = {
    "VARIANTS": "std3_jax.variants",
    "HyperParams": "std3_jax.variants",
    "make_hyperparams": "std3_jax.variants",
    "stack": "std3_jax.variants",
    "ConfigError": "std3_jax.errors",
    "RunDirError": "std3_jax.errors",
    "Std3Error": "std3_jax.errors",
    "TrainConfig": "std3_jax.config",
    "RunDir": "std3_jax.rundir",
    "load_policy": "std3_jax.policy",
    "Trainer": "std3_jax.trainer",
    "TrainState": "std3_jax.trainer",
    "make_train": "std3_jax.trainer",
    "make_train_fn": "std3_jax.trainer",
    "register_env": "std3_jax_envs",  # your own env by name: `std3_jax_envs.register`
}
_MODULES = ("roughness", "runtime", "schedules", "smoothing")

__all__ = sorted([*_EXPORTS, *_MODULES])


def __getattr__(name: str) -> Any:
    if name in _EXPORTS or name in _MODULES:
        envs = importlib.import_module("std3_jax_envs")  # first: imports brax quietly
        if name == "register_env":
            value = envs.register
        else:
            module = importlib.import_module(_EXPORTS.get(name, f"std3_jax.{name}"))
            value = getattr(module, name) if name in _EXPORTS else module
        globals()[name] = value
        return value
    raise AttributeError(f"module 'std3_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
