"""The simulator's truth of each frame an emulated IMU board sends, recorded beside the frame.

A simulated live or control run records its truth where ``pcc simulate`` does, in ``gt_``
columns of ``frames.csv`` (recording-format.md), so ``pcc evaluate`` and ``pcc compare`` read it
as they read a simulated recording. A live recording keeps only the frames that arrived: a frame
lost in transit leaves no row, and the first one to arrive is ``t = 0``. So a row's truth is
found by the frame's own stamp, never by the row's position or its stream time: the emulated
board stamps its frame k with ``seq = k`` and board time ``t_us = k * period_us``, and a
row's truth is that of frame k. Hardware runs have no :class:`FrameTruth`, so they claim none.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from ..drivers.imu import DeviceError
from ..drivers.imu_protocol import ImuFrame

__all__ = ["FrameTruth"]

#: The frame stamp's counters wrap as the firmware's do (FRAME.md): seq uint16, t_us uint32.
_SEQ_MASK = 0xFFFF
_T_US_MASK = 0xFFFFFFFF


class FrameTruth:
    """The truth of a frame, found by its stamp.

    Parameters
    ----------
    columns : sequence of str
        The ``gt_`` columns (recording-format.md), in the order ``values`` gives them.
    period_us : int
        The emulated board's clock step between frames, us
        (:attr:`~pcc_estimation.drivers.emulators.EmulatedImuBoard.period_us`).
    values : callable
        ``values(k)`` is the truth of the board's frame k (0-based, as sent), shape
        (len(columns),), in each column's unit (rad, m). Frame k's truth exists once the board
        has sent it.

    Notes
    -----
    Calls must come in the order the frames arrive: the board time is unrolled across its
    uint32 wrap (every 71.6 min) from one frame to the next.
    """

    def __init__(
        self, columns: Sequence[str], period_us: int, values: Callable[[int], np.ndarray]
    ) -> None:
        self.columns = list(columns)
        self.period_us = int(period_us)
        self._values = values
        self._t_us: int | None = None  # board time of the last frame, unrolled, us
        self._last = 0

    @classmethod
    def of_frames(cls, frames: pd.DataFrame, period_us: int) -> FrameTruth:
        """The ``gt_`` columns of a simulated ``frames.csv`` table whose row k the board sends
        as its frame k.

        Parameters
        ----------
        frames : pandas.DataFrame
            A simulated recording's frames (:func:`~pcc_estimation.simulate.simulate`).
        period_us : int
            The board's clock step, us.
        """
        columns = [c for c in frames.columns if c.startswith("gt_")]
        table = frames[columns].to_numpy(float)
        return cls(columns, period_us, table.__getitem__)

    def frame_index(self, frame: ImuFrame) -> int:
        """The board's index k of ``frame``, from its stamp.

        Raises
        ------
        DeviceError
            The stamp is not one the emulated board gives (``t_us`` off its grid, or ``seq``
            not ``k`` mod 2^16): the board was reset, or is not the emulated one.
        """
        if self._t_us is None:
            self._t_us = frame.t_us
        else:
            self._t_us += (frame.t_us - self._last) & _T_US_MASK
        self._last = frame.t_us
        k, off_grid = divmod(self._t_us, self.period_us)
        if off_grid or (k & _SEQ_MASK) != frame.seq:
            raise DeviceError(
                f"frame {frame.seq} (board time {frame.t_us} us): not a stamp of the emulated "
                f"board (frame k is seq k, t_us k * {self.period_us}), so its simulated truth "
                "is unknown"
            )
        return k

    def __call__(self, frame: ImuFrame) -> dict[str, float]:
        """The truth columns of ``frame``'s row: ``gt_`` name -> value (rad, m)."""
        values = np.asarray(self._values(self.frame_index(frame)), dtype=float)
        return dict(zip(self.columns, values.tolist(), strict=True))
