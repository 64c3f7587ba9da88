"""Encoding and incremental decoding of ``pcc-imu-frame/1`` (``firmware/FRAME.md``).

:class:`FrameDecoder` is fed raw bytes as they arrive and returns every complete, CRC-valid frame.
It resynchronises after garbage or a torn frame (drop one byte, look for the next sync), rejects
CRC failures, counts frames lost to sequence gaps, and never invents a frame.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .crc import crc16 as _crc16

__all__ = [
    "SYNC",
    "QUAT_SCALE",
    "ImuFrame",
    "DecoderStats",
    "FrameDecoder",
    "crc16_ccitt",
    "encode_frame",
    "frame_length",
]

SYNC = b"\xa5\x5a"
QUAT_SCALE = 1.0 / (1 << 14)  # BNO055 quaternion LSB
GYRO_SCALE = np.pi / 180.0 / 16.0  # rad/s per LSB (1/16 deg/s)
ACCEL_SCALE = 1.0 / 100.0  # m/s^2 per LSB
MAG_SCALE = 1.0 / 16.0  # uT per LSB
_HEADER = struct.Struct("<BBHI")  # flags, n, seq, t_us (after the sync)
_MAX_IMUS = 16
_FUSED_BLOCK = 9
_RAW_BLOCK = 27


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), as the firmware computes it (bitwise
    there, by table here: the same function)."""
    return _crc16(data, 0x1021, crc)


def frame_length(n: int, raw: bool) -> int:
    """Bytes in a frame of n IMUs: sync, header, blocks, CRC."""
    return 2 + _HEADER.size + n * (_RAW_BLOCK if raw else _FUSED_BLOCK) + 2


@dataclass(frozen=True, eq=False)
class ImuFrame:
    """One decoded frame.

    Attributes
    ----------
    seq : int
        Frame counter (uint16).
    t_us : int
        Microcontroller time, us (uint32, wraps).
    quat_wxyz : ndarray, shape (n, 4)
        Orientation each IMU reports (its own reference), as sent (norm ~1).
    calib : ndarray of int, shape (n, 4)
        Calibration status sys, gyro, accel, mag (0..3).
    gyro, accel, mag : ndarray, shape (n, 3), or None
        Raw mode: rad/s, m/s^2, uT in the sensor frame.
    host_time : float
        Host clock (``time.monotonic``) when the frame's last byte was read, s.
    restarted : bool
        The board's clock moved in a way the host's does not allow since the previous frame
        (backwards, not a uint32 wrap, or ahead by more than the time between the two frames'
        arrival plus ``FrameDecoder.max_gap``, or not at all): the board was reset (or its clock
        jumped).
        ``seq`` and ``t_us`` start over; nothing else about the frame is wrong.
    """

    seq: int
    t_us: int
    quat_wxyz: NDArray[np.float64]
    calib: NDArray[np.int64]
    gyro: NDArray[np.float64] | None = None
    accel: NDArray[np.float64] | None = None
    mag: NDArray[np.float64] | None = None
    host_time: float = float("nan")
    restarted: bool = False


def encode_frame(
    seq: int,
    t_us: int,
    quat_wxyz: NDArray[np.float64],
    calib: NDArray[np.int64] | None = None,
    gyro: NDArray[np.float64] | None = None,
    accel: NDArray[np.float64] | None = None,
    mag: NDArray[np.float64] | None = None,
) -> bytes:
    """The bytes the firmware sends for one frame (used by the device emulator and tests).

    Parameters
    ----------
    seq, t_us : int
        Counter and microcontroller time (wrapped to uint16 / uint32).
    quat_wxyz : ndarray, shape (n, 4)
        Unit quaternions; sent as int16 at 2^14 per unit.
    calib : ndarray, shape (n, 4), optional
        Calibration status (default all 3).
    gyro, accel, mag : ndarray, shape (n, 3), optional
        All three for raw mode: rad/s, m/s^2, uT.
    """
    quat_wxyz = np.asarray(quat_wxyz, dtype=float)
    n = len(quat_wxyz)
    if not 1 <= n <= _MAX_IMUS:
        raise ValueError(f"a frame holds 1..{_MAX_IMUS} IMUs, got {n}")
    raw = gyro is not None
    calib = np.full((n, 4), 3) if calib is None else np.asarray(calib)
    body = bytearray(_HEADER.pack(1 if raw else 0, n, seq & 0xFFFF, t_us & 0xFFFFFFFF))
    for i in range(n):
        q = np.clip(np.round(quat_wxyz[i] / QUAT_SCALE), -32768, 32767).astype(int)
        body += struct.pack("<4h", *q.tolist())
        c = calib[i]
        body.append((int(c[0]) << 6) | (int(c[1]) << 4) | (int(c[2]) << 2) | int(c[3]))
        if raw:
            for vec, scale in ((gyro, GYRO_SCALE), (accel, ACCEL_SCALE), (mag, MAG_SCALE)):
                v = np.clip(np.round(np.asarray(vec[i]) / scale), -32768, 32767).astype(int)
                body += struct.pack("<3h", *v.tolist())
    return SYNC + bytes(body) + struct.pack("<H", crc16_ccitt(bytes(body)))


