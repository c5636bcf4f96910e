"""`TrainConfig`: one frozen, typed configuration of a training run, checked before compiling.

Every field is either *static* (sizes, step counts, switches: they shape the compiled
program) or *traced* (marked with `traced(...)`): the traced fields become the leaves of
`HyperParams` (see `variants.py`), built from the config mechanically, so a sweep over
them, or over the STD3 variants, is a vmap, not a recompile.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from std3_jax import schedules
from std3_jax.errors import ConfigError
from std3_jax.roughness import ROUGHNESS_NORMS

NOISE_TYPES = ("gaussian", "ou")
# What the warm-up does: uniformly random actions (TD3's and SB3's learning_starts), or the
# exploration noise alone, a = clip(ε, −1, 1), with the run's noise process (μ not used).
WARMUP_ACTIONS = ("uniform", "noise")

# The actor-critic the regulariser is added to: TD3 (the paper's) or SAC (a tanh-squashed
# Gaussian policy with a learned entropy temperature α; its deterministic action tanh(mean)
# is what R_smooth and evaluation read). A variant sets it (`variants.Variant.algorithm`).
ALGORITHMS = ("td3", "sac")
REGULARIZERS = ("none", "supervised", "contrastive")
SCHEDULES = ("fixed", "linear", "adaptive")
# Step counters are int32 on the device: every step count must stay below this.
MAX_STEPS = 2**31 - 1


def traced(default: Any) -> Any:
    """A field that becomes a traced leaf of `HyperParams` (sweepable by vmap)."""
    return dataclasses.field(default=default, metadata={"traced": True})


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (SPEC §2); defaults are the paper's TD3.

    Step counts are environment steps. `total_steps` includes the `warmup_steps` of
    random actions (`warmup_actions`: uniform, or the exploration noise ε alone); training
    then runs in chunks of `eval_every` steps, each followed by an evaluation of
    `eval_episodes` deterministic episodes.

    A variant (`variants.VARIANTS`) is a `.replace` of `regularizer`, `schedule` (and, for
    TD3, `fix_weight`). The three `use_*` switches decide what is compiled; a non-zero
    weight for a term whose switch is off is an error.
    """

    env: str = "pendulum"
    backend: str | None = None  # physics backend of a Brax env; None: the env's default
    algorithm: str = "td3"  # td3 or sac (static: they are different programs); set by variant
    # --- budget (static)
    total_steps: int = 100_000
    warmup_steps: int = 10_000
    warmup_actions: str = "uniform"
    eval_every: int = 5_000
    eval_episodes: int = 5
    episode_length: int | None = None  # None: the env's own time limit k_M
    # --- TD3 structure (static)
    batch_size: int = 100
    buffer_size: int = 200_000
    actor_hidden: tuple[int, ...] = (400, 300)
    critic_hidden: tuple[int, ...] = (400, 300)
    policy_delay: int = 2
    # The replay ratio (static): each training step steps `num_envs` envs of the run at once
    # and makes `updates_per_step` critic updates per env step (an actor update every
    # `policy_delay` of them); 1 and 1 are TD3's one transition per critic update.
    num_envs: int = 1
    updates_per_step: int = 1
    noise_type: str = "gaussian"
    normalize_obs: bool = True
    normalize_reward: bool = True
    roughness_norm: str = "normalized"
    # --- what is compiled (static switches)
    use_smoothing: bool = True  # the S/C regulariser R_smooth of eq. (6) (μ(s_{t+1}))
    use_spatial: bool = False  # the CAPS spatial term λ_sp E[ρ(μ(s), μ(s + ε))]
    use_reward_penalty: bool = False  # the reward-penalty baseline w_S r_S (sec. 5.3)
    # --- SAC's entropy temperature (static; read only with algorithm="sac")
    init_entropy_coef: float = 1.0  # α at the start (SB3's and sbx's "auto_1.0")
    target_entropy: float | None = None  # H̄ of α's loss; None: −|A| (SB3, sbx, brax)
    # --- TD3 hyperparameters (traced)
    actor_lr: float = traced(1e-3)  # Adam's η, per run through optax.inject_hyperparams
    critic_lr: float = traced(1e-3)
    gamma: float = traced(0.98)
    tau: float = traced(0.005)
    exploration_noise: float = traced(0.1)
    ou_theta: float = traced(0.15)
    target_noise: float = traced(0.2)
    target_noise_clip: float = traced(0.5)
    obs_clip: float = traced(10.0)
    reward_clip: float = traced(10.0)
    # --- STD3 smoothing (traced); a variant sets regularizer and schedule
    regularizer: str = traced("none")  # R_smooth: none (TD3), supervised, contrastive
    schedule: str = traced("fixed")  # λ_s(f): fixed, linear, adaptive
    fix_weight: float = traced(0.2)  # λ of the fix schedule
    f_p1: float = traced(0.6)  # end of phase 1 of the lin schedule
    lin_max_weight: float = traced(0.4)  # λ_M of the lin schedule
    adapt_init_weight: float = traced(1e-4)  # λ_0
    adapt_min_weight: float = traced(1e-6)  # λ_m
    adapt_max_weight: float = traced(1.0)  # λ_M
    rho_min: float = traced(0.08)  # ρ_m
    rho_max: float = traced(0.1)  # ρ_M
    s_up: float = traced(2.0)  # s⁺
    s_down: float = traced(0.5)  # s⁻
    roughness_ema: float = traced(1.0)  # α of the EMA of ρ̃; 1 = the paper (no averaging)
    spatial_weight: float = traced(0.0)  # CAPS spatial term λ_sp (needs use_spatial)
    spatial_sigma: float = traced(0.05)  # σ_sp, in normalised-observation units
    reward_penalty_weight: float = traced(0.0)  # w_S (needs use_reward_penalty)

    def __post_init__(self) -> None:
        validate(self)

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with `changes` applied (and validated)."""
        unknown = sorted(set(changes) - set(field_names()))
        if unknown:
            raise ConfigError(
                f"unknown config field {unknown[0]!r}; valid fields are: {', '.join(field_names())}"
            )
        return dataclasses.replace(self, **changes)

    @property
    def num_chunks(self) -> int:
        """Number of (train chunk, evaluation) rounds after the warm-up."""
        return (self.total_steps - self.warmup_steps) // self.eval_every

    def static_fields(self) -> dict[str, Any]:
        """The static fields: runs that share them share one compiled program."""
        return {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if not _is_traced(f)
        }


def _is_traced(f: dataclasses.Field) -> bool:
    return bool(f.metadata.get("traced"))


def traced_field_names() -> tuple[str, ...]:
    """Names of the traced fields, in declaration order (= the fields of `HyperParams`)."""
    return tuple(f.name for f in dataclasses.fields(TrainConfig) if _is_traced(f))


def field_names() -> tuple[str, ...]:
    """Names of all `TrainConfig` fields (for `--set key=value`)."""
    return tuple(f.name for f in dataclasses.fields(TrainConfig))


INT_FIELDS = (
    "total_steps",
    "warmup_steps",
    "eval_every",
    "eval_episodes",
    "episode_length",
    "batch_size",
    "buffer_size",
    "policy_delay",
    "num_envs",
    "updates_per_step",
)
BOOL_FIELDS = ("normalize_obs", "normalize_reward", "use_smoothing", "use_spatial")
BOOL_FIELDS += ("use_reward_penalty",)
TUPLE_FIELDS = ("actor_hidden", "critic_hidden")
CHOICES = {
    "algorithm": ALGORITHMS,
    "noise_type": NOISE_TYPES,
    "warmup_actions": WARMUP_ACTIONS,
    "roughness_norm": ROUGHNESS_NORMS,
    "regularizer": REGULARIZERS,
    "schedule": SCHEDULES,
}
# Largest network width accepted; wider layers are almost surely a typo.
MAX_WIDTH = 65_536
MAX_NUM_ENVS = 65_536


def _int_field(name: str, value: Any, lo: int, hi: int = MAX_STEPS) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{name} must be in [{lo}, {hi}], got {value}")


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return float(value)


def _in_range(name: str, value: Any, lo: float, hi: float, why: str = "") -> None:
    value = _finite(name, value)
    if not lo <= value <= hi:
        raise ConfigError(f"{name} must be in [{lo}, {hi}]{why}, got {value!r}")


def _non_negative(name: str, value: Any) -> None:
    if _finite(name, value) < 0:
        raise ConfigError(f"{name} must be >= 0, got {value!r}")


def _positive(name: str, value: Any) -> None:
    if not _finite(name, value) > 0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")


def validate(config: TrainConfig) -> None:
    """Raise ConfigError naming the first field that is out of range and what is allowed."""
    from std3_jax_envs import check_backend, registered_names
    from std3_jax_envs.registry import check_import_path, is_import_path

    if not isinstance(config.env, str):
        raise ConfigError(
            f"env must be a name or an import path 'package.module:factory', got "
            f"{type(config.env).__name__} (register an env object first: "
            "std3_jax_envs.register(name, env))"
        )
    if not is_import_path(config.env) and config.env not in registered_names():
        raise ConfigError(
            f"unknown env {config.env!r}; valid names are: {', '.join(registered_names())}, "
            "or your own env as 'package.module:factory'"
        )
    try:
        # Only the form here: a config (a run directory's, for `load_policy`) need not import
        # its env; `make_setup` imports and checks it before anything compiles.
        if is_import_path(config.env):
            check_import_path(config.env)
        check_backend(config.env, config.backend)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    for name in ("total_steps", "eval_every", "eval_episodes", "batch_size", "buffer_size"):
        _int_field(name, getattr(config, name), 1)
    _int_field("policy_delay", config.policy_delay, 1, 1000)
    _int_field("num_envs", config.num_envs, 1, MAX_NUM_ENVS)
    _int_field("updates_per_step", config.updates_per_step, 1, 1000)
    _int_field("eval_episodes", config.eval_episodes, 1, 10_000)
    if config.episode_length is not None:
        _int_field("episode_length", config.episode_length, 1, 10_000_000)
    _int_field("warmup_steps", config.warmup_steps, 1)
    if not config.warmup_steps < config.total_steps:
        raise ConfigError(
            f"warmup_steps must be in [1, total_steps) = [1, {config.total_steps}), "
            f"got {config.warmup_steps}"
        )
    train_steps = config.total_steps - config.warmup_steps
    if train_steps % config.eval_every:
        raise ConfigError(
            f"total_steps - warmup_steps = {train_steps} must be a multiple of "
            f"eval_every = {config.eval_every} (training runs in chunks of eval_every steps)"
        )
    if config.eval_every % (config.policy_delay * config.num_envs):
        per_step = f"policy_delay = {config.policy_delay}"
        if config.num_envs > 1:
            per_step = f"policy_delay × num_envs = {config.policy_delay * config.num_envs}"
        raise ConfigError(
            f"eval_every = {config.eval_every} must be a multiple of {per_step} (the env "
            "steps of one training step)"
        )
    if config.warmup_steps % config.num_envs:
        raise ConfigError(
            f"warmup_steps = {config.warmup_steps} must be a multiple of num_envs = "
            f"{config.num_envs} (the warm-up steps all envs of a run together)"
        )
    if config.buffer_size < config.num_envs:
        raise ConfigError(
            f"buffer_size = {config.buffer_size} must be >= num_envs = {config.num_envs} (one "
            "training step stores a transition per env)"
        )
    if config.buffer_size < config.batch_size:
        raise ConfigError(
            f"buffer_size = {config.buffer_size} must be >= batch_size = {config.batch_size}"
        )
    for name in TUPLE_FIELDS:
        sizes = getattr(config, name)
        if (
            not isinstance(sizes, tuple)
            or not sizes
            or not all(
                isinstance(w, int) and not isinstance(w, bool) and 0 < w <= MAX_WIDTH for w in sizes
            )
        ):
            raise ConfigError(
                f"{name} must be a non-empty tuple of integers in [1, {MAX_WIDTH}], got {sizes!r}"
            )
    for name in BOOL_FIELDS:
        if not isinstance(getattr(config, name), bool):
            raise ConfigError(f"{name} must be true or false, got {getattr(config, name)!r}")
    for name, choices in CHOICES.items():
        if getattr(config, name) not in choices:
            raise ConfigError(
                f"{name} must be one of {', '.join(choices)}, got {getattr(config, name)!r}"
            )
    _in_range("gamma", config.gamma, 0.0, 1.0, " (a discount factor)")
    _in_range("tau", config.tau, 0.0, 1.0, " (Polyak coefficient)")
    for name in ("actor_lr", "critic_lr", "obs_clip", "reward_clip"):
        _positive(name, getattr(config, name))
    for name in (
        "exploration_noise",
        "target_noise",
        "target_noise_clip",
        "spatial_weight",
        "spatial_sigma",
        "reward_penalty_weight",
    ):
        _non_negative(name, getattr(config, name))
    _in_range("ou_theta", config.ou_theta, 0.0, 1.0, " (the OU mean-reversion rate θ)")
    try:
        schedules.validate_fixed(config.fix_weight, name="fix_weight")
        schedules.validate_linear(
            config.f_p1, config.lin_max_weight, names=("f_p1", "lin_max_weight")
        )
        schedules.validate_adaptive(
            config.adapt_min_weight,
            config.adapt_max_weight,
            config.rho_min,
            config.rho_max,
            config.s_up,
            config.s_down,
            lam_init=config.adapt_init_weight,
            ema=config.roughness_ema,
            names=ADAPTIVE_NAMES,
        )
    except ValueError as err:
        raise ConfigError(str(err)) from None
    _positive("init_entropy_coef", config.init_entropy_coef)
    if config.target_entropy is not None:
        _finite("target_entropy", config.target_entropy)
    _check_switches(config)
    _check_algorithm(config)


ADAPTIVE_NAMES = {
    "lam_min": "adapt_min_weight",
    "lam_max": "adapt_max_weight",
    "rho_min": "rho_min",
    "rho_max": "rho_max",
    "s_up": "s_up",
    "s_down": "s_down",
    "lam_init": "adapt_init_weight",
    "ema": "roughness_ema",
}


def _check_switches(config: TrainConfig) -> None:
    """A traced weight whose term is not compiled would silently do nothing: refuse it."""
    if config.regularizer != "none" and not config.use_smoothing:
        raise ConfigError(
            f"regularizer={config.regularizer!r} needs use_smoothing=true "
            "(with use_smoothing=false only td3 is compiled)"
        )
    if config.spatial_weight != 0 and not config.use_spatial:
        raise ConfigError(
            f"spatial_weight={config.spatial_weight} needs use_spatial=true "
            "(the CAPS spatial term is compiled only then)"
        )
    if config.reward_penalty_weight != 0 and not config.use_reward_penalty:
        raise ConfigError(
            f"reward_penalty_weight={config.reward_penalty_weight} needs "
            "use_reward_penalty=true (the reward penalty of td3_reward_penalty is compiled "
            "only then; the CLI turns it on when that variant is trained)"
        )


def _check_algorithm(config: TrainConfig) -> None:
    """Settings of one algorithm given to the other would silently do nothing: refuse them."""
    if config.algorithm == "td3":
        if config.init_entropy_coef != 1.0 or config.target_entropy is not None:
            raise ConfigError(
                "init_entropy_coef and target_entropy are SAC's entropy temperature; td3 has "
                "none (train the sac or ssac_* variants to use them)"
            )
        return
    if config.noise_type != "gaussian":
        raise ConfigError(
            f"noise_type={config.noise_type!r} is TD3's exploration noise; SAC explores by "
            "sampling its own policy (set noise_type=gaussian)"
        )
    if config.warmup_actions != "uniform":
        raise ConfigError(
            f"warmup_actions={config.warmup_actions!r} plays TD3's exploration noise; SAC's "
            "warm-up is uniform random actions (set warmup_actions=uniform)"
        )
    if config.use_reward_penalty:
        raise ConfigError("use_reward_penalty is td3_reward_penalty's, a TD3 baseline")


def _expected_type(name: str) -> str:
    if name in INT_FIELDS:
        return "an integer" + (" or none" if name == "episode_length" else "")
    if name in BOOL_FIELDS:
        return "true or false"
    if name in TUPLE_FIELDS:
        return "comma-separated positive integers such as 400,300"
    if name in CHOICES:
        return "one of " + ", ".join(CHOICES[name])
    if name == "backend":
        return "a backend name or none"
    if name == "target_entropy":
        return "a number or none"
    if name == "env":
        return "an env name"
    return "a number"


def parse_int(raw: str) -> int:
    """An integer from "30000" or "3e4"; a fraction, inf or nan raises ValueError."""
    text = raw.strip()
    try:
        return int(text)
    except ValueError:
        pass
    value = float(text)  # "3e4" is 30000; "2.5" is refused below
    if not math.isfinite(value) or value != int(value):
        raise ValueError(raw)
    return int(value)


def _parse_value(name: str, raw: str) -> Any:
    text = raw.strip()
    if name in INT_FIELDS:
        if name == "episode_length" and text.lower() == "none":
            return None
        return parse_int(text)
    if name in BOOL_FIELDS:
        if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise ValueError(raw)
        return text.lower() in ("true", "1", "yes")
    if name in TUPLE_FIELDS:
        parts = text.replace("x", ",").split(",")  # 400,300 or 400x300
        if not all(p.strip() for p in parts):  # "32,,x", "32,", ""
            raise ValueError(raw)
        return tuple(parse_int(p) for p in parts)
    if name == "backend":
        return None if text.lower() in ("none", "") else text
    if name == "target_entropy" and text.lower() == "none":
        return None
    if name in CHOICES or name == "env":
        return text
    value = float(text)
    return value


def parse_assignment(assignment: str) -> tuple[str, Any]:
    """`key=value` → (field name, value of the field's type); errors name the field."""
    if "=" not in assignment:
        raise ConfigError(f"--set expects key=value, got {assignment!r}")
    key, raw = assignment.split("=", 1)
    key = key.strip().replace("-", "_")
    if key in RENAMED:
        raise ConfigError(f"config field {key!r} is now called {RENAMED[key]!r}")
    if key not in field_names():
        raise ConfigError(
            f"unknown config field {key!r}; valid fields are: {', '.join(field_names())}"
        )
    try:
        return key, _parse_value(key, raw)
    except (ValueError, OverflowError):
        raise ConfigError(f"{key} expects {_expected_type(key)}, got {raw!r}") from None


# Fields a `--set` may not change, and what to use instead.
NOT_SETTABLE = {
    "env": "choose the env with --env, not --set env=…",
    "algorithm": "algorithm is set by the variant (td3, std3_*: TD3; sac, ssac_*: SAC); "
    "choose variants with --variant",
    "regularizer": "regularizer is set by the variant; choose variants with --variant",
    "schedule": "schedule is set by the variant; choose variants with --variant",
}


def parse_overrides(assignments: Sequence[str]) -> dict[str, Any]:
    """`--set key=value` strings → {field: typed value}; later ones win. The env and the
    variant's fields are refused (they have their own flags)."""
    changes: dict[str, Any] = {}
    for assignment in assignments:
        key, value = parse_assignment(assignment)
        if key in NOT_SETTABLE:
            raise ConfigError(NOT_SETTABLE[key])
        changes[key] = value
    return changes


def parse_override(config: TrainConfig, assignment: str) -> TrainConfig:
    """Apply one `key=value` string, converting `value` to the field's type."""
    key, value = parse_assignment(assignment)
    return config.replace(**{key: value})


# Fields renamed since schema version 0 of config.json.
RENAMED = {"smoothing_weight": "fix_weight"}


def to_dict(config: TrainConfig) -> dict[str, Any]:
    """JSON-friendly dict of every resolved field."""
    return {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(config).items()
    }


def from_dict(values: dict[str, Any]) -> TrainConfig:
    """The `TrainConfig` of a `to_dict` dict (lists become tuples); errors name the field."""
    if not isinstance(values, dict):
        raise ConfigError(f"a config must be a JSON object, got {type(values).__name__}")
    unknown = sorted(set(values) - set(field_names()))
    if unknown:
        raise ConfigError(f"unknown config field {unknown[0]!r}")
    converted = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    try:
        return TrainConfig(**converted)
    except TypeError as err:  # e.g. a tuple compared with an int
        raise ConfigError(f"invalid config: {err}") from None
