"""The expected failures of a run, each with its own exit code for the command line.

Anything else that reaches `main` is a bug and keeps its traceback.
"""

from __future__ import annotations

import errno


def first_line(err: BaseException, limit: int | None = None) -> str:
    """The first line of `err`'s message (its type's name if empty), cut to `limit`
    characters: what a one-line error quotes of a library's exception."""
    text = str(err).strip()
    line = text.splitlines()[0] if text else type(err).__name__
    if limit is not None and len(line) > limit:
        line = line[: limit - 3] + "..."
    return line


class Std3Error(Exception):
    """An expected failure: the CLI prints `error: <message>` and exits with `exit_code`."""

    exit_code = 1


class ConfigError(Std3Error, ValueError):
    """An invalid configuration or command line (raised before anything compiles)."""

    exit_code = 2


class RunDirError(Std3Error, ValueError):
    """A run directory that cannot be written, read or resumed as asked."""

    exit_code = 3


class ResourceError(Std3Error):
    """The run does not fit this machine (memory, disk), or its devices failed to start."""

    exit_code = 4


class DiskFullError(ResourceError):
    """A write failed because the disk (or the file-size limit) is full."""


# What a full disk, a quota or `ulimit -f` looks like: the errno of an OSError, or the text
# of a tensorstore status inside orbax's ValueError (OUT_OF_RANGE … File too large).
_DISK_FULL_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}
_DISK_FULL_TEXTS = ("No space left on device", "File too large", "Disk quota exceeded")


def disk_full_reason(err: BaseException) -> str | None:
    """The reason, when `err` (or an exception it was raised from) is a full disk."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, OSError) and err.errno in _DISK_FULL_ERRNOS:
            return err.strerror or str(err)
        for text in _DISK_FULL_TEXTS:
            if text in str(err):
                return text
        err = err.__cause__ or err.__context__
    return None


class NonFiniteLossError(Std3Error, RuntimeError):
    """A loss became NaN or inf; the message names the step, variant and seed."""

    exit_code = 5


EXIT_INTERRUPTED = 130  # Ctrl-C / SIGTERM, as a shell reports SIGINT
