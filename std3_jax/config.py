"""`TrainConfig`: one frozen, typed configuration of a training run, checked before compiling.

Structural fields (sizes, step counts, switches) are static: they shape the compiled
program. Float hyperparameters become traced leaves of `HyperParams` (see `variants.py`),
so a sweep over them — or over the STD3 variants — is a vmap, not a recompile.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from std3_jax import schedules

NOISE_TYPES = ("gaussian", "ou")
ROUGHNESS_NORMS = ("normalized", "unscaled")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (SPEC §2); defaults are the paper's TD3.

    Step counts are environment steps. `total_steps` includes the `warmup_steps` of
    uniformly random actions; training then runs in chunks of `eval_every` steps, each
    followed by an evaluation of `eval_episodes` deterministic episodes.
    """

    env: str = "pendulum"
    backend: str | None = None  # physics backend of a Brax env; None: the env's default
    # --- budget (static)
    total_steps: int = 100_000
    warmup_steps: int = 10_000
    eval_every: int = 5_000
    eval_episodes: int = 5
    episode_length: int | None = None  # None: the env's own time limit k_M
    # --- TD3 structure (static)
    batch_size: int = 100
    buffer_size: int = 200_000
    actor_hidden: tuple[int, ...] = (400, 300)
    critic_hidden: tuple[int, ...] = (400, 300)
    policy_delay: int = 2
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    noise_type: str = "gaussian"
    normalize_obs: bool = True
    normalize_reward: bool = True
    roughness_norm: str = "normalized"
    # --- TD3 hyperparameters (traced)
    gamma: float = 0.98
    tau: float = 0.005
    exploration_noise: float = 0.1
    ou_theta: float = 0.15
    target_noise: float = 0.2
    target_noise_clip: float = 0.5
    obs_clip: float = 10.0
    reward_clip: float = 10.0
    # --- STD3 smoothing (traced); which of them a variant uses is set by the variant
    smoothing_weight: float = 0.2  # λ of the fix schedule
    f_p1: float = 0.6  # end of phase 1 of the lin schedule
    lin_max_weight: float = 0.4  # λ_M of the lin schedule
    adapt_init_weight: float = 1e-4  # λ_0
    adapt_min_weight: float = 1e-6  # λ_m
    adapt_max_weight: float = 1.0  # λ_M
    rho_min: float = 0.08  # ρ_m
    rho_max: float = 0.1  # ρ_M
    s_up: float = 2.0  # s⁺
    s_down: float = 0.5  # s⁻
    roughness_ema: float = 1.0  # α of the EMA of ρ̃; 1 = the paper (no averaging)
    spatial_weight: float = 0.0  # CAPS spatial term λ_sp (off by default)
    spatial_sigma: float = 0.05  # σ_sp, in normalised-observation units
    reward_penalty_weight: float = 0.0  # w_S of the reward-penalty baseline (off)

    def __post_init__(self) -> None:
        validate(self)

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with `changes` applied (and validated)."""
        return dataclasses.replace(self, **changes)

    @property
    def num_chunks(self) -> int:
        """Number of (train chunk, evaluation) rounds after the warm-up."""
        return (self.total_steps - self.warmup_steps) // self.eval_every


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def _in_range(name: str, value: float, lo: float, hi: float, why: str = "") -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name} must be in [{lo}, {hi}]{why}, got {value!r}")


def validate(config: TrainConfig) -> None:
    """Raise ValueError naming the first field that is out of range and what is allowed."""
    from envs import check_backend, registered_names

    if config.env not in registered_names():
        raise ValueError(
            f"unknown env {config.env!r}; valid names are: {', '.join(registered_names())}"
        )
    check_backend(config.env, config.backend)
    for name in ("total_steps", "eval_every", "eval_episodes", "batch_size", "buffer_size"):
        _positive_int(name, getattr(config, name))
    _positive_int("policy_delay", config.policy_delay)
    if config.episode_length is not None:
        _positive_int("episode_length", config.episode_length)
    if isinstance(config.warmup_steps, bool) or not isinstance(config.warmup_steps, int):
        raise ValueError(f"warmup_steps must be an integer, got {config.warmup_steps!r}")
    if not 1 <= config.warmup_steps < config.total_steps:
        raise ValueError(
            f"warmup_steps must be in [1, total_steps) = [1, {config.total_steps}), "
            f"got {config.warmup_steps}"
        )
    train_steps = config.total_steps - config.warmup_steps
    if train_steps % config.eval_every:
        raise ValueError(
            f"total_steps - warmup_steps = {train_steps} must be a multiple of "
            f"eval_every = {config.eval_every} (training runs in chunks of eval_every steps)"
        )
    if config.eval_every % config.policy_delay:
        raise ValueError(
            f"eval_every = {config.eval_every} must be a multiple of "
            f"policy_delay = {config.policy_delay}"
        )
    for name in ("actor_hidden", "critic_hidden"):
        sizes = getattr(config, name)
        if not sizes or not all(isinstance(w, int) and w > 0 for w in sizes):
            raise ValueError(f"{name} must be a non-empty tuple of positive ints, got {sizes!r}")
    if config.noise_type not in NOISE_TYPES:
        raise ValueError(f"noise_type must be one of {NOISE_TYPES}, got {config.noise_type!r}")
    if config.roughness_norm not in ROUGHNESS_NORMS:
        raise ValueError(
            f"roughness_norm must be one of {ROUGHNESS_NORMS}, got {config.roughness_norm!r}"
        )
    _in_range("gamma", config.gamma, 0.0, 1.0, " (a discount factor)")
    _in_range("tau", config.tau, 0.0, 1.0, " (Polyak coefficient)")
    for name in ("actor_lr", "critic_lr"):
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be > 0, got {value!r}")
    for name in (
        "exploration_noise",
        "target_noise",
        "target_noise_clip",
        "spatial_weight",
        "spatial_sigma",
        "reward_penalty_weight",
    ):
        value = getattr(config, name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be >= 0, got {value!r}")
    _in_range("ou_theta", config.ou_theta, 0.0, 1.0, " (OU damping per step)")
    for name in ("obs_clip", "reward_clip"):
        if not getattr(config, name) > 0:
            raise ValueError(f"{name} must be > 0, got {getattr(config, name)!r}")
    schedules.validate_fixed(config.smoothing_weight)
    schedules.validate_linear(config.f_p1, config.lin_max_weight)
    schedules.validate_adaptive(
        config.adapt_min_weight,
        config.adapt_max_weight,
        config.rho_min,
        config.rho_max,
        config.s_up,
        config.s_down,
        lam_init=config.adapt_init_weight,
        ema=config.roughness_ema,
    )


def field_names() -> tuple[str, ...]:
    """Names of all `TrainConfig` fields (for `--set key=value`)."""
    return tuple(f.name for f in dataclasses.fields(TrainConfig))


def parse_override(config: TrainConfig, assignment: str) -> TrainConfig:
    """Apply one `key=value` string, converting `value` to the field's type."""
    key, value = parse_assignment(config, assignment)
    return config.replace(**{key: value})


