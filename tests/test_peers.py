"""benchmarks/peers.py keeps every measured row in --out, also when it is interrupted."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from benchmarks import peers


def _row(name: str, seeds: int) -> dict:
    return {"peer": name, "seeds": seeds, "wall_s": 10.0 * seeds, "steady_env_steps_per_s": 100.0}


def test_an_interrupted_run_keeps_its_rows(monkeypatch, tmp_path):
    out = tmp_path / "peers.json"
    monkeypatch.setattr(
        sys, "argv", ["peers", "--seeds", "1,2,4", "--sb3-threads", "1", "--out", str(out)]
    )
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda extra: None)

    def fake_peer(name: str, seeds: int, total_steps: int, **_: int) -> dict:
        if seeds == 4:
            raise KeyboardInterrupt  # the user stops it during the 4-seed rows
        return _row(name, seeds)

    monkeypatch.setattr(peers, "peer", fake_peer)
    monkeypatch.setattr(peers, "ours", lambda v, s, t: _row(f"std3-jax {v}", s))
    with pytest.raises(KeyboardInterrupt):
        peers.main()
    report = json.loads(out.read_text())
    assert report["complete"] is False
    assert [r["peer"] for r in report["rows"]] == [
        "rejax", "sbx", "sb3", "std3-jax td3", "std3-jax std3_c_fix"
    ]  # fmt: skip
    assert [(r["peer"], r["seeds"]) for r in report["seed_scaling"]] == [
        ("rejax", 2), ("std3-jax td3", 2)
    ]  # fmt: skip
    assert report["ratios_ours_over_peer"]["std3-jax td3 / sbx"] == {
        "steady": 1.0, "wall": 1.0, "steady_per_repeat": [1.0], "wall_per_repeat": [1.0],
        "steady_ci95": None, "wall_ci95": None,
    }  # fmt: skip


def test_a_finished_run_is_marked_complete(monkeypatch, tmp_path):
    out = tmp_path / "peers.json"
    monkeypatch.setattr(
        sys, "argv", ["peers", "--seeds", "1,2", "--sb3-threads", "1", "--out", str(out)]
    )
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda extra: None)
    monkeypatch.setattr(peers, "peer", lambda n, s, t, **_: _row(n, s))
    monkeypatch.setattr(peers, "ours", lambda v, s, t: _row(f"std3-jax {v}", s))
    peers.main()
    report = json.loads(out.read_text())
    assert report["complete"] is True and len(report["seed_scaling"]) == 2


def test_repeats_alternate_the_one_seed_rows_and_take_median_ratios(monkeypatch, tmp_path):
    """Three repeats: the five rows three times, in turn; the ratio is the median of the
    paired ones."""
    out = tmp_path / "peers.json"
    argv = ["peers", "--seeds", "1", "--repeats", "3", "--sb3-threads", "1", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda extra: None)
    walls = iter([30.0, 20.0, 40.0])  # rejax's wall time in each repeat

    def fake_peer(name: str, seeds: int, total_steps: int, **_: int) -> dict:
        return {**_row(name, seeds), "wall_s": next(walls) if name == "rejax" else 10.0}

    monkeypatch.setattr(peers, "peer", fake_peer)
    monkeypatch.setattr(peers, "ours", lambda v, s, t: _row(f"std3-jax {v}", s))
    peers.main()
    report = json.loads(out.read_text())
    order = [(r["peer"], r["repeat"]) for r in report["rows"]]
    names = ["rejax", "sbx", "sb3", "std3-jax td3", "std3-jax std3_c_fix"]
    assert order == [(n, k) for k in range(3) for n in names]
    rejax = report["ratios_ours_over_peer"]["std3-jax td3 / rejax"]
    assert rejax["wall_per_repeat"] == [3.0, 2.0, 4.0] and rejax["wall"] == 3.0


def _pass(rejax_wall: float, c_fix_steady: float, repeat: int) -> list[dict]:
    rows = [{**_row(n, 1), "repeat": repeat} for n in ("rejax", "sbx", "sb3", "std3-jax td3")]
    rows[0]["wall_s"] = rejax_wall
    c_fix = {**_row("std3-jax std3_c_fix", 1), "steady_env_steps_per_s": c_fix_steady}
    return [*rows, {**c_fix, "repeat": repeat}]


def test_pool_takes_every_complete_repeat_as_a_pass_and_the_median_over_them(tmp_path):
    """Two reports: three complete passes (an interrupted repeat is left out); the pooled
    ratios are the medians of the per-pass ratios."""
    first = {"rows": _pass(30.0, 90.0, 0) + _pass(20.0, 100.0, 1)}
    interrupted = {"rows": _pass(15.0, 80.0, 0) + _pass(99.0, 99.0, 1)[:3]}
    result = peers.pool({"a.json": first, "b.json": interrupted})
    assert [(p["report"], p["repeat"]) for p in result["passes"]] == [
        ("a.json", 0), ("a.json", 1), ("b.json", 0)
    ]  # fmt: skip
    assert [p["wall_vs_rejax"] for p in result["passes"]] == [3.0, 2.0, 1.5]
    assert result["medians"]["wall_vs_rejax"] == 2.0
    assert result["medians"]["wall_vs_sb3"] == 1.0
    assert result["medians"]["c_fix_steady_over_td3"] == 0.9
    # The median of three resampled passes is one of them: its interval lies within them.
    low, high = result["medians_ci95"]["wall_vs_rejax"]
    assert 1.5 <= low <= 2.0 <= high <= 3.0 and result["medians_ci95"]["wall_vs_sb3"] == [1, 1]
    with pytest.raises(ValueError, match="no report"):
        peers.pool({"b.json": {"rows": _pass(1.0, 1.0, 0)[:4]}})
    on_another_box = {**first, "machine": {"processor": "Intel(R) Xeon(R) Processor"}}
    with pytest.raises(ValueError, match="different machines"):
        peers.pool({"a.json": first, "x.json": on_another_box})
    # The XLA:CPU flags choose the dots' kernels: passes of other flags make no median, and a
    # report from before they were recorded pools only with its kind.
    eigen = ["--xla_cpu_experimental_ynn_fusion_type="]
    ynnpack = ["--xla_cpu_experimental_ynn_fusion_type=LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"]
    with pytest.raises(ValueError, match="different XLA:CPU flags: a.json: not recorded; x.json"):
        peers.pool({"a.json": first, "x.json": {**first, "xla_cpu_flags": eigen}})
    with pytest.raises(ValueError, match="different XLA:CPU flags"):
        peers.pool(
            {"a": {**first, "xla_cpu_flags": ynnpack}, "b": {**first, "xla_cpu_flags": eigen}}
        )
    same = peers.pool(
        {"a": {**first, "xla_cpu_flags": eigen}, "b": {**first, "xla_cpu_flags": eigen}}
    )
    assert same["xla_cpu_flags"] == eigen and result["xla_cpu_flags"] is None
    throughput_report = {"config": {}, "results": [{"variant": "td3", "seeds": 1}]}
    no_wall = {"rows": [{k: v for k, v in _row("rejax", 1).items() if k != "wall_s"}]}
    bad_scaling = {**first, "seed_scaling": [{"peer": "rejax", "seeds": 4}]}
    for malformed in ([], throughput_report, {"rows": [{"peer": "rejax"}]}, no_wall, bad_scaling):
        with pytest.raises(ValueError, match="x.json is not a peers report"):
            peers.pool({"a.json": first, "x.json": malformed})


def test_pool_refuses_an_unreadable_report_in_one_line(monkeypatch, tmp_path, capsys):
    missing = str(tmp_path / "missing.json")
    monkeypatch.setattr(sys, "argv", ["peers", "--pool", missing])
    with pytest.raises(SystemExit) as stop:
        peers.main()
    assert stop.value.code == 2
    assert f"--pool: cannot read {missing}" in capsys.readouterr().err


def test_scaling_repeats_alternate_the_scaling_rows_and_pool_with_their_pairs(
    monkeypatch, tmp_path
):
    """Two rounds of the 4-seed rows, in turn; the ratio is the median of the paired ones,
    and --pool takes each round (and an old report's unnumbered row) as one pass."""
    out = tmp_path / "peers.json"
    argv = ["peers", "--seeds", "1,4", "--scaling-repeats", "2", "--sb3-threads", "1"]
    argv += ["--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda extra: None)
    walls = iter([80.0, 60.0])  # rejax's 4-seed wall time in each round

    def fake_peer(name: str, seeds: int, total_steps: int, **_: int) -> dict:
        row = _row(name, seeds)
        return {**row, "wall_s": next(walls)} if seeds == 4 else row

    monkeypatch.setattr(peers, "peer", fake_peer)
    monkeypatch.setattr(peers, "ours", lambda v, s, t: _row(f"std3-jax {v}", s))
    peers.main()
    report = json.loads(out.read_text())
    order = [(r["peer"], r["seeds"], r["repeat"]) for r in report["seed_scaling"]]
    assert order == [(n, 4, k) for k in range(2) for n in ("rejax", "std3-jax td3")]
    four = report["scaling_ratios"]["4 seeds"]
    assert four["wall_per_repeat"] == [2.0, 1.5] and four["wall"] == 1.75
    assert four["wall_ci95"] == [1.5, 2.0]
    old = {  # an earlier report on this machine and flags, from before rows were numbered
        "machine": report["machine"],
        "xla_cpu_flags": report["xla_cpu_flags"],
        "rows": _pass(10.0, 100.0, 0),
        "seed_scaling": [_row("rejax", 4), _row("std3-jax td3", 4)],
    }
    pooled = peers.pool({"new.json": report, "old.json": old})["scaling_vs_rejax"]
    assert pooled["4 seeds"]["wall_per_repeat"] == [2.0, 1.5, 1.0]
    assert pooled["4 seeds"]["wall"] == 1.5
    assert "2 seeds" not in pooled


def test_scaling_repeats_below_one_are_refused(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["peers", "--scaling-repeats", "0"])
    with pytest.raises(SystemExit) as stop:
        peers.main()
    assert stop.value.code == 2
    assert "--scaling-repeats must be >= 1, got 0" in capsys.readouterr().err


def test_the_peers_venv_gets_the_accelerator_jax_at_its_own_version(monkeypatch, tmp_path):
    """An existing venv is kept; --peers-jax-extra adds jax[EXTRA] pinned to its jax."""
    python = tmp_path / "python"
    python.write_text("")
    monkeypatch.setattr(peers, "PEERS_PYTHON", str(python))
    commands = []

    def fake_run(command, **kwargs):
        commands.append(command)
        return subprocess.CompletedProcess(command, 0, stdout="0.10.2\n", stderr="")

    monkeypatch.setattr(peers.subprocess, "run", fake_run)
    peers.ensure_peers_venv(None)
    assert commands == []  # nothing to install
    peers.ensure_peers_venv("cuda12")
    assert commands[-1] == [str(python), "-m", "pip", "install", "-q", "jax[cuda12]==0.10.2"]
    assert len(commands) == 2  # the version query, then the install


def test_a_bad_jax_extra_is_refused_before_anything_installs(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["peers", "--peers-jax-extra", "cuda12; rm -rf"])
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda extra: pytest.fail("installed"))
    with pytest.raises(SystemExit) as stop:
        peers.main()
    assert stop.value.code == 2
    assert "--peers-jax-extra must be pip extras" in capsys.readouterr().err


def test_a_peer_is_timed_as_a_whole_process_as_ours_is(monkeypatch, tmp_path):
    """peer() keeps the worker's own wall time (agent creation to the end of training) and
    adds the process's, imports included, timed from the parent; the ratios then give both,
    and --pool takes process_wall over the passes that have it."""
    worker = tmp_path / "worker.py"  # a peer whose own clock says it trained for 0.1 s
    row = {"peer": "rejax", "seeds": 1, "wall_s": 0.1, "steady_env_steps_per_s": 100.0}
    worker.write_text(
        "import json, os, tempfile\n"
        "os.makedirs(os.path.join(tempfile.gettempdir(), 'SB3-log'))\n"  # as SB3's logger does
        f"print(json.dumps({{**{row!r}, 'tmp': tempfile.gettempdir()}}))\n"
    )
    monkeypatch.setattr(peers, "PEERS_PYTHON", sys.executable)
    monkeypatch.setattr(peers, "PEER_WORKER", str(worker))
    clock = iter([100.0, 100.5])  # the parent's clock around the worker's whole process
    monkeypatch.setattr(peers.time, "perf_counter", lambda: next(clock))
    measured = peers.peer("rejax", 1, 100)
    assert not os.path.exists(measured.pop("tmp"))  # the worker's temporary files are gone
    assert measured["wall_s"] == 0.1 and measured["process_wall_s"] == 0.5
    ours = {**_row("std3-jax td3", 1), "process_wall_s": 10.0}
    theirs = {**_row("rejax", 1), "wall_s": 12.0, "process_wall_s": 15.0}
    assert peers.paired(ours, theirs) == {"wall": 1.2, "steady": 1.0, "process_wall": 1.5}
    assert "process_wall" not in peers.paired(_row("std3-jax td3", 1), theirs)
    old = {"rows": _pass(20.0, 100.0, 0)}
    new = {"rows": [{**r, "process_wall_s": 2 * r["wall_s"]} for r in _pass(30.0, 100.0, 0)]}
    pooled = peers.pool({"old.json": old, "new.json": new})
    assert [p["wall_vs_rejax"] for p in pooled["passes"]] == [2.0, 3.0]
    assert pooled["medians"]["wall_vs_rejax"] == 2.5
    assert pooled["medians"]["process_wall_vs_rejax"] == 3.0  # the new pass alone
    summary = peers.summarize([peers.paired(ours, theirs)] * 2)
    assert summary["process_wall_per_repeat"] == [1.5, 1.5]
    older = {"wall": 1.0, "steady": 1.0}  # a pass from before process_wall_s existed
    mixed = peers.summarize([peers.paired(ours, theirs), older])
    assert mixed["wall_per_repeat"] == [1.2, 1.0] and mixed["process_wall_per_repeat"] == [1.5]
    assert "process_wall" not in peers.summarize([older, older])


def test_sb3_threads_add_a_row_per_thread_count_paired_with_ours(monkeypatch, tmp_path):
    """--sb3-threads 1,2: SB3 twice per repeat, one torch thread (the row "sb3", as in every
    earlier report) and two ("sb3 2 threads"), each paired with our td3; --pool still finds
    the five rows it pools."""
    out = tmp_path / "peers.json"
    argv = ["peers", "--seeds", "1", "--sb3-threads", "1,2", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda extra: None)
    asked = []

    def fake_peer(name: str, seeds: int, total_steps: int, **kwargs: int) -> dict:
        asked.append((name, kwargs))
        threads = kwargs.get("torch_threads")
        row = _row(peers.sb3_row(threads) if threads else name, seeds)
        return {**row, "wall_s": 30.0 if threads == 2 else row["wall_s"]}

    monkeypatch.setattr(peers, "peer", fake_peer)
    monkeypatch.setattr(peers, "ours", lambda v, s, t: _row(f"std3-jax {v}", s))
    peers.main()
    report = json.loads(out.read_text())
    assert asked == [
        ("rejax", {"torch_threads": None}), ("sbx", {"torch_threads": None}),
        ("sb3", {"torch_threads": 1}), ("sb3", {"torch_threads": 2}),
    ]  # fmt: skip
    assert report["sb3_torch_threads"] == [1, 2]
    assert [r["peer"] for r in report["rows"]][2:4] == ["sb3", "sb3 2 threads"]
    ratios = report["ratios_ours_over_peer"]
    assert ratios["std3-jax td3 / sb3"]["wall"] == 1.0
    assert ratios["std3-jax td3 / sb3 2 threads"]["wall"] == 3.0
    pooled = peers.pool({"new.json": report})
    assert len(pooled["passes"]) == 1
    assert pooled["medians"]["wall_vs_sb3"] == 1.0
    assert pooled["medians"]["wall_vs_sb3 2 threads"] == 3.0


def test_sb3_trains_at_one_thread_and_at_torchs_default_unless_told(monkeypatch):
    """--sb3-threads' default: 1, then one per core (torch's own default), once each."""
    monkeypatch.setattr(peers.os, "cpu_count", lambda: 4)
    assert peers.default_sb3_threads() == "1,4"
    monkeypatch.setattr(peers.os, "cpu_count", lambda: 1)
    assert peers.default_sb3_threads() == "1"


def test_the_worker_hands_sb3_its_thread_count_and_refuses_none(monkeypatch, tmp_path):
    """peer() passes --torch-threads to the worker and names the row after it; the worker
    refuses a count below one before it imports anything."""
    worker = tmp_path / "worker.py"  # prints the arguments it was given, as a row
    worker.write_text(
        "import json, sys\n"
        "print(json.dumps({'peer': 'sb3', 'seeds': 1, 'wall_s': 1.0, 'argv': sys.argv[1:],"
        " 'steady_env_steps_per_s': 1.0}))\n"
    )
    monkeypatch.setattr(peers, "PEERS_PYTHON", sys.executable)
    monkeypatch.setattr(peers, "PEER_WORKER", str(worker))
    row = peers.peer("sb3", 1, 100, torch_threads=2)
    assert row["peer"] == "sb3 2 threads"
    assert row["argv"] == ["sb3", "--seeds", "1", "--torch-threads", "2", "--total-steps", "100"]
    assert peers.peer("sb3", 1, 100)["peer"] == "sb3"
    with pytest.raises(ValueError, match="torch_threads is SB3's, not rejax's"):
        peers.peer("rejax", 1, 100, torch_threads=2)
    real_worker = os.path.join(os.path.dirname(peers.__file__), "_peer_worker.py")
    refused = subprocess.run(
        [sys.executable, real_worker, "sb3", "--torch-threads", "0"],
        capture_output=True,
        text=True,
    )
    assert refused.returncode == 2
    assert "--torch-threads must be >= 1, got 0" in refused.stderr
    not_sb3 = [sys.executable, real_worker, "sbx", "--torch-threads", "2"]
    refused = subprocess.run(not_sb3, capture_output=True, text=True)
    assert refused.returncode == 2 and "--torch-threads is SB3's, not sbx's" in refused.stderr
