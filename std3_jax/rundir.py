"""A run directory: the one place that writes and reads a run's files.

    DIR/config.json          RunSpec: schema version, config, variants × seeds, env facts
    DIR/metrics.csv          one row per (evaluation, variant, seed)
    DIR/summary.json         the paper's summary protocol (sec. 5)
    DIR/policy/              final actor parameters and observation statistics (orbax)
    DIR/checkpoints/N/       TrainState after N chunks + its RunSpec fingerprint (orbax)
    DIR/corrupt_checkpoints/ unreadable checkpoints, moved out of the way on resume
    DIR/*.png                plots
    DIR/tensorboard/         with --tensorboard: TensorBoard scalars per variant and seed
    DIR/run.log              each session: versions, devices, layout, compile and train times
    DIR/.lock                the writer's lock while a run trains (`runlock`)

Arrays are saved as host numpy arrays with the padding runs removed, so they carry no device
placement: any process, with any device count, reads them back and places them itself.
Every small file is written atomically (a temporary file, then a rename); run.log is
appended to.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime
import functools
import hashlib
import io
import json
import logging
import os
import re
import shutil
import sys
import time
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from std3_jax.config import RENAMED, TrainConfig, from_dict, to_dict
from std3_jax.errors import ConfigError, RunDirError, first_line
from std3_jax.metrics_file import MetricsCheck, check_metrics, read_metrics
from std3_jax.runlock import LOCK_FILE, check_free
from std3_jax.sweep import Sweep, as_sweep, keys, label, variant_points
from std3_jax.variants import Variant, parse_variants

# orbax logs every save at INFO/WARNING through absl, and an ERROR for each unreadable file
# it meets, where a failure also raises: the progress bar and our one-line warnings say enough.
logging.getLogger("absl").setLevel(logging.CRITICAL)
log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
# The TrainState's pytree layout, in the checkpoint fingerprint: 2 = the learning rates in
# the optimiser states (optax.inject_hyperparams); 3 = the evaluation stream's key
# (`TrainState.eval_key`). Bump it when the meaning of the state's leaves changes; a change
# of the leaves themselves is caught on restore, which compares the checkpoint's tree with
# today's leaf by leaf (`_check_same_leaves`).
STATE_LAYOUT = 3
# Where evaluation keys come from, recorded in config.json as "eval_stream": 1 = split from
# the training key at each evaluation (std3-jax 0.1), so `eval_every` changed training;
# 2 = fold_in(run key, env step), a stream of its own (0.2 on). A config.json without the
# key was written by 0.1.
EVAL_STREAM = 2
EVAL_STREAM_VERSIONS = {1: "0.1", 2: "0.2"}
# Fields added after STATE_LAYOUT 2, left out of the fingerprint at these defaults so that
# the checkpoints of earlier runs (which trained with them) still resume.
FINGERPRINT_DEFAULTS = {"num_envs": 1, "updates_per_step": 1, "warmup_actions": "uniform"}
FINGERPRINT_DEFAULTS.update(algorithm="td3", init_entropy_coef=1.0, target_entropy=None)
CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
SUMMARY_FILE = "summary.json"
LOG_FILE = "run.log"
POLICY_DIR = "policy"
CHECKPOINT_DIR = "checkpoints"
CORRUPT_DIR = "corrupt_checkpoints"
PLOT_FILES = ("learning_curves.png", "roughness.png", "smoothing_weight.png", "actions.png")
RUN_FILES = (CONFIG_FILE, METRICS_FILE, SUMMARY_FILE, POLICY_DIR, CHECKPOINT_DIR, CORRUPT_DIR)
RUN_FILES += PLOT_FILES + (LOG_FILE, "tensorboard", LOCK_FILE)

METRIC_COLUMNS = (
    "step",
    "variant",
    "seed",
    "eval_return",
    "eval_reward_per_step",
    "eval_roughness",
    "eval_smoothness",
    "smoothing_weight",  # λ_s in force during the chunk just evaluated
    "eval_fft_smoothness",
    "critic_loss",
    "actor_loss",
)


MAX_KEPT_CHECKPOINTS = 1000


@dataclasses.dataclass(frozen=True)
class Retention:
    """Which chunk checkpoints a run directory keeps. Each holds the whole training state,
    replay buffers included (the default pendulum run: 33 MB each).

    keep: the newest `keep` checkpoints stay while the run trains (2: one to fall back on
      when the newest is damaged; 1 halves the directory).
    drop_when_done: delete them all once policy/ and summary.json are written; the run then
      opens as before but an extension (`--resume --total-steps`) trains from the start.
    """

    keep: int = 2
    drop_when_done: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.keep, bool) or not isinstance(self.keep, int):
            raise ConfigError(f"keep_checkpoints must be an integer, got {self.keep!r}")
        if not 1 <= self.keep <= MAX_KEPT_CHECKPOINTS:
            raise ConfigError(
                f"keep_checkpoints must be in [1, {MAX_KEPT_CHECKPOINTS}], got {self.keep}"
            )
        if not isinstance(self.drop_when_done, bool):
            raise ConfigError(
                f"drop_checkpoints_when_done must be true or false, got {self.drop_when_done!r}"
            )


DEFAULT_RETENTION = Retention()


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What a run directory trains: a base config, its variants × sweep points × seeds, the
    env's facts.

    Run i of the run axis is `runs[i]` = (label, seed), the label being the variant's name
    at its sweep point (`sweep.label`); its config is `run_configs()[i]`, the base config at
    that point with the variant applied. All runs share the base config's static fields.
    """

    config: TrainConfig
    variants: tuple[Variant, ...]
    seeds: tuple[int, ...]
    env: dict[str, Any]  # backend, observation_size, action_low/high, episode_length
    sweep: Sweep = ()
    # The run-axis layout (`runtime.run_layout`): ≥ 2 runs on every device, so that each run
    # equals itself in any larger set bit for bit. Not in the fingerprint: a checkpoint
    # restores under either layout.
    exact: bool = False
    # `EVAL_STREAM` for a new run; what an older config.json records (1 when it has no key).
    eval_stream: int = EVAL_STREAM
    # Not in the fingerprint: it changes what stays on disk, not what is trained.
    retention: Retention = DEFAULT_RETENTION

    @functools.cached_property  # derived once: runs, labels and the metric keys read it
    def groups(self) -> list[tuple[str, Variant, dict[str, float]]]:
        """(label, variant, point) of every variant × sweep point, in run-axis order."""
        return [
            (label(v.name, p), v, p) for v in self.variants for p in variant_points(self.sweep, v)
        ]

    @property
    def runs(self) -> list[tuple[str, int]]:
        return [(name, s) for name, _, _ in self.groups for s in self.seeds]

    @property
    def variant_names(self) -> list[str]:
        return [v.name for v in self.variants]

    @property
    def labels(self) -> list[str]:
        """The run groups' names: the variants', with their sweep point when swept."""
        return [name for name, _, _ in self.groups]

    def run_records(self) -> list[dict[str, Any]]:
        """Per run: its variant, seed and the swept values it reads."""
        return [{"variant": v.name, "seed": s, **p} for _, v, p in self.groups for s in self.seeds]

    def metric_keys(self) -> list[dict[str, Any]]:
        """Per run: the key columns of its metrics.csv rows, every swept key included (NaN
        where the run's variant ignores it)."""
        swept = keys(self.sweep)
        return [
            {
                "variant": r["variant"],
                "seed": r["seed"],
                **{k: r.get(k, float("nan")) for k in swept},
            }
            for r in self.run_records()
        ]

    def metrics_header(self) -> list[str]:
        """metrics.csv's columns: the step, each run's key columns, the metrics (and SAC's
        temperature α, `entropy_coef`, for a SAC run)."""
        sac = ["entropy_coef"] if self.config.algorithm == "sac" else []
        return ["step", *self.metric_keys()[0], *METRIC_COLUMNS[3:], *sac]

    def run_configs(self) -> list[TrainConfig]:
        """The config of each run on the run axis, in order."""
        return [v.apply(self.config.replace(**p)) for _, v, p in self.groups for _ in self.seeds]

    def fingerprint(self) -> str:
        """A hash of everything a checkpoint's state depends on except `total_steps`, which
        `--resume DIR --total-steps N` may raise."""
        values = to_dict(self.config)
        values.pop("total_steps")
        for name, default in FINGERPRINT_DEFAULTS.items():
            if values.get(name) == default:  # as before the field existed
                values.pop(name)
        payload = {"config": values, "runs": self.runs, "env": self.env}
        payload["state_layout"] = STATE_LAYOUT  # a state of another layout cannot be restored
        if self.sweep:
            payload["sweep"] = self.sweep
        text = json.dumps(payload, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_json(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION,
            "config": to_dict(self.config),
            "variants": self.variant_names,
            "seeds": list(self.seeds),
            "sweep": [[k, list(values)] for k, values in self.sweep],
            "runs": self.run_records(),
            "env": self.env,
            "exact": self.exact,
            "eval_stream": self.eval_stream,
            "retention": dataclasses.asdict(self.retention),
            "fingerprint": self.fingerprint(),
        }


def spec_from_json(meta: Any, source: str = CONFIG_FILE) -> RunSpec:
    """The RunSpec of a parsed config.json (schema 0 or 1); errors name `source`."""
    if not isinstance(meta, dict):
        raise RunDirError(f"{source}: expected a JSON object, got {type(meta).__name__}")
    version = meta.get("schema_version", 0)
    if version not in (0, SCHEMA_VERSION):
        raise RunDirError(
            f"{source}: schema_version {version!r} is not one this version of std3_jax reads "
            f"(0 or {SCHEMA_VERSION})"
        )
    missing = [k for k in ("config", "variants", "seeds", "env") if k not in meta]
    if missing:
        raise RunDirError(f"{source}: missing key {missing[0]!r}; is this a std3_jax run?")
    values = meta["config"]
    if not isinstance(values, dict):
        raise RunDirError(f"{source}: 'config' must be an object")
    if isinstance(meta["env"], dict):
        _find_recorded_env(values.get("env"), meta["env"])
    try:
        variants = parse_variants(list(meta["variants"]))
        if version == 0:
            values = _migrate_v0(values, variants)
        config = from_dict(values)
        for variant in variants:
            variant.check_algorithm(config)
    except (ConfigError, TypeError, ValueError) as err:
        raise RunDirError(f"{source}: {err}") from None
    seeds = meta["seeds"]
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**32 for s in seeds)
        or len(set(seeds)) != len(seeds)
    ):
        raise RunDirError(
            f"{source}: 'seeds' must be distinct integers in [0, 2**32), got {seeds!r}"
        )
    seeds = tuple(seeds)
    raw_sweep = meta.get("sweep", [])
    try:
        if not isinstance(raw_sweep, list) or not all(
            isinstance(item, list) and len(item) == 2 and isinstance(item[1], list)
            for item in raw_sweep
        ):
            raise ValueError(f"expected a list of [key, [values]] pairs, got {raw_sweep!r}")
        sweep = as_sweep([(k, tuple(vs)) for k, vs in raw_sweep])
    except (ConfigError, TypeError, ValueError) as err:
        raise RunDirError(f"{source}: 'sweep': {err}") from None
    if not isinstance(meta["env"], dict):
        raise RunDirError(f"{source}: 'env' must be an object")
    exact = meta.get("exact", True)  # runs written before the key existed were padded
    if not isinstance(exact, bool):
        raise RunDirError(f"{source}: 'exact' must be true or false, got {exact!r}")
    eval_stream = meta.get("eval_stream", 1)  # runs written before the key: 0.1's stream
    if eval_stream not in EVAL_STREAM_VERSIONS or isinstance(eval_stream, bool):
        raise RunDirError(
            f"{source}: 'eval_stream' must be one of {sorted(EVAL_STREAM_VERSIONS)}, "
            f"got {eval_stream!r}"
        )
    retention = meta.get("retention", {})
    if not isinstance(retention, dict) or set(retention) - {"keep", "drop_when_done"}:
        raise RunDirError(
            f"{source}: 'retention' must be an object of keep and drop_when_done, got {retention!r}"
        )
    try:
        retention = Retention(**retention)
    except ConfigError as err:
        raise RunDirError(f"{source}: {err}") from None
    return RunSpec(
        config=config,
        variants=variants,
        seeds=seeds,
        env=dict(meta["env"]),
        sweep=sweep,
        exact=exact,
        eval_stream=eval_stream,
        retention=retention,
    )


