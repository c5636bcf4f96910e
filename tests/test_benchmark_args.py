"""The benchmarks' shared arguments: a bad comma-separated list stops them before they build or
train anything, and each variant compiles with the CLI's switches."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import pytest

from benchmarks import (
    _common,
    highway_throughput,
    peers,
    roofline,
    single_run,
    throughput,
)


def _parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog="bench")


@pytest.mark.parametrize(
    "variant, smoothing, penalty",
    [("td3", False, False), ("std3_c_fix", True, False), ("td3_reward_penalty", False, True)],
)
def test_a_benchmark_compiles_each_variant_with_the_clis_switches(variant, smoothing, penalty):
    config = _common.for_variant(_common.peers_setup(use_smoothing=True), variant)
    assert (config.use_smoothing, config.use_reward_penalty) == (smoothing, penalty)
    assert config.env == "pendulum" and config.warmup_steps == 1000  # the rest stays


def test_choose_counts_known_values():
    assert _common.choose_counts(_parser(), " 1, 2,,8 ", "--seeds") == [1, 2, 8]


@pytest.mark.parametrize(
    "text, shown", [("1,x", "'x'"), ("2,0", "'0'"), ("-1", "'-1'"), (",", "','")]
)
def test_choose_counts_refuses_what_is_not_a_positive_integer(capsys, text, shown):
    with pytest.raises(SystemExit):
        _common.choose_counts(_parser(), text, "--seeds")
    assert f"--seeds {shown}: expected positive integers" in capsys.readouterr().err


@pytest.mark.parametrize(
    "module, argv, message",
    [
        (throughput, ["--seeds", "1,two"], "--seeds 'two'"),
        (throughput, ["--variants", "td3,std3"], "--variants 'std3': the valid ones are td3,"),
        (roofline, ["--batch-sizes", "100,0"], "--batch-sizes '0'"),
        (roofline, ["--variants", "ddpg"], "--variants 'ddpg': the valid ones are td3,"),
        (single_run, ["--settings", "default,fast"], "--settings 'fast': the valid ones are"),
        (single_run, ["--seeds", "4,x"], "--seeds 'x'"),
        (peers, ["--seeds", "1,2,x"], "--seeds 'x'"),  # before the peers' venv is created
        (single_run, ["--repeats", "0"], "--repeats must be >= 1, got 0"),
        (single_run, ["--pool", "/no/report.json"], "--pool: cannot read /no/report.json"),
    ],
)
def test_a_bad_list_stops_the_benchmark_before_it_starts(
    monkeypatch, capsys, module, argv, message
):
    monkeypatch.setattr(sys, "argv", [module.__name__, *argv])
    monkeypatch.setattr(
        _common, "setup_process", lambda *a, **k: pytest.fail("started after a bad list")
    )
    monkeypatch.setattr(peers, "ensure_peers_venv", lambda extra: pytest.fail("installed peers"))
    with pytest.raises(SystemExit) as exit_info:
        module.main()
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_highway_throughput_counts(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["hw", "--n-envs", "1, 64", "--n-traffic", "0,20"])
    args = highway_throughput._parse()
    assert (args.n_envs, args.n_traffic) == ([1, 64], [0, 20])
    monkeypatch.setattr(sys, "argv", ["hw", "--n-envs", "0,64"])
    with pytest.raises(SystemExit):
        highway_throughput._parse()
    assert "expected integers ≥ 1 separated by commas, got '0,64'" in capsys.readouterr().err


def test_highway_throughput_parses_its_lists_without_jax():
    """Its parser runs in highway-env's venv, as a script from the benchmarks folder."""
    folder = os.path.dirname(highway_throughput.__file__)
    code = (
        f"import sys; sys.path.insert(0, {folder!r}); sys.argv = ['hw', '--n-envs', '1,64']; "
        "import highway_throughput as h; print(h._parse().n_envs, 'jax' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["[1,", "64]", "False"]


@pytest.mark.e2e
def test_gpu_sh_stops_before_it_measures_where_jax_sees_no_gpu(tmp_path):
    """On a CPU-only jax, benchmarks/gpu.sh says what to install and writes nothing, rather
    than spending hours on CPU numbers filed as a GPU's."""
    script = os.path.join(_common.REPO, "benchmarks", "gpu.sh")
    out = tmp_path / "gpu"
    env = {**_common.subprocess_env(), "PYTHON": sys.executable, "OUT": str(out)}
    result = subprocess.run(["bash", script], capture_output=True, text=True, env=env)
    assert result.returncode == 2, result.stderr
    assert "sees no GPU (its default backend: cpu)" in result.stderr
    assert "pip install -e '.[cuda12]' -c constraints.txt" in result.stderr
    assert not out.exists()
    no_jax = {**env, "PYTHON": "/bin/false"}  # a python that cannot import jax
    result = subprocess.run(["bash", script], capture_output=True, text=True, env=no_jax)
    assert result.returncode == 2 and "jax did not import" in result.stderr
