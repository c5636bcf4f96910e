"""benchmarks/peers_sac.py: the spread test's arithmetic, the summary, and a run's rows."""

from __future__ import annotations

import json
import math
import sys

import pytest

from benchmarks import peers, peers_sac


def test_the_spread_test_is_twice_the_standard_error_of_the_difference():
    result = peers_sac.spread_test([1.0, 2.0, 3.0], [2.0, 3.0, 4.0])
    se = math.sqrt(1 / 3 + 1 / 3)  # both sample variances are 1
    assert result["mean_diff"] == -1.0 and result["se_diff"] == round(se, 2)
    assert result["threshold"] == round(2 * se, 2) and result["z"] == round(-1 / se, 2)
    assert result["within"] is True
    assert peers_sac.spread_test([10.0, 11.0, 12.0], [0.0, 1.0, 2.0])["within"] is False
    assert peers_sac.spread_test([1.0], [2.0, 3.0]) is None  # no spread with one seed


def _sbx(seed: int, total_steps: int) -> dict:
    return {
        "peer": peers_sac.SBX,
        "seed": seed,
        "wall_s": 100.0,
        "process_wall_s": 110.0,
        "steady_env_steps_per_s": 200.0 + seed,
        "process_env_steps_per_s": total_steps / 110.0,
        "final_return": [-150.0 - 10 * seed],
    }


def _ours(variant: str, seeds: int, total_steps: int, eval_every: int) -> dict:
    return {
        "peer": peers_sac.our_row(variant),
        "variant": variant,
        "seeds": seeds,
        "process_wall_s": 66.0,
        "steady_env_steps_per_s": 1200.0,
        "steady_env_steps_per_s_per_seed": 1200.0 / seeds,
        "final_return": [-160.0, -150.0, -170.0][:seeds],
    }


def test_a_run_measures_sbx_seed_by_seed_then_ours_and_compares(monkeypatch, tmp_path):
    out = tmp_path / "peers_sac.json"
    monkeypatch.setattr(sys, "argv", ["peers_sac", "--variants", "sac", "--out", str(out)])
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda *a: None)
    monkeypatch.setattr(peers_sac, "sbx_row", _sbx)
    monkeypatch.setattr(peers_sac, "ours", _ours)
    peers_sac.main()
    report = json.loads(out.read_text())
    assert report["complete"] is True
    assert [(r["peer"], r.get("seed")) for r in report["rows"]] == [
        ("sbx sac", 0), ("sbx sac", 1), ("sbx sac", 2), ("std3-jax sac", None)
    ]  # fmt: skip
    config = report["our_configs"]["sac"]  # the CLI's config of the setup: the --set's took
    assert (config["algorithm"], config["policy_delay"], config["actor_hidden"]) == (
        "sac", 1, [400, 300]
    )  # fmt: skip
    summary = report["summary"]
    assert summary["sbx"]["final_return"] == [-150.0, -160.0, -170.0]
    assert summary["sbx"]["mean"] == -160.0 and summary["sbx"]["std"] == 10.0
    assert summary["sbx"]["steady_env_steps_per_s_mean"] == 201.0
    ours = summary["std3-jax sac"]
    assert ours["mean"] == -160.0 and ours["spread_test"]["within"] is True
    assert ours["speed"] == {
        "per_seed_steady": round(400 / 201, 2),
        "all_seeds_steady": round(1200 / 201, 2),
        "all_seeds_process_wall": 5.0,  # 3 × 110 s of sbx against 66 s of ours
    }


def test_a_setup_our_cli_refuses_stops_before_the_peers_venv(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["peers_sac", "--total-steps", "20500"])
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda *a: pytest.fail("installed peers"))
    with pytest.raises(SystemExit) as exit_info:
        peers_sac.main()
    assert exit_info.value.code == 2
    assert "must be a multiple of" in capsys.readouterr().err
