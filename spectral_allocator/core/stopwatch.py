"""Phase timings for log lines."""

from __future__ import annotations

import time


class Stopwatch:
    """Wall seconds of the phases of one piece of work (a map's allocation), for a log line.

    >>> watch = Stopwatch(start=0.0)
    >>> watch.summary()
    '0.00 s ()'
    """

    def __init__(self, start: float):
        self._start = self._last = start
        self._laps: list[tuple[str, float]] = []

    def lap(self, phase: str) -> None:
        now = time.monotonic()
        self._laps.append((phase, now - self._last))
        self._last = now

    def summary(self) -> str:
        phases = ", ".join(f"{phase} {seconds:.2f}" for phase, seconds in self._laps)
        return f"{self._last - self._start:.2f} s ({phases})"


__all__ = ["Stopwatch"]
