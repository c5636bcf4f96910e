"""benchmarks/paper_highway.py end to end at a tiny budget: a piece of each figure trains
(Fig. 6's swept), Fig. 2's policies are driven from the run directory, the figures and
highway.json are written, and Fig. 6's numbers recompute from the committed metrics.csv.

Two of the four pieces train here: each highway piece compiles for 30-40 s, and the other two
driving pieces are the same code with other variants (the λ sweep is tested in test_sweep)."""

import json
import os

import numpy as np
import pytest

from benchmarks import paper_highway as hw
from std3_jax import summary
from std3_jax import sweep as sweep_lib
from std3_jax.rundir import RunDir

TINY = [
    "--seeds", "1", "--total-steps", "150", "--episodes", "2",
    "--set", "episode_length=50", "--set", "warmup_steps=50", "--set", "eval_every=50",
    "--set", "batch_size=16", "--set", "buffer_size=200",
    "--set", "actor_hidden=8,8", "--set", "critic_hidden=8,8",
]  # fmt: skip


@pytest.mark.e2e
def test_tiny_highway_run_writes_both_figures_from_raw_data(tmp_path):
    work, results = str(tmp_path / "work"), str(tmp_path / "results")
    pieces = ["overtaking", "driving_penalty"]  # Fig. 2's, and a swept piece of Fig. 6
    argv = ["--scale", "paper", *TINY, "--pieces", ",".join(pieces)]
    hw.main([*argv, "--work", work, "--results", results])
    base = os.path.join(results, "paper", "highway")
    assert sorted(os.listdir(base)) == sorted(pieces)
    for name in ("fig2.png", "fig6.png"):
        assert os.path.getsize(os.path.join(results, name)) > 10_000
    with open(os.path.join(results, "highway.json")) as f:
        numbers = json.load(f)

    fig2 = numbers["fig2"]
    assert set(fig2["variants"]) == {"td3", "std3_s_lin"}
    for stats in fig2["variants"].values():
        assert stats["episodes"] == 2 and 0 <= stats["collisions"] <= 2
        assert -1.0 <= stats["smoothness_mean"] <= 0.0
    trace = np.asarray(fig2["traces"]["td3"])
    assert trace.ndim == 2 and trace.shape[1] == 2 and 1 <= len(trace) <= 50
    assert np.all(np.abs(trace) <= 1.0)

    fig6 = numbers["fig6"]
    expected = [sweep_lib.label("td3_reward_penalty", {"reward_penalty_weight": w}) for w in hw.W_S]
    assert sorted(fig6) == sorted(expected)
    # The violins' numbers are the highway protocol applied to the committed metrics.csv.
    penalty_dir = os.path.join(base, "driving_penalty")
    spec = RunDir(penalty_dir).read_spec()
    assert spec.sweep == (("reward_penalty_weight", hw.W_S),)
    recomputed = summary.summarize(
        RunDir(penalty_dir).read_metrics(), ["td3_reward_penalty"], [0], 150, 20, 0.5, spec.sweep
    )
    label = sweep_lib.label("td3_reward_penalty", {"reward_penalty_weight": 2.0})
    assert fig6[label]["performance_mean"] == pytest.approx(
        recomputed["variants"][label]["reward_per_step_mean"]
    )
    assert fig6[label]["smoothness_mean"] == pytest.approx(
        recomputed["variants"][label]["smoothness_mean"]
    )
    # Redrawing from the committed results alone gives the same numbers.
    os.remove(os.path.join(results, "highway.json"))
    hw.main(["--scale", "paper", "--figures-only", "--results", results])
    with open(os.path.join(results, "highway.json")) as f:
        assert json.load(f)["fig6"] == fig6


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit):
        hw.parse_args(["--figures", "fig3"])
    with pytest.raises(SystemExit):
        hw.parse_args(["--episodes", "0"])
    with pytest.raises(SystemExit, match="2"):
        hw.parse_args(["--figures", "fig2", "--pieces", "driving_td3"])  # a fig6 piece


def test_a_bad_name_is_refused_with_the_valid_ones(capsys):
    for argv in (["--pieces", "driving_x"], ["--pieces", " , "], ["--figures", ","]):
        with pytest.raises(SystemExit):
            hw.parse_args(argv)
        valid = "fig2, fig6" if argv[0] == "--figures" else ", ".join(p.name for p in hw.PIECES)
        assert f"the valid ones are {valid}" in capsys.readouterr().err


def test_fig6_tick_labels_are_short():
    assert hw.tick_label("td3") == "TD3"
    assert hw.tick_label("td3_reward_penalty[reward_penalty_weight=0.5]") == "penalty w_S=0.5"
    assert hw.tick_label("std3_c_lin[lin_max_weight=1]") == "C,lin λ_M=1"
    assert hw.tick_label("std3_s_lin[lin_max_weight=0.1,tau=0.01]") == "S,lin λ_M=0.1 tau=0.01"


def test_pieces_selects_within_the_figures():
    assert [p.name for p in hw.parse_args([]).pieces] == [p.name for p in hw.PIECES]
    args = hw.parse_args(["--pieces", "driving_lin, driving_td3"])
    assert [p.name for p in args.pieces] == ["driving_td3", "driving_lin"]  # PIECES' order


RESULTS = os.path.join(os.path.dirname(__file__), os.pardir, "results", "cpu", "highway")


@pytest.mark.parametrize("piece", hw.PIECES, ids=lambda p: p.name)
def test_the_cpu_scale_is_the_config_of_its_committed_results(piece):
    """`--scale cpu` (the quick preset) still builds the config each committed piece ran."""
    path = os.path.join(RESULTS, piece.name)
    if not os.path.exists(os.path.join(path, "config.json")):
        pytest.skip(f"{piece.name} has no committed results yet")
    committed = RunDir(path).read_spec().config
    assert hw.piece_config(piece, hw.parse_args(["--scale", "cpu"])) == committed
