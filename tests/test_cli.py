"""The command line: every bad input gets a one-line error naming the field, with its own
exit code, before anything compiles or is written. (Fresh-process behaviour: signals,
other device counts, resumes, is in test_cli_process.py and test_cli_jobs.py.)"""

import json
import os

import pytest
from _suite import TINY, TINY_FLAGS, cli_flags

from std3_jax import experiment, train
from std3_jax.config import TrainConfig, parse_override
from std3_jax.trainer import make_env
from std3_jax.variants import VARIANTS

CONFIG, RUNDIR, RESOURCE = 2, 3, 4

# (argv, exit code, text the one error line must contain)
BAD_INPUTS = [
    (["--env", "pendlum"], CONFIG, "unknown env 'pendlum'; valid names are: ant,"),
    (["--variant", "td3,std3_x"], CONFIG, "unknown variant 'std3_x'; valid variants are: td3,"),
    (["--variant", "td3,td3"], CONFIG, "variant 'td3' is listed twice"),
    (["--variant", ","], CONFIG, "no variant given; valid variants are"),
    (["--total-steps", "-5"], CONFIG, "--total-steps must be a positive integer"),
    (["--total-steps", "1.5"], CONFIG, "--total-steps expects an integer, got '1.5'"),
    (["--total-steps", "3000000000"], CONFIG, "total_steps must be in [1, 2147483647]"),
    (["--seeds", "0"], CONFIG, "--seeds must be a positive integer"),
    (["--seeds", "abc"], CONFIG, "--seeds expects an integer, got 'abc'"),
    (["--seeds", "100000"], CONFIG, "--seeds must be at most 65536"),
    (["--eval-every", "7000"], CONFIG, "must be a multiple of eval_every = 7000"),
    (["--eval-every", "0"], CONFIG, "--eval-every must be a positive integer"),
    (["--preset", "fast"], CONFIG, "argument --preset: invalid choice: 'fast'"),
    (["--no-such-flag"], CONFIG, "unrecognized arguments: --no-such-flag"),
    (["--set", "f_p1=1.5"], CONFIG, "f_p1 (end of phase 1) must be in [0, 1)"),
    (["--set", "s_down=2"], CONFIG, "s_down must be in (0, 1)"),
    (["--set", "rho_min=0.2", "--set", "rho_max=0.1"], CONFIG, "need rho_min <= rho_max"),
    (["--set", "adapt_init_weight=5"], CONFIG, "adapt_init_weight must be in"),
    (["--set", "gamma=1.5"], CONFIG, "gamma must be in [0.0, 1.0]"),
    (["--set", "tau=-0.1"], CONFIG, "tau must be in [0.0, 1.0]"),
    (["--set", "warmup_steps=-1"], CONFIG, "warmup_steps must be in [1, "),
    (["--set", "warmup_steps=25000"], CONFIG, "warmup_steps must be in [1, total_steps)"),
    (["--set", "no_such_field=1"], CONFIG, "unknown config field 'no_such_field'"),
    (["--set", "fix_weight"], CONFIG, "--set expects key=value, got 'fix_weight'"),
    (["--set", "fix_weight=abc"], CONFIG, "fix_weight expects a number, got 'abc'"),
    (["--set", "fix_weight=-1"], CONFIG, "fix_weight must be >= 0"),
    (["--set", "smoothing_weight=0.5"], CONFIG, "'smoothing_weight' is now called 'fix_weight'"),
    (["--set", "lin_max_weight=nan"], CONFIG, "lin_max_weight must be finite"),
    (["--set", "actor_lr=inf"], CONFIG, "actor_lr must be finite"),
    (["--set", "actor_hidden=abc"], CONFIG, "actor_hidden expects comma-separated positive"),
    (["--set", "actor_hidden=100000,100000"], CONFIG, "actor_hidden must be a non-empty tuple"),
    (["--set", "critic_hidden=0,3"], CONFIG, "critic_hidden must be a non-empty tuple"),
    (["--set", "total_steps=1.5"], CONFIG, "total_steps expects an integer, got '1.5'"),
    (["--set", "batch_size=2.5e0"], CONFIG, "batch_size expects an integer, got '2.5e0'"),
    (["--set", "batch_size=1e400"], CONFIG, "batch_size expects an integer, got '1e400'"),
    (["--set", "buffer_size=50", "--set", "batch_size=256"], CONFIG, "buffer_size = 50 must"),
    (["--set", "episode_length=0"], CONFIG, "episode_length must be in [1, "),
    (["--set", "policy_delay=0"], CONFIG, "policy_delay must be in [1, "),
    (["--set", "eval_episodes=0"], CONFIG, "eval_episodes must be in [1, "),
    (["--set", "normalize_obs=maybe"], CONFIG, "normalize_obs expects true or false"),
    (["--set", "noise_type=pink"], CONFIG, "noise_type must be one of gaussian, ou"),
    (["--set", "roughness_norm=l1"], CONFIG, "roughness_norm must be one of normalized"),
    (["--set", "env=ant"], CONFIG, "choose the env with --env"),
    (["--set", "regularizer=supervised"], CONFIG, "regularizer is set by the variant"),
    (["--set", "spatial_weight=0.1"], CONFIG, "spatial_weight=0.1 needs use_spatial=true"),
    (["--set", "reward_penalty_weight=0.1"], CONFIG, "needs use_reward_penalty=true"),
    (["--set", "use_smoothing=false"], CONFIG, "needs use_smoothing=true"),
    (
        ["--env", "hopper", "--backend", "bullet"],
        CONFIG,
        "backend 'bullet' is not available for 'hopper'; valid: generalized, positional",
    ),
    (["--env", "swimmer", "--set", "backend=mjx"], CONFIG, "valid: generalized"),
    (["--backend", "mjx"], CONFIG, "env 'pendulum' is pure JAX and has no physics backend"),
    (["--set", "buffer_size=1e9"], RESOURCE, "GiB for their buffers and networks"),
    (["--set", "actor_hidden=60000,60000"], RESOURCE, "actor_hidden=(60000, 60000)"),
    (["--seeds", "30000"], RESOURCE, "60000 runs need about"),
    (["--first-seed", "-1"], CONFIG, "--first-seed must be a non-negative integer, got -1"),
    (["--first-seed", "1.5"], CONFIG, "--first-seed expects an integer, got '1.5'"),
    (
        ["--seeds", "2", "--first-seed", str(2**32 - 1)],
        CONFIG,
        "seeds 4294967295..4294967296 pass 4294967295, the largest seed a 32-bit PRNG key",
    ),
    (["--summary-best", "0"], CONFIG, "--summary-best must be a positive integer"),
    (["--summary-best", "2.5"], CONFIG, "--summary-best expects an integer, got '2.5'"),
    (["--summary-last", "1.5"], CONFIG, "--summary-last must be in (0, 1]"),
    (["--summary-last", "x"], CONFIG, "--summary-last expects a number in (0, 1]"),
    (["--coordinator", "localhost:1"], CONFIG, "--coordinator needs --distributed"),
    (["--distributed", "--process-id", "0"], CONFIG, "go together"),
    (
        ["--distributed", "--coordinator", "h:1", "--num-processes", "2", "--process-id", "2"],
        CONFIG,
        "--process-id must be in [0, 2), got 2",
    ),
    (["--set", "critic_hidden=32,,x"], CONFIG, "critic_hidden expects comma-separated positive"),
    (["--set", "actor_hidden=64,"], CONFIG, "actor_hidden expects comma-separated positive"),
    (
        ["--total-steps", "2000", "--set", "total_steps=3500"],
        CONFIG,
        "--total-steps and --set total_steps=… both set total_steps; give one of them",
    ),
    (
        ["--env", "hopper", "--backend", "spring", "--set", "backend=mjx"],
        CONFIG,
        "--backend and --set backend=… both set backend",
    ),
    (
        ["--set", "fix_weight=0.5", "--sweep", "fix_weight=0.1,0.2"],
        CONFIG,
        "--set fix_weight=… and --sweep fix_weight=… both set fix_weight",
    ),
    (
        ["--variant", "td3,std3_c_lin", "--sweep", "fix_weight=0.1,0.2"],
        CONFIG,
        "the sweep over fix_weight changes no run: none of the variants td3, std3_c_lin reads",
    ),
    (["--keep-checkpoints", "0"], CONFIG, "--keep-checkpoints must be a positive integer"),
    (["--keep-checkpoints", "5000"], CONFIG, "--keep-checkpoints must be at most 1000"),
    (["--distributed-timeout", "5"], CONFIG, "--distributed-timeout needs --distributed"),
    (
        ["--distributed", "--coordinator", "127.0.0.1:1", "--num-processes", "2"]
        + ["--process-id", "1", "--distributed-timeout", "1"],
        RESOURCE,
        "no coordinator answered at 127.0.0.1:1 within 1 s",
    ),
    (["--out="], CONFIG, "--out must be a non-empty path"),
    (["--resume="], CONFIG, "--resume must be a non-empty path"),
    (["--resume", "/no/such/run"], RUNDIR, "cannot resume /no/such/run: no such directory"),
    (["--out", "/etc/passwd"], RUNDIR, "/etc/passwd exists and is not a directory"),
]


