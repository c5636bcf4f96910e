"""The run-axis layout: a run set smaller than the device count trains unpadded on fewer
devices; `exact` pads to ≥ 2 runs per device on every device. The XLA:CPU flags the CLI
compiles with."""

import functools
import json
import os
import shutil
import subprocess
import sys

import jax
import pytest
from _suite import COMPILE_CACHE, REPO, TINY

from benchmarks._common import subprocess_env
from std3_jax import experiment, runtime
from std3_jax.rundir import RunDir


@pytest.mark.parametrize(
    ("runs", "devices", "exact", "used", "padded"),
    [
        (1, 2, False, 1, 1),  # one run: one device, nothing computed twice
        (2, 2, False, 2, 2),
        (3, 2, False, 2, 4),  # an uneven split pads one run
        (5, 1, False, 1, 5),
        (1, 2, True, 2, 4),  # exact: 2 runs on every device
        (3, 2, True, 2, 4),
        (5, 2, True, 2, 6),
        (1, 1, True, 1, 2),
    ],
)
def test_run_layout(runs, devices, exact, used, padded):
    cpus = [object()] * devices  # only counted
    layout = runtime.run_layout(runs, cpus, exact)
    assert (len(layout.devices), layout.num_padded) == (used, padded)


def test_run_layout_refuses_nothing_to_lay_out():
    with pytest.raises(ValueError, match="need runs and devices"):
        runtime.run_layout(0, jax.devices())


def test_a_single_run_trains_on_one_device_unpadded_and_resumes_bit_for_bit(tmp_path, td3_run):
    assert len(jax.devices()) == 2  # conftest: two host devices, as the CLI on 2 cores
    out = str(tmp_path / "one")
    prepared = experiment.prepare(TINY, "td3", 1, out)
    assert (len(prepared.layout.devices), prepared.num_padded) == (1, 1)
    assert not prepared.spec.exact
    experiment.run(prepared, progress=False, make_plots=False, max_chunks=1)
    assert RunDir(out).read_spec().exact is False  # config.json keeps the layout
    experiment.run(experiment.prepare_resume(out), progress=False, make_plots=False)
    full = td3_run  # the same run, trained without a stop (conftest.py)
    assert experiment.read_metrics(out + "/metrics.csv") == experiment.read_metrics(
        full + "/metrics.csv"
    )


def test_run_log_and_progress_bar_say_what_ran_where_and_how_fast(tmp_path, capsys):
    import jax as jax_

    out = str(tmp_path / "logged")
    experiment.run(
        experiment.prepare(TINY, "td3,std3_c_fix", 1, out),
        progress=True,
        make_plots=False,
        max_chunks=1,
    )
    experiment.run(experiment.prepare_resume(out), progress=True, make_plots=False)
    with open(RunDir(out).file("run.log")) as f:
        log = f.read()
    assert log.count('versions: {"std3-jax"') == 2 and f'"jax": "{jax_.__version__}"' in log
    assert "start: 2 runs (td3, std3_c_fix × seeds [0])" in log
    assert "2 of 2 devices" in log and "resume after chunk 1" in log
    assert log.count("compiled in") == 2
    assert "trained chunks 1-1 of 2" in log and "trained chunks 2-2 of 2" in log
    bar = capsys.readouterr().err
    assert "env-step/s" in bar and "td3 R " in bar and "std3_c_fix R " in bar and " ρ " in bar


REGION_FLAG = "--xla_cpu_copy_insertion_use_region_analysis"
DOTS_FLAG = "--xla_cpu_experimental_ynn_fusion_type"
# XLA:CPU's own default: each dot handed to YNNPACK (the same bits as an unset flag).
YNNPACK_DOTS = f"{DOTS_FLAG}=LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"
OURS = f"{REGION_FLAG}=true {DOTS_FLAG}="


@pytest.mark.parametrize(
    ("before", "after"),
    [
        (None, OURS),
        ("--xla_foo=1", f"--xla_foo=1 {OURS}"),
        (f"{REGION_FLAG}=false", f"{REGION_FLAG}=false {DOTS_FLAG}="),  # the user's choice stands
        (YNNPACK_DOTS, f"{YNNPACK_DOTS} {REGION_FLAG}=true"),
        (f"--xla_foo=1 {OURS}", f"--xla_foo=1 {OURS}"),  # not twice
    ],
)
def test_use_xla_cpu_flags_adds_what_the_environment_does_not_set(monkeypatch, before, after):
    if before is None:
        monkeypatch.delenv("XLA_FLAGS", raising=False)
    else:
        monkeypatch.setenv("XLA_FLAGS", before)
    runtime.use_xla_cpu_flags()
    assert os.environ["XLA_FLAGS"] == after


@pytest.mark.parametrize(
    ("jaxlib", "flagged"),
    [
        ("0.10.2", True),
        ("0.10.0", True),
        ("0.10.3.dev20270101", True),
        ("0.9.2", False),
        ("0.11.0", False),
        ("1.10.0", False),
    ],
)
def test_the_flags_go_only_to_the_jaxlib_series_they_were_tested_with(jaxlib, flagged):
    assert runtime.xla_cpu_flags(jaxlib) == (runtime.XLA_CPU_FLAGS if flagged else ())


