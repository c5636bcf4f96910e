"""metrics.csv: reading it, and checking it before a resume appends to it.

A resume keeps the rows up to its checkpoint's step and appends the rest, so the file must be
this run's: its header, one row per (step, run), every row whole. `check_metrics` says what
is wrong in one line, or what it can repair safely: rows repeated word for word (dropped),
and damaged rows at the end of the file, as a write cut short by a crash or a full disk
leaves them (dropped, and their chunk trained again, which needs a checkpoint before it).
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from std3_jax.errors import RunDirError

INT_COLUMNS = ("step", "seed")
STR_COLUMNS = ("variant",)
FIX = "restore it from a copy, or train the run afresh in a new directory"


def _converted(row: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in row.items():
        if k in INT_COLUMNS:
            number = float(v)
            if not number.is_integer():
                raise ValueError(f"{k} {v!r} is not an integer")
            out[k] = int(number)
        elif k in STR_COLUMNS:
            out[k] = v
        else:
            out[k] = float(v)
    return out


def read_metrics(path: str) -> list[dict[str, Any]]:
    """Rows of a metrics.csv, numbers converted (strict: any damage raises ValueError)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [_converted(r) for r in rows]


@dataclasses.dataclass(frozen=True)
class MetricsCheck:
    """What `check_metrics` found: the good rows (duplicates dropped), how many repeated
    rows it dropped, and where damaged trailing rows begin (None: none)."""

    rows: list[dict[str, Any]]
    duplicates: int = 0
    damaged_lines: int = 0
    # The last env step through which every chunk's rows are whole (None: no whole chunk):
    # a resume restarts from a checkpoint at or before it and recomputes the rest.
    complete_through: int | None = None

    def notes(self) -> list[str]:
        """One line per repair, for the log and the user."""
        notes = []
        if self.duplicates:
            noun = "row" if self.duplicates == 1 else "rows"
            notes.append(f"metrics.csv: dropped {self.duplicates} repeated {noun}")
        if self.damaged_lines:
            one = self.damaged_lines == 1
            notes.append(
                f"metrics.csv: dropped {self.damaged_lines} damaged {'line' if one else 'lines'}"
                f" at its end (a write cut short); {'its chunk is' if one else 'their chunks are'}"
                " trained again"
            )
        return notes


def check_metrics(
    path: str,
    header: Sequence[str],
    runs: Sequence[tuple[Any, ...]],
    first_step: int,
    eval_every: int,
) -> MetricsCheck:
    """Check the metrics.csv at `path` against the run's `header` and its `runs` (the key
    columns after `step` of each run's rows; rows of steps `first_step`, `first_step +
    eval_every`, …); raises `RunDirError` naming the file and what to do when it cannot be
    repaired safely. A missing file holds no rows."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            lines = f.read().splitlines()
    except FileNotFoundError:
        return MetricsCheck(rows=[])
    except UnicodeDecodeError:
        raise RunDirError(f"{path} is not a text CSV (binary data in it); {FIX}") from None
    except OSError as err:
        raise RunDirError(f"cannot read {path}: {err.strerror or err}") from None
    if not lines:
        return MetricsCheck(rows=[])
    found = next(csv.reader([lines[0]]))
    if found != list(header):
        missing = [c for c in header if c not in found]
        extra = [c for c in found if c not in header]
        what = (f"missing {', '.join(missing)}" if missing else "") + (
            f"{'; ' if missing else ''}unexpected {', '.join(extra)}" if extra else ""
        )
        raise RunDirError(
            f"{path}'s header is not this run's ({what or 'columns out of order'}); {FIX}"
        )
    keys_of_runs = {_norm(run) for run in runs}
    width = len(next(iter(runs)))
    good: list[dict[str, Any]] = []
    seen: dict[tuple[Any, ...], str] = {}  # key → its line as written
    duplicates = 0
    first_damaged: int | None = None
    for number, line in enumerate(lines[1:], start=2):
        row = _parse(line, header, keys_of_runs, width)
        if row is None:
            if first_damaged is None:
                first_damaged = number
            continue
        if first_damaged is not None:
            raise RunDirError(
                f"{path} line {first_damaged} is damaged, and whole rows follow it; {FIX}"
            )
        key = (row["step"], *_norm(tuple(row[c] for c in header[1 : 1 + width])))
        if key in seen:
            if seen[key] != line:
                raise RunDirError(
                    f"{path} line {number} repeats the row of step {row['step']}, "
                    f"{row['variant']} seed {row['seed']} with other values; {FIX}"
                )
            duplicates += 1
            continue
        seen[key] = line
        good.append(row)
    damaged = 0 if first_damaged is None else len(lines) - first_damaged + 1
    per_step = collections.Counter(r["step"] for r in good)
    complete_through = None
    step = first_step
    while per_step.get(step) == len(keys_of_runs):
        complete_through, step = step, step + eval_every
    return MetricsCheck(good, duplicates, damaged, complete_through)


def _norm(key: tuple[Any, ...]) -> tuple[Any, ...]:
    """A run key with NaN as "nan", so that keys compare and hash (a swept value that a
    variant ignores is NaN in its rows)."""
    return tuple("nan" if isinstance(x, float) and math.isnan(x) else x for x in key)


def _parse(
    line: str, header: Sequence[str], runs: set[tuple[Any, ...]], width: int
) -> dict[str, Any] | None:
    """The row of one line, or None when it is damaged (short, long, not numbers, or a run
    this directory does not train)."""
    try:
        fields = next(csv.reader([line]))
    except (csv.Error, StopIteration):
        return None
    if len(fields) != len(header):
        return None
    try:
        row = _converted(dict(zip(header, fields)))
    except ValueError:
        return None
    if _norm(tuple(row[c] for c in header[1 : 1 + width])) not in runs:
        return None
    return row
