"""Progress display: a tqdm bar on a terminal, plain periodic lines anywhere else.

A log file (output redirected, CI) gets one line per :data:`LINE_EVERY_S` seconds at most
(and the last), never carriage-return updates.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

__all__ = ["LINE_EVERY_S", "PlainProgress", "progress_bar"]

#: seconds between two plain progress lines at least
LINE_EVERY_S = 10.0


class PlainProgress:
    """tqdm's ``update``/``n``/``close`` as plain lines on ``stream``: ``desc: n/total unit
    (p %), elapsed s``, printed when :data:`LINE_EVERY_S` passed since the last one, and at
    the end."""

    def __init__(self, total: int, desc: str, unit: str, stream: TextIO | None = None,
                 every_s: float = LINE_EVERY_S):
        self.total, self.desc, self.unit = int(total), desc, unit
        self.stream = stream if stream is not None else sys.stderr
        self.every_s = float(every_s)
        self.n = 0
        self._t0 = self._last = time.monotonic()
        self._printed_n = -1

    def update(self, k: int = 1) -> None:
        self.n += int(k)
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self._line(now)

    def _line(self, now: float) -> None:
        pct = 100.0 * self.n / self.total if self.total else 100.0
        print(f"{self.desc}: {self.n}/{self.total} {self.unit} ({pct:.0f} %), "
              f"{now - self._t0:.0f} s", file=self.stream, flush=True)
        self._last, self._printed_n = now, self.n

    def close(self) -> None:
        if self._printed_n != self.n:
            self._line(time.monotonic())


def progress_bar(total: int, desc: str, unit: str, stream: TextIO | None = None) -> Any:
    """A tqdm bar if ``stream`` (default stderr) is a terminal, else :class:`PlainProgress`."""
    stream = stream if stream is not None else sys.stderr
    if stream.isatty():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, leave=False, file=stream)
    return PlainProgress(total, desc, unit, stream)