def _find_recorded_env(name: Any, env: dict[str, Any]) -> None:
    """Register a user env that a run recorded but this process has not: by the factory's
    import path in config.json, or, where it had none (an object, a lambda, a factory in
    `__main__`), as an env that says how to register it again when it is made. So the run
    opens in any process (`load_policy` needs no env), and resume and evaluate either find
    the env or fail in one line."""
    from std3_jax_envs import register, registered_names
    from std3_jax_envs.registry import EnvSpec, is_import_path

    if not isinstance(name, str) or is_import_path(name) or name in registered_names():
        return
    length = env.get("episode_length")
    length = length if isinstance(length, int) and not isinstance(length, bool) else None
    factory = env.get("factory")
    if isinstance(factory, str):
        try:
            register(name, factory, episode_length=length)
            return
        except ValueError:
            pass  # not importable here: the placeholder below says so when it is made

    def unavailable(**_: Any) -> Any:
        where = f" (its factory {factory} does not import here)" if factory else ""
        raise ValueError(
            f"env {name!r} was registered in the process that trained this run{where}; "
            f"register it again first: std3_jax_envs.register({name!r}, env_or_factory), or "
            "train with an import path as the env, --env package.module:factory"
        )

    register(name, EnvSpec(unavailable, length or 1, user=True))


