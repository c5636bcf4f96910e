"""`interrupts`: two calls at once (the training compile beside the warm-up), and what a
signal does before the process exits."""

import signal
import threading

import pytest

from std3_jax import interrupts
from std3_jax.errors import EXIT_INTERRUPTED
from std3_jax.interrupts import StopFlag, overlapped, wait


def test_overlapped_runs_both_at_once_and_returns_both_results():
    """Each call waits for the other to have started: sequential calls would time out."""
    started = {"first": threading.Event(), "second": threading.Event()}

    def call(me: str, other: str, value: int) -> int:
        started[me].set()
        assert started[other].wait(timeout=10), f"{other} never ran beside {me}"
        return value

    results = overlapped(lambda: call("first", "second", 1), lambda: call("second", "first", 2))
    assert results == (1, 2)


def test_overlapped_raises_either_error_after_both_ended():
    finished = threading.Event()

    def slow_then_done() -> int:
        finished.wait(timeout=0.2)
        finished.set()
        return 1

    def fails() -> int:
        raise ValueError("second failed")

    with pytest.raises(ValueError, match="second failed"):
        overlapped(slow_then_done, fails)
    assert finished.is_set()  # the first call was waited for

    def first_fails() -> int:
        raise KeyError("first failed")

    with pytest.raises(KeyError, match="first failed"):
        overlapped(first_fails, lambda: 2)


def test_wait_of_overlapped_passes_the_results_through():
    assert wait(overlapped, lambda: "compiled", lambda: "warmed up") == ("compiled", "warmed up")


class _Exited(Exception):
    pass


@pytest.fixture
def exits(monkeypatch) -> list[str]:
    """What happened in order: "finish" (the store's wait) and "exit CODE" (os._exit)."""
    events: list[str] = []

    def fake_exit(code: int) -> None:
        events.append(f"exit {code}")
        raise _Exited

    monkeypatch.setattr(interrupts.os, "_exit", fake_exit)
    return events


def test_a_second_signal_completes_the_checkpoint_being_written_before_it_exits(exits):
    flag = StopFlag()
    flag.finish_writes = lambda: exits.append("finish")
    flag.request(signal.SIGINT, None)
    assert flag.requested and exits == []  # the first one only asks the loop to stop
    with pytest.raises(_Exited):
        flag.request(signal.SIGINT, None)
    assert exits == ["finish", f"exit {EXIT_INTERRUPTED}"]


def test_a_second_signal_says_what_is_saved_once_the_write_is_done(exits, capsys):
    flag = StopFlag()
    flag.finish_writes = lambda: exits.append("finish")
    flag.saved_message = lambda: f"saved after {exits}"
    flag.request(signal.SIGINT, None)
    with pytest.raises(_Exited):
        flag.request(signal.SIGINT, None)
    assert "second SIGINT: exiting now; saved after ['finish']" in capsys.readouterr().err


def test_a_second_signal_inside_a_write_exits_after_it_and_after_the_background_write(exits):
    flag = StopFlag()
    flag.finish_writes = lambda: exits.append("finish")
    flag.request(signal.SIGTERM, None)
    with pytest.raises(_Exited), flag.critical():
        flag.request(signal.SIGTERM, None)
        exits.append("file written")
    assert exits == ["file written", "finish", f"exit {EXIT_INTERRUPTED}"]


def test_a_write_that_fails_does_not_stop_the_exit(exits, capsys):
    flag = StopFlag()

    def failing_write() -> None:
        exits.append("finish")
        raise OSError("No space left on device")

    flag.finish_writes = failing_write
    flag.request(signal.SIGINT, None)
    with pytest.raises(_Exited):
        flag.request(signal.SIGINT, None)
    assert exits == ["finish", f"exit {EXIT_INTERRUPTED}"]
    assert "the checkpoint being written failed: No space left on device" in capsys.readouterr().err


def test_a_first_signal_while_compiling_exits_at_once_after_the_store_and_its_message(
    exits, capsys
):
    """As `experiment.run` sets it up while compiling: the store's wait (nothing is in
    flight yet) and the message of what is on disk; the first signal exits."""
    flag = StopFlag()
    flag.finish_writes = lambda: exits.append("finish")
    flag.exit_message = "no chunk had finished"
    with pytest.raises(_Exited):
        flag.request(signal.SIGINT, None)
    assert exits == ["finish", f"exit {EXIT_INTERRUPTED}"]
    assert "interrupted by SIGINT: no chunk had finished" in capsys.readouterr().err
