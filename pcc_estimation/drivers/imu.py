"""IMU stream driver over a serial port (pyserial), for the ``pcc_imu_streamer`` firmware.

Opens the port, parses ``pcc-imu-frame/1`` (``firmware/FRAME.md``) with
:class:`~pcc_estimation.drivers.imu_protocol.FrameDecoder`, stamps every frame with the host clock
when its last byte was read, and reports a stalled or unplugged device as an exception with one
clear line.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import serial

from ..errors import PccError
from .imu_protocol import FrameDecoder, ImuFrame

__all__ = ["DeviceError", "DeviceStalled", "DeviceDisconnected", "ImuStream", "imu_count_error"]

# CRC-valid frames of another IMU count before the board is called misconfigured: one could be
# garbage that passes the CRC by chance (1 in 65536), three in a run cannot.
_OTHER_COUNT_FRAMES = 3


class DeviceError(PccError, RuntimeError):
    """A device problem; ``str()`` is one line naming the port."""


class DeviceStalled(DeviceError):
    """No valid frame within the stall timeout."""


class DeviceDisconnected(DeviceError):
    """The port went away (unplugged, or the other end closed)."""


def imu_count_error(port: str, reported: int, declared: int) -> DeviceError:
    """The one-line error for a board set up for another number of IMUs than the meta's."""
    return DeviceError(
        f"{port}: the board reports {reported} IMU(s) per frame, the meta declares {declared}"
    )


class ImuStream:
    """Frames from the IMU firmware on a serial port.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyACM0``, or a pty in tests).
    baudrate : int
        Serial speed (the firmware's ``Serial.begin`` value).
    n_imus : int, optional
        IMUs per frame the meta declares: frames with another count are not delivered, and a
        board that sends them is a :class:`DeviceError` saying both counts.
    stall_timeout : float
        Seconds without a valid frame before :class:`DeviceStalled`.
    first_frame_timeout : float
        Seconds allowed for the first frame after the port is opened (at least
        ``stall_timeout``): opening the port resets an Arduino Uno, whose bootloader and
        sensor set-up take about 1.8 s before it sends anything.
    serial_kwargs
        Passed to ``serial.Serial`` (e.g. ``rtscts``).
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 115200,
        n_imus: int | None = None,
        stall_timeout: float = 1.0,
        first_frame_timeout: float = 5.0,
        **serial_kwargs: Any,
    ) -> None:
        self.port = port
        self.stall_timeout = stall_timeout
        self.first_frame_timeout = max(first_frame_timeout, stall_timeout)
        self._any_frame = False
        self.decoder = FrameDecoder(n_imus)
        try:
            self._serial = serial.Serial(port, baudrate, timeout=0.05, **serial_kwargs)
        except (serial.SerialException, OSError) as e:
            raise DeviceError(f"{port}: cannot open IMU port ({e})") from None
        self._last_frame = time.monotonic()

    @property
    def stats(self):
        """The decoder's counts: frames, CRC errors, bad headers, skipped bytes, dropped,
        restarts, frames of another IMU count."""
        return self.decoder.stats

    def send(self, data: bytes) -> None:
        """Write a command to the board (the firmware reads one-byte commands)."""
        try:
            self._serial.write(data)
        except (serial.SerialException, OSError) as e:
            raise DeviceDisconnected(f"{self.port}: IMU device disconnected ({e})") from None

    def close(self) -> None:
        """Close the port (idempotent)."""
        if self._serial.is_open:
            self._serial.close()

    def __enter__(self) -> ImuStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def read(self) -> list[ImuFrame]:
        """Frames completed by what the port holds now (waits at most ~50 ms for bytes).

        Raises
        ------
        DeviceError
            The board sends frames of another IMU count than ``n_imus``.
        DeviceDisconnected
            The port reports an error or end of file.
        DeviceStalled
            No valid frame for ``stall_timeout`` s.
        """
        try:
            waiting = self._serial.in_waiting
            data = self._serial.read(max(1, waiting))
        except (serial.SerialException, OSError) as e:
            raise DeviceDisconnected(f"{self.port}: IMU device disconnected ({e})") from None
        now = time.monotonic()
        frames = self.decoder.feed(data, now) if data else []
        s = self.stats
        limit = self.stall_timeout if self._any_frame else self.first_frame_timeout
        stalled = not frames and now - self._last_frame > limit
        # Counted since the last frame of the expected count (a stray one is no verdict).
        if s.other_count_run >= _OTHER_COUNT_FRAMES or (stalled and s.other_count_run):
            raise imu_count_error(self.port, s.other_n, self.decoder.expected_imus)
        if frames:
            self._last_frame = now
            self._any_frame = True
        elif stalled:
            since = "" if self._any_frame else " since the port was opened"
            raise DeviceStalled(
                f"{self.port}: no valid IMU frame for {now - self._last_frame:.1f} s{since} "
                f"({s.frames} good, {s.crc_errors} CRC errors, {s.skipped_bytes} bytes skipped "
                "so far): is the firmware running and the baud rate right?"
            )
        return frames

    def frames(self) -> Iterator[ImuFrame]:
        """Every valid frame, as it arrives, until an error is raised or the port is closed."""
        while self._serial.is_open:
            yield from self.read()