def check_eval_stream(spec: RunSpec, path: str) -> None:
    """Refuse to train on a run whose evaluations drew from another key stream: its
    checkpoints hold another state layout, and going on would mix two streams in one run."""
    if spec.eval_stream != EVAL_STREAM:
        version = EVAL_STREAM_VERSIONS[spec.eval_stream]
        raise RunDirError(
            f"{path} was trained by std3-jax {version}, whose evaluations drew their keys from "
            f"the training stream (eval_stream {spec.eval_stream}); this version draws them "
            f"from a stream of their own (eval_stream {EVAL_STREAM}), so it cannot resume or "
            f"extend the run. Its files still open here (load_policy, evaluate, the table); "
            f"to train it further, use std3-jax {version} (CHANGELOG.md), or train it afresh "
            "in a new directory"
        )


def _migrate_v0(values: dict[str, Any], variants: Sequence[Variant]) -> dict[str, Any]:
    """Schema 0 (before the static switches): renamed fields, switches from the weights."""
    values = {RENAMED.get(k, k): v for k, v in values.items()}
    values.setdefault("use_smoothing", any(v.regularizer != "none" for v in variants))
    values.setdefault("use_spatial", float(values.get("spatial_weight", 0.0)) > 0)
    values.setdefault("use_reward_penalty", float(values.get("reward_penalty_weight", 0.0)) > 0)
    return values


