"""Sweeps: a grid of traced hyperparameter values, trained as more rows of the run axis.

A sweep is `((key, (v1, v2, ...)), ...)`. Its points are the Cartesian product of the
values; every variant × point × seed is one run of the same compiled program, because the
swept keys are traced fields of `TrainConfig` (`HyperParams` leaves). A variant is trained
once per distinct setting it reads: TD3 ignores the smoothing weights, each schedule reads
only its own, and only `td3_reward_penalty` reads w_S (`variant_points`). A static field sets
shapes or what is compiled, so it cannot be swept in one program and is refused.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

from std3_jax.config import TrainConfig, traced_field_names
from std3_jax.errors import ConfigError
from std3_jax.variants import Variant, get_variant

Sweep = tuple[tuple[str, tuple[float, ...]], ...]
Point = dict[str, float]
# Every spelling `as_sweep` takes: a Sweep, {key: values}, ["key=v1,v2", ...], or None.
SweepLike = Sweep | Mapping[str, Sequence[float]] | Sequence[str] | None

# Traced, but set by `--variant` (a variant is a `.replace` of these two).
_BY_VARIANT = ("regularizer", "schedule")


def sweepable_keys() -> tuple[str, ...]:
    """The config fields a sweep may vary: the numeric traced fields."""
    return tuple(k for k in traced_field_names() if k not in _BY_VARIANT)


def _check_key(key: str) -> None:
    if key in _BY_VARIANT:
        raise ConfigError(f"sweep key {key!r} is chosen by --variant; list the variants instead")
    if key not in sweepable_keys():
        kind = "static" if key in TrainConfig.__dataclass_fields__ else "unknown"
        why = (
            " (it sets array shapes or what is compiled, so one program cannot vary it)"
            if kind == "static"
            else ""
        )
        raise ConfigError(
            f"sweep key {key!r} is {kind}{why}; sweepable keys are: {', '.join(sweepable_keys())}"
        )


def make_sweep(grid: Mapping[str, Sequence[float]]) -> Sweep:
    """A checked sweep from `{key: values}` (the Python API); order is kept."""
    sweep = []
    for key, values in grid.items():
        _check_key(key)
        try:
            floats = tuple(float(v) for v in values)
        except (TypeError, ValueError):
            raise ConfigError(f"sweep {key}: values must be numbers, got {values!r}") from None
        if not floats:
            raise ConfigError(f"sweep {key}: no values given")
        if not all(math.isfinite(v) for v in floats):
            raise ConfigError(f"sweep {key}: values must be finite, got {floats}")
        if len(set(floats)) != len(floats):
            raise ConfigError(f"sweep {key}: a value is listed twice in {floats}")
        sweep.append((key, floats))
    return tuple(sweep)


def parse_sweep(specs: Sequence[str]) -> Sweep:
    """`["lin_max_weight=0.2,0.4", "f_p1=0.5,0.6"]` (`--sweep`, repeatable) → a Sweep."""
    grid: dict[str, list[str]] = {}
    for spec in specs:
        key, sep, raw = spec.partition("=")
        key = key.strip()
        if not sep or not key or not raw.strip():
            raise ConfigError(f"--sweep expects KEY=V1,V2,..., got {spec!r}")
        if key in grid:
            raise ConfigError(f"--sweep {key} is given twice")
        grid[key] = [v.strip() for v in raw.split(",")]
    return make_sweep(grid)


def as_sweep(sweep: SweepLike) -> Sweep:
    """Any accepted spelling of a sweep → a checked Sweep (None or empty: no sweep)."""
    if not sweep:
        return ()
    if isinstance(sweep, Mapping):
        return make_sweep(sweep)
    if all(isinstance(s, str) for s in sweep):
        return parse_sweep(list(sweep))  # type: ignore[arg-type]
    return make_sweep({key: values for key, values in sweep})  # type: ignore[misc]


def points(sweep: Sweep) -> list[Point]:
    """Every combination of the swept values, the last key varying fastest; [{}] when
    there is no sweep."""
    keys = [k for k, _ in sweep]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in sweep))]


def variant_points(sweep: Sweep, variant: Variant) -> list[Point]:
    """The points at which `variant` is trained: each point without the keys the variant
    ignores (`Variant.ignores`), duplicates dropped, so that a variant is not trained twice
    on the same settings (TD3 in a λ sweep is trained once)."""
    out: list[Point] = []
    for point in points(sweep):
        mine = {k: v for k, v in point.items() if not variant.ignores(k)}
        if mine not in out:
            out.append(mine)
    return out


def keys(sweep: Sweep) -> tuple[str, ...]:
    return tuple(k for k, _ in sweep)


def label(variant: str, point: Mapping[str, float]) -> str:
    """The name of a variant at a sweep point: `td3_reward_penalty[reward_penalty_weight=0.5]`,
    or the variant's own name when nothing is swept."""
    if not point:
        return variant
    return f"{variant}[{','.join(f'{k}={_number(v)}' for k, v in point.items())}]"


def _number(value: float) -> str:
    """The shortest text that reads back as `value` (so distinct values get distinct
    labels), without a trailing ".0": 0.4, 1, 1e-06."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def row_label(row: Mapping[str, Any], swept: Sequence[str]) -> str:
    """The label of the run a metrics.csv row belongs to (the swept keys its variant
    ignores are not part of it)."""
    variant = get_variant(row["variant"])
    return label(row["variant"], {k: float(row[k]) for k in swept if not variant.ignores(k)})
