"""Your own environment: a tiny JAX env outside std3_jax (tests/user_envs/drift_env.py) trains
through the CLI by import path and through the API by name, and its runs resume, evaluate
and load in fresh processes; a wrong env object is refused in one line before compiling."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from _suite import REPO, TINY, TINY_BUDGET, child_env, cli_flags

from std3_jax import experiment, trainer
from std3_jax.errors import ConfigError

USER_ENVS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "user_envs")
FLAGS = cli_flags(episode_length=40)  # TINY's budget on the drift env


def _env(with_user_envs: bool = True, devices: int = 2) -> dict[str, str]:
    env = child_env(devices=devices)
    if with_user_envs:
        env["PYTHONPATH"] = os.pathsep.join([USER_ENVS, env["PYTHONPATH"]])
    return env


def _run(args: list[str], *, module: str = "std3_jax.train", with_user_envs: bool = True):
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        capture_output=True,
        text=True,
        env=_env(with_user_envs),
        timeout=600,
    )


def _python(code: str, with_user_envs: bool = True) -> subprocess.CompletedProcess:
    """`code` in a fresh plain `python` of one device (the CLI's runs train on two)."""
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=_env(with_user_envs, devices=1),
        cwd=REPO,
        timeout=600,
    )


@pytest.mark.e2e
def test_an_env_by_import_path_trains_resumes_evaluates_and_loads_anywhere(tmp_path):
    out = str(tmp_path / "drift")
    first = FLAGS[:1] + ["600"] + FLAGS[2:]  # one chunk now, the second on resume
    trained = _run(["--env", "drift_env:make_drift", "--variant", "td3,std3_c_lin", *first,
                    "--out", out])  # fmt: skip
    assert trained.returncode == 0, trained.stderr
    with open(os.path.join(out, "config.json")) as f:
        meta = json.load(f)
    assert meta["config"]["env"] == "drift_env:make_drift"
    assert meta["env"]["action_low"] == [-0.5] and meta["env"]["observation_size"] == 2
    resumed = _run(["--resume", out, "--total-steps", str(TINY_BUDGET["total_steps"])])
    assert resumed.returncode == 0, resumed.stderr
    evaluated = _run(
        [out, "--variant", "std3_c_lin", "--episodes", "2"], module="std3_jax.evaluate"
    )
    assert evaluated.returncode == 0, evaluated.stderr
    assert "std3_c_lin" in evaluated.stdout
    # The policy is an MLP: it loads where the env's package does not even import, in a
    # process with another device count than the CLI that trained it.
    with open(os.path.join(out, "run.log")) as f:
        assert "2 of 2 devices" in f.read()
    code = (
        "import jax, numpy as np, std3_jax; assert len(jax.devices()) == 1; "
        f"p = std3_jax.load_policy({out!r}, 'td3'); "
        "a = np.asarray(p(np.zeros(2, np.float32))); "
        "assert a.shape == (1,) and abs(float(a[0])) <= 0.5, a; print('ok')"
    )
    loaded = _python(code, with_user_envs=False)
    assert loaded.returncode == 0 and "ok" in loaded.stdout, loaded.stderr
    # Without the package, training it is one line that says what failed.
    again = _run(["--resume", out, "--total-steps", "800"], with_user_envs=False)
    assert again.returncode == 2
    assert "cannot import 'drift_env'" in again.stderr and len(again.stderr.splitlines()) == 1


@pytest.mark.e2e
def test_an_env_registered_by_name_resumes_in_a_fresh_process_when_its_factory_imports(tmp_path):
    registered, lambda_run = str(tmp_path / "registered"), str(tmp_path / "lambda")
    budget = {**TINY_BUDGET, "total_steps": 600}
    code = f"""
import sys; sys.path.insert(0, {USER_ENVS!r})
import std3_jax, drift_env
from std3_jax import experiment
std3_jax.register_env("drift", drift_env.make_drift)
std3_jax.register_env("drift_obj", drift_env.Drift(), episode_length=40)
for name, out in (("drift", {registered!r}), ("drift_obj", {lambda_run!r})):
    config = std3_jax.TrainConfig(env=name, **{budget!r})
    experiment.run(experiment.prepare(config, "td3", 1, out), progress=False, make_plots=False)
print("trained")
"""
    trained = _python(code, with_user_envs=False)
    assert trained.returncode == 0 and "trained" in trained.stdout, trained.stderr
    with open(os.path.join(registered, "config.json")) as f:
        assert json.load(f)["env"]["factory"] == "drift_env:make_drift"
    with open(os.path.join(lambda_run, "config.json")) as f:
        assert "factory" not in json.load(f)["env"]  # an object: nothing a process can import
    resumed = _run(["--resume", registered, "--total-steps", "700"])  # no register call
    assert resumed.returncode == 0, resumed.stderr
    rows = experiment.read_metrics(os.path.join(registered, "metrics.csv"))
    assert [r["step"] for r in rows] == [600, 700] and np.isfinite(rows[-1]["eval_return"])
    refused = _run(["--resume", lambda_run, "--total-steps", "700"])
    assert refused.returncode == 2 and len(refused.stderr.splitlines()) == 1
    assert "register it again first: std3_jax_envs.register('drift_obj'" in refused.stderr
    loads = _python(
        f"import std3_jax; std3_jax.load_policy({lambda_run!r}); print('ok')",
        with_user_envs=False,
    )
    assert loads.returncode == 0 and "ok" in loads.stdout, loads.stderr


@pytest.mark.parametrize(
    "factory, message",
    [
        ("NoObservationSize", "observation_size raised AttributeError"),
        ("WrongActionBox", "action_bounds have shapes (2,) and (2,), not (1,)"),
        ("PythonBranch", "reset/step do not trace under jax.jit (TracerBoolConversionError"),
        ("nothing_here", "module 'drift_env' has no 'nothing_here'"),
        ("DRIFT", None),  # an env object at module level is fine
    ],
)
def test_a_wrong_env_is_one_line_before_anything_compiles(factory, message, monkeypatch):
    monkeypatch.syspath_prepend(USER_ENVS)
    config = TINY.replace(env=f"drift_env:{factory}", episode_length=40)
    if message is None:
        assert trainer.make_setup(config).info.action_high.tolist() == [0.5]
        return
    with pytest.raises(ConfigError) as err:
        trainer.make_setup(config)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_an_import_path_is_checked_for_its_form_without_importing_it():
    with pytest.raises(ConfigError, match="an import path is 'package.module:factory'"):
        TINY.replace(env="drift env:make")
    assert TINY.replace(env="not_installed_pkg.envs:make").env == "not_installed_pkg.envs:make"
