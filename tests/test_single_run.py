"""benchmarks/single_run.py's paired summary and `--pool`, on rows worked out by hand."""

import json

import pytest

from benchmarks import single_run

MACHINE = {"processor": "AMD EPYC", "cpu_id": "AuthenticAMD 25/1/1", "simd": "avx2", "cpu_count": 2}


def row(setting, repeat, wall, train, compile_s, final=(-146.5,), seeds=1):
    return {
        "setting": setting,
        "variant": "td3",
        "seeds": seeds,
        "repeat": repeat,
        "process_wall_s": wall,
        "train_s": train,
        "compile_s": compile_s,
        "final_return": list(final),
    }


def test_each_setting_is_paired_with_the_first_repeat_by_repeat():
    rows = [
        row("default", 0, 100.0, 80.0, 10.0),
        row("one_device", 0, 90.0, 72.0, 12.0),
        row("default", 1, 80.0, 64.0, 10.0),
        row("one_device", 1, 88.0, 72.0, 9.0),
        row("default", 2, 50.0, 40.0, 10.0),  # no one_device row: not a pair
    ]
    (entry,) = single_run.paired(rows, ["default", "one_device"])
    assert entry["setting"] == "one_device" and entry["against"] == "default"
    assert entry["pairs"] == 2
    assert entry["process_wall_ratio_per_pair"] == [0.9, 1.1]
    assert entry["process_wall_ratio"] == pytest.approx(1.0)
    assert entry["train_ratio_per_pair"] == [0.9, 1.125]
    assert entry["train_ratio"] == pytest.approx(1.0125)
    assert entry["compile_ratio_per_pair"] == [1.2, 0.9]
    lo, hi = entry["process_wall_ratio_ci95"]
    assert 0.9 <= lo <= 1.0 <= hi <= 1.1
    assert entry["same_return"] is True


def test_a_different_final_return_is_reported():
    rows = [row("default", 0, 100.0, 80.0, 10.0), row("exact", 0, 180.0, 160.0, 10.0, (-145.3,))]
    (entry,) = single_run.paired(rows, ["default", "exact"])
    assert entry["pairs"] == 1 and entry["process_wall_ratio"] == 1.8
    assert entry["process_wall_ratio_ci95"] is None  # one pair has no interval
    assert entry["same_return"] is False


def test_seed_counts_are_paired_apart_and_a_setting_never_measured_is_left_out():
    rows = [
        row("default", 0, 100.0, 80.0, 10.0),
        row("one_device", 0, 50.0, 40.0, 5.0),
        row("default", 0, 200.0, 160.0, 10.0, seeds=4),
        row("one_device", 0, 300.0, 240.0, 15.0, seeds=4),
    ]
    entries = single_run.paired(rows, ["default", "one_device", "exact"])
    assert [(e["seeds"], e["process_wall_ratio"]) for e in entries] == [(1, 0.5), (4, 1.5)]


def report(rows, machine=MACHINE, total_steps=21000):
    return {"benchmark": "single_run", "total_steps": total_steps, "eval_every": 5000,
            "machine": machine, "rows": rows}  # fmt: skip


def test_pool_pairs_repeats_within_each_report_only():
    first = report([row("default", 0, 100.0, 80.0, 10.0), row("one_device", 0, 90.0, 72.0, 9.0)])
    second = report([row("default", 0, 60.0, 48.0, 10.0), row("one_device", 0, 66.0, 48.0, 11.0)])
    pooled = single_run.pool({"a.json": first, "b.json": second}, ["default", "one_device"])
    (entry,) = pooled["paired"]
    assert entry["pairs"] == 2
    assert entry["process_wall_ratio_per_pair"] == [0.9, 1.1]
    assert pooled["machine"] == MACHINE and pooled["total_steps"] == 21000


@pytest.mark.parametrize(
    "second, message",
    [
        (report([], machine={**MACHINE, "cpu_id": "AuthenticAMD 25/17/0"}), "different machines"),
        (report([], total_steps=10000), "different setups"),
        ({"rows": [{"setting": "default"}]}, "is not a single_run report"),
    ],
)
def test_pool_refuses_reports_of_another_setup_or_machine(second, message):
    first = report([row("default", 0, 100.0, 80.0, 10.0)])
    with pytest.raises(ValueError, match=message):
        single_run.pool({"a.json": first, "b.json": second}, ["default", "one_device"])


def test_the_pool_command_writes_the_summary(tmp_path, capsys, monkeypatch):
    path = tmp_path / "a.json"
    path.write_text(
        json.dumps(
            report([row("default", 0, 100.0, 80.0, 10.0), row("one_device", 0, 80.0, 64.0, 8.0)])
        )
    )
    out = tmp_path / "pool.json"
    monkeypatch.setattr(
        "sys.argv",
        ["single_run", "--pool", str(path), "--settings", "default,one_device", "--out", str(out)],
    )
    single_run.main()
    written = json.loads(out.read_text())
    assert written["paired"][0]["process_wall_ratio"] == 0.8
    assert json.loads(capsys.readouterr().out) == written


def test_the_pool_command_names_a_report_of_another_kind(tmp_path, capsys, monkeypatch):
    path = tmp_path / "peers.json"
    path.write_text(json.dumps({"benchmark": "peers", "rows": [{"peer": "rejax"}]}))
    monkeypatch.setattr("sys.argv", ["single_run", "--pool", str(path)])
    with pytest.raises(SystemExit) as exit_info:
        single_run.main()
    assert exit_info.value.code == 2
    assert f"--pool: {path} is not a single_run report" in capsys.readouterr().err
