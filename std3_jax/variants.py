"""The named variants (Table 2's seven on TD3, the reward-penalty baseline of sec. 5.3, and
the same seven on SAC) and the traced `HyperParams` of a run.

A variant is a `.replace` of the config's traced fields (which regulariser, which schedule),
so any set of variants, and any sweep of the traced fields, trains in one compiled, vmapped
program. `make_hyperparams` builds the traced leaves from the config field by field.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from std3_jax.config import REGULARIZERS, SCHEDULES, TrainConfig, traced_field_names
from std3_jax.errors import ConfigError

# Integer codes of the string-valued traced fields (their index in the tuple).
REGULARIZER_NONE, REGULARIZER_SUPERVISED, REGULARIZER_CONTRASTIVE = range(len(REGULARIZERS))
SCHEDULE_FIXED, SCHEDULE_LINEAR, SCHEDULE_ADAPTIVE = range(len(SCHEDULES))


# The traced fields each part of a variant reads; a variant ignores the others of this list
# (a sweep over them trains it once, `sweep.variant_points`).
_SCHEDULE_KEYS = {
    "fixed": ("fix_weight",),
    "linear": ("f_p1", "lin_max_weight"),
    "adaptive": (
        "adapt_init_weight",
        "adapt_min_weight",
        "adapt_max_weight",
        "rho_min",
        "rho_max",
        "s_up",
        "s_down",
        "roughness_ema",
    ),
}
_VARIANT_KEYS = frozenset(k for keys in _SCHEDULE_KEYS.values() for k in keys) | {
    "reward_penalty_weight"
}
# TD3's exploration and target-policy noise, which SAC (a stochastic policy) does not read.
_TD3_ONLY_KEYS = frozenset({"exploration_noise", "ou_theta", "target_noise", "target_noise_clip"})


@dataclasses.dataclass(frozen=True)
class Variant:
    """A named method: a `.replace` of the config's `regularizer` and `schedule`, whether
    it trains on the smoothness-penalised reward (w_S = `reward_penalty_weight`), and the
    actor-critic it is added to (`algorithm`, a static field the config must have)."""

    name: str
    regularizer: str
    schedule: str
    reward_penalty: bool = False
    algorithm: str = "td3"

    @property
    def baseline(self) -> str:
        """The variant its % columns compare with: its algorithm without a regulariser."""
        return self.algorithm

    def changes(self) -> dict[str, Any]:
        """The config fields this variant sets. TD3 logs λ_s = 0 (it has no R_smooth), and
        every variant but the reward-penalty baseline trains with w_S = 0."""
        changes: dict[str, Any] = {"regularizer": self.regularizer, "schedule": self.schedule}
        if self.regularizer == "none":
            changes["fix_weight"] = 0.0
        if not self.reward_penalty:
            changes["reward_penalty_weight"] = 0.0
        return changes

    def ignores(self, key: str) -> bool:
        """Whether this variant's training does not depend on traced field `key`: TD3 has
        no schedule, each schedule reads only its own weights, and only the reward-penalty
        baseline reads w_S."""
        if key in _TD3_ONLY_KEYS:
            return self.algorithm != "td3"
        if key not in _VARIANT_KEYS:
            return False
        if key == "reward_penalty_weight":
            return not self.reward_penalty
        return self.regularizer == "none" or key not in _SCHEDULE_KEYS[self.schedule]

    def check_algorithm(self, config: TrainConfig) -> None:
        """A ConfigError unless `config` trains this variant's algorithm."""
        if config.algorithm != self.algorithm:
            raise ConfigError(
                f"{self.name} trains {self.algorithm.upper()}, but the config's algorithm is "
                f"{config.algorithm!r}; one run trains one algorithm (the CLI sets it from "
                f"--variant; in Python, config.replace(algorithm={self.algorithm!r}))"
            )

    def apply(self, config: TrainConfig) -> TrainConfig:
        """`config` with this variant's fields set (and validated)."""
        self.check_algorithm(config)
        if self.reward_penalty and not config.reward_penalty_weight > 0:
            raise ConfigError(
                f"{self.name} needs reward_penalty_weight > 0 (its w_S), got "
                f"{config.reward_penalty_weight}; e.g. --set reward_penalty_weight=0.5"
            )
        return config.replace(**self.changes())


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("td3", "none", "fixed"),
        Variant("std3_s_fix", "supervised", "fixed"),
        Variant("std3_s_lin", "supervised", "linear"),
        Variant("std3_s_adapt", "supervised", "adaptive"),
        Variant("std3_c_fix", "contrastive", "fixed"),
        Variant("std3_c_lin", "contrastive", "linear"),
        Variant("std3_c_adapt", "contrastive", "adaptive"),
        Variant("td3_reward_penalty", "none", "fixed", reward_penalty=True),
        # Smoothed SAC: the regulariser on SAC's deterministic action tanh(mean).
        Variant("sac", "none", "fixed", algorithm="sac"),
        Variant("ssac_s_fix", "supervised", "fixed", algorithm="sac"),
        Variant("ssac_s_lin", "supervised", "linear", algorithm="sac"),
        Variant("ssac_s_adapt", "supervised", "adaptive", algorithm="sac"),
        Variant("ssac_c_fix", "contrastive", "fixed", algorithm="sac"),
        Variant("ssac_c_lin", "contrastive", "linear", algorithm="sac"),
        Variant("ssac_c_adapt", "contrastive", "adaptive", algorithm="sac"),
    )
}


