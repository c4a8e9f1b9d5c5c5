"""Ctrl-C (SIGINT) and SIGTERM: end a run with status ``interrupted`` and its record so far.

:func:`handling_signals` (the CLI wraps every command in it) turns both signals into an
:class:`Interrupted` exception, raised where the program is, so that ``finally`` blocks run and
temporary folders are removed. Code that must not be cut in the middle (the servo loop's
frame, writing the record and the video, moving outputs into place) runs inside
:func:`deferred`: a signal there is only noted, the servo loop polls it once per frame
(:func:`poll`) and ends with status ``interrupted``, and a signal not polled is raised when the
outermost deferred block ends. Later signals, while the record is being written, are noted and
do not cut it short. Exit status: 128 + the signal number (130 for SIGINT, 143 for SIGTERM).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType
from typing import Any

__all__ = ["Interrupted", "deferred", "handling_signals", "poll", "received"]

_state: dict[str, Any] = {"depth": 0, "pending": None, "received": None, "active": False}


class Interrupted(BaseException):  # noqa: N818 -- like KeyboardInterrupt, not an error
    """The process received SIGINT or SIGTERM (a BaseException, like KeyboardInterrupt).

    Attributes:
        signum: the signal number.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal.Signals(signum).name}")

    @property
    def exit_code(self) -> int:
        """The shell's convention: 128 + the signal number."""
        return 128 + self.signum


def _handler(signum: int, frame: FrameType | None) -> None:
    first = _state["received"] is None
    if first:
        _state["received"] = signum
    if _state["depth"] > 0 or not first:
        if first:
            _state["pending"] = signum
        else:
            print(f"vs-mujoco: {signal.Signals(signum).name} received again; finishing the "
                  "record first", file=sys.stderr)
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def handling_signals() -> Iterator[None]:
    """Install the SIGINT/SIGTERM handlers for the duration of the block (main thread only;
    elsewhere this does nothing)."""
    if threading.current_thread() is not threading.main_thread() or _state["active"]:
        yield
        return
    old = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    _state.update(depth=0, pending=None, received=None, active=True)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _state.update(active=False, depth=0, pending=None)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A block a signal does not cut: the signal is noted, and raised (as
    :class:`Interrupted`) when the outermost such block ends, unless :func:`poll` took it."""
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
        if _state["depth"] == 0 and _state["pending"] is not None:
            signum, _state["pending"] = _state["pending"], None
            raise Interrupted(signum)


def poll() -> int | None:
    """The signal noted inside a deferred block (and forget it), or None."""
    signum, _state["pending"] = _state["pending"], None
    return signum


def received() -> int | None:
    """The first signal received while :func:`handling_signals` was active, or None."""
    return _state["received"]