@pytest.fixture
def never_trains(monkeypatch):
    def must_not_train(*args, **kwargs):
        raise AssertionError("training started: the bad input was not caught before it")

    monkeypatch.setattr(experiment, "run", must_not_train)


def _one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, captured.err  # one line, no traceback
    assert lines[0].startswith("error: ")
    return lines[0]


@pytest.mark.parametrize("argv, code, message", BAD_INPUTS)
def test_bad_input_gets_one_line_naming_the_field(
    argv, code, message, capsys, tmp_path, never_trains
):
    out = ["--out", str(tmp_path / "never-written")] if not any("--out" in a for a in argv) else []
    if any(a.startswith("--resume") for a in argv):
        out = []
    assert train.main(argv + out) == code
    assert message in _one_error_line(capsys)
    assert not (tmp_path / "never-written").exists()  # nothing was written


def _fake_run(path, config_json) -> None:
    os.makedirs(path)
    with open(os.path.join(path, "config.json"), "w") as f:
        f.write(config_json)


def _spec_json(**changes) -> str:
    meta = {
        "schema_version": 1,
        "config": {"env": "pendulum", "total_steps": 700, "warmup_steps": 500, "eval_every": 100},
        "variants": ["td3"],
        "seeds": [0],
        "env": {},
        "eval_stream": 2,
    }
    meta.update(changes)
    return json.dumps(meta)