def get_variant(name: str) -> Variant:
    """The `Variant` called `name`; unknown names raise a ConfigError listing the valid ones."""
    if name not in VARIANTS:
        raise ConfigError(f"unknown variant {name!r}; valid variants are: {', '.join(VARIANTS)}")
    return VARIANTS[name]


def parse_variants(spec: str | Sequence[str | Variant]) -> tuple[Variant, ...]:
    """'td3,std3_c_lin' (or a list of names, or of Variants: what `parse_variants` returned
    passes through as it is) → Variants, checked; a name given twice is an error."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    items = [i for i in items if isinstance(i, Variant) or i.strip()]
    names = [i.name if isinstance(i, Variant) else i.strip() for i in items]
    if not names:
        raise ConfigError(f"no variant given; valid variants are: {', '.join(VARIANTS)}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"variant {twice[0]!r} is listed twice in {','.join(names)}")
    return tuple(i if isinstance(i, Variant) else get_variant(n) for i, n in zip(items, names))


@struct.dataclass
class HyperParams:
    """Traced hyperparameters of one run; stack them to vmap over runs.

    Its fields are exactly the traced fields of `TrainConfig`, in the same order
    (`make_hyperparams` checks this); string fields are their integer codes.
    """

    actor_lr: jax.Array
    critic_lr: jax.Array
    gamma: jax.Array
    tau: jax.Array
    exploration_noise: jax.Array
    ou_theta: jax.Array
    target_noise: jax.Array
    target_noise_clip: jax.Array
    obs_clip: jax.Array
    reward_clip: jax.Array
    regularizer: jax.Array  # REGULARIZER_NONE / _SUPERVISED / _CONTRASTIVE
    schedule: jax.Array  # SCHEDULE_FIXED / _LINEAR / _ADAPTIVE
    fix_weight: jax.Array
    f_p1: jax.Array
    lin_max_weight: jax.Array
    adapt_init_weight: jax.Array
    adapt_min_weight: jax.Array
    adapt_max_weight: jax.Array
    rho_min: jax.Array
    rho_max: jax.Array
    s_up: jax.Array
    s_down: jax.Array
    roughness_ema: jax.Array
    spatial_weight: jax.Array
    spatial_sigma: jax.Array
    reward_penalty_weight: jax.Array


_CODES = {"regularizer": REGULARIZERS, "schedule": SCHEDULES}
_NAMES = tuple(f.name for f in dataclasses.fields(HyperParams))
if traced_field_names() != _NAMES:  # a field added to one and not the other
    raise ImportError(
        f"HyperParams fields {_NAMES} differ from TrainConfig's traced fields "
        f"{traced_field_names()}"
    )


def _leaf(name: str, value: Any) -> jax.Array:
    if name in _CODES:
        return jnp.int32(_CODES[name].index(value))
    return jnp.asarray(value, jnp.float32)


def make_hyperparams(config: TrainConfig, variant: Variant | str | None = None) -> HyperParams:
    """The traced hyperparameters of `config` (after applying `variant`, if given)."""
    if variant is not None:
        config = (get_variant(variant) if isinstance(variant, str) else variant).apply(config)
    return HyperParams(**{name: _leaf(name, getattr(config, name)) for name in _NAMES})


def stack(hyperparams: Sequence[HyperParams]) -> HyperParams:
    """Stack per-run hyperparameters along a new leading run axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *hyperparams)


def uses_smoothing(variants: Sequence[Variant]) -> bool:
    """Whether any variant has a regulariser (so `use_smoothing` must be on)."""
    return any(v.regularizer != "none" for v in variants)


def algorithm_of(variants: Sequence[Variant]) -> str:
    """The one algorithm `variants` train; TD3 and SAC variants together are an error (they
    are different programs: train them as two runs)."""
    algorithms = list(dict.fromkeys(v.algorithm for v in variants))  # in their order
    if len(algorithms) > 1:
        by = {a: ", ".join(v.name for v in variants if v.algorithm == a) for a in algorithms}
        raise ConfigError(
            "one run trains one algorithm: "
            + "; ".join(f"{names} train{'s' if ',' not in names else ''} {a.upper()}"
                        for a, names in by.items())
            + " (train them as two runs)"
        )  # fmt: skip
    return algorithms[0]


def with_default_switches(changes: dict[str, Any], variants: Sequence[Variant]) -> dict[str, Any]:
    """`changes` with the static switches defaulted from the variants, unless given:
    `algorithm` (TD3 or SAC, from the variants), `use_smoothing` (a set of only `td3` or
    `sac` compiles the plain algorithm, no μ(s_{t+1}) pass), `use_reward_penalty` (compiled
    only with `td3_reward_penalty`) and, for SAC, `policy_delay` = 1 (an actor and α update
    after every critic update, as SB3's and sbx's SAC)."""
    algorithm = algorithm_of(variants)
    defaults: dict[str, Any] = {
        "algorithm": algorithm,
        "use_smoothing": uses_smoothing(variants),
        "use_reward_penalty": any(v.reward_penalty for v in variants),
    }
    if algorithm == "sac":
        defaults["policy_delay"] = 1
    return {**defaults, **changes}


def as_numpy(hp: HyperParams) -> dict[str, np.ndarray]:
    """Plain numpy dict of the hyperparameters (for logs)."""
    return {name: np.asarray(getattr(hp, name)) for name in _NAMES}
