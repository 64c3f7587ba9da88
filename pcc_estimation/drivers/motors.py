"""Tendon motors: Dynamixel XM430-W210-T on Protocol 2.0 through dynamixel-sdk.

:class:`TendonMotors` pings every motor, puts it in extended position mode with a profile
velocity and acceleration, enables torque, and then sets tendon lengths (group sync write of
goal positions) and reads them back (group sync read of present positions). Lengths map to ticks
through the spool radius, relative to a zero taken when the driver starts (or given).

Safety:

- Every goal is checked before it is sent: a length that is not finite, outside the soft limits,
  or a goal outside the XM430's extended-position range is a :class:`MotorError` naming the
  tendon, the motor and the value; nothing is sent then.
- Torque goes off on :meth:`TendonMotors.close` (idempotent), on leaving ``with`` whatever the
  reason (exception, ``KeyboardInterrupt``, the CLI's SIGTERM/SIGHUP exception,
  :mod:`pcc_estimation.signals`), and when the constructor fails half-way; a signal arriving
  while the motors are being switched off is held until all have been tried. Torque off is
  tried on every motor even when some fail; those that fail are named with their cause. An
  error already on its way out is never replaced by a torque-off failure: both go into one
  line.
- The port is read with short blocking waits, not the SDK's busy polling, so a loaded host (or
  the emulated bus's thread) is not starved while an answer is due.
- A transaction whose status packet is missing or corrupted (no answer within the SDK's packet
  timeout, a CRC error either way) is retried up to ``retries`` times, ``RETRY_WAIT_S * 2**k``
  apart (a busy bus or host, electrical noise). Every retried instruction is idempotent (reads,
  writes of the same value). Only then is the motor reported as not answering, with the SDK's
  result text; a status packet with the alert bit set is reported with the motor's hardware
  error status decoded (overload, overheating, ...).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Sequence

import numpy as np
from dynamixel_sdk import (
    COMM_PORT_BUSY,
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)
from numpy.typing import NDArray

from ..errors import PccError
from ..signals import deferred
from .xm430 import (
    ERR_ALERT,
    ERR_CRC,
    EXTENDED_POSITION,
    GOAL_RANGE,
    HARDWARE_ERRORS,
    TICKS_PER_TURN,
    XM430,
)

__all__ = ["MotorError", "TendonMotors", "hardware_error_text"]

#: Longest blocking wait of one read of the port while a status packet is due, s.
READ_WAIT_S = 0.002
#: Wait before the first retry of a failed transaction, s (doubled on each further retry).
RETRY_WAIT_S = 0.01
_TRANSIENT = (COMM_RX_TIMEOUT, COMM_RX_CORRUPT, COMM_PORT_BUSY)


class MotorError(PccError, RuntimeError):
    """A motor problem; ``str()`` is one line naming the motor and the port."""


def hardware_error_text(status: int) -> str:
    """The XM430's Hardware Error Status byte in words (``"overload, overheating"``)."""
    names = [name for bit, name in HARDWARE_ERRORS.items() if status >> bit & 1]
    unknown = status & ~sum(1 << b for b in HARDWARE_ERRORS)
    if unknown:
        names.append(f"unknown bits 0x{unknown:02x}")
    return ", ".join(names) or "none"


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
        Soft limits per tendon, m (default none: only the motors' own goal range applies).
    zero_length : sequence of float, optional
        Tendon lengths at the present positions when the driver starts, m (default 0: lengths
        are then changes from the start).
    baudrate : int
    profile_velocity : int
        XM430 units (0.229 rpm); 0 means as fast as possible.
    profile_acceleration : int
        XM430 units (214.577 rev/min^2).
    retries : int
        Retries of a transaction whose status packet is missing or corrupted (see the module
        docstring); 0 fails on the first.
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
        retries: int = 3,
    ) -> None:
        self.port_name = port
        self.ids = [int(i) for i in ids]
        m = len(self.ids)
        self.radius = np.broadcast_to(np.asarray(spool_radius, dtype=float), (m,)).copy()
        self.direction = np.ones(m) if direction is None else np.asarray(direction, float)
        self.min_length = None if min_length is None else np.asarray(min_length, float)
        self.max_length = None if max_length is None else np.asarray(max_length, float)
        self.retries = int(retries)
        self._port = PortHandler(port)
        self._ph = PacketHandler(2.0)
        self._torque_on = False
        try:
            opened = self._port.openPort()
        except Exception as e:  # noqa: BLE001 - the SDK raises pyserial's errors as they come
            raise MotorError(f"{port}: cannot open the motor port ({e})") from None
        if not opened:
            raise MotorError(f"{port}: cannot open the motor port")
        try:
            if not self._port.setBaudRate(baudrate):
                raise MotorError(f"{port}: cannot set baud rate {baudrate}")
            # The SDK polls for a status packet with a non-blocking read in a loop: that spins a
            # core (holding the GIL) while the motor, or an emulated bus in this process, is
            # trying to answer. A short blocking read waits for the bytes instead, at the same
            # packet timeout.
            self._port.ser.timeout = READ_WAIT_S
            # From here on torque may be on (a motor left torqued by an earlier run, or ours).
            self._torque_on = True
            for i in self.ids:
                model = self._ping(i)
                if model != XM430.MODEL:
                    raise MotorError(f"{port}: motor {i} is model {model}, expected XM430 (1030)")
                self._write(i, XM430.TORQUE_ENABLE, 1, 0, "torque enable")
                self._write(i, XM430.OPERATING_MODE, 1, EXTENDED_POSITION, "operating mode")
                self._write(
                    i, XM430.PROFILE_ACCELERATION, 4, profile_acceleration, "profile acceleration"
                )
                self._write(i, XM430.PROFILE_VELOCITY, 4, profile_velocity, "profile velocity")
            self._sync_write = GroupSyncWrite(self._port, self._ph, XM430.GOAL_POSITION, 4)
            self._sync_read = GroupSyncRead(self._port, self._ph, XM430.PRESENT_POSITION, 4)
            for i in self.ids:
                self._sync_read.addParam(i)
            self.zero_ticks = self._present_ticks()
            self.zero_length = (
                np.zeros(m) if zero_length is None else np.asarray(zero_length, float)
            )
            for i in self.ids:
                self._write(i, XM430.TORQUE_ENABLE, 1, 1, "torque enable")
        except BaseException as e:
            self._close_after(e)
            raise

    # -- low level -----------------------------------------------------------------------
    def _retrying(self, fn: Callable[[], tuple]) -> tuple:
        """``fn()`` -> ``(..., result, error)``, repeated while the status packet is missing or
        corrupted, at most ``retries`` times; the last outcome."""
        for attempt in range(self.retries + 1):
            out = fn()
            res, err = out[-2], out[-1]
            transient = res in _TRANSIENT or (res == COMM_SUCCESS and err & ~ERR_ALERT == ERR_CRC)
            if not transient or attempt == self.retries:
                return out
            # The SDK gave up on this transaction and may leave the port marked busy; a late
            # answer, if any, is flushed by the next transmission.
            self._port.is_using = False
            time.sleep(RETRY_WAIT_S * 2**attempt)
        raise AssertionError("unreachable")

    def _check(self, res: int, err: int, motor: int, what: str, alert_ok: bool = False) -> None:
        tries = f", {self.retries + 1} tries" if self.retries else ""
        if res != COMM_SUCCESS:
            raise MotorError(
                f"{self.port_name}: motor {motor} does not answer ({what}: "
                f"{_sdk_text(self._ph.getTxRxResult(res))}{tries})"
            )
        if err & ERR_ALERT and not alert_ok:
            raise MotorError(
                f"{self.port_name}: motor {motor} reports a hardware error on {what} "
                f"({self._hardware_error(motor)})"
            )
        if err & ~ERR_ALERT:
            raise MotorError(
                f"{self.port_name}: motor {motor} reports an error on {what} "
                f"({_sdk_text(self._ph.getRxPacketError(err & ~ERR_ALERT))})"
            )

    def _hardware_error(self, motor: int) -> str:
        """The motor's Hardware Error Status in words (or why it could not be read)."""
        status, res, _ = self._retrying(
            lambda: self._ph.read1ByteTxRx(self._port, motor, XM430.HARDWARE_ERROR_STATUS)
        )
        if res != COMM_SUCCESS:
            return f"hardware error status unreadable: {_sdk_text(self._ph.getTxRxResult(res))}"
        return f"hardware error status 0x{status:02x}: {hardware_error_text(status)}"

    def _ping(self, motor: int) -> int:
        model, res, err = self._retrying(lambda: self._ph.ping(self._port, motor))
        self._check(res, err, motor, "ping")
        return model

    def _write(
        self, motor: int, addr: int, size: int, value: int, what: str, alert_ok: bool = False
    ) -> None:
        fn = {1: self._ph.write1ByteTxRx, 4: self._ph.write4ByteTxRx}[size]
        raw = value & ((1 << (8 * size)) - 1)
        res, err = self._retrying(lambda: fn(self._port, motor, addr, raw))
        self._check(res, err, motor, f"write of {what}", alert_ok)

    def _sync_read_once(self) -> tuple[list[int] | None, int, int, int]:
        """One sync read of present positions: (ticks or None, failing motor, result, error)."""
        res = self._sync_read.txPacket()
        if res != COMM_SUCCESS:
            return None, self.ids[0], res, 0
        out = []
        for i in self.ids:
            data, res, err = self._ph.readRx(self._port, i, 4)
            if res == COMM_SUCCESS and len(data) != 4:
                res = COMM_RX_CORRUPT  # a stray status packet of this motor, not the answer
            if res != COMM_SUCCESS or err:
                self._port.is_using = False  # the SDK leaves it set when a read fails
                return None, i, res, err
            out.append(struct.unpack("<i", bytes(data))[0])
        return out, self.ids[0], COMM_SUCCESS, 0

    def _present_ticks(self) -> NDArray[np.int64]:
        ticks, motor, res, err = self._retrying(self._sync_read_once)
        if ticks is None:
            self._check(res, err, motor, "sync read of present position")
        return np.array(ticks, dtype=np.int64)

    # -- tendon lengths ------------------------------------------------------------------
    def _goal_ticks(self, lengths: NDArray[np.float64]) -> NDArray[np.float64]:
        """Goal ticks (unrounded) for tendon lengths, m: shortening by ``r * angle`` per motor."""
        turns = -(np.asarray(lengths, float) - self.zero_length) / (2 * math.pi * self.radius)
        return self.zero_ticks + self.direction * turns * TICKS_PER_TURN

    def ticks_to_lengths(self, ticks: NDArray[np.int64]) -> NDArray[np.float64]:
        """Tendon lengths (m) for motor positions (ticks)."""
        turns = (np.asarray(ticks) - self.zero_ticks) / TICKS_PER_TURN * self.direction
        return self.zero_length - turns * 2 * math.pi * self.radius

    def check_lengths(self, lengths: Sequence[float]) -> NDArray[np.int64]:
        """The goal ticks for tendon lengths, m, after every check :meth:`set_lengths` makes.

        Raises
        ------
        MotorError
            A length that is not a finite number, outside the soft limits, or whose goal lies
            outside the motor's range (the first such tendon, with its value).
        """
        try:
            lengths = np.asarray(lengths, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise MotorError(
                f"{self.port_name}: tendon lengths {lengths!r} are not numbers"
            ) from None
        if len(lengths) != len(self.ids):
            raise MotorError(
                f"{self.port_name}: {len(lengths)} tendon lengths for {len(self.ids)} motors"
            )
        goal = self._goal_ticks(lengths)
        for k, value in enumerate(lengths):
            lo = None if self.min_length is None else float(self.min_length[k])
            hi = None if self.max_length is None else float(self.max_length[k])
            shown = f"{value:.4f}" if abs(value) < 1e6 else f"{value:.4g}"
            what = f"{self.port_name}: tendon {k + 1} (motor {self.ids[k]}) length {shown} m"
            if not math.isfinite(value):
                raise MotorError(f"{what} is not finite")
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                limits = ", ".join("none" if v is None else f"{v:.4f}" for v in (lo, hi))
                raise MotorError(f"{what} is outside its soft limits [{limits}] m")
            if not abs(goal[k]) <= GOAL_RANGE:
                raise MotorError(
                    f"{what} needs goal position {goal[k]:.4g} ticks, outside the motor's range "
                    f"+-{GOAL_RANGE}"
                )
        return np.round(goal).astype(np.int64)

    def set_lengths(self, lengths: Sequence[float]) -> None:
        """Command tendon lengths, m (one group sync write; nothing is sent if any is refused,
        see :meth:`check_lengths`)."""
        ticks = self.check_lengths(lengths)
        self._sync_write.clearParam()
        for i, tk in zip(self.ids, ticks.tolist(), strict=True):
            self._sync_write.addParam(i, list(struct.pack("<i", int(tk))))
        res = self._sync_write.txPacket()
        if res != COMM_SUCCESS:
            raise MotorError(
                f"{self.port_name}: sync write of goal positions to motors {self.ids} failed "
                f"({_sdk_text(self._ph.getTxRxResult(res))})"
            )

    def read_lengths(self) -> NDArray[np.float64]:
        """Present tendon lengths, m (one group sync read)."""
        return self.ticks_to_lengths(self._present_ticks())

    # -- safety --------------------------------------------------------------------------
    def torque_off(self) -> None:
        """Disable torque on every motor, trying all even if some fail.

        Raises
        ------
        MotorError
            Naming each motor that did not acknowledge, with its cause, and the ones that did.
        """
        # A transaction cut short (a signal, an exception in the SDK) leaves the port marked
        # busy: it is not, and torque off must not be refused for it.
        self._port.is_using = False
        failed: list[str] = []
        done: list[int] = []
        for i in self.ids:
            try:
                # A motor in hardware-error shutdown answers with the alert bit set: the write
                # is done and its torque is off anyway.
                self._write(i, XM430.TORQUE_ENABLE, 1, 0, "torque enable", alert_ok=True)
                done.append(i)
            except MotorError as e:
                failed.append(str(e).removeprefix(f"{self.port_name}: "))
            except Exception as e:  # noqa: BLE001 - keep switching the others off
                failed.append(f"motor {i}: {type(e).__name__}: {e}")
        self._torque_on = False
        if failed:
            ok = f"torque off on motor(s) {done}" if done else "torque off on no motor"
            raise MotorError(f"{self.port_name}: torque off failed: {'; '.join(failed)}; {ok}")

    def close(self) -> None:
        """Torque off, then close the port (idempotent). A SIGTERM / SIGHUP / Ctrl-C arriving
        meanwhile waits until every motor has been tried (:func:`pcc_estimation.signals.
        deferred`)."""
        with deferred():
            try:
                if self._torque_on:
                    self.torque_off()
            finally:
                if self._port.is_open:
                    self._port.closePort()

    def _close_after(self, exc: BaseException | None) -> None:
        """Close; a torque-off failure joins an exception already on its way out."""
        try:
            self.close()
        except MotorError as off:
            if exc is None or not isinstance(exc, Exception):
                # nothing else to report, or a signal / Ctrl-C: the motors' state comes first
                raise
            raise MotorError(f"{exc}; {str(off).removeprefix(f'{self.port_name}: ')}") from exc

    def __enter__(self) -> TendonMotors:
        return self

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        self._close_after(exc)


def _sdk_text(text: str) -> str:
    """The SDK's message without its ``[TxRxResult] `` / ``[RxPacketError] `` tag."""
    return text.split("] ", 1)[-1]