@dataclass
class DecoderStats:
    """What the decoder saw (counts since it was created)."""

    frames: int = 0  # good frames delivered
    crc_errors: int = 0  # frames with a sync and a plausible header but a wrong CRC
    bad_headers: int = 0  # syncs followed by an impossible header (garbage)
    skipped_bytes: int = 0  # bytes discarded while resynchronising
    dropped: int = 0  # frames missing according to sequence gaps
    restarts: int = 0  # frames after which the board's clock and counter started over
    other_count: int = 0  # CRC-valid frames holding another number of IMUs than expected
    other_count_run: int = 0  # ... of them since the last frame of the expected count
    other_n: int | None = None  # the IMU count of the last such frame
    last_seq: int | None = None
    last_t_us: int | None = None
    last_host_time: float = float("nan")
    history: list[str] = field(default_factory=list)  # first few problems, for messages


def _decode(buf: bytes, host_time: float, restarted: bool) -> ImuFrame:
    flags, n, seq, t_us = _HEADER.unpack_from(buf, 2)
    raw = bool(flags & 1)
    off = 2 + _HEADER.size
    quat = np.empty((n, 4))
    calib = np.empty((n, 4), dtype=np.int64)
    vecs = np.empty((3, n, 3)) if raw else None
    for i in range(n):
        quat[i] = np.array(struct.unpack_from("<4h", buf, off)) * QUAT_SCALE
        c = buf[off + 8]
        calib[i] = ((c >> 6) & 3, (c >> 4) & 3, (c >> 2) & 3, c & 3)
        off += _FUSED_BLOCK
        if raw:
            for j, scale in enumerate((GYRO_SCALE, ACCEL_SCALE, MAG_SCALE)):
                vecs[j, i] = np.array(struct.unpack_from("<3h", buf, off)) * scale
                off += 6
    if raw:
        return ImuFrame(seq, t_us, quat, calib, vecs[0], vecs[1], vecs[2], host_time, restarted)
    return ImuFrame(seq, t_us, quat, calib, host_time=host_time, restarted=restarted)


class FrameDecoder:
    """Incremental parser: ``feed(bytes) -> list[ImuFrame]``.

    Parameters
    ----------
    expected_imus : int, optional
        Deliver only frames of this IMU count. A CRC-valid frame of another count is skipped
        whole and counted (``other_count``, ``other_n``: the board is set up for another robot);
        one with a wrong CRC is garbage that happens to contain a sync.
    max_gap : float
        Seconds the board's clock may run ahead of the host's between two frames (the frames'
        arrival times; without them, in all) before the step is taken for a restart
        (:attr:`ImuFrame.restarted`): a reset board starts ``t_us`` at zero again, which after
        a wrap of the uint32 can look like a step forward.
    """

    def __init__(self, expected_imus: int | None = None, max_gap: float = 1.0) -> None:
        self._buf = bytearray()
        self.expected_imus = expected_imus
        self.max_gap = max_gap
        self.stats = DecoderStats()

    def _restarted(self, t_us: int, host_time: float) -> bool:
        """Whether the board's clock step to ``t_us`` is a restart, not time passing."""
        s = self.stats
        if s.last_t_us is None:
            return False
        step = ((t_us - s.last_t_us) & 0xFFFFFFFF) * 1e-6  # forward, across a uint32 wrap
        host = host_time - s.last_host_time
        allowed = self.max_gap + (host if host > 0 else 0.0)  # NaN host times: max_gap only
        return step == 0 or step > allowed  # a clock that stands still is no clock either

    def _note(self, msg: str) -> None:
        if len(self.stats.history) < 20:
            self.stats.history.append(msg)

    def feed(self, data: bytes, host_time: float = float("nan")) -> list[ImuFrame]:
        """Add received bytes; return the complete valid frames they finish, in order."""
        self._buf += data
        out: list[ImuFrame] = []
        buf = self._buf
        while True:
            start = buf.find(SYNC)
            if start < 0:
                # keep a trailing 0xA5: it may be the first half of the next sync
                keep = 1 if buf.endswith(SYNC[:1]) else 0
                self.stats.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                self.stats.skipped_bytes += start
                del buf[:start]
            if len(buf) < 2 + _HEADER.size:
                break
            flags, n, seq, t_us = _HEADER.unpack_from(buf, 2)
            if flags & 0xFE or not 1 <= n <= _MAX_IMUS:
                self.stats.bad_headers += 1
                self.stats.skipped_bytes += 1
                del buf[:1]
                continue
            length = frame_length(n, bool(flags & 1))
            if len(buf) < length:
                break
            body = bytes(buf[2 : length - 2])
            (crc,) = struct.unpack_from("<H", buf, length - 2)
            if crc16_ccitt(body) != crc:
                self.stats.crc_errors += 1
                self._note("CRC mismatch")
                self.stats.skipped_bytes += 1
                del buf[:1]  # the frame may be torn: its tail can hold the next sync
                continue
            if self.expected_imus is not None and n != self.expected_imus:
                self.stats.other_count += 1
                self.stats.other_count_run += 1
                self.stats.other_n = n
                self._note(f"frame of {n} IMU(s), {self.expected_imus} expected")
                del buf[:length]
                continue
            restarted = self._restarted(t_us, host_time)
            frame = _decode(bytes(buf[:length]), host_time, restarted)
            del buf[:length]
            if restarted:
                self.stats.restarts += 1
                self._note(f"board restarted at seq {frame.seq} (t_us {frame.t_us})")
            elif self.stats.last_seq is not None:
                gap = (frame.seq - self.stats.last_seq - 1) & 0xFFFF
                if gap:
                    self.stats.dropped += gap
                    self._note(f"{gap} frame(s) missing before seq {frame.seq}")
            self.stats.last_seq = frame.seq
            self.stats.last_t_us = frame.t_us
            self.stats.last_host_time = host_time
            self.stats.other_count_run = 0
            self.stats.frames += 1
            out.append(frame)
        return out
