"""Sweeps as vmap axes: parsing and refusals, one compile for a grid, a swept run equal to
the same settings alone, the metrics columns, the summary per point, the CLI and resume."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _suite import TINY, TINY_FLAGS

from std3_jax import experiment, summary
from std3_jax import sweep as sweep_lib
from std3_jax.errors import ConfigError
from std3_jax.policy import load_policy

GRID = {"lin_max_weight": [0.1, 0.8], "f_p1": [0.3, 0.6]}


def test_parse_and_points() -> None:
    sweep = sweep_lib.parse_sweep(["lin_max_weight=0.1,0.8", "f_p1=0.3, 0.6"])
    assert sweep == (("lin_max_weight", (0.1, 0.8)), ("f_p1", (0.3, 0.6)))
    assert sweep_lib.as_sweep(GRID) == sweep
    assert sweep_lib.points(sweep) == [
        {"lin_max_weight": 0.1, "f_p1": 0.3},
        {"lin_max_weight": 0.1, "f_p1": 0.6},
        {"lin_max_weight": 0.8, "f_p1": 0.3},
        {"lin_max_weight": 0.8, "f_p1": 0.6},
    ]
    assert sweep_lib.points(()) == [{}]
    assert (
        sweep_lib.label("std3_s_lin", {"lin_max_weight": 0.4}) == "std3_s_lin[lin_max_weight=0.4]"
    )
    assert sweep_lib.label("td3", {}) == "td3"
    # Distinct values get distinct labels, however many digits they share.
    assert sweep_lib.label("td3", {"tau": 1.0}) == "td3[tau=1]"
    assert sweep_lib.label("td3", {"tau": 1e-6}) == "td3[tau=1e-06]"
    close = [sweep_lib.label("td3", {"tau": v}) for v in (0.1234567, 0.1234568)]
    assert close[0] != close[1]


@pytest.mark.parametrize(
    "specs, message",
    [
        (["batch_size=32,64"], "'batch_size' is static"),
        (["actor_hidden=64"], "'actor_hidden' is static"),
        (["lambda=0.1"], "'lambda' is unknown; sweepable keys are: actor_lr, critic_lr, gamma"),
        (["schedule=0,1"], "chosen by --variant"),
        (["gamma=0.9,0.9"], "listed twice"),
        (["gamma=0.9,high"], "values must be numbers"),
        (["gamma"], "expects KEY=V1,V2"),
        (["gamma=0.9", "gamma=0.8"], "given twice"),
    ],
)
def test_bad_sweeps_are_refused_with_the_reason(specs, message) -> None:
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
        sweep_lib.parse_sweep(specs)


def test_an_out_of_range_value_is_refused_before_compiling(tmp_path) -> None:
    with pytest.raises(ConfigError, match="gamma"):
        experiment.prepare(TINY, "td3", 1, str(tmp_path / "x"), sweep={"gamma": [0.9, 1.5]})
    assert not os.path.exists(tmp_path / "x")


def test_a_grid_compiles_once_and_each_point_equals_its_settings_alone(tmp_path, monkeypatch):
    traces = []
    original = experiment.train_round

    def counted(setup, state):
        traces.append(1)
        return original(setup, state)

    monkeypatch.setattr(experiment, "train_round", counted)
    swept_dir = str(tmp_path / "swept")
    result = experiment.run(
        experiment.prepare(TINY, "std3_s_lin", 2, swept_dir, sweep=GRID),
        progress=False,
        make_plots=False,
    )
    assert len(traces) == 1  # 2 × 2 points × 2 seeds = 8 runs, one compiled chunk program
    rows = experiment.read_metrics(os.path.join(swept_dir, "metrics.csv"))
    assert len(rows) == 8 * 2
    with open(os.path.join(swept_dir, "metrics.csv")) as f:
        assert f.readline().startswith("step,variant,seed,lin_max_weight,f_p1,eval_return")
    labels = [sweep_lib.label("std3_s_lin", p) for p in sweep_lib.points(sweep_lib.as_sweep(GRID))]
    assert list(result["variants"]) == labels
    stats = result["variants"][labels[2]]
    assert (stats["variant"], stats["lin_max_weight"], stats["f_p1"]) == ("std3_s_lin", 0.8, 0.3)
    # λ_M differs between points: the λ_s in force at the end differs too.
    final = {
        sweep_lib.row_label(r, ("lin_max_weight", "f_p1")): r for r in rows if r["step"] == 700
    }
    assert final[labels[0]]["smoothing_weight"] != final[labels[2]]["smoothing_weight"]

    point = {"lin_max_weight": 0.8, "f_p1": 0.3}
    alone_dir = str(tmp_path / "alone")
    # exact: 2 runs on 2 devices would otherwise be 1 per device, an unbatched program
    experiment.run(
        experiment.prepare(TINY.replace(**point), "std3_s_lin", 2, alone_dir, exact=True),
        progress=False,
        make_plots=False,
    )
    alone = experiment.read_metrics(os.path.join(alone_dir, "metrics.csv"))
    mine = [r for r in rows if r["lin_max_weight"] == 0.8 and r["f_p1"] == 0.3]
    assert len(mine) == len(alone) == 4
    for a, b in zip(alone, mine):
        for key in experiment.METRIC_COLUMNS:
            assert a[key] == b[key], key  # bit for bit
    obs = jnp.array([0.3, -0.9, 1.7])
    for seed in (0, 1):
        np.testing.assert_array_equal(
            load_policy(alone_dir, "std3_s_lin", seed)(obs),
            load_policy(swept_dir, labels[2], seed)(obs),
        )
    with pytest.raises(ValueError, match="several variants"):
        load_policy(swept_dir)


def _rows(variant, w, base, steps=(100, 200)):
    return [
        {
            "step": step,
            "variant": variant,
            "seed": 0,
            "reward_penalty_weight": w,
            "eval_return": base,
            "eval_reward_per_step": base / 200,
            "eval_roughness": 0.1,
            "eval_smoothness": -0.1,
            "eval_fft_smoothness": 1.0,
        }
        for step in steps
    ]


def test_summary_compares_each_point_with_td3() -> None:
    """TD3 ignores w_S, so a w_S sweep trains it once (NaN in its w_S column); each
    penalty point is compared with that one TD3."""
    rows = _rows("td3", float("nan"), -100.0)
    rows += _rows("td3_reward_penalty", 0.5, -120.0) + _rows("td3_reward_penalty", 1.0, -150.0)
    sweep = (("reward_penalty_weight", (0.5, 1.0)),)
    variants = ["td3", "td3_reward_penalty"]
    result = summary.summarize(rows, variants, [0], 200, 1, 1.0, sweep)
    assert list(result["variants"]) == [
        "td3",
        "td3_reward_penalty[reward_penalty_weight=0.5]",
        "td3_reward_penalty[reward_penalty_weight=1]",
    ]
    penalty = result["variants"]["td3_reward_penalty[reward_penalty_weight=1]"]
    assert penalty["return_mean"] == -150.0
    assert penalty["return_change_pct"] == pytest.approx(-50.0)
    assert result["sweep"] == {"reward_penalty_weight": [0.5, 1.0]}
    table = summary.format_table(result, "highway_driving")
    assert "td3_reward_penalty[reward_penalty_weight=0.5]" in table


def test_a_variant_is_trained_once_per_setting_it_reads() -> None:
    from std3_jax.variants import get_variant

    sweep = sweep_lib.as_sweep({"lin_max_weight": [0.2, 0.4], "reward_penalty_weight": [1.0, 2.0]})
    counts = {
        name: len(sweep_lib.variant_points(sweep, get_variant(name)))
        for name in ("td3", "td3_reward_penalty", "std3_s_lin", "std3_c_fix", "std3_c_adapt")
    }
    assert counts == {
        "td3": 1,
        "td3_reward_penalty": 2,
        "std3_s_lin": 2,
        "std3_c_fix": 1,
        "std3_c_adapt": 1,
    }
    both = sweep_lib.as_sweep({"gamma": [0.9, 0.99], "lin_max_weight": [0.2, 0.4]})
    assert sweep_lib.variant_points(both, get_variant("td3")) == [{"gamma": 0.9}, {"gamma": 0.99}]


def test_cli_sweep_and_resume(tmp_path) -> None:
    from std3_jax import train

    out = str(tmp_path / "cli")
    argv = [*TINY_FLAGS, "--variant", "td3", "--seeds", "1", "--sweep", "tau=0.005,0.01"]
    argv += ["--out", out]
    assert train.main(argv) == 0
    with open(os.path.join(out, "config.json")) as f:
        meta = json.load(f)
    assert meta["sweep"] == [["tau", [0.005, 0.01]]]
    assert [r["tau"] for r in meta["runs"]] == [0.005, 0.01]
    assert train.main(["--resume", out, "--total-steps", "800", "--no-progress"]) == 0
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    assert sorted({(r["tau"], r["step"]) for r in rows})[-1] == (0.01, 800)
    assert train.main(["--resume", out, "--sweep", "tau=0.1"]) == 2
    assert train.main(["--sweep", "batch_size=1,2", "--out", str(tmp_path / "bad")]) == 2


def test_learning_rates_are_swept_through_the_optimiser_state(tmp_path) -> None:
    """actor_lr / critic_lr are traced (optax.inject_hyperparams): a grid over them is one
    program, each run's Adam state holds its own η, and η changes what is learned."""
    from std3_jax import trainer
    from std3_jax.variants import make_hyperparams

    setup = trainer.make_setup(TINY)
    fast = make_hyperparams(TINY.replace(actor_lr=3e-3, critic_lr=2e-3), "td3")
    state = trainer.init(setup, jax.random.PRNGKey(0), fast)
    assert float(state.actor_opt_state.hyperparams["learning_rate"]) == pytest.approx(3e-3)
    assert float(state.critic_opt_state.hyperparams["learning_rate"]) == pytest.approx(2e-3)
    out = str(tmp_path / "lr")
    experiment.run(
        experiment.prepare(TINY, "td3", 1, out, sweep={"critic_lr": [1e-3, 1e-2]}),
        progress=False,
        make_plots=False,
    )
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    by_lr = {r["critic_lr"]: r["critic_loss"] for r in rows if r["step"] == 700}
    assert set(by_lr) == {1e-3, 1e-2} and by_lr[1e-3] != by_lr[1e-2]


def test_td3_beside_a_lambda_sweep_is_trained_once(tmp_path) -> None:
    out = str(tmp_path / "once")
    sweep = {"lin_max_weight": [0.1, 0.8]}
    prepared = experiment.prepare(TINY, "td3,std3_s_lin", 1, out, sweep=sweep)
    result = experiment.run(prepared, progress=False, make_plots=False)
    assert list(result["variants"]) == [
        "td3", "std3_s_lin[lin_max_weight=0.1]", "std3_s_lin[lin_max_weight=0.8]"
    ]  # fmt: skip
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    assert len(rows) == 3 * 2
    assert all(np.isnan(r["lin_max_weight"]) for r in rows if r["variant"] == "td3")
    lin = result["variants"]["std3_s_lin[lin_max_weight=0.8]"]
    expected = 100 * (lin["roughness_mean"] / result["variants"]["td3"]["roughness_mean"] - 1)
    assert lin["roughness_change_pct"] == pytest.approx(expected)
