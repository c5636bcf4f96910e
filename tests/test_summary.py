"""The paper's summary protocol (sec. 5): best B evaluations by R̃_π in the last T_B, pooled."""

import numpy as np
import pytest

from std3_jax import summary


def _row(variant, seed, step, ret, per_step, rough=0.1, smooth=-0.05, fft=0.2):
    return dict(
        variant=variant, seed=seed, step=step, eval_return=ret, eval_reward_per_step=per_step,
        eval_roughness=rough, eval_smoothness=smooth, eval_fft_smoothness=fft,
    )  # fmt: skip


def test_evaluations_are_ranked_by_reward_per_step_not_return():
    # An episode that ends early has a lower return but a higher reward per step.
    rows = [
        _row("td3", 0, 100, ret=-50.0, per_step=-5.0),  # outside the last 20 %
        _row("td3", 0, 900, ret=100.0, per_step=2.0, rough=0.4),  # 50 steps, then it ended
        _row("td3", 0, 1000, ret=150.0, per_step=1.0, rough=0.2),  # the full 150 steps
    ]
    result = summary.summarize(rows, ["td3"], [0], total_steps=1000, best=1, last_fraction=0.2)
    td3 = result["variants"]["td3"]
    assert td3["return_mean"] == 100.0 and td3["reward_per_step_mean"] == 2.0
    assert td3["roughness_mean"] == pytest.approx(0.4)
    assert result["protocol"]["ranked_by"] == "eval_reward_per_step"
    idx = summary.best_evaluations(np.array([100, 900, 1000]), np.array([-5, 2, 1]), 1000, 2, 0.2)
    assert idx.tolist() == [1, 2]  # the window holds the last two; the first is left out


def test_pooled_statistics_and_change_vs_td3():
    rows = []
    for seed, (td3_r, c_r) in enumerate([(1.0, 1.5), (3.0, 2.5)]):
        rows.append(_row("td3", seed, 1000, 200 * td3_r, td3_r, rough=0.4, smooth=-0.2, fft=0.3))
        rows.append(_row("std3_c_lin", seed, 1000, 200 * c_r, c_r, rough=0.1, smooth=-0.05))
    result = summary.summarize(rows, ["td3", "std3_c_lin"], [0, 1], 1000, best=5)
    td3, c_lin = result["variants"]["td3"], result["variants"]["std3_c_lin"]
    assert td3["reward_per_step_mean"] == 2.0 and td3["reward_per_step_std"] == 1.0
    assert c_lin["reward_per_step_mean"] == 2.0 and c_lin["reward_per_step_std"] == 0.5
    assert c_lin["roughness_change_pct"] == pytest.approx(-75.0)
    assert c_lin["smoothness_change_pct"] == pytest.approx(75.0)  # (−0.05 + 0.2) / |−0.2|
    assert c_lin["fft_smoothness_change_pct"] == pytest.approx(100 * (0.2 - 0.3) / 0.3)
    assert c_lin["return_std_pct"] == pytest.approx(100 * 100 / 400)
    assert td3["median_seed_return"] == 400.0 and td3["num_points"] == 2


def test_protocol_defaults_and_validation():
    assert summary.default_protocol("pendulum") == (5, 0.2)
    assert summary.default_protocol("highway_driving") == (20, 0.5)
    with pytest.raises(ValueError, match="summary-best"):
        summary.validate_protocol(0, 0.2)
    with pytest.raises(ValueError, match="summary-last"):
        summary.validate_protocol(5, 0.0)
