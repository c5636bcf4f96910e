"""The command line: bad input fails fast with a message saying what is allowed."""

import pytest

from std3_jax import experiment, train
from std3_jax.config import TrainConfig, parse_override
from std3_jax.trainer import make_env


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env", "pendlum"], "unknown env 'pendlum'; valid names are: ant,"),
        (
            ["--variant", "td3,std3_x"],
            "unknown variant 'std3_x'; valid variants are: td3, std3_s_fix",
        ),
        (["--total-steps", "-5"], "--total-steps must be a positive integer"),
        (["--seeds", "0"], "seeds must be a positive integer"),
        (["--set", "f_p1=1.5"], "f_p1 (end of phase 1) must be in [0, 1)"),
        (["--set", "s_down=2"], "s_down"),
        (["--set", "rho_min=0.2", "--set", "rho_max=0.1"], "rho_min <= rho_max"),
        (["--set", "gamma=1.5"], "gamma must be in [0.0, 1.0]"),
        (["--set", "warmup_steps=-1"], "warmup_steps must be in [1, "),
        (["--set", "no_such_field=1"], "unknown config field 'no_such_field'"),
        (["--eval-every", "7000"], "must be a multiple of eval_every"),
        (
            ["--env", "hopper", "--backend", "bullet"],
            "backend 'bullet' is not available for 'hopper'; valid: generalized, positional",
        ),
        (["--env", "swimmer", "--set", "backend=mjx"], "valid: generalized"),
        (["--backend", "mjx"], "env 'pendulum' is pure JAX and has no physics backend"),
    ],
)
def test_invalid_input_fails_before_compiling(argv, message, capsys, tmp_path, monkeypatch):
    def must_not_train(*args, **kwargs):
        raise AssertionError("training started: the bad input was not caught before compiling")

    monkeypatch.setattr(experiment, "run", must_not_train)
    assert train.main(argv + ["--out", str(tmp_path / "never-written")]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert not (tmp_path / "never-written").exists()  # nothing was written


def test_overrides_are_typed():
    config = TrainConfig(total_steps=20_000, warmup_steps=5_000, eval_every=1_000)
    config = parse_override(config, "actor_hidden=64,64")
    config = parse_override(config, "normalize_reward=false")
    config = parse_override(config, "total_steps=3e4")
    assert config.actor_hidden == (64, 64)
    assert config.normalize_reward is False
    assert config.total_steps == 30_000


def test_backend_flag_reaches_the_env():
    config, *_ = train.resolve(
        train.build_parser().parse_args(["--env", "inverted_pendulum", "--backend", "spring"])
    )
    assert config.backend == "spring"
    assert make_env(config)[1].backend == "spring"
    assert make_env(config.replace(backend=None))[1].backend == "generalized"  # the default
    assert parse_override(config, "backend=none").backend is None


def test_help_lists_the_flags(capsys):
    with pytest.raises(SystemExit):
        train.main(["--help"])
    out = capsys.readouterr().out
    for flag in (
        "--env",
        "--variant",
        "--seeds",
        "--total-steps",
        "--eval-every",
        "--out",
        "--preset",
        "--set",
        "--resume",
        "--backend",
    ):
        assert flag in out
