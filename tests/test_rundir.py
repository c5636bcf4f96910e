"""RunDir: config.json round trip and schema migration, metrics rows, the new-run checks."""

import hashlib
import json
import os

import pytest

from std3_jax.config import TrainConfig, to_dict
from std3_jax.errors import RunDirError
from std3_jax.rundir import METRIC_COLUMNS, STATE_LAYOUT, RunDir, RunSpec
from std3_jax.variants import parse_variants

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = {"name": "pendulum", "backend": "jax", "observation_size": 3}


def _spec(**config) -> RunSpec:
    return RunSpec(TrainConfig(**config), parse_variants("td3,std3_c_lin"), (0, 1), ENV)


def test_spec_round_trips_through_config_json(tmp_path):
    spec = _spec(fix_weight=0.3, actor_hidden=(64, 32), use_spatial=True, spatial_weight=0.1)
    run = RunDir(str(tmp_path / "run"))
    run.create(overwrite=False)
    run.write_spec(spec)
    back = run.read_spec()
    assert back == spec and back.fingerprint() == spec.fingerprint()
    with open(run.file("config.json")) as f:
        meta = json.load(f)
    assert meta["schema_version"] == 1 and meta["runs"][1] == {"variant": "td3", "seed": 1}
    assert not [n for n in os.listdir(run.path) if ".tmp" in n]  # written atomically


def test_the_layout_is_recorded_and_older_runs_read_as_exact(tmp_path):
    """Runs written before `exact` existed were padded to ≥ 2 runs per device: they resume
    bit for bit only with that layout. The layout is not in the fingerprint."""
    spec = _spec()
    meta = spec.to_json()
    assert meta["exact"] is False
    exact = RunSpec(spec.config, spec.variants, spec.seeds, ENV, exact=True)
    assert exact.fingerprint() == spec.fingerprint()
    run = RunDir(str(tmp_path / "old"))
    run.create(overwrite=False)
    del meta["exact"]
    with open(run.file("config.json"), "w") as f:
        json.dump(meta, f)
    assert run.read_spec().exact is True
    meta["exact"] = "yes"
    with open(run.file("config.json"), "w") as f:
        json.dump(meta, f)
    with pytest.raises(RunDirError, match="'exact' must be true or false"):
        run.read_spec()


def test_fingerprint_ignores_total_steps_only():
    base = _spec(total_steps=20_000, warmup_steps=10_000, eval_every=500)
    longer = _spec(total_steps=30_000, warmup_steps=10_000, eval_every=500)
    other = _spec(total_steps=20_000, warmup_steps=10_000, eval_every=500, gamma=0.9)
    assert base.fingerprint() == longer.fingerprint() != other.fingerprint()
    # A field added later leaves the fingerprint of its default as before it existed (so
    # older checkpoints still resume), and changes it otherwise.
    noise = _spec(total_steps=20_000, warmup_steps=10_000, eval_every=500, warmup_actions="noise")
    assert noise.fingerprint() != base.fingerprint()
    payload = json.dumps(
        {"config": {k: v for k, v in to_dict(base.config).items() if k not in (
            "total_steps", "num_envs", "updates_per_step", "warmup_actions", "algorithm",
            "init_entropy_coef", "target_entropy")},
         "runs": base.runs, "env": base.env, "state_layout": STATE_LAYOUT},
        sort_keys=True, default=str,
    )  # fmt: skip
    assert base.fingerprint() == hashlib.sha256(payload.encode()).hexdigest()[:16]


def test_schema_0_run_directory_is_read_with_its_renamed_field():
    swingup = os.path.join(REPO, "benchmarks", "results", "learning_envs", "swingup")
    spec = RunDir(swingup).read_spec()  # a CLI run directory of 2026-12-14
    assert spec.config.fix_weight == 0.2  # was "smoothing_weight"
    assert spec.config.use_smoothing and not spec.config.use_spatial
    assert spec.variant_names == ["td3", "std3_c_lin"] and spec.seeds == (0, 1, 2)


def test_keep_metrics_through_drops_later_rows_only(tmp_path):
    run = RunDir(str(tmp_path))
    row = {k: 0.5 for k in METRIC_COLUMNS} | {"variant": "td3", "seed": 0}
    run.append_metrics([row | {"step": s} for s in (100, 200, 300)])
    run.keep_metrics_through(200)
    assert [r["step"] for r in run.read_metrics()] == [100, 200]
    assert run.read_metrics()[0]["eval_return"] == 0.5


def test_new_run_checks_change_nothing(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(RunDirError, match="exists and is not a directory"):
        RunDir(str(tmp_path / "file")).check_new(overwrite=False)
    with pytest.raises(RunDirError, match="is not empty"):
        RunDir(str(tmp_path)).check_new(overwrite=False)
    RunDir(str(tmp_path / "new" / "deeper")).check_new(overwrite=False)
    assert not (tmp_path / "new").exists()  # a check creates nothing
    with pytest.raises(RunDirError, match="non-empty path"):
        RunDir("  ")
