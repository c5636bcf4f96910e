"""What a CLI process spends outside its training: interpreter start, imports and exit.

Each row is a fresh process of one interpreter (`--python`, this one by default, e.g. the
`.venv/bin/python` of two venvs that differ in one package) that imports what
`python -m std3_jax.train` imports before it trains (`CLI_IMPORTS`) and then leaves as the CLI
does (`runtime.exit_process`), or, with `--exits plain,cli`, also through the interpreter's
own finalization (`sys.exit`). The parent times the whole process; the child reports how
long its imports took and when its last line of Python ran, so the rest splits into the
interpreter's start and its exit. `--repeats N` runs every (interpreter, exit) setting in
turn N times (A B A B …), so that a drift of a shared machine hits every setting alike.

One more process per interpreter runs with `python -X importtime` and gives the cumulative
import time of the heaviest packages (jax, ml_dtypes, brax, mujoco.mjx, orbax, …).

Prints one JSON document: per setting the medians, with their 95 % bootstrap intervals, of
the process wall time, the imports and the exit; and for every other setting, the medians of
its paired differences from the first setting (negative: faster).

    python -m benchmarks.startup [--python PY ...] [--exits cli] [--repeats 20] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

from std3_jax.provenance import machine_info

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/startup.py`: this folder is sys.path[0]
    import _common

EXITS = ("cli", "plain")
TIMES = ("wall_s", "imports_s", "start_s", "exit_s")  # each setting's medians
# The packages whose cumulative `-X importtime` the breakdown reports, where imported.
PACKAGES = (
    "std3_jax",
    "jax",
    "ml_dtypes",
    "numpy",
    "scipy",
    "brax",
    "mujoco",
    "mujoco.mjx",
    "trimesh",
    "flax",
    "optax",
    "chex",
    "orbax.checkpoint",
    "tensorstore",
    "matplotlib",
)
# What `python -m std3_jax.train` imports before it trains: the CLI module itself is light
# (the package loads its names lazily), its `main` imports the trainer and its libraries.
CLI_IMPORTS = "import std3_jax.train, std3_jax.experiment"
_CHILD = (
    """
import time
start = time.perf_counter()
"""
    + CLI_IMPORTS
    + """
imports_s = time.perf_counter() - start
import json, sys
from importlib.metadata import version
heavy = [name for name in ("jax", "brax", "mujoco") if name in sys.modules]
print(json.dumps({{"imports_s": imports_s, "ml_dtypes": version("ml_dtypes"),
                  "imported": heavy, "last_line": time.time()}}), flush=True)
if {exit!r} == "cli":
    from std3_jax import runtime
    runtime.exit_process(0)