_TMP_SUFFIX = re.compile(r"\.tmp-\d+$")


def write_atomic(path: str, text: str | bytes) -> None:
    """Write `text` (or bytes) to `path` through a temporary file (`PATH.tmp-PID`) and a
    rename: never half written. A failed write removes its temporary file; one left by a
    killed process is recognised by `is_temporary` and removed by the next writer."""
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "wb") if isinstance(text, bytes) else open(tmp, "w", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def is_temporary(name: str) -> bool:
    """Whether `name` is a `write_atomic` temporary file of a run file (config.json,
    summary.json): never a file of its own, and stale once no writer holds the lock."""
    return bool(_TMP_SUFFIX.search(name)) and _TMP_SUFFIX.sub("", name) in RUN_FILES


def _check_can_write_in(folder: str) -> None:
    """Raise unless a file can be made in `folder`: a probe, removed at once (permission
    bits do not tell for root, nor for a read-only mount or an immutable folder)."""
    probe = os.path.join(folder, f".write-probe-{os.getpid()}")
    try:
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as err:
        raise RunDirError(
            f"cannot resume: {folder} is not writable ({err.strerror or err}); make it "
            "writable, or copy the run to a folder that is"
        ) from None


def _without_empty(tree: Any) -> Any:
    """`tree` with zero-size leaves as None: orbax refuses to save them (an MJX pipeline
    state's `act` is [runs, 0]). They hold no data and are rebuilt from the template."""
    return jax.tree.map(lambda x: None if x.size == 0 else x, tree)


def _with_empty(restored: Any, like: Any) -> Any:
    """`restored` with the zero-size leaves of `like` rebuilt. A None in `like` (the
    contact of a generalized, spring or positional pipeline state) stays None."""

    def fill(template: Any, value: Any) -> Any:
        if template is None:
            return None
        return np.zeros(template.shape, template.dtype) if template.size == 0 else value

    return jax.tree.map(fill, like, restored, is_leaf=lambda x: x is None)


def _host(tree: Any) -> Any:
    """Every leaf as a host numpy array (no device placement)."""
    return jax.tree.map(np.asarray, jax.device_get(tree))


class RunDir:
    """Reads and writes the files of one run directory (see the module docstring)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        if isinstance(path, os.PathLike):
            path = os.fspath(path)
        if not isinstance(path, str) or not path.strip():
            raise RunDirError(
                f"the run directory must be a non-empty path (a str or pathlib.Path), got {path!r}"
            )
        self.path = os.path.abspath(os.path.expanduser(path))

    def file(self, name: str) -> str:
        return os.path.join(self.path, name)

    def __repr__(self) -> str:
        return f"RunDir({self.path!r})"

    # ----- checks, before anything is written -----------------------------------------
    def contents(self) -> list[str]:
        """The directory's entries but its writer lock (`runlock`) and the temporary files
        a killed writer left (`is_temporary`), which are no run's files."""
        if not os.path.isdir(self.path):
            return []
        return sorted(e for e in os.listdir(self.path) if e != LOCK_FILE and not is_temporary(e))

    def remove_temporary(self) -> None:
        """Remove the temporary files a killed writer left; the caller holds the lock."""
        for name in os.listdir(self.path):
            if is_temporary(name):
                with contextlib.suppress(FileNotFoundError):
                    os.remove(self.file(name))

    def check_new(self, overwrite: bool) -> None:
        """Raise unless a new run may be written here (nothing is changed): nobody trains
        it, and it is empty or, with `overwrite`, a run directory."""
        if os.path.isdir(self.path):
            check_free(self.path, "overwrite" if overwrite else "write")
        self._check_new_files(overwrite)

    def _check_new_files(self, overwrite: bool) -> None:
        if os.path.exists(self.path) and not os.path.isdir(self.path):
            raise RunDirError(f"{self.path} exists and is not a directory")
        entries = self.contents()
        if entries and not overwrite:
            shown = ", ".join(entries[:4]) + (", …" if len(entries) > 4 else "")
            raise RunDirError(
                f"{self.path} is not empty ({shown}); pass --overwrite to replace the run "
                f"there, or --resume {self.path} to continue it"
            )
        foreign = [e for e in entries if e not in RUN_FILES]
        if foreign and overwrite:
            raise RunDirError(
                f"{self.path} holds files that are not a run's ({', '.join(foreign[:4])}); "
                "--overwrite only replaces a run directory"
            )
        self._check_writable()

    def _check_writable(self) -> None:
        parent = self.path
        while not os.path.exists(parent):
            parent = os.path.dirname(parent)
        if not os.path.isdir(parent) or not os.access(parent, os.W_OK | os.X_OK):
            raise RunDirError(f"cannot write {self.path}: {parent} is not a writable directory")

    def check_resumable(self) -> None:
        if not os.path.isdir(self.path):
            raise RunDirError(f"cannot resume {self.path}: no such directory")
        if not os.path.exists(self.file(CONFIG_FILE)):
            raise RunDirError(f"cannot resume {self.path}: it has no {CONFIG_FILE} (not a run)")
        check_free(self.path, "resume")
        self._check_writable()
        for folder in (self.path, self.file(CHECKPOINT_DIR)):
            if os.path.isdir(folder):
                _check_can_write_in(folder)

    # ----- writing ----------------------------------------------------------------------
    def create(self, overwrite: bool) -> None:
        """Make the directory, removing a previous run's files first when `overwrite`. The
        caller holds the directory's writer lock (`runlock.RunLock`)."""
        self._check_new_files(overwrite)
        try:
            os.makedirs(self.path, exist_ok=True)
        except OSError as err:
            raise RunDirError(f"cannot create {self.path}: {err.strerror}") from None
        self.remove_temporary()
        for name in self.contents():
            target = self.file(name)
            if os.path.isdir(target):
                shutil.rmtree(target)
            else:
                os.remove(target)

    def write_spec(self, spec: RunSpec) -> None:
        write_atomic(self.file(CONFIG_FILE), json.dumps(spec.to_json(), indent=2) + "\n")

    def read_spec(self) -> RunSpec:
        path = self.file(CONFIG_FILE)
        try:
            with open(path) as f:
                meta = json.load(f)
        except FileNotFoundError:
            raise RunDirError(
                f"{self.path} is not a run directory: it has no {CONFIG_FILE}"
            ) from None
        except json.JSONDecodeError as err:
            raise RunDirError(f"{path} is not valid JSON: {err}") from None
        except (OSError, UnicodeDecodeError) as err:
            raise RunDirError(f"cannot read {path}: {err}") from None
        return spec_from_json(meta, path)

    def append_metrics(self, rows: Sequence[dict[str, Any]]) -> None:
        path = self.file(METRICS_FILE)
        new = not os.path.exists(path)
        with open(path, "a", newline="") as f:
            # METRIC_COLUMNS, with the swept keys after `seed` in a sweep (`loop.metrics_rows`)
            writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else METRIC_COLUMNS)
            if new:
                writer.writeheader()
            writer.writerows(rows)
            f.flush()

    def read_metrics(self) -> list[dict[str, Any]]:
        """Rows of metrics.csv with numbers converted ([] if there is none yet)."""
        path = self.file(METRICS_FILE)
        return read_metrics(path) if os.path.exists(path) else []

    def check_metrics(self, spec: RunSpec) -> MetricsCheck:
        """metrics.csv checked against `spec` before a resume (`metrics_file.check_metrics`):
        a `RunDirError` where it cannot be repaired safely; nothing is changed."""
        runs = [tuple(keys.values()) for keys in spec.metric_keys()]
        config = spec.config
        return check_metrics(
            self.file(METRICS_FILE),
            spec.metrics_header(),
            runs,
            config.warmup_steps + config.eval_every,
            config.eval_every,
        )

    def keep_metrics_through(self, step: int, rows: Sequence[dict[str, Any]] | None = None) -> None:
        """Keep the rows up to env step `step` and drop the later ones (those of chunks a
        resume recomputes); `rows`: the file's rows as `check_metrics` repaired them."""
        rows = [r for r in (self.read_metrics() if rows is None else rows) if r["step"] <= step]
        if not rows:  # the next append writes the header, with the run's own columns
            if os.path.exists(self.file(METRICS_FILE)):
                os.remove(self.file(METRICS_FILE))
            return
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
        write_atomic(self.file(METRICS_FILE), buffer.getvalue())

    def append_log(self, line: str) -> None:
        """Add a timestamped line to run.log (what ran where, when, and how long it took)."""
        stamp = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        with open(self.file(LOG_FILE), "a") as f:
            f.write(f"{stamp} {line}\n")

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_atomic(self.file(SUMMARY_FILE), json.dumps(summary, indent=2) + "\n")

    def read_summary(self) -> dict[str, Any]:
        with open(self.file(SUMMARY_FILE)) as f:
            return json.load(f)

    def summary_readable(self) -> bool:
        """Whether summary.json is there and a JSON object (else a finish rewrites it)."""
        try:
            return isinstance(self.read_summary(), dict)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return False

    # ----- arrays -----------------------------------------------------------------------
    def save_policy(self, tree: Any) -> None:
        """Write the final policies (leading axis: the spec's runs) as host arrays."""
        with _checkpointer() as checkpointer:
            checkpointer.save(self.file(POLICY_DIR), _host(tree), force=True)

    def load_policy_tree(self) -> Any:
        path = self.file(POLICY_DIR)
        if not os.path.isdir(path):
            raise RunDirError(f"{self.path} has no trained policy yet ({POLICY_DIR}/ is missing)")
        try:
            with _checkpointer() as checkpointer:
                return checkpointer.restore(path)  # saved as numpy: restored as numpy
        except Exception as err:  # noqa: BLE001 - any damage: one line naming the folder
            raise RunDirError(
                f"{path} is unreadable ({first_line(err, 100)}); --resume {self.path} writes "
                "it again from the last checkpoint, if the run kept one"
            ) from None

    def checkpoints(self, keep: int = Retention.keep) -> CheckpointStore:
        """The run's chunk checkpoints, of which the store keeps the newest `keep`."""
        return CheckpointStore(self.file(CHECKPOINT_DIR), self.file(CORRUPT_DIR), keep)

    def drop_checkpoints(self) -> None:
        """Delete the chunk checkpoints (`Retention.drop_when_done`, once finished)."""
        shutil.rmtree(self.file(CHECKPOINT_DIR), ignore_errors=True)

    def has_policy(self) -> bool:
        return os.path.isdir(self.file(POLICY_DIR))

    def policy_readable(self) -> bool:
        """Whether policy/ is there and reads (else a finish writes it again)."""
        try:
            self.load_policy_tree()
        except RunDirError:
            return False
        return True


