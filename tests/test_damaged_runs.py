"""A finished run whose files were damaged: `--resume` repairs what it safely can (and says
so) or refuses in one line naming the file and what to do, changing nothing."""

import hashlib
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from _suite import TINY_FLAGS, XDG_CACHE, child_env

from std3_jax import train
from std3_jax.errors import RunDirError
from std3_jax.metrics_file import check_metrics
from std3_jax.rundir import RunDir

RUNDIR = 3
TINY = TINY_FLAGS
HEADER = ["step", "variant", "seed", "eval_return"]
RUNS = [("td3", 0), ("td3", 1)]


def _digest(path: str) -> dict[str, str]:
    digest = {}
    for root, _, files in os.walk(path):
        for name in files:
            full = os.path.join(root, name)
            with open(full, "rb") as f:
                digest[os.path.relpath(full, path)] = hashlib.sha256(f.read()).hexdigest()
    return digest


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> str:
    out = str(tmp_path_factory.mktemp("damaged") / "finished")
    assert train.main([*TINY, "--variant", "td3,std3_c_lin", "--seeds", "2", "--out", out]) == 0
    return out


@pytest.fixture
def run(finished, tmp_path) -> str:
    copy = str(tmp_path / "run")
    shutil.copytree(finished, copy)
    return copy


def _lines(run: str) -> list[str]:
    with open(os.path.join(run, "metrics.csv")) as f:
        return f.read().splitlines()


def _write_lines(run: str, lines: list[str]) -> None:
    with open(os.path.join(run, "metrics.csv"), "w") as f:
        f.write("\n".join(lines) + "\n")


def _error(capsys) -> str:
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


# ----- metrics.csv, checked on its own -------------------------------------------------------
def _check(tmp_path, text: str):
    path = tmp_path / "metrics.csv"
    path.write_text(text)
    return check_metrics(str(path), HEADER, RUNS, 600, 100)


def test_whole_rows_are_read_and_the_last_whole_step_is_found(tmp_path):
    rows = "600,td3,0,1\n600,td3,1,2\n700,td3,0,3\n"
    check = _check(tmp_path, f"step,variant,seed,eval_return\n{rows}")
    assert [r["eval_return"] for r in check.rows] == [1.0, 2.0, 3.0]
    assert check.complete_through == 600 and not check.notes()  # step 700 lacks seed 1


@pytest.mark.parametrize(
    "text, message",
    [
        ("step,variant,seed\n600,td3,0\n", "header is not this run's (missing eval_return)"),
        ("step,variant,seed,eval_return,x\n", "(unexpected x)"),
        ("step,variant,eval_return,seed\n", "(columns out of order)"),
        ("step,variant,seed,eval_return\n600,td3,0,zz\n600,td3,1,2\n", "line 2 is damaged"),
        ("step,variant,seed,eval_return\n600,td3,7,1\n600,td3,1,2\n", "line 2 is damaged"),
        ("step,variant,seed,eval_return\n600,td3,0,1\n600,td3,0,5\n", "line 3 repeats the row"),
    ],
)
def test_damage_that_cannot_be_repaired_is_named(tmp_path, text, message):
    with pytest.raises(RunDirError, match="restore it from a copy") as err:
        _check(tmp_path, text)
    assert message in str(err.value) and str(tmp_path / "metrics.csv") in str(err.value)


def test_repeated_rows_and_a_cut_last_line_are_repaired(tmp_path):
    row = "600,td3,0,1"
    check = _check(tmp_path, f"step,variant,seed,eval_return\n{row}\n{row}\n600,td3,1,2\n700,td")
    assert len(check.rows) == 2 and check.duplicates == 1 and check.damaged_lines == 1
    assert check.complete_through == 600
    assert check.notes() == [
        "metrics.csv: dropped 1 repeated row",
        "metrics.csv: dropped 1 damaged line at its end (a write cut short); its chunk is "
        "trained again",
    ]