def parse_assignment(config: TrainConfig, assignment: str) -> tuple[str, Any]:
    """`key=value` → (field name, value converted to the field's type)."""
    if "=" not in assignment:
        raise ValueError(f"--set expects key=value, got {assignment!r}")
    key, raw = assignment.split("=", 1)
    key = key.strip().replace("-", "_")
    if key not in field_names():
        raise ValueError(
            f"unknown config field {key!r}; valid fields are: {', '.join(field_names())}"
        )
    current = getattr(config, key)
    value: Any
    if isinstance(current, bool):
        if raw.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"{key} expects true/false, got {raw!r}")
        value = raw.lower() in ("true", "1")
    elif isinstance(current, tuple):
        value = tuple(int(v) for v in raw.replace("x", ",").split(",") if v)
    elif key == "episode_length":
        value = None if raw.lower() == "none" else int(raw)
    elif key == "backend":
        value = None if raw.lower() == "none" else raw
    elif isinstance(current, int):
        value = int(float(raw)) if "e" in raw.lower() else int(raw)
    elif isinstance(current, float):
        value = float(raw)
    else:
        value = raw
    return key, value


def to_dict(config: TrainConfig) -> dict[str, Any]:
    """JSON-friendly dict of every resolved field."""
    return {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(config).items()
    }
