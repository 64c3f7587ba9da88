"""What a live run measures: frames, latency (in bounded memory), frames behind, bad reports."""

from __future__ import annotations

import math
import random
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

__all__ = ["LatencyStats", "LiveStats"]


class LatencyStats:
    """Latency samples in memory that does not grow with the run.

    Count and maximum are exact; the median and percentiles come from a uniform reservoir of
    ``capacity`` samples (exact while the run has fewer; Vitter's algorithm R, seeded), the
    status line's from the last ``recent``.

    Parameters
    ----------
    capacity : int
        Reservoir size (4096 floats: 32 kB).
    recent : int
        Samples kept for the status line.
    seed : int
        Of the reservoir's replacement choices.
    """

    def __init__(self, capacity: int = 4096, recent: int = 50, seed: int = 0) -> None:
        self.count = 0
        self.max = math.nan
        self._reservoir = np.empty(capacity)
        self._recent: deque[float] = deque(maxlen=recent)
        self._rng = random.Random(seed)

    def add(self, seconds: float) -> None:
        """One sample, s."""
        self.count += 1
        if not seconds <= self.max:  # also the first (max NaN)
            self.max = seconds
        self._recent.append(seconds)
        cap = len(self._reservoir)
        if self.count <= cap:
            self._reservoir[self.count - 1] = seconds
        else:
            j = self._rng.randrange(self.count)
            if j < cap:
                self._reservoir[j] = seconds

    def sample(self) -> np.ndarray:
        """The reservoir: every sample so far, or a uniform subset of ``capacity`` of them, s."""
        return self._reservoir[: min(self.count, len(self._reservoir))].copy()

    def recent(self) -> list[float]:
        """The last ``recent`` samples, s."""
        return list(self._recent)


@dataclass
class LiveStats:
    """What a live run measured."""

    frames: int = 0
    latency: LatencyStats = field(default_factory=LatencyStats)  # last byte read -> estimate
    behind: int = 0  # frames whose estimate came later than one frame interval after arrival
    bad: list[int] = field(default_factory=list)  # bad reports per IMU
    restarts: int = 0  # board resets bridged
    started: float = field(default_factory=time.monotonic)

    def summary(self) -> str:
        """One line: frames, rate, latency median / p99 / max, frames behind, bad reports per
        IMU, board restarts."""
        lat = self.latency.sample() * 1e3 if self.latency.count else np.array([math.nan])
        dur = time.monotonic() - self.started
        line = (
            f"{self.frames} frames in {dur:.1f} s ({self.frames / max(dur, 1e-9):.1f} Hz); "
            f"latency median {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
            f"max {1e3 * self.latency.max:.2f} ms; {self.behind} frame(s) behind; "
            f"bad reports per IMU {counts(self.bad)}"
        )
        if self.restarts:
            line += f"; {self.restarts} board restart(s)"
        return line


def counts(bad: list[int]) -> str:
    """Bad reports per IMU as ``[0 3 0]``: the summary's and the status line's form."""
    return "[" + " ".join(str(b) for b in bad) + "]"