def _this_process_only() -> ocp.options.MultiprocessingOptions:
    """Orbax acting for this process alone. The run directory holds host arrays that only
    process 0 writes (`runtime`), so in a `jax.distributed` job orbax must neither wait for
    the other processes nor leave the writing or reading to process 0."""
    index = jax.process_index()
    return ocp.options.MultiprocessingOptions(primary_host=index, active_processes={index})


def _checkpointer() -> ocp.StandardCheckpointer:
    _drop_reports_of_abandoned_io()
    return ocp.StandardCheckpointer(multiprocessing_options=_this_process_only())


class CheckpointStore:
    """The chunk checkpoints of a run: unpadded host arrays plus the RunSpec fingerprint."""

    def __init__(self, directory: str, corrupt_directory: str, max_to_keep: int = 2) -> None:
        self.directory = directory
        self.corrupt_directory = corrupt_directory
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=True, multiprocessing_options=_this_process_only()
        )
        self.manager = ocp.CheckpointManager(directory, options=options)
        _drop_reports_of_abandoned_io()

    def steps(self) -> list[int]:
        """The chunks on disk, once the checkpoint being written (if any) is complete."""
        self.wait()
        return sorted(self.manager.all_steps())

    def save(self, chunk: int, state: Any, fingerprint: str) -> None:
        """Start saving `state` as checkpoint `chunk`; returns once orbax holds its own copy.

        The write goes on in orbax's background thread while the next chunk trains (orbax
        copies host arrays before it returns, so `state` may change). The next save, `wait`,
        `steps` and `close` wait for it to complete; until then the checkpoint before it is
        the newest on disk (orbax writes to a temporary directory and renames it).
        """
        args = ocp.args.Composite(
            state=ocp.args.StandardSave(_without_empty(_host(state))),
            meta=ocp.args.JsonSave({"fingerprint": fingerprint, "chunk": chunk}),
        )
        self.manager.save(chunk, args=args, force=True)

    def wait(self) -> None:
        """Block until the checkpoint being written, if any, is complete on disk."""
        self.manager.wait_until_finished()

    def restore_latest(
        self, like: Any, fingerprint: str, through: int | None = None
    ) -> tuple[int, Any] | None:
        """The newest readable checkpoint (of chunk `through` or before, if given) as
        (chunk, host state shaped like `like`).

        An unreadable checkpoint is moved to `corrupt_checkpoints/` and the one before it
        tried. A readable one written for another spec is an error. None: no checkpoint.
        """
        abstract = _without_empty(jax.tree.map(lambda x: np.empty(x.shape, x.dtype), like))
        for step in reversed(self.steps()):
            if through is not None and step > through:
                continue
            try:  # the fingerprint first: another config's state need not even be readable
                meta = self.manager.restore(
                    step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())
                ).meta
            except Exception as err:  # noqa: BLE001 - any unreadable checkpoint is set aside
                self._warn_unreadable(step, err)
                continue
            if meta.get("fingerprint") != fingerprint:
                raise RunDirError(
                    f"checkpoint {step} in {self.directory} belongs to another config or "
                    f"version of std3_jax (fingerprint {meta.get('fingerprint')} != "
                    f"{fingerprint}); not resuming"
                )
            try:
                stored = self._stored_tree(step)
            except Exception as err:  # noqa: BLE001
                self._warn_unreadable(step, err)
                continue
            dropped = _check_same_leaves(stored, abstract, step, self.directory)
            try:
                state = self.manager.restore(
                    step, args=ocp.args.Composite(state=ocp.args.StandardRestore(stored))
                ).state
                state = _by_path(state, abstract)
                _check_shapes(state, abstract)
            except Exception as err:  # noqa: BLE001
                self._warn_unreadable(step, err)
                continue
            if dropped and jax.process_index() == 0:
                print(
                    f"note: checkpoint {step} holds {len(dropped)} state leaves this version "
                    f"of std3_jax no longer has ({', '.join(dropped[:3])}"
                    f"{', …' if len(dropped) > 3 else ''}); resuming without them"
                )
            return step, _with_empty(state, like)
        return None

    def _stored_tree(self, step: int) -> Any:
        """The state tree of checkpoint `step` as written (its structure, each leaf an empty
        host array of the stored shape and dtype), from orbax's metadata alone."""
        path = os.path.join(self.directory, str(step), "state")
        with _checkpointer() as checkpointer:
            stored = checkpointer.metadata(path).item_metadata
        tree = jax.tree.map(lambda x: np.empty(x.shape, x.dtype), stored.tree)
        if not jax.tree.leaves(tree):
            raise ValueError("its state holds no arrays")
        return tree

    def delete_after(self, chunk: int) -> list[int]:
        """Delete the checkpoints of chunks after `chunk` (a resume from `chunk` rewrites
        them); returns their chunks."""
        later = [step for step in self.steps() if step > chunk]
        for step in later:
            self.manager.delete(step)
        return later

    def _warn_unreadable(self, step: int, err: Exception) -> None:
        if jax.process_index() != 0:  # process 0 sets it aside; the others skip it too
            return
        moved = self._set_aside(step)
        log.info("checkpoint %s is unreadable (%s); moved to %s", step, err, moved)
        print(
            f"warning: checkpoint {step} is unreadable ({first_line(err, 100)}); moved it to "
            f"{moved}"
        )

    def _set_aside(self, step: int) -> str:
        os.makedirs(self.corrupt_directory, exist_ok=True)
        target = os.path.join(self.corrupt_directory, f"{step}-{time.strftime('%Y%m%d-%H%M%S')}")
        shutil.move(os.path.join(self.directory, str(step)), target)
        self.manager.reload()
        return target

    def close(self) -> None:
        self.manager.close()


