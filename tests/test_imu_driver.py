"""IMU frame protocol and the pyserial driver, through a pty against an emulated board."""

from __future__ import annotations

import os
import time
import tty

import numpy as np
import pytest

from pcc_estimation.drivers.emulators import EmulatedImuBoard, Fault
from pcc_estimation.drivers.imu import DeviceDisconnected, DeviceStalled, ImuStream
from pcc_estimation.drivers.imu_protocol import (
    QUAT_SCALE,
    FrameDecoder,
    crc16_ccitt,
    encode_frame,
    frame_length,
)


def _quats(rng, frames, n):
    q = rng.normal(size=(frames, n, 4))
    return q / np.linalg.norm(q, axis=2, keepdims=True)


def test_crc_check_value():
    assert crc16_ccitt(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE


def test_frame_md_example():
    data = encode_frame(7, 1000, np.array([[1.0, 0, 0, 0]]), calib=np.array([[3, 3, 3, 3]]))
    assert data[:19].hex(" ") == "a5 5a 00 01 07 00 e8 03 00 00 00 40 00 00 00 00 00 00 ff"
    assert len(data) == frame_length(1, raw=False) == 21


def test_roundtrip_fused_and_raw(rng):
    q = _quats(rng, 1, 3)[0]
    frame = FrameDecoder().feed(encode_frame(65535, 2**32 - 1, q))[0]
    assert frame.seq == 65535 and frame.t_us == 2**32 - 1
    np.testing.assert_allclose(frame.quat_wxyz, q, atol=QUAT_SCALE / 2 + 1e-12)
    g, a, m = rng.normal(size=(3, 3, 3))
    raw = FrameDecoder().feed(encode_frame(1, 5, q, gyro=g, accel=9 * a, mag=40 * m))[0]
    np.testing.assert_allclose(raw.gyro, g, atol=np.pi / 180 / 32 + 1e-12)
    np.testing.assert_allclose(raw.accel, 9 * a, atol=0.005 + 1e-12)
    np.testing.assert_allclose(raw.mag, 40 * m, atol=1 / 32 + 1e-12)


def test_decoder_faults_every_good_frame_none_invented(rng):
    q = _quats(rng, 40, 2)
    frames = [encode_frame(k, 1000 * k, q[k]) for k in range(40)]
    stream = bytearray()
    good = []
    for k, f in enumerate(frames):
        if k == 5:
            stream += rng.integers(0, 256, 50, dtype=np.uint8).tobytes() + b"\xa5\x5a\x00"
        if k == 10:  # torn: half a frame, then the next one
            stream += f[: len(f) // 2]
            continue
        if k == 15:  # corrupted payload
            b = bytearray(f)
            b[14] ^= 0x55
            stream += b
            continue
        if k == 20:  # lost on the wire
            continue
        stream += f
        good.append(k)
    dec = FrameDecoder(expected_imus=2)
    out = []
    for i in range(0, len(stream), 7):  # arrives in small pieces
        out += dec.feed(bytes(stream[i : i + 7]))
    assert [f.seq for f in out] == good
    for f in out:
        np.testing.assert_allclose(f.quat_wxyz, q[f.seq], atol=QUAT_SCALE)
    assert dec.stats.crc_errors >= 2  # the torn frame and the corrupted one
    assert dec.stats.dropped == 3  # 10, 15 and 20 missing from the sequence


def test_sequence_wrap_is_not_a_gap():
    dec = FrameDecoder()
    q = np.array([[1.0, 0, 0, 0]])
    dec.feed(encode_frame(65535, 0, q) + encode_frame(0, 1, q))
    assert dec.stats.dropped == 0 and dec.stats.frames == 2


def _collect(stream: ImuStream, until: float, count: int | None = None) -> list:
    out = []
    while time.monotonic() < until and (count is None or len(out) < count):
        out += stream.read()
    return out


def test_through_pty_with_faults(rng):
    q = _quats(rng, 60, 2)
    faults = [
        Fault(3, "garbage"),
        Fault(8, "corrupt"),
        Fault(12, "truncate"),
        Fault(20, "drop"),
        Fault(30, "garbage"),
        Fault(41, "corrupt"),
    ]
    board = EmulatedImuBoard(q, rate_hz=200.0, faults=faults, seed=3)
    with ImuStream(board.port, n_imus=2, stall_timeout=2.0) as stream:
        board.start()
        got = _collect(stream, time.monotonic() + 3.0, count=len(q) - 4)
        board.join(1.0)
    assert [f.seq for f in got] == board.sent  # every good frame, in order, none invented
    for f in got:
        np.testing.assert_allclose(f.quat_wxyz, q[f.seq], atol=QUAT_SCALE)
    assert stream.stats.crc_errors >= 3
    assert stream.stats.dropped == 4  # 8, 12, 20, 41
    assert all(np.isfinite(f.host_time) for f in got)
    board.close()


def test_burst_is_delivered_whole(rng):
    q = _quats(rng, 300, 2)
    board = EmulatedImuBoard(q, rate_hz=None)
    with ImuStream(board.port, n_imus=2) as stream:
        board.start()
        got = _collect(stream, time.monotonic() + 5.0, count=300)
    assert [f.seq for f in got] == list(range(300))
    board.close()


def test_silence_is_reported(rng):
    q = _quats(rng, 10, 1)
    board = EmulatedImuBoard(q, rate_hz=100.0, faults=[Fault(5, "silence", seconds=1.0)])
    with ImuStream(board.port, n_imus=1, stall_timeout=0.3) as stream:
        board.start()
        with pytest.raises(DeviceStalled, match=r"no valid IMU frame for 0\.\d s \(5 good"):
            _collect(stream, time.monotonic() + 1.0)
    board.join(2.0)
    board.close()


def test_the_first_frame_gets_the_boards_start_up_time():
    # Opening the port resets an Uno: nothing arrives for ~1.8 s, which is no stall yet.
    m, s = os.openpty()
    tty.setraw(m)
    tty.setraw(s)
    with ImuStream(os.ttyname(s), n_imus=1, stall_timeout=0.2, first_frame_timeout=0.8) as stream:
        opened = time.monotonic()
        while time.monotonic() - opened < 0.5:
            assert stream.read() == []  # past stall_timeout, within the start-up time
        with pytest.raises(DeviceStalled, match=r"s since the port was opened \(0 good"):
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                stream.read()
        assert time.monotonic() - opened >= 0.8
    os.close(m)


def test_disconnect_is_reported(rng):
    q = _quats(rng, 20, 1)
    board = EmulatedImuBoard(q, rate_hz=100.0, faults=[Fault(10, "disconnect")])
    stream = ImuStream(board.port, n_imus=1, stall_timeout=5.0)
    board.start()
    with pytest.raises(DeviceDisconnected, match="IMU device disconnected"):
        _collect(stream, time.monotonic() + 2.0)
    stream.close()
    board.join(1.0)


def test_unopenable_port_is_one_line():
    from pcc_estimation.drivers.imu import DeviceError

    with pytest.raises(DeviceError, match="/dev/nonexistent-imu: cannot open IMU port"):
        ImuStream("/dev/nonexistent-imu")


def test_restart_is_flagged_not_a_gap():
    """A reset board starts counter and clock at zero: flagged, not 65000 lost frames."""
    q = np.array([[1.0, 0, 0, 0]])
    dec = FrameDecoder()
    stream = b"".join(encode_frame(s, t, q) for s, t in [(100, 5_000_000), (101, 5_010_000)])
    stream += encode_frame(0, 0, q) + encode_frame(1, 10_000, q)
    assert [f.restarted for f in dec.feed(stream)] == [False, False, True, False]
    assert dec.stats.restarts == 1 and dec.stats.dropped == 0
    # a wrap of the uint32 clock is time passing; a clock that stands still is not
    dec = FrameDecoder()
    out = dec.feed(b"".join(encode_frame(k, t, q) for k, t in enumerate([2**32 - 10_000, 0, 0])))
    assert [f.restarted for f in out] == [False, False, True]


def test_board_clock_is_judged_by_the_host_clock():
    q = np.array([[1.0, 0, 0, 0]])
    dec = FrameDecoder(max_gap=0.5)
    assert not dec.feed(encode_frame(1, 0, q), host_time=10.0)[0].restarted
    # 3 s of silence on both clocks: a gap (frames lost), not a restart
    assert not dec.feed(encode_frame(2, 3_000_000, q), host_time=13.0)[0].restarted
    # the board's clock 2 s ahead within 0.1 s of the host's: a jump
    assert dec.feed(encode_frame(3, 5_000_000, q), host_time=13.1)[0].restarted


def test_other_imu_count_is_counted_not_delivered():
    q3 = np.tile([1.0, 0, 0, 0], (3, 1))
    dec = FrameDecoder(expected_imus=2)
    out = dec.feed(encode_frame(0, 0, q3) + encode_frame(1, 10_000, q3[:2]))
    assert [f.seq for f in out] == [1]
    assert (dec.stats.other_count, dec.stats.other_n, dec.stats.bad_headers) == (1, 3, 0)


def test_stray_frames_of_another_count_are_no_verdict():
    """Isolated CRC-valid frames of another IMU count (garbage passing the CRC) neither stop a
    run nor turn a later stall into a wrong-count message: only three in a row do."""

    from pcc_estimation.drivers.imu_protocol import encode_frame

    m, s = os.openpty()
    tty.setraw(m)
    tty.setraw(s)
    q2, q3 = np.tile([1.0, 0, 0, 0], (2, 1)), np.tile([1.0, 0, 0, 0], (3, 1))
    seq = 0
    with ImuStream(os.ttyname(s), n_imus=2, stall_timeout=0.5) as stream:
        for _ in range(3):
            for q in [q2] * 20 + [q3] + [q2] * 20:
                os.write(m, encode_frame(seq, seq * 10000, q))
                seq += 1
            deadline = time.monotonic() + 5.0
            got = 0
            while got < 40 and time.monotonic() < deadline:
                got += len(stream.read())
            assert got == 40
        assert stream.stats.other_count == 3
        with pytest.raises(DeviceStalled):
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                stream.read()
    os.close(m)