sys.exit(0)
"""
)


def child_code(exit_kind: str) -> str:
    """The child's program: the CLI's imports, one JSON line, then the exit `exit_kind`."""
    if exit_kind not in EXITS:
        raise ValueError(f"exit must be one of {', '.join(EXITS)}, got {exit_kind!r}")
    return _CHILD.format(exit=exit_kind)


def _run(python: str, *args: str) -> tuple[str, str, float, float]:
    """`python *args` in a fresh process with this tree on PYTHONPATH: its stdout, its
    stderr, its wall time and the clock time (`time.time()`) when it had ended; a
    RuntimeError if it failed."""
    env = _common.subprocess_env(PYTHONPATH=_common.REPO)
    start = time.perf_counter()
    result = subprocess.run([python, *args], capture_output=True, text=True, env=env)
    wall_s, ended = time.perf_counter() - start, time.time()
    if result.returncode != 0:
        raise RuntimeError(f"{python} failed:\n{result.stderr[-2000:]}")
    return result.stdout, result.stderr, wall_s, ended


def measure(python: str, exit_kind: str) -> dict[str, Any]:
    """One fresh process of `python`: its wall time, imports, start and exit in seconds."""
    stdout, _, wall_s, ended = _run(python, "-c", child_code(exit_kind))
    row = json.loads(stdout.strip().splitlines()[-1])
    exit_s = ended - row["last_line"]
    return {
        "python": python,
        "exit": exit_kind,
        "ml_dtypes": row["ml_dtypes"],
        "imported": row["imported"],
        "wall_s": round(wall_s, 3),
        "imports_s": round(row["imports_s"], 3),
        "exit_s": round(exit_s, 3),
        "start_s": round(wall_s - row["imports_s"] - exit_s, 3),
    }


def parse_importtime(stderr: str) -> dict[str, float]:
    """Module -> cumulative import time in seconds, from `python -X importtime` output
    (`import time: self [us] | cumulative | module`, nested modules indented)."""
    times: dict[str, float] = {}
    for line in stderr.splitlines():
        if not line.startswith("import time:"):
            continue
        fields = line[len("import time:") :].split("|")
        if len(fields) != 3 or not fields[1].strip().isdigit():
            continue  # the header line
        module = fields[2].strip()
        times.setdefault(module, int(fields[1]) / 1e6)  # the first import is the real one
    return times


def import_breakdown(python: str) -> dict[str, float]:
    """The cumulative import time of each of `PACKAGES` that the CLI imports
    (`CLI_IMPORTS`), in one `-X importtime` process of `python`."""
    _, stderr, _, _ = _run(python, "-X", "importtime", "-c", CLI_IMPORTS)
    times = parse_importtime(stderr)
    return {name: round(times[name], 3) for name in PACKAGES if name in times}


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians and their 95 % intervals of one setting's rows."""
    out: dict[str, Any] = {"processes": len(rows), "ml_dtypes": rows[0]["ml_dtypes"]}
    for field in TIMES:
        values = [r[field] for r in rows]
        out[field] = round(statistics.median(values), 3)
        out[f"{field}_ci95"] = _common.median_interval(values, digits=3)
    return out


def paired_differences(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> dict[str, Any]:
    """Per field, the median of b − a over the rounds (each round measured both in turn)."""
    out: dict[str, Any] = {}
    for field in TIMES:
        values = [y[field] - x[field] for x, y in zip(a, b, strict=True)]
        out[field] = round(statistics.median(values), 3)
        out[f"{field}_ci95"] = _common.median_interval(values, digits=3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", nargs="+", default=[sys.executable], metavar="PY")
    parser.add_argument("--exits", default="cli", help=f"comma-separated: {', '.join(EXITS)}")
    parser.add_argument("--repeats", type=int, default=20, help="rounds of all settings")
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    exits = _common.choose_names(parser, args.exits, list(EXITS), "--exits")
    for python in args.python:
        if not (os.path.isfile(python) and os.access(python, os.X_OK)):
            parser.error(f"--python {python!r} is not an executable file")
    settings = [(python, exit_kind) for python in args.python for exit_kind in exits]
    rows: dict[tuple[str, str], list[dict[str, Any]]] = {s: [] for s in settings}
    for repeat in range(args.repeats):
        for python, exit_kind in settings:
            row = measure(python, exit_kind)
            row["repeat"] = repeat
            print(json.dumps(row), file=sys.stderr, flush=True)
            rows[(python, exit_kind)].append(row)
    names = [f"{python} ({exit_kind} exit)" for python, exit_kind in settings]
    report: dict[str, Any] = {
        "benchmark": "startup",
        "machine": machine_info(),
        "repeats": args.repeats,
        "settings": {name: summarize(rows[s]) for name, s in zip(names, settings, strict=True)},
        "imports": {python: import_breakdown(python) for python in args.python},
        "rows": [row for s in settings for row in rows[s]],
    }
    report["paired_differences_from_the_first"] = {
        name: paired_differences(rows[settings[0]], rows[s])
        for name, s in zip(names[1:], settings[1:], strict=True)
    }
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
