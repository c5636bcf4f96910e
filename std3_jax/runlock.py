"""One writer per run directory: an exclusive lock on `DIR/.lock`, held while a run trains.

The lock is `fcntl.flock` on an open file, so the operating system releases it whenever the
holder exits, a `kill -9` included. The file names its holder while held and is emptied on
a clean release; one that still names a holder nobody runs as is stale (its writer was
killed): the next writer takes it over and says so. Reading a run
directory (`load_policy`, `evaluate`, `RunDir`) takes no lock.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from typing import Any, TextIO

from std3_jax.errors import RunDirError

LOCK_FILE = ".lock"


def _holder() -> dict[str, Any]:
    return {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}


def _describe(holder: dict[str, Any] | None) -> str:
    if not holder:
        return "another process"
    since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(holder.get("since", 0)))
    return f"process {holder.get('pid')} on {holder.get('host')} (since {since})"


def _read_holder(f: TextIO) -> dict[str, Any] | None:
    f.seek(0)
    try:
        holder = json.loads(f.read() or "null")
    except json.JSONDecodeError:
        return None
    return holder if isinstance(holder, dict) else None


def lock_path(directory: str) -> str:
    return os.path.join(directory, LOCK_FILE)


def is_held(directory: str) -> bool:
    """Whether a live process holds the lock of `directory` (no file is created)."""
    return held_by(directory) is not None


def held_by(directory: str) -> str | None:
    """Who holds the lock of `directory`, or None when nobody does (or there is no lock file).
    Creates nothing."""
    path = lock_path(directory)
    try:
        f = open(path)  # noqa: SIM115 - closed below, after the probe
    except OSError:
        return None
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _describe(_read_holder(f))
        except OSError:
            return None
        fcntl.flock(f, fcntl.LOCK_UN)
        return None


def _busy(directory: str, holder: str, doing: str) -> RunDirError:
    return RunDirError(
        f"cannot {doing} {directory}: {holder} is training it (one writer per run "
        "directory); wait for it to finish or stop it first"
    )


def check_free(directory: str, doing: str) -> None:
    """Raise `RunDirError` if a live process holds the lock of `directory`."""
    holder = held_by(directory)
    if holder is not None:
        raise _busy(directory, holder, doing)


class RunLock:
    """The writer's lock of one run directory, a context manager (see the module docstring).

    `acquire` raises `RunDirError` when another live process holds it, and returns the
    message to print when it took over a stale lock (else None)."""

    def __init__(self, directory: str) -> None:
        self.directory = directory
        self._file: TextIO | None = None

    def acquire(self, doing: str = "write") -> str | None:
        os.makedirs(self.directory, exist_ok=True)
        f = open(lock_path(self.directory), "a+")  # noqa: SIM115 - held until release()
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _describe(_read_holder(f))
            f.close()
            raise _busy(self.directory, holder, doing) from None
        previous = _read_holder(f)
        f.seek(0)
        f.truncate()
        f.write(json.dumps(_holder()))
        f.flush()
        self._file = f
        if previous:  # a clean release empties the file: its holder was killed
            return (
                f"took over the lock of {self.directory} from {_describe(previous)}, which "
                "no longer holds it (the process ended without releasing it)"
            )
        return None

    def release(self) -> None:
        if self._file is None:
            return
        try:
            self._file.seek(0)
            self._file.truncate()  # empty: released, not abandoned
            self._file.flush()
            fcntl.flock(self._file, fcntl.LOCK_UN)
        finally:
            self._file.close()
            self._file = None

    @property
    def held(self) -> bool:
        return self._file is not None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
