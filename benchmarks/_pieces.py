"""Long experiments in resumable pieces: train one run directory (or go on with it), copy
its raw results with their wall time, and commit them as each piece finishes.

Shared by `paper_table2.py` and `paper_highway.py`. A piece is one `experiment.run` (one
compiled program) in its own work directory; it survives an interrupted session through
`--resume`, and its wall time adds up over the sessions it took.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from std3_jax import experiment, runtime
from std3_jax.config import TrainConfig
from std3_jax.errors import ConfigError, Std3Error
from std3_jax.provenance import machine_info
from std3_jax.rundir import RunDir, write_atomic

RAW_FILES = ("metrics.csv", "config.json", "summary.json")
PARTIAL_TIMING = "partial_timing.json"  # in the work directory of an interrupted piece
_LEGACY_PARTIAL_TIMING = "paper_table2_timing.json"


def command_line(module: str, argv: Sequence[str] | None) -> str:
    """The command that was run, for `timing.json`: `python -m MODULE` and its arguments."""
    return f"python -m {module} " + " ".join(sys.argv[1:] if argv is None else argv)


def piece_state(run_dir: RunDir, total_steps: int) -> str:
    """'new', 'partial' or 'finished' for the run directory of one piece."""
    if not os.path.exists(run_dir.file("config.json")):
        return "new" if not run_dir.contents() else "partial"
    rows = run_dir.read_metrics()
    done = rows and max(r["step"] for r in rows) >= total_steps
    return "finished" if done and os.path.exists(run_dir.file("summary.json")) else "partial"


def progress_hook(work: str, total_steps: int, every_s: float = 60.0) -> Callable[[Any], None]:
    """A hook that prints, at most every `every_s`, the step and each variant's mean eval
    return, so that a background job's log shows where it is."""
    start, last = time.time(), 0.0

    def hook(report: Any) -> None:
        nonlocal last
        now = time.time()
        if now - last < every_s and report.step < total_steps:
            return
        last = now
        by_variant: dict[str, list[float]] = {}
        for row in report.rows:
            by_variant.setdefault(row["variant"], []).append(row["eval_return"])
        returns = ", ".join(f"{v} {sum(r) / len(r):.1f}" for v, r in by_variant.items())
        elapsed = (now - start) / 60
        print(
            f"{work}: step {report.step}/{total_steps} ({elapsed:.1f} min): {returns}", flush=True
        )

    return hook


def train_piece(
    config: TrainConfig,
    variants: Sequence[str],
    seeds: int,
    work: str,
    *,
    resume: bool,
    overwrite: bool,
    sweep: Mapping[str, Sequence[float]] | None = None,
    first_seed: int = 0,
) -> float:
    """Train (or resume) one piece of seeds first_seed … first_seed + seeds − 1 in `work`;
    returns this call's wall time in seconds (0 when it was already trained)."""
    run_dir = RunDir(work)
    state = piece_state(run_dir, config.total_steps)
    if state == "finished" and not overwrite:
        print(f"{work}: already trained", flush=True)
        return 0.0
    if state == "partial" and not (resume or overwrite):
        raise ConfigError(f"{work} holds an unfinished run; pass --resume or --overwrite")
    start = time.time()
    if state == "partial" and resume:
        prepared = experiment.prepare_resume(work)
    else:
        prepared = experiment.prepare(
            config, list(variants), seeds, work, overwrite=overwrite, sweep=sweep,
            first_seed=first_seed,
        )  # fmt: skip
    experiment.run(
        prepared,
        progress=False,
        make_plots=False,
        log=lambda line: print(f"{work}: {line}", flush=True),
        hooks=[progress_hook(work, config.total_steps)],
        program_cache=runtime.program_cache_dir(),  # as the CLI: a resume skips tracing
    )
    return time.time() - start


def run_piece(
    config: TrainConfig,
    variants: Sequence[str],
    seeds: int,
    work: str,
    dest: str,
    command: str,
    *,
    resume: bool,
    overwrite: bool,
    sweep: Mapping[str, Sequence[float]] | None = None,
    first_seed: int = 0,
) -> float:
    """`train_piece`, then `collect` into `dest`; returns this call's wall time. On an
    interrupt it keeps the wall time for the resume and exits with what to do next; on any
    other error of ours it exits with the message."""
    start = time.time()
    try:
        wall_s = train_piece(
            config,
            variants,
            seeds,
            work,
            resume=resume,
            overwrite=overwrite,
            sweep=sweep,
            first_seed=first_seed,
        )
    except experiment.Interrupted as stopped:
        record_partial(work, time.time() - start)
        sys.exit(f"{stopped}\ncontinue with --resume")
    except Std3Error as err:
        sys.exit(f"error: {err}")
    if wall_s or not os.path.exists(os.path.join(dest, "timing.json")):
        collect(work, dest, wall_s, command)
    return wall_s


def previous_wall_s(work: str) -> float:
    """Wall time of the earlier, interrupted sessions of the piece in `work`."""
    for name in (PARTIAL_TIMING, _LEGACY_PARTIAL_TIMING):
        path = os.path.join(work, name)
        if os.path.exists(path):
            with open(path) as f:
                return float(json.load(f)["wall_s"])
    return 0.0


def record_partial(work: str, wall_s: float) -> None:
    """Keep an interrupted piece's wall time in its run directory for the resume."""
    previous = previous_wall_s(work)
    if os.path.isdir(work):
        write_atomic(
            os.path.join(work, PARTIAL_TIMING), json.dumps({"wall_s": previous + wall_s}) + "\n"
        )


def training_machine(work: str) -> dict[str, Any]:
    """The machine as the training process saw it (its devices, its load when it finished),
    from the piece's `summary.json`; this process's `machine_info` for a summary without one.
    A piece collected by hand, from a plain `python`, would otherwise record that process's
    JAX devices (one on a CPU), not the training's."""
    machine = RunDir(work).read_summary().get("machine")
    return machine if machine else machine_info()


def collect(work: str, dest: str, wall_s: float, command: str) -> None:
    """Copy a finished piece's raw files to `dest` with its timing (added to the previous
    sessions' wall time when the piece was resumed) and the machine it trained on."""
    os.makedirs(dest, exist_ok=True)
    previous = previous_wall_s(work)
    for name in RAW_FILES:
        shutil.copyfile(os.path.join(work, name), os.path.join(dest, name))
    timing = {
        "wall_s": round(previous + wall_s, 1),
        "finished": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": command,
        "machine": training_machine(work),
    }
    write_atomic(os.path.join(dest, "timing.json"), json.dumps(timing, indent=2) + "\n")


def git_commit(paths: Sequence[str], message: str) -> None:
    """Commit exactly `paths` (nothing else that is staged), if they changed."""
    subprocess.run(["git", "add", "--", *paths], check=True)
    staged = subprocess.run(["git", "diff", "--cached", "--quiet", "--", *paths], check=False)
    if staged.returncode != 0:
        subprocess.run(["git", "commit", "-q", "-m", message, "--", *paths], check=True)
