"""benchmarks/throughput.py --interleave: every variant's chunk timed in turn, each round."""

import json
import sys

import pytest
from _suite import TINY

from benchmarks import throughput


def test_interleaved_rounds_pair_each_variant_with_td3():
    rows = throughput.measure_interleaved(TINY, ["td3", "std3_c_fix"], 2, 3)
    assert [(r["variant"], r["seeds"]) for r in rows] == [("td3", 2), ("std3_c_fix", 2)]
    td3, c_fix = rows
    assert len(td3["chunk_s_per_round"]) == len(c_fix["chunk_s_per_round"]) == 3
    assert td3["overhead_vs_td3_pct_per_round"] == [0.0, 0.0, 0.0]
    paired = [
        round(100 * (c / t - 1), 1)
        for c, t in zip(c_fix["chunk_s_per_round"], td3["chunk_s_per_round"])
    ]
    for got, want in zip(c_fix["overhead_vs_td3_pct_per_round"], paired):
        assert abs(got - want) <= 0.11  # both rounded to 0.1 %
    # Mean rate over the rounds: 2 runs × 100 env steps per chunk.
    mean_s = sum(td3["chunk_s_per_round"]) / 3
    assert sorted(c_fix["overhead_vs_td3_pct_per_round"])[1] == c_fix["overhead_vs_td3_pct"]
    low, high = c_fix["overhead_vs_td3_pct_ci95"]
    rounds = c_fix["overhead_vs_td3_pct_per_round"]
    assert min(rounds) <= low <= c_fix["overhead_vs_td3_pct"] <= high <= max(rounds)
    assert abs(td3["env_steps_per_s"] - 200 / mean_s) <= 0.01 * td3["env_steps_per_s"] + 0.1
    actor_rate = td3["critic_updates_per_s"] / TINY.policy_delay
    assert abs(td3["actor_updates_per_s"] - actor_rate) <= 0.1


def test_one_variant_after_the_other_gives_the_same_fields():
    # td3 at 2 seeds, the program the test above compiled: a hit in the suite's cache.
    row = throughput.measure(TINY, "td3", 2, 2)
    assert row["variant"] == "td3" and row["seeds"] == 2
    assert row["env_steps_per_s"] > 0 and row["compile_s"] > 0
    actor_rate = row["critic_updates_per_s"] / TINY.policy_delay
    assert abs(row["actor_updates_per_s"] - actor_rate) <= 0.1


def _report(overheads: list[float], **config) -> dict:
    rows = [
        {"variant": "td3", "seeds": 1, "overhead_vs_td3_pct_per_round": [0.0] * len(overheads)},
        {
            "variant": "std3_c_fix",
            "seeds": 1,
            "overhead_vs_td3_pct": sorted(overheads)[len(overheads) // 2],
            "overhead_vs_td3_pct_per_round": overheads,
        },
    ]
    return {"config": {"env": "pendulum", **config}, "results": rows}


def test_pool_takes_the_median_of_every_paired_round_of_the_reports():
    result = throughput.pool({"a": _report([1.0, 5.0, 9.0]), "b": _report([2.0, 30.0])})
    (c_fix,) = result["pooled"]  # td3's own rows are left out
    assert c_fix["variant"] == "std3_c_fix" and c_fix["rounds"] == 5
    assert c_fix["overhead_vs_td3_pct"] == 5.0
    assert c_fix["overhead_vs_td3_pct_per_report"] == {"a": 5.0, "b": 30.0}
    low, high = c_fix["overhead_vs_td3_pct_ci95"]
    assert 1.0 <= low <= 5.0 <= high <= 30.0


def test_pool_refuses_reports_of_other_setups_or_without_rounds(monkeypatch, capsys):
    with pytest.raises(ValueError, match="different setups"):
        throughput.pool({"a": _report([1.0, 2.0]), "b": _report([1.0, 2.0], num_envs=4)})
    with pytest.raises(ValueError, match="different setups"):  # no "steps": 1 000
        throughput.pool({"a": _report([1.0, 2.0]), "b": _report([1.0, 2.0], steps=250)})
    both = throughput.pool({"a": _report([1.0, 2.0]), "b": _report([3.0, 4.0], steps=1000)})
    assert both["pooled"][0]["rounds"] == 4
    for malformed in ([], {"config": {}}, {"config": {}, "results": [{"seeds": 1}]}):
        with pytest.raises(ValueError, match="is not a throughput report"):
            throughput.pool({"a": _report([1.0, 2.0]), "x.json": malformed})
    milan = {"processor": "AMD EPYC", "cpu_id": "AuthenticAMD 25/1/1", "cpu_count": 2}
    genoa = {**milan, "cpu_id": "AuthenticAMD 25/17/1"}
    on_milan, on_genoa = _report([1.0, 2.0]), _report([3.0, 4.0])
    on_milan["machine"], on_genoa["machine"] = milan, genoa
    with pytest.raises(ValueError, match="different machines: a: AMD EPYC .AuthenticAMD 25/1/1"):
        throughput.pool({"a": on_milan, "b": on_genoa})
    with pytest.raises(ValueError, match="different machines"):  # b does not say
        throughput.pool({"a": on_milan, "b": _report([3.0, 4.0])})
    assert throughput.pool({"a": on_milan, "b": on_milan})["machine"]["cpu_id"] == milan["cpu_id"]
    sequential = {"config": {}, "results": [{"variant": "std3_c_fix", "seeds": 1}]}
    with pytest.raises(ValueError, match="no report has paired rounds"):
        throughput.pool({"a": sequential})
    monkeypatch.setattr(sys, "argv", ["throughput", "--pool", "/nonexistent.json"])
    with pytest.raises(SystemExit) as stop:
        throughput.main()
    assert stop.value.code == 2
    assert "--pool: cannot read /nonexistent.json" in capsys.readouterr().err


def test_pool_from_the_command_line_also_writes_out(tmp_path, monkeypatch, capsys):
    reports = []
    for name, overheads in (("a.json", [1.0, 5.0, 9.0]), ("b.json", [2.0, 30.0])):
        reports.append(tmp_path / name)
        reports[-1].write_text(json.dumps(_report(overheads)))
    out = tmp_path / "pooled.json"
    argv = ["throughput", "--pool", *map(str, reports), "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    throughput.main()
    written = json.loads(out.read_text())
    assert written == json.loads(capsys.readouterr().out)
    assert written["pooled"][0]["overhead_vs_td3_pct"] == 5.0