def test_binary_metrics_are_named(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(RunDirError, match="is not a text CSV"):
        check_metrics(str(path), HEADER, RUNS, 600, 100)


# ----- a damaged finished run, resumed through the CLI -----------------------------------------
def test_a_cut_last_row_is_recomputed_from_the_checkpoint_before_it(run, finished, capsys):
    lines = _lines(run)
    _write_lines(run, [*lines[:-1], lines[-1][:20]])
    assert train.main(["--resume", run, "--no-progress"]) == 0
    out = capsys.readouterr()
    assert "dropped 1 damaged line at its end" in out.out + out.err
    assert "resuming from checkpoint 1 (env step 600)" in out.out + out.err
    assert _lines(run) == _lines(finished)  # chunk 2 trained again, bit for bit
    assert sorted(os.listdir(os.path.join(run, "checkpoints"))) == ["1", "2"]


def test_repeated_rows_are_dropped_and_the_run_finishes_again(run, finished, capsys):
    lines = _lines(run)
    _write_lines(run, [*lines, *lines[-4:]])
    assert train.main(["--resume", run, "--no-progress"]) == 0
    assert "dropped 4 repeated rows" in "".join(capsys.readouterr())
    assert _lines(run) == _lines(finished)


@pytest.mark.parametrize(
    "damage, message",
    [
        ("garbage row", "metrics.csv line 3 is damaged, and whole rows follow it"),
        ("binary", "metrics.csv is not a text CSV"),
        ("column dropped", "metrics.csv's header is not this run's (missing eval_fft"),
        ("metrics deleted", "metrics.csv is missing or holds no whole chunk"),
    ],
)
def test_damage_that_cannot_be_repaired_changes_nothing(run, capsys, damage, message):
    metrics = os.path.join(run, "metrics.csv")
    lines = _lines(run)
    if damage == "garbage row":
        _write_lines(run, [*lines[:2], "x,y,z", *lines[2:]])
    elif damage == "binary":
        with open(metrics, "wb") as f:
            f.write(os.urandom(4096))
    elif damage == "column dropped":
        _write_lines(run, [",".join(line.split(",")[:-3] + line.split(",")[-2:]) for line in lines])
    else:
        os.remove(metrics)
    before = _digest(run)
    assert train.main(["--resume", run, "--total-steps", "900", "--no-progress"]) == RUNDIR
    line = _error(capsys)
    assert message in line and run in line, line
    assert _digest(run) == before  # config.json not extended, nothing written


def test_a_finished_run_without_checkpoints_is_still_finished(run, capsys):
    shutil.rmtree(os.path.join(run, "checkpoints"))
    assert train.main(["--resume", run, "--no-progress"]) == 0
    assert "is already trained to 700 steps" in capsys.readouterr().out


def test_a_garbage_summary_is_written_again(run, finished, capsys):
    with open(os.path.join(run, "summary.json"), "w") as f:
        f.write("{not json")
    actions = _digest(run)["actions.png"]
    assert train.main(["--resume", run, "--no-progress"]) == 0
    assert _lines(run) == _lines(finished)
    again, before = (RunDir(path).read_summary() for path in (run, finished))
    assert again["variants"] == before["variants"]
    assert _digest(run)["actions.png"] == actions  # no chunk trained: its traces are kept


def _garble(path: str) -> None:
    for root, _, files in os.walk(path):
        for name in files:
            full = os.path.join(root, name)
            size = os.path.getsize(full)
            with open(full, "wb") as f:
                f.write(os.urandom(size))


@pytest.mark.e2e
def test_a_garbage_newest_checkpoint_is_set_aside_in_one_line(run, finished):
    """In a fresh process, as a user meets it: orbax's abandoned reads would print tens of
    "Event loop is closed" tracebacks after the warning (only the state's array files)."""
    for root, _, files in os.walk(os.path.join(run, "checkpoints", "2", "state")):
        if os.path.basename(root) == "d":
            for name in files:
                size = os.path.getsize(os.path.join(root, name))
                with open(os.path.join(root, name), "wb") as f:
                    f.write(os.urandom(size))
    result = subprocess.run(
        [sys.executable, "-m", "std3_jax.train", "--resume", run, "--no-progress"],
        capture_output=True,
        text=True,
        env=child_env(cache=XDG_CACHE),
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr and "Event loop" not in result.stderr, result.stderr
    warnings = [line for line in result.stdout.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "checkpoint 2 is unreadable (" in warnings[0], result.stdout
    # Chunk 2 trained again from checkpoint 1, in a process with its own XLA options and
    # devices (the last bits may differ from this process's): its rows, once each.
    keys = [line.split(",")[:3] for line in _lines(run)]
    assert keys == [line.split(",")[:3] for line in _lines(finished)]
    assert _lines(run)[:5] == _lines(finished)[:5]  # the header and chunk 1's rows, kept


@pytest.mark.parametrize("damage", ["deleted", "garbage"])
def test_without_a_readable_checkpoint_the_run_trains_again_from_the_start_and_says_so(
    run, finished, capsys, damage
):
    if damage == "deleted":
        shutil.rmtree(os.path.join(run, "checkpoints"))
    else:
        _garble(os.path.join(run, "checkpoints"))
    assert train.main(["--resume", run, "--total-steps", "800", "--no-progress"]) == 0
    out = "".join(capsys.readouterr())
    assert "holds no readable checkpoint at or before step 700" in out
    assert "training again from the start" in out
    td3 = [line for line in _lines(run) if ",td3," in line]
    assert td3[:4] == [line for line in _lines(finished) if ",td3," in line]  # bit for bit
    assert [line.split(",")[0] for line in td3] == ["600", "600", "700", "700", "800", "800"]


# ----- a full disk ----------------------------------------------------------------------------
def _cli_with_file_limit(args: list[str], kib: int | None, cache: str):
    """The CLI under bash's `ulimit -f KIB`: a write past it fails with EFBIG, as on a full
    disk (Python ignores SIGXFSZ)."""
    limit = f"ulimit -f {kib} && " if kib is not None else ""
    return subprocess.run(
        ["bash", "-c", f'{limit}exec "$@"', "bash", sys.executable, "-m", "std3_jax.train", *args],
        capture_output=True,
        text=True,
        env=child_env(cache=cache),
        timeout=600,
    )


@pytest.fixture(scope="module")
def cache() -> str:
    """The suite's compile cache (its programs compiled once, by whichever test came first)."""
    return XDG_CACHE


@pytest.mark.e2e
def test_a_full_disk_at_the_first_write_leaves_an_empty_directory(tmp_path, cache):
    out = str(tmp_path / "run")
    result = _cli_with_file_limit([*TINY, "--variant", "td3", "--out", out], 1, cache)
    assert result.returncode == 4, result.stderr
    assert "Traceback" not in result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("error: the disk is full (File too large) while writing "), line
    assert line.endswith("nothing was written: free space, then run the same command again")
    assert RunDir(out).contents() == []  # no config.json.tmp-* left: the same command works


@pytest.mark.e2e
def test_a_full_disk_at_a_checkpoint_keeps_the_run_resumable(tmp_path, cache):
    """The runs and flags of conftest.py's `cli_run`: its training program, compiled once."""
    out = str(tmp_path / "run")
    args = [*TINY, "--variant", "td3,std3_c_adapt", "--seeds", "2", "--out", out]
    result = _cli_with_file_limit(args, 40, cache)  # a checkpoint's array file is larger
    assert result.returncode == 4, result.stderr
    assert "Traceback" not in result.stderr
    assert f"then continue with --resume {out}" in result.stderr.strip().splitlines()[-1]
    result = _cli_with_file_limit(["--resume", out, "--no-progress"], None, cache)
    assert result.returncode == 0, result.stderr
    steps = [line.split(",")[0] for line in _lines(out)[1:]]
    assert steps == ["600"] * 4 + ["700"] * 4  # every (variant, seed) once per step


def test_a_temporary_file_of_a_killed_writer_is_not_a_foreign_file(run, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "config.json.tmp-4242").write_text('{"half": ')
    assert RunDir(str(empty)).contents() == []  # a new run may start here
    RunDir(str(empty)).create(overwrite=False)
    assert os.listdir(empty) == []
    stale = os.path.join(run, "summary.json.tmp-4242")
    with open(stale, "w") as f:
        f.write("{")
    assert train.main(["--resume", run, "--total-steps", "800", "--no-progress"]) == 0
    assert not os.path.exists(stale)


# ----- reading a finished run from Python ------------------------------------------------------
def test_a_pathlib_path_opens_the_run_and_the_policy_checks_the_observation(finished):
    import jax
    import jax.numpy as jnp

    from std3_jax import load_policy

    path = pathlib.Path(finished)
    assert RunDir(path).read_spec().config.env == "pendulum"
    policy = load_policy(path, "td3", 1)
    assert policy(jnp.zeros(3)).shape == (1,) and policy(jnp.zeros((4, 3))).shape == (4, 1)
    for bad in (jnp.zeros(1), jnp.zeros((3, 1)), jnp.float32(0.0)):
        with pytest.raises(ValueError, match=r"takes observations of shape \[3\] or \[\.\.\., 3\]"):
            jax.jit(policy)(bad)


def test_the_summary_of_a_finished_run_follows_new_protocol_flags(run, capsys):
    assert train.main(["--resume", run, "--summary-best", "1", "--summary-last", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "summarised again (best 1, last 0.5)" in out
    assert "best 1 evaluation in the last 50% of training" in out
    assert RunDir(run).read_summary()["protocol"]["best"] == 1
    assert train.main(["--resume", run, "--summary-best", "5", "--summary-last", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "note: a seed has only 2 evaluations in the last 20% of training, fewer than" in out


# ----- checkpoint retention -----------------------------------------------------------------
def test_a_run_that_drops_its_checkpoints_stays_readable_and_extends_from_the_start(
    tmp_path, finished, capsys
):
    out = str(tmp_path / "small")
    flags = ["--keep-checkpoints", "1", "--drop-checkpoints-when-done"]
    assert (
        train.main([*TINY, "--variant", "td3,std3_c_lin", "--seeds", "2", *flags, "--out", out])
        == 0
    )
    assert not os.path.exists(os.path.join(out, "checkpoints"))
    assert _lines(out) == _lines(finished)  # retention changes what stays, not what trains
    assert RunDir(out).read_spec().retention.keep == 1
    assert train.main(["--resume", out, "--no-progress"]) == 0
    assert "is already trained to 700 steps" in capsys.readouterr().out
    assert train.main(["--resume", out, "--total-steps", "800", "--no-progress"]) == 0
    assert "checkpoints were dropped when it finished" in "".join(capsys.readouterr())
    assert [line.split(",")[0] for line in _lines(out)[1::4]] == ["600", "700", "800"]


def test_a_run_keeps_the_newest_checkpoints_it_was_told_to(run, capsys):
    assert sorted(os.listdir(os.path.join(run, "checkpoints"))) == ["1", "2"]  # the default
    assert train.main(["--resume", run, "--total-steps", "900", "--no-progress"]) == 0
    assert sorted(os.listdir(os.path.join(run, "checkpoints"))) == ["3", "4"]


def test_a_corrupt_policy_is_one_line_and_resume_writes_it_again(run, finished, capsys):
    from std3_jax import load_policy

    for root, _, files in os.walk(os.path.join(run, "policy")):
        for name in files:
            with open(os.path.join(root, name), "wb") as f:
                f.write(b"\x00garbage")
    with pytest.raises(RunDirError, match="policy is unreadable"):
        load_policy(run, "td3")
    from std3_jax import evaluate

    assert evaluate.main([run, "--variant", "td3"]) == RUNDIR
    assert "policy is unreadable" in _error(capsys)
    assert train.main(["--resume", run, "--no-progress"]) == 0
    assert load_policy(run, "td3")(np.zeros(3)) == load_policy(finished, "td3")(np.zeros(3))


def test_a_read_only_checkpoints_folder_is_refused_in_one_line_before_anything_changes(run, capsys):
    """Made immutable with chattr, which binds root too (the suite may run as root, for whom
    permission bits do not)."""
    checkpoints = os.path.join(run, "checkpoints")
    if subprocess.run(["chattr", "+i", checkpoints], capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available here")
    try:
        before = _digest(run)
        assert train.main(["--resume", run, "--total-steps", "800", "--no-progress"]) == RUNDIR
        line = _error(capsys)
        assert f"cannot resume: {checkpoints} is not writable" in line, line
        assert _digest(run) == before
    finally:
        subprocess.run(["chattr", "-i", checkpoints], check=True)
