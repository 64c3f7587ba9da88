"""Emulated devices on pseudo-terminals, so the real drivers run their real code path.

:class:`PtyDevice` is the far end of a serial port: the driver opens :attr:`PtyDevice.port` with
pyserial exactly as it would open ``/dev/ttyACM0``, and the emulator writes bytes into the pty
master. :class:`EmulatedImuBoard` streams ``pcc-imu-frame/1`` frames of a recording and can
corrupt, truncate, burst, go silent or disconnect on request.
"""

from __future__ import annotations

import os
import threading
import time
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from .imu_protocol import SYNC, encode_frame

__all__ = ["PtyDevice", "Fault", "EmulatedImuBoard"]


class PtyDevice:
    """A pseudo-terminal pair; the driver side is :attr:`port`."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # bytes through untouched (no echo, no CR/LF mapping)
        self.port = os.ttyname(self._slave)
        self._closed = False

    def write(self, data: bytes) -> None:
        """Send bytes to the driver."""
        view = memoryview(data)
        while view:
            n = os.write(self._master, view)
            view = view[n:]

    def read(self, n: int = 4096, timeout: float = 0.0) -> bytes:
        """Bytes the driver sent (empty if none within ``timeout`` s)."""
        import select

        ready, _, _ = select.select([self._master], [], [], timeout)
        return os.read(self._master, n) if ready else b""

    def disconnect(self) -> None:
        """Close the device end: the driver's next read fails (as when unplugged)."""
        if not self._closed:
            os.close(self._master)
            os.close(self._slave)
            self._closed = True

    close = disconnect


@dataclass(frozen=True)
class Fault:
    """Something to do to frame ``at`` (0-based index of the frames sent)."""

    at: int
    kind: str  # "corrupt" (flip a payload byte), "truncate" (send the first half only),
    #            "garbage" (bytes before the frame), "drop" (skip it: a sequence gap),
    #            "silence" (pause ``seconds`` before it), "disconnect" (close instead)
    seconds: float = 0.0


class EmulatedImuBoard(PtyDevice):
    """The Arduino streamer: frames of given reports, at a rate, with injected faults.

    Parameters
    ----------
    quat_wxyz : ndarray, shape (frames, n, 4)
        Reports to send (unit quaternions; sent as int16, so 2^-14 resolution).
    raw : tuple of three ndarrays (frames, n, 3), optional
        Raw mode: gyro, accelerometer, magnetometer instead (quaternion fields zero).
    source : callable, optional
        ``source(k)`` gives frame k's reports (n, 4) when it is sent: a simulated plant in the
        loop (``quat_wxyz`` then only sets how many frames).
    rate_hz : float or None
        Frame rate; None sends as fast as the pty takes them (a burst).
    faults : iterable of Fault
    seed : int
        For the garbage bytes.
    """

    def __init__(
        self,
        quat_wxyz: np.ndarray,
        rate_hz: float | None = 100.0,
        faults: Iterable[Fault] = (),
        seed: int = 0,
        raw: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        source: Callable[[int], np.ndarray] | None = None,
    ) -> None:
        super().__init__()
        self.quat_wxyz = np.asarray(quat_wxyz, dtype=float)
        # source(k) -> (n, 4) computes frame k's reports when it is sent (a plant in the loop);
        # quat_wxyz then only fixes the number of frames
        self.source = source
        # raw mode (AMG): gyro (rad/s), accel (m/s^2), mag (uT), each (frames, n, 3); the chip
        # does not fuse then, so the quaternion fields read zero, as on the real board.
        self.raw = raw
        self.rate_hz = rate_hz
        #: Board clock step between frames, us: frame k is stamped ``seq = k``,
        #: ``t_us = k * period_us`` (both wrapping as the firmware's counters do).
        self.period_us = int(1e6 / rate_hz) if rate_hz else 10_000
        self.faults = {f.at: f for f in faults}
        self._rng = np.random.default_rng(seed)
        self.sent: list[int] = []  # indices of frames sent intact
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def frame_bytes(self, k: int) -> bytes:
        """Frame k as the firmware encodes it (seq = k, t_us = k * period_us)."""
        dt_us = self.period_us
        if self.raw is not None:
            g, a, m = (v[k] for v in self.raw)
            return encode_frame(k, k * dt_us, np.zeros_like(self.quat_wxyz[k]), None, g, a, m)
        q = self.quat_wxyz[k] if self.source is None else self.source(k)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        return encode_frame(k, k * dt_us, q)

    def run(self) -> None:
        """Send every frame (blocking), applying the faults."""
        period = 1.0 / self.rate_hz if self.rate_hz else 0.0
        t0 = time.monotonic()
        for k in range(len(self.quat_wxyz)):
            if self._stop.is_set():
                return
            fault = self.faults.get(k)
            data = self.frame_bytes(k)
            if fault is not None:
                if fault.kind == "disconnect":
                    self.disconnect()
                    return
                if fault.kind == "silence":
                    time.sleep(fault.seconds)
                    t0 += fault.seconds
                elif fault.kind == "drop":
                    continue
                elif fault.kind == "corrupt":
                    b = bytearray(data)
                    b[12] ^= 0xFF
                    data = bytes(b)
                elif fault.kind == "truncate":
                    data = data[: len(data) // 2]
                elif fault.kind == "garbage":
                    junk = self._rng.integers(0, 256, 23, dtype=np.uint8).tobytes()
                    self.write(junk + SYNC[:1])  # ending half a sync, to be nasty
            if period:
                delay = t0 + k * period - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            self.write(data)
            if fault is None or fault.kind in ("garbage", "silence"):
                self.sent.append(k)

    def start(self) -> None:
        """Run in a background thread."""
        self._thread = threading.Thread(target=self.run, daemon=True)
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        """Wait for the background thread."""
        if self._thread is not None:
            self._thread.join(timeout)

    def stop(self) -> None:
        """Stop sending (waits for the thread), then close the device."""
        self._stop.set()
        self.join(5.0)
        self.disconnect()
