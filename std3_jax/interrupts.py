"""Stopping a run on SIGINT/SIGTERM without losing anything or printing a traceback.

A signal handler only runs in the main thread between Python bytecodes, so a main thread
blocked in an XLA compile or a device wait would hear Ctrl-C only when that call returns.
`wait` therefore runs such calls in a worker thread while the main thread stays free.

- The first signal sets `StopFlag.requested`; the host loop stops after the round in
  flight, once it is checkpointed. While nothing is in flight that is worth finishing
  (compiling, the warm-up), the handler exits at once with `exit_message`.
- A second signal exits at once, except inside `critical()` (a file being written), where
  it exits as soon as the write is done. Before any exit, `finish_writes` completes the
  checkpoint orbax is still writing in the background, so the newest chunk is not lost.
  The last complete checkpoint stays readable in any case: orbax writes each checkpoint
  to a temporary directory and renames it when complete.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

from std3_jax.errors import EXIT_INTERRUPTED

T = TypeVar("T")
U = TypeVar("U")
_POLL_S = 0.05


class StopFlag:
    """What the training loop knows of signals; install it with `installed()`."""

    def __init__(self) -> None:
        self.requested = False
        self.signal_name = ""
        # When set, the first signal exits at once with this message (nothing to finish).
        self.exit_message: str | None = None
        # Called before exiting: completes a checkpoint still being written (the store's wait).
        self.finish_writes: Callable[[], None] | None = None
        # What is on disk to continue from (read once the writes are finished), for the
        # message of a second signal.
        self.saved_message: Callable[[], str] | None = None
        self._critical = 0
        self._exit_after_critical = False

    def request(self, signum: int, frame: Any) -> None:  # noqa: ARG002
        name = signal.Signals(signum).name
        if self.exit_message is not None and not self.requested:
            self.signal_name = name
            self._exit(f"interrupted by {name}: {self.exit_message}")
        if self.requested:
            if self._critical:
                self._exit_after_critical = True
                return
            self._exit(f"second {name}: exiting now", with_saved=True)
        self.requested = True
        self.signal_name = name
        print(
            f"\n{name}: stopping after the current chunk (interrupt again to exit at once)",
            file=sys.stderr,
            flush=True,
        )

    def _saved(self) -> str:
        """ "; " and what is on disk to continue from, when the loop said (`saved_message`)."""
        if self.saved_message is None:
            return ""
        try:
            return f"; {self.saved_message()}"
        except Exception:  # noqa: BLE001 - the exit must not fail on its message
            return ""

    def _exit(self, message: str, with_saved: bool = False) -> None:
        if self.finish_writes is not None:
            try:
                self.finish_writes()
            except Exception as err:  # noqa: BLE001 - a failed write must not stop the exit
                print(f"\nthe checkpoint being written failed: {err}", file=sys.stderr)
        if with_saved:  # read once the writes above are complete
            message += self._saved()
        print(f"\n{message}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(EXIT_INTERRUPTED)  # no interpreter teardown under a running XLA thread

    @contextmanager
    def critical(self) -> Iterator[None]:
        """A block a second signal must not cut short (writing a file)."""
        self._critical += 1
        try:
            yield
        finally:
            self._critical -= 1
            if not self._critical and self._exit_after_critical:
                self._exit("second interrupt: exiting now", with_saved=True)

    @contextmanager
    def installed(self) -> Iterator[StopFlag]:
        """Handle SIGINT and SIGTERM with this flag inside the block (main thread only)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        signals = (signal.SIGINT, signal.SIGTERM)
        previous = {s: signal.signal(s, self.request) for s in signals}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)


def _start(fn: Callable[[], T], name: str) -> tuple[threading.Thread, dict[str, Any]]:
    """`fn()` started in a daemon thread; the outcome dict gets its "value" or "error"."""
    outcome: dict[str, Any] = {}

    def target() -> None:
        try:
            outcome["value"] = fn()
        except BaseException as err:  # noqa: BLE001 - re-raised in the caller's thread
            outcome["error"] = err

    worker = threading.Thread(target=target, name=name, daemon=True)
    worker.start()
    return worker, outcome


def _result(outcome: dict[str, Any]) -> Any:
    """The value of a finished `_start` call, or its exception raised here."""
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


def wait(fn: Callable[..., T], *args: Any) -> T:
    """`fn(*args)` in a worker thread, the main thread polling so that signals are handled
    while it runs. Returns its result or raises its exception."""
    worker, outcome = _start(lambda: fn(*args), "std3-wait")
    while worker.is_alive():
        worker.join(_POLL_S)
    return _result(outcome)


def overlapped(first: Callable[[], T], second: Callable[[], U]) -> tuple[T, U]:
    """`first()` in a worker thread while `second()` runs in this one; both results, or the
    first exception (of `second`, else of `first`) once both have ended. For two XLA
    calls that release the GIL (a compile and a run), so that they share the cores."""
    worker, outcome = _start(first, "std3-overlap")
    try:
        other = second()
    finally:
        worker.join()
    return _result(outcome), other
