"""benchmarks/compile_time.py: the programs' compile figures and the paired option sets."""

import sys

import pytest

from benchmarks import compile_time
from std3_jax.config import TrainConfig

TINY = TrainConfig(
    total_steps=400, warmup_steps=100, eval_every=100, batch_size=8, buffer_size=400,
    actor_hidden=(8,), critic_hidden=(8,), eval_episodes=2, episode_length=20,
    normalize_obs=False, normalize_reward=False, use_smoothing=False,
)  # fmt: skip


def test_each_program_is_compiled_and_counted():
    rows = compile_time.measure_programs(TINY, "td3", ["init", "training_step"])
    assert [r["program"] for r in rows] == ["init", "training_step"]
    for row in rows:
        assert row["compile_s"] > 0 and row["compile_cpu_s"] > 0 and row["trace_lower_s"] > 0
        assert row["fusions"] > 0


def test_an_option_set_is_paired_with_the_default_round_by_round():
    no_options = {"no_options": {}, "again": {}}  # the default program against itself
    row, again = compile_time.measure_options(TINY, "td3", no_options, rounds=3)
    for measured in (row, again):  # each side compiled twice (A B B A), after a warm-up
        each = measured["compile_s_each"]
        assert len(each["default"]) == len(each[measured["options"]]) == 2
        assert min(each["default"]) <= measured["compile_s"]["default"] <= max(each["default"])
        assert min(each["default"]) > 0.01  # compiled each time, not taken from a cache
    assert row["same_parameters_after_a_chunk"] and row["largest_parameter_difference"] == 0
    per_round = row["chunk_time_over_default_per_round"]
    assert len(per_round) == 3 and row["chunk_time_over_default"] == sorted(per_round)[1]
    low, high = row["chunk_time_over_default_ci95"]
    assert min(per_round) <= low <= high <= max(per_round)
    assert set(row["compile_s"]) == set(row["env_steps_per_s"]) == {"default", "no_options"}


def test_the_unrolled_threefry_compiles_the_same_programs_with_fewer_fusions():
    result = compile_time.measure_fusion_count(TINY, "td3", rounds=2)
    assert set(result) == {"init", "round"}
    for program in result.values():
        rolled, unrolled = program["rolled"], program["unrolled"]
        assert 0 < unrolled["fusions"] < rolled["fusions"]
        assert len(rolled["compile_s_per_round"]) == len(unrolled["compile_s_per_round"]) == 2
        assert min(rolled["compile_s_per_round"]) <= rolled["compile_s"] > 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--parts", "everything"], "--parts 'everything': the valid ones are programs"),
        (["--fusion-rounds", "0"], "--fusion-rounds must be >= 1"),
        (["--options", "fast"], "--options 'fast': the valid ones are legacy_emitters"),
        (["--steps", "3"], "--steps must be an even number >= 2"),
        (["--rounds", "0"], "--rounds must be >= 1"),
        (["--worker", "fast"], "--worker 'fast': not an option set"),
    ],
)
def test_bad_arguments_are_refused_before_anything_compiles(monkeypatch, capsys, argv, message):
    monkeypatch.setattr(sys, "argv", ["compile_time", *argv])
    with pytest.raises(SystemExit) as stop:
        compile_time.main()
    assert stop.value.code == 2
    assert message in capsys.readouterr().err


def _fake_worker(code: str):
    return lambda name, variant, steps, rounds, runs: [sys.executable, "-c", code]


def test_each_option_set_runs_in_its_own_worker_and_a_dead_one_is_reported(monkeypatch):
    # a worker prints its row as the last line of its stdout
    row = '{"options": "legacy_emitters", "chunk_time_over_default": 1.04}'
    monkeypatch.setattr(
        compile_time, "_worker_command", _fake_worker(f"print('x'); print({row!r})")
    )
    (ok,) = compile_time.measure_options_in_workers(["legacy_emitters"], "td3", 2, 1)
    assert ok == {"options": "legacy_emitters", "chunk_time_over_default": 1.04}

    # a segfault in XLA:CPU kills the worker, not the benchmark
    crash = "import os, sys; print('in XLA', file=sys.stderr); os.kill(os.getpid(), 11)"
    monkeypatch.setattr(compile_time, "_worker_command", _fake_worker(crash))
    dead, next_one = compile_time.measure_options_in_workers(
        ["onednn_dots", "llvm_o1"], "td3", 2, 1
    )
    assert dead["options"] == "onednn_dots" and dead["failed"] == "killed by SIGSEGV"
    assert dead["compiler_options"] == compile_time.OPTION_SETS["onednn_dots"]
    assert dead["stderr_tail"] == ["in XLA"]
    assert next_one["options"] == "llvm_o1"  # the next set still ran
    monkeypatch.setattr(compile_time, "_worker_command", _fake_worker("raise SystemExit(3)"))
    (exited,) = compile_time.measure_options_in_workers(["llvm_o1"], "td3", 2, 1)
    assert exited["failed"] == "exit code 3"


def test_the_worker_command_names_its_option_set_and_chunk():
    command = compile_time._worker_command("llvm_o1", "std3_c_fix", 250, 40, 3)
    assert command[:3] == [sys.executable, "-m", "benchmarks.compile_time"]
    assert command[3:] == [
        "--worker", "llvm_o1", "--variant", "std3_c_fix", "--steps", "250", "--rounds", "40",
        "--runs", "3",
    ]  # fmt: skip