@pytest.mark.parametrize(
    "config_json, message",
    [
        ("{not json", "config.json is not valid JSON: Expecting property name"),
        ('{"variants": ["td3"]}', "config.json: missing key 'config'"),
        (_spec_json(variants=["td3", "td3"]), "variant 'td3' is listed twice"),
        (_spec_json(variants=["ppo"]), "unknown variant 'ppo'"),
        (_spec_json(variants=["sac"]), "config.json: sac trains SAC, but the config's algorithm"),
        (_spec_json(config={"env": "pendulum", "foo": 1}), "unknown config field 'foo'"),
        (_spec_json(config={"env": "pendulum", "gamma": "high"}), "gamma must be a number"),
        (_spec_json(schema_version=7), "schema_version 7 is not one this version"),
        (_spec_json(seeds=[0, 0]), "'seeds' must be distinct integers"),
        (_spec_json(seeds="abc"), "'seeds' must be distinct integers in [0, 2**32), got 'abc'"),
        (_spec_json(seeds=[-1]), "'seeds' must be distinct integers in [0, 2**32), got [-1]"),
        (_spec_json(sweep=5), "'sweep': expected a list of [key, [values]] pairs, got 5"),
        (_spec_json(retention={"keep": 0}), "keep_checkpoints must be in [1, 1000], got 0"),
        (_spec_json(retention=[2]), "'retention' must be an object of keep and drop_when_done"),
        ("[1, 2]", "config.json: expected a JSON object"),
    ],
)
def test_a_foreign_or_broken_run_directory_is_named(
    config_json, message, capsys, tmp_path, never_trains
):
    run = str(tmp_path / "run")
    _fake_run(run, config_json)
    assert train.main(["--resume", run]) == RUNDIR
    line = _one_error_line(capsys)
    assert message in line and run in line


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--set", "gamma=0.9"], "--set cannot change it"),
        (["--seeds", "5"], "--seeds cannot change it"),
        (["--first-seed", "3"], "--first-seed cannot change it"),
        (["--variant", "td3"], "--variant cannot change it"),
        (["--keep-checkpoints", "1"], "--keep-checkpoints cannot change it"),
        (["--total-steps", "600"], "--total-steps 600 is less than the run's total_steps 700"),
    ],
)
def test_resume_refuses_changes_other_than_extending(extra, message, capsys, tmp_path):
    run = str(tmp_path / "run")
    _fake_run(run, _spec_json())
    assert train.main(["--resume", run, *extra]) == CONFIG
    assert message in _one_error_line(capsys)


