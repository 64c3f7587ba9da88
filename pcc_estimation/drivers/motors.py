"""Tendon motors: Dynamixel XM430-W210-T on Protocol 2.0 through dynamixel-sdk.

:class:`TendonMotors` pings every motor, puts it in extended position mode with a profile
velocity and acceleration, enables torque, and then sets tendon lengths (group sync write of
goal positions) and reads them back (group sync read of present positions). Lengths map to ticks
through the spool radius, relative to a zero taken when the driver starts (or given); commands
outside the soft length limits are refused. Torque goes off on close, on any exception inside
``with``, and on Ctrl-C.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np
from dynamixel_sdk import (
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)
from numpy.typing import NDArray

from ..errors import PccError
from .dynamixel_bus import XM430

__all__ = ["MotorError", "TendonMotors"]

TICKS_PER_TURN = 4096
EXTENDED_POSITION = 4


class MotorError(PccError, RuntimeError):
    """A motor problem; ``str()`` is one line naming the motor and the port."""


class TendonMotors:
    """Tendon lengths through Dynamixel motors.

    Parameters
    ----------
    port : str
        Serial port of the U2D2 (or a pty in tests).
    ids : sequence of int
        Motor IDs, one per tendon, in tendon order.
    spool_radius : float or sequence
        Spool radius per motor, m: a tendon shortens by ``radius * angle``.
    direction : sequence of +1/-1, optional
        +1 where positive ticks shorten the tendon (default all +1).
    min_length, max_length : sequence of float, optional
        Soft limits per tendon, m (default none).
    zero_length : sequence of float, optional
        Tendon lengths at the present positions when the driver starts, m (default 0: lengths
        are then changes from the start).
    baudrate : int
    profile_velocity : int
        XM430 units (0.229 rpm); 0 means as fast as possible.
    profile_acceleration : int
        XM430 units (214.577 rev/min^2).
    """

    def __init__(
        self,
        port: str,
        ids: Sequence[int],
        spool_radius: float | Sequence[float],
        direction: Sequence[int] | None = None,
        min_length: Sequence[float] | None = None,
        max_length: Sequence[float] | None = None,
        zero_length: Sequence[float] | None = None,
        baudrate: int = 57600,
        profile_velocity: int = 100,
        profile_acceleration: int = 20,
    ) -> None:
        self.port_name = port
        self.ids = [int(i) for i in ids]
        m = len(self.ids)
        self.radius = np.broadcast_to(np.asarray(spool_radius, dtype=float), (m,)).copy()
        self.direction = np.ones(m) if direction is None else np.asarray(direction, float)
        self.min_length = None if min_length is None else np.asarray(min_length, float)
        self.max_length = None if max_length is None else np.asarray(max_length, float)
        self._port = PortHandler(port)
        self._ph = PacketHandler(2.0)
        try:
            opened = self._port.openPort()
        except Exception as e:  # noqa: BLE001 - the SDK raises pyserial's errors as they come
            raise MotorError(f"{port}: cannot open the motor port ({e})") from None
        if not opened:
            raise MotorError(f"{port}: cannot open the motor port")
        self._torque_on = False
        try:
            if not self._port.setBaudRate(baudrate):
                raise MotorError(f"{port}: cannot set baud rate {baudrate}")
            for i in self.ids:
                model, res, err = self._ph.ping(self._port, i)
                self._check(res, err, i, "ping")
                if model != XM430.MODEL:
                    raise MotorError(f"{port}: motor {i} is model {model}, expected XM430 (1030)")
                self._write(i, XM430.TORQUE_ENABLE, 1, 0)
                self._write(i, XM430.OPERATING_MODE, 1, EXTENDED_POSITION)
                self._write(i, XM430.PROFILE_ACCELERATION, 4, profile_acceleration)
                self._write(i, XM430.PROFILE_VELOCITY, 4, profile_velocity)
            self._sync_write = GroupSyncWrite(self._port, self._ph, XM430.GOAL_POSITION, 4)
            self._sync_read = GroupSyncRead(self._port, self._ph, XM430.PRESENT_POSITION, 4)
            for i in self.ids:
                self._sync_read.addParam(i)
            self.zero_ticks = self._present_ticks()
            self.zero_length = (
                np.zeros(m) if zero_length is None else np.asarray(zero_length, float)
            )
            for i in self.ids:
                self._write(i, XM430.TORQUE_ENABLE, 1, 1)
            self._torque_on = True
        except BaseException:
            self.close()
            raise

    # -- low level -----------------------------------------------------------------------
    def _check(self, res: int, err: int, motor: int, what: str) -> None:
        if res != COMM_SUCCESS:
            raise MotorError(
                f"{self.port_name}: motor {motor} does not answer ({what}: "
                f"{self._ph.getTxRxResult(res)})"
            )
        if err:
            raise MotorError(
                f"{self.port_name}: motor {motor} reports an error on {what} "
                f"({self._ph.getRxPacketError(err)})"
            )

    def _write(self, motor: int, addr: int, size: int, value: int) -> None:
        fn = {1: self._ph.write1ByteTxRx, 4: self._ph.write4ByteTxRx}[size]
        res, err = fn(self._port, motor, addr, value & ((1 << (8 * size)) - 1))
        self._check(res, err, motor, f"write of address {addr}")

    def _present_ticks(self) -> NDArray[np.int64]:
        res = self._sync_read.txRxPacket()
        if res != COMM_SUCCESS:
            raise MotorError(
                f"{self.port_name}: sync read of present positions failed "
                f"({self._ph.getTxRxResult(res)})"
            )
        out = []
        for i in self.ids:
            if not self._sync_read.isAvailable(i, XM430.PRESENT_POSITION, 4):
                raise MotorError(f"{self.port_name}: motor {i} did not answer the sync read")
            raw = self._sync_read.getData(i, XM430.PRESENT_POSITION, 4)
            out.append(struct.unpack("<i", struct.pack("<I", raw))[0])
        return np.array(out, dtype=np.int64)

    # -- tendon lengths ------------------------------------------------------------------
    def lengths_to_ticks(self, lengths: NDArray[np.float64]) -> NDArray[np.int64]:
        """Goal ticks for tendon lengths (m): shortening by ``r * angle`` per motor."""
        turns = -(np.asarray(lengths, float) - self.zero_length) / (2 * math.pi * self.radius)
        return self.zero_ticks + np.round(self.direction * turns * TICKS_PER_TURN).astype(int)

    def ticks_to_lengths(self, ticks: NDArray[np.int64]) -> NDArray[np.float64]:
        """Tendon lengths (m) for motor positions (ticks)."""
        turns = (np.asarray(ticks) - self.zero_ticks) / TICKS_PER_TURN * self.direction
        return self.zero_length - turns * 2 * math.pi * self.radius

    def set_lengths(self, lengths: Sequence[float]) -> None:
        """Command tendon lengths, m (one group sync write)."""
        lengths = np.asarray(lengths, dtype=float)
        for k, value in enumerate(lengths):
            lo = None if self.min_length is None else self.min_length[k]
            hi = None if self.max_length is None else self.max_length[k]
            if (
                not math.isfinite(value)
                or (lo is not None and value < lo)
                or (hi is not None and value > hi)
            ):
                raise MotorError(
                    f"{self.port_name}: tendon {k + 1} (motor {self.ids[k]}) length {value:.4f} m "
                    f"is outside its soft limits [{lo}, {hi}] m"
                )
        ticks = self.lengths_to_ticks(lengths)
        self._sync_write.clearParam()
        for i, tk in zip(self.ids, ticks.tolist(), strict=True):
            self._sync_write.addParam(i, list(struct.pack("<i", int(tk))))
        res = self._sync_write.txPacket()
        if res != COMM_SUCCESS:
            raise MotorError(f"{self.port_name}: sync write failed ({self._ph.getTxRxResult(res)})")

    def read_lengths(self) -> NDArray[np.float64]:
        """Present tendon lengths, m (one group sync read)."""
        return self.ticks_to_lengths(self._present_ticks())

    # -- safety --------------------------------------------------------------------------
    def torque_off(self) -> None:
        """Disable torque on every motor, trying all even if some fail."""
        errors = []
        for i in self.ids:
            try:
                res, err = self._ph.write1ByteTxRx(self._port, i, XM430.TORQUE_ENABLE, 0)
                if res != COMM_SUCCESS:
                    errors.append(i)
            except Exception:  # noqa: BLE001 - keep switching the others off
                errors.append(i)
        self._torque_on = False
        if errors:
            raise MotorError(f"{self.port_name}: torque off failed on motor(s) {errors}")

    def close(self) -> None:
        """Torque off, then close the port (idempotent)."""
        try:
            if self._torque_on:
                self.torque_off()
        finally:
            if self._port.is_open:
                self._port.closePort()

    def __enter__(self) -> TendonMotors:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
