"""From a board's frame to stream time and orientations: the clock and, in raw mode, the
Mahony filters."""

from __future__ import annotations

import numpy as np

from ..drivers.imu_protocol import ImuFrame
from ..mahony import MahonyFilter
from ..model.so3 import matrix_to_quat_wxyz

__all__ = ["RawOrientations", "StreamClock", "mahony_step"]


class StreamClock:
    """The board's clock as stream time, s, from 0 at the first frame: uint32 wraps unrolled,
    restarts (:attr:`ImuFrame.restarted`) bridged by one frame interval. Integer microseconds,
    so the times are exact however long the run."""

    def __init__(self, period_us: int) -> None:
        self.period_us = period_us
        self._us: int | None = None
        self._last = 0

    def __call__(self, frame: ImuFrame) -> float:
        if self._us is None:
            self._us = 0
        elif frame.restarted:
            self._us += self.period_us
        else:
            self._us += (frame.t_us - self._last) & 0xFFFFFFFF
        self._last = frame.t_us
        return self._us * 1e-6


def mahony_step(flt: MahonyFilter, dt: float, gyro, accel, mag) -> np.ndarray:
    """One filter update, or NaN (a bad report) with the filter's state kept: for raw signals
    that are not finite, or an update that would leave it non-finite (the first reading
    initialises it, and an all-zero one, as a board sends while starting, cannot)."""
    nan = np.full((3, 3), np.nan)
    if not (np.isfinite(gyro).all() and np.isfinite(accel).all() and np.isfinite(mag).all()):
        return nan
    R0, bias0 = flt.R, flt.bias.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        R = flt.update(dt, gyro, accel, mag)
    if np.isfinite(R).all():
        return R
    flt.R, flt.bias = R0, bias0
    return nan


class RawOrientations:
    """One Mahony filter per IMU, turning raw signals into orientations (AMG mode).

    Each filter's time step is measured from its own last good update, so an IMU whose reports
    were bad for a while resumes with the time that really passed.

    Parameters
    ----------
    n : int
        IMU count.
    """

    def __init__(self, n: int) -> None:
        self.filters = [MahonyFilter() for _ in range(n)]
        self.filtered_at = [0.0] * n  # time of each filter's last update

    def __call__(self, frame: ImuFrame, t: float) -> np.ndarray:
        """Orientations at stream time ``t``, (n, 4) wxyz; NaN rows for bad reports."""
        R = []
        for i, flt in enumerate(self.filters):
            dt = t - self.filtered_at[i] if flt.R is not None else 0.0
            R.append(mahony_step(flt, dt, frame.gyro[i], frame.accel[i], frame.mag[i]))
            if flt.R is not None and np.isfinite(R[-1]).all():
                self.filtered_at[i] = t
        R = np.array(R)
        ok = np.isfinite(R).all(axis=(1, 2))
        quat = np.full((len(self.filters), 4), np.nan)
        if ok.any():
            quat[ok] = matrix_to_quat_wxyz(R[ok])
        return quat
