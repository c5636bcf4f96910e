"""The expected failures of a run, each with its own exit code for the command line.

Anything else that reaches `main` is a bug and keeps its traceback.
"""

from __future__ import annotations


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
    """The run does not fit this machine (memory), or its devices failed to start."""

    exit_code = 4


class NonFiniteLossError(Std3Error, RuntimeError):
    """A loss became NaN or inf; the message names the step, variant and seed."""

    exit_code = 5


EXIT_INTERRUPTED = 130  # Ctrl-C / SIGTERM, as a shell reports SIGINT