@functools.cache
def _drop_reports_of_abandoned_io() -> None:
    """Silence what the abandoned reads and writes of a failed restore or save report.

    When one array of a checkpoint cannot be read or written (damage, a full disk), orbax's
    call ends and closes its event loop while tensorstore still completes the other array
    operations; each then reports "Event loop is closed" as an unraisable exception: tens to
    hundreds of tracebacks after our one line (and asyncio logs the abandoned tasks). This
    drops exactly those and passes every other one on; it is installed once, by the first
    checkpoint store or checkpointer.
    """
    # The same abandoned reads, when asyncio collects their tasks, log "Task exception was
    # never retrieved" with the traceback; the failure itself has been raised and handled.
    logging.getLogger("asyncio").addFilter(
        lambda record: not record.getMessage().startswith("Task exception was never retrieved")
    )
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        value = unraisable.exc_value
        if isinstance(value, RuntimeError) and str(value) == "Event loop is closed":
            return
        previous(unraisable)

    sys.unraisablehook = hook


def _leaf_paths(tree: Any) -> dict[str, Any]:
    """Each leaf of `tree` by its path ("critic_params/params/…"), whatever containers hold
    it: a dataclass field, a dict key and a tuple index are all one path segment, so a
    state and the nested dicts orbax writes it as have the same paths."""
    flat = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(path, simple=True, separator="/"): leaf for path, leaf in flat}


