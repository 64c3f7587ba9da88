"""Status lines and warnings of a live run, which never make the loop wait."""

from __future__ import annotations

import math
import queue
import sys
import threading
from collections.abc import Callable

import numpy as np

from ..estimators.base import Estimate
from .stats import LiveStats, counts

__all__ = ["Reporter", "status_line", "warn_stderr"]


def warn_stderr(line: str) -> None:
    """The default warning sink: ``pcc: warning: ...`` on stderr, flushed at once."""
    print(f"pcc: warning: {line}", file=sys.stderr, flush=True)


class Reporter:
    """Hands status lines to ``fn`` in a thread of its own, through a one-slot queue: when the
    consumer is slow, new lines replace the waiting one and the loop never waits."""

    def __init__(self, fn: Callable[[str], None]) -> None:
        self._fn = fn
        self._q: queue.Queue[str | None] = queue.Queue(maxsize=1)
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def offer(self, line: str) -> None:
        """Queue ``line`` if the slot is free; otherwise drop it (and count it)."""
        try:
            self._q.put_nowait(line)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while (line := self._q.get()) is not None:
            self._fn(line)

    def close(self) -> None:
        """Stop the thread after the waiting line, without hanging on a stuck consumer."""
        while True:
            try:
                self._q.put(None, timeout=0.5)
                break
            except queue.Full:  # consumer stuck on a line: give up waiting, it is a daemon
                return
        self._thread.join(2.0)


def status_line(est: Estimate, stats: LiveStats) -> str:
    """One status line: stream time, frames, recent latency, drift per IMU, behind, bad."""
    drift = " ".join(f"{math.degrees(d):+.1f}" for d in est.drift)
    lat = stats.latency.recent() or [math.nan]
    return (
        f"t={est.t:7.2f} s  frames {stats.frames}  latency {1e3 * np.median(lat):.2f} ms  "
        f"drift [deg] {drift}  behind {stats.behind}  bad {counts(stats.bad)}"
    )