def test_a_non_empty_directory_is_refused_without_overwrite(capsys, tmp_path, never_trains):
    run = tmp_path / "run"
    run.mkdir()
    (run / "notes.txt").write_text("mine")
    assert train.main(["--out", str(run)]) == RUNDIR
    line = _one_error_line(capsys)
    assert "is not empty (notes.txt); pass --overwrite" in line
    assert train.main(["--out", str(run), "--overwrite"]) == RUNDIR  # not a run: kept
    assert "holds files that are not a run's (notes.txt)" in _one_error_line(capsys)
    assert (run / "notes.txt").read_text() == "mine"


def test_overrides_are_typed():
    config = TrainConfig(total_steps=20_000, warmup_steps=5_000, eval_every=1_000)
    config = parse_override(config, "actor_hidden=64,64")
    config = parse_override(config, "normalize_reward=false")
    config = parse_override(config, "total_steps=3e4")
    config = parse_override(config, "episode_length=none")
    assert config.actor_hidden == (64, 64)
    assert config.normalize_reward is False
    assert config.total_steps == 30_000
    assert config.episode_length is None


def test_backend_flag_reaches_the_env():
    config, *_ = train.resolve(
        train.build_parser().parse_args(["--env", "inverted_pendulum", "--backend", "spring"])
    )
    assert config.backend == "spring"
    assert make_env(config)[1].backend == "spring"
    assert make_env(config.replace(backend=None))[1].backend == "generalized"  # the default
    assert parse_override(config, "backend=none").backend is None


@pytest.mark.parametrize(
    "argv, compiled",
    [
        (["--variant", "td3"], False),  # plain TD3: no μ(s_{t+1}) pass
        (["--variant", "td3", "--set", "use_smoothing=true"], True),  # as asked
        (["--variant", "td3,std3_c_lin"], True),
        (["--variant", "std3_s_fix"], True),
    ],
)
def test_use_smoothing_defaults_from_the_variants(argv, compiled):
    config, *_ = train.resolve(train.build_parser().parse_args(argv))
    assert config.use_smoothing is compiled


def test_the_flags_of_a_new_run_reach_its_config():
    args = train.build_parser().parse_args(
        ["--env", "mountain_car_continuous", "--preset", "paper", "--seeds", "2"]
        + ["--total-steps", "60000", "--eval-every", "10000", "--variant", "std3_s_adapt"]
        + ["--set", "fix_weight=0.7", "--set", "actor_hidden=64x64", "--first-seed", "7"]
    )
    config, variants, seeds, first_seed, out = train.resolve(args)
    assert (config.env, config.noise_type, config.gamma) == ("mountain_car_continuous", "ou", 0.99)
    assert (config.total_steps, config.eval_every, config.fix_weight) == (60_000, 10_000, 0.7)
    assert config.actor_hidden == (64, 64)
    assert ([v.name for v in variants], seeds, first_seed) == (["std3_s_adapt"], 2, 7)
    assert out == "runs/mountain_car_continuous"
    _, variants, seeds, first_seed, _ = train.resolve(train.build_parser().parse_args([]))
    assert ([v.name for v in variants], seeds, first_seed) == (["td3", "std3_c_lin"], 3, 0)
    assert variants == (VARIANTS["td3"], VARIANTS["std3_c_lin"])  # objects, to the spec


def test_the_suites_tiny_flags_train_its_tiny_config():
    """tests/_suite.py: the CLI tests' flags give the in-process tests' `TINY` (the CLI
    compiles plain TD3 for td3 alone), so both train the same programs."""
    for variants, smoothing in (("td3,std3_c_adapt", True), ("td3", False)):
        args = train.build_parser().parse_args([*TINY_FLAGS, "--variant", variants])
        assert train.resolve(args)[0] == TINY.replace(use_smoothing=smoothing)
    args = train.build_parser().parse_args(cli_flags(episode_length=40, total_steps=900))
    assert train.resolve(args)[0] == TINY.replace(episode_length=40, total_steps=900)


def test_help_lists_every_env_and_variant_and_the_defaults(capsys):
    import std3_jax_envs as envs
    from std3_jax.variants import VARIANTS

    assert train.main(["--help"]) == 0
    text = capsys.readouterr().out
    flat = " ".join(text.split())  # argparse wraps
    for name in (*envs.registered_names(), *VARIANTS):
        assert f" {name}" in flat, name
    assert "default pendulum" in flat and "default td3,std3_c_lin" in flat
    assert "--preset {paper,quick} the env's budget" in flat