def _check_same_leaves(stored: Any, abstract: Any, step: int, directory: str) -> list[str]:
    """The leaves of checkpoint `step` that today's state lacks (they are dropped); a
    `RunDirError` if today's state has a leaf the checkpoint lacks or holds at another shape
    or dtype. The fingerprint matched, so the run is the same: only the version differs."""
    have, want = _leaf_paths(stored), _leaf_paths(abstract)
    lacking = [path for path in want if path not in have]
    changed = [
        path
        for path in want
        if path in have
        and (have[path].shape, have[path].dtype) != (want[path].shape, want[path].dtype)
    ]
    if lacking or changed:
        first = lacking[0] if lacking else changed[0]
        got = "lacks" if lacking else f"holds at {have[first].shape} {have[first].dtype}"
        raise RunDirError(
            f"checkpoint {step} in {directory} was written by a version of std3_jax whose "
            f"training state differs from this one's ({len(lacking)} leaves missing, "
            f"{len(changed)} of another shape or dtype; it {got} {first}); resume with the "
            "version that trained it (run.log names it), or train afresh with --overwrite"
        )
    return [path for path in have if path not in want]


def _by_path(restored: Any, abstract: Any) -> Any:
    """`restored` (a tree as written) rebuilt in the structure of `abstract`, leaf by path."""
    leaves = _leaf_paths(restored)
    paths = _leaf_paths(abstract)
    return jax.tree.unflatten(jax.tree.structure(abstract), [leaves[path] for path in paths])


def _check_shapes(restored: Any, abstract: Any) -> None:
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(abstract)):
        if got.shape != want.shape or got.dtype != want.dtype:
            raise ValueError(f"leaf {got.shape} {got.dtype} != {want.shape} {want.dtype}")