def test_the_pinned_jaxlib_gets_the_flags():
    # constraints.txt's jaxlib is the one the flags were measured with: a new pin that
    # leaves the tested series fails here until the flags are checked against it.
    assert runtime.xla_cpu_flags() == runtime.XLA_CPU_FLAGS


def test_another_jaxlib_compiles_without_the_flags_and_says_so(monkeypatch):
    monkeypatch.setattr(runtime, "installed_version", lambda name: "0.11.1")
    monkeypatch.setenv("XLA_FLAGS", "--xla_foo=1")
    with pytest.warns(UserWarning, match=r"tested with jaxlib 0\.10\.x only"):
        runtime.use_xla_cpu_flags()
    assert os.environ["XLA_FLAGS"] == "--xla_foo=1"


# One vmapped train_chunk of a tiny TD3 run, its state donated as the CLI does: the copies
# of buffer-sized arrays in the compiled program and a hash of the state after the chunk.
_CHUNK_SCRIPT = """
import hashlib, json
import jax, numpy as np, re
from std3_jax import runtime, trainer
from std3_jax.config import TrainConfig
from std3_jax.variants import make_hyperparams, stack
runtime.use_xla_cpu_flags()
config = TrainConfig(
    env="pendulum", total_steps=200, warmup_steps=100, eval_every=50, buffer_size=1000,
    actor_hidden=(16, 16), critic_hidden=(16, 16), batch_size=8, normalize_obs=False,
    normalize_reward=False, use_smoothing=False)
setup = trainer.make_setup(config)
init = jax.jit(jax.vmap(lambda k, h: trainer.init(setup, k, h)))
state = init(jax.random.split(jax.random.PRNGKey(0), 1), stack([make_hyperparams(config, "td3")]))
chunk = jax.jit(jax.vmap(lambda s: trainer.train_chunk(setup, s)[0]), donate_argnums=0)
compiled = chunk.lower(state).compile()
# copies of buffer-sized arrays, [buffer_size, ...] or [runs, buffer_size, ...]
pattern = re.compile(rf"= f32\\[(\\d+,)?{config.buffer_size}[\\],].*\\bcopy\\(")
copies = sum(1 for line in compiled.as_text().splitlines() if pattern.search(line))
leaves = jax.tree.leaves(compiled(state))
digest = hashlib.sha256(b"".join(np.asarray(x).tobytes() for x in leaves)).hexdigest()
ynnpack = "ynn_fusion" in compiled.as_text()
print(json.dumps({"copies": copies, "state": digest, "ynnpack": ynnpack}))
"""


@functools.cache  # the CLI's flags' chunk serves both tests below: run once
def _chunk_in_fresh_process(xla_flags: str | None) -> dict:
    """The script's figures from a fresh process, compiled into the suite's cache (whose key
    holds XLA_FLAGS: each flag set is its own program)."""
    env = subprocess_env(PYTHONPATH=REPO, JAX_COMPILATION_CACHE_DIR=COMPILE_CACHE)
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    result = subprocess.run(
        [sys.executable, "-c", _CHUNK_SCRIPT], capture_output=True, text=True, env=env
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.e2e
def test_region_analysis_removes_the_per_step_buffer_copies_and_changes_no_bit():
    """XLA's default copy insertion copies replay-buffer fields inside the training loop
    (the gathers of a step read them, its insert writes them in place); with the CLI's
    flags it copies none, and the chunk ends in the same state bit for bit."""
    default = _chunk_in_fresh_process(f"{REGION_FLAG}=false")
    ours = _chunk_in_fresh_process(None)
    assert default["copies"] > 0
    assert ours["copies"] == 0
    assert ours["state"] == default["state"]


@pytest.mark.e2e
def test_the_dots_run_on_xla_s_own_kernels_unless_the_user_asks_for_ynnpack():
    """The CLI's flags leave every dot of the training chunk to XLA:CPU's Eigen kernels;
    a user's `XLA_FLAGS` naming YNNPACK's dots stands, and rounds differently."""
    ours = _chunk_in_fresh_process(None)
    ynnpack = _chunk_in_fresh_process(YNNPACK_DOTS)
    assert not ours["ynnpack"]
    assert ynnpack["ynnpack"]
    assert ynnpack["copies"] == ours["copies"] == 0
    assert ynnpack["state"] != ours["state"]


def test_run_takes_a_prepared_run_and_the_01_arguments_with_a_deprecation_warning(
    tmp_path, td3_run
):
    old, new = str(tmp_path / "old"), str(tmp_path / "new")
    with pytest.warns(DeprecationWarning, match=r"experiment.run\(experiment.prepare\("):
        experiment.run(TINY, "td3", 1, old, progress=False, make_plots=False)
    shutil.copytree(td3_run, new)  # experiment.run(experiment.prepare(TINY, "td3", 1, new))
    assert experiment.read_metrics(old + "/metrics.csv") == experiment.read_metrics(
        new + "/metrics.csv"
    )
    with pytest.raises(TypeError, match="goes to prepare"):
        experiment.run(experiment.prepare_resume(new), seeds=2, progress=False)
