"""Fault injection on the IMU stream: bad reports, wrong IMU counts, board resets, corruption.

The bytes come from an encoder written here from ``firmware/FRAME.md`` alone (not the driver's
nor the emulator's), through a real pty, into the real driver (``ImuStream``) and the real live
loop, mostly by ``pcc live --imu-port PTY --meta META``. Every run is checked for what it
counts, that it went on, the one-line messages, and that ``pcc reprocess --skip-bad`` of its
recording equals its live estimates.
"""

from __future__ import annotations

import array
import dataclasses
import fcntl
import gc
import json
import math
import os
import re
import select
import sys
import termios
import threading
import tracemalloc
import tty

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.cli import main
from pcc_estimation.drivers.imu import ImuStream
from pcc_estimation.drivers.imu_protocol import FrameDecoder
from pcc_estimation.estimators import ESTIMATORS, make_estimator
from pcc_estimation.live import LatencyStats, run_live
from pcc_estimation.recording import QUAT_FAULTS, quaternion_faults, read_recording
from pcc_estimation.simulate import SCENARIOS, simulate_recording

from .conftest import TOL_LIVE_REPROCESS

RATE = 50.0  # Hz: 20 ms frames
CAL = 1.0  # s of straight calibration window
DURATION = 2.0  # s of stream time per run


# ------------------------------------------------------------------ the encoder (FRAME.md) --
def crc_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE, bit by bit: poly 0x1021, init 0xFFFF, no reflection, no final xor."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def _i16(v: float) -> bytes:
    return int(v).to_bytes(2, "little", signed=True)


def frame(seq: int, t_us: int, quats, raw=None, calib: int = 0xFF) -> bytes:
    """One ``pcc-imu-frame/1``: quaternions as floats (sent at 2^14 per unit, as the BNO055
    does); ``raw`` = (gyro rad/s, accel m/s^2, mag uT) per IMU for raw mode."""
    n = len(quats)
    body = bytes([1 if raw is not None else 0, n])
    body += (seq % 65536).to_bytes(2, "little") + (t_us % 2**32).to_bytes(4, "little")
    for i, q in enumerate(quats):
        body += b"".join(_i16(round(c * 16384)) for c in q) + bytes([calib])
        if raw is not None:
            g, a, m = (np.asarray(v[i], float) for v in raw)
            body += b"".join(_i16(round(c * 16 * 180 / math.pi)) for c in g)  # 1/16 deg/s
            body += b"".join(_i16(round(c * 100)) for c in a)  # 1/100 m/s^2
            body += b"".join(_i16(round(c * 16)) for c in m)  # 1/16 uT
    return b"\xa5\x5a" + body + crc_ccitt_false(body).to_bytes(2, "little")


def test_encoder_is_frame_md():
    """The encoder reproduces FRAME.md's example and check value, and the driver reads it."""
    assert crc_ccitt_false(b"123456789") == 0x29B1
    data = frame(7, 1000, [[1.0, 0, 0, 0]])
    assert data[:19].hex(" ") == "a5 5a 00 01 07 00 e8 03 00 00 00 40 00 00 00 00 00 00 ff"
    (f,) = FrameDecoder().feed(data)
    assert (f.seq, f.t_us) == (7, 1000) and f.quat_wxyz.tolist() == [[1.0, 0, 0, 0]]


# ------------------------------------------------------------------------ the pty feeder --
class Board:
    """The far end of a pty: once started, sends the given bytes as fast as the driver takes
    them (or ``disconnect_after`` bytes, then closes, as an unplugged board). Start it after the
    driver opened the port: opening flushes what the port holds, as with a real board.

    With ``tokens``, one frame of ``frame_len`` bytes per token taken (lockstep with a reader
    that releases them), so no more than a known number of frames are ever in flight.
    """

    def __init__(
        self,
        data: bytes,
        disconnect_after: int | None = None,
        tokens: threading.Semaphore | None = None,
        frame_len: int = 256,
    ) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._data = memoryview(data)[:disconnect_after]
        self._disconnect = disconnect_after is not None
        self._tokens = tokens
        self._chunk = frame_len
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _send(self, view: memoryview) -> None:
        while view and not self._stop.is_set():
            if select.select([], [self._master], [], 0.05)[1]:
                try:
                    view = view[os.write(self._master, view) :]
                except BlockingIOError:
                    pass

    def _run(self) -> None:
        view = self._data
        while view and not self._stop.is_set():
            if self._tokens is None or self._tokens.acquire(timeout=0.05):
                self._send(view[: self._chunk])
                view = view[self._chunk :]
        if self._disconnect:
            # unplug once the driver has read every byte sent (however slow the machine)
            waiting = array.array("i", [1])
            while waiting[0] and not self._stop.wait(0.01):
                fcntl.ioctl(self._slave, termios.FIONREAD, waiting)
            self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread.ident is not None and threading.current_thread() is not self._thread:
            self._thread.join(5.0)
        if not self._closed:
            self._closed = True
            os.close(self._master)
            os.close(self._slave)


@pytest.fixture(scope="module")
def sim():
    """Two segments' reports (fused, and raw AMG) of a moving robot, 50 Hz, 3 s."""
    sc = dataclasses.replace(
        SCENARIOS["seed-dynamic"], duration=DURATION + 1.0, rate_hz=RATE, straight_until=CAL
    )
    rec = simulate_recording(sc)
    raw = [
        rec.frames[[f"imu{i}_{s}{a}" for i in range(1, rec.n + 1) for a in "xyz"]]
        .to_numpy()
        .reshape(len(rec), rec.n, 3)
        for s in "gam"
    ]
    return rec, raw


def _stream(quats, t0_us: int = 0, raw=None, restarts=(), n=None) -> tuple[bytes, list[int]]:
    """Frames k = 0.. of ``quats`` (frames, n, 4) at RATE; the board restarts (counter and
    clock from zero) before each frame in ``restarts``. Returns the bytes and every frame's
    (seq) as sent."""
    dt_us = round(1e6 / RATE)
    out, seqs, k0 = bytearray(), [], 0
    for k, q in enumerate(quats):
        if k in restarts:
            k0 = k
            t0_us = 0
        seq = k - k0
        r = None if raw is None else [v[k] for v in raw]
        out += frame(seq, t0_us + seq * dt_us, q if n is None else q[:n], raw=r)
        seqs.append(seq)
    return bytes(out), seqs


def _meta(tmp_path, rec) -> str:
    path = tmp_path / "robot.json"
    path.write_text(json.dumps(rec.meta.to_dict()))
    return str(path)


def _live(tmp_path, capsys, monkeypatch, rec, data, *extra, estimator="closed-form", board=None):
    """``pcc live`` on a pty fed with ``data``: (exit code, stdout, stderr lines, folder)."""
    board = board or Board(data)

    class Opened(ImuStream):  # the real driver; the board starts once it has the port open
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            board.start()

    monkeypatch.setattr("pcc_estimation.drivers.imu.ImuStream", Opened)
    out = tmp_path / "run"
    argv = ["live", "--imu-port", board.port, "--meta", _meta(tmp_path, rec), "--quiet"]
    argv += ["--straight-until", str(CAL), "--duration", str(DURATION), "--record", str(out)]
    argv += ["--estimator", estimator, *extra]
    try:
        rc = main(argv)
    finally:
        board.close()
    cap = capsys.readouterr()
    return rc, cap.out, cap.err.strip().splitlines(), out


def _same_as_reprocess(tmp_path, folder, estimator="closed-form") -> pd.DataFrame:
    """The live estimates, checked against ``pcc reprocess --skip-bad`` of the recording."""
    re_csv = tmp_path / "re.csv"
    argv = ["reprocess", str(folder), "--estimator", estimator, "--skip-bad", "--quiet"]
    assert main([*argv, "--out", str(re_csv)]) == 0
    live = pd.read_csv(folder / "estimates.csv")
    offline = pd.read_csv(re_csv)
    assert list(live.columns) == list(offline.columns)
    np.testing.assert_allclose(live.to_numpy(), offline.to_numpy(), atol=TOL_LIVE_REPROCESS)
    return live


def _frames_in_run() -> int:
    return int(round(DURATION * RATE)) + 1  # t = 0 .. DURATION


# ------------------------------------------------------------------------- bad reports --
@pytest.mark.parametrize("estimator", list(ESTIMATORS))
def test_zero_quaternions_every_estimator(tmp_path, capsys, monkeypatch, sim, estimator):
    """BNO055 fusion start (zeros) and bus errors later: counted per IMU, frames skipped."""
    rec, _ = sim
    q = rec.quat_wxyz.copy()
    bad1 = [0, 1, 2, 3, 70]  # imu1: fusion start, one bus error after calibration
    bad2 = [0, 1, 2, 3, 4, 5, 6, 7, 51, 52, 90]  # imu2: longer start, the first estimated frame
    q[bad1, 0] = 0.0
    q[bad2, 1] = 0.0
    data, _ = _stream(q)
    rc, out, err, folder = _live(tmp_path, capsys, monkeypatch, rec, data, estimator=estimator)
    assert rc == 0, err
    assert "bad reports per IMU [5 11]" in out
    warnings = [line for line in err if line.startswith("pcc: warning:")]
    assert len(warnings) == 2 and len(err) == 2, err  # once per IMU, nothing else
    assert "imu1: zero quaternion at t=0.000 s (frame 0)" in warnings[0]
    assert "imu2: zero quaternion at t=0.000 s (frame 0)" in warnings[1]
    live = _same_as_reprocess(tmp_path, folder, estimator)
    assert len(live) == _frames_in_run()
    invalid = sorted(set(bad1) | set(bad2))
    assert np.flatnonzero(live["valid"] == 0).tolist() == invalid
    assert live.loc[invalid, "seg1_dx"].isna().all()
    assert live.drop(index=invalid)[["seg1_dx", "seg2_dy", "tip_z"]].notna().all().all()
    frames = pd.read_csv(folder / "frames.csv")  # recorded as received
    assert (frames.loc[bad2, ["imu2_qw", "imu2_qx", "imu2_qy", "imu2_qz"]] == 0).all().all()


class TamperedStream(ImuStream):
    """The real driver on the pty, with given frames' quaternions replaced after decoding: the
    wire format (int16) cannot carry NaN, infinity or a norm of 1e7, another source could."""

    def __init__(self, port: str, values: dict[int, tuple[int, list[float]]], **kw) -> None:
        super().__init__(port, **kw)
        self.values = values

    def read(self):
        out = []
        for f in super().read():
            if f.seq in self.values:
                i, q = self.values[f.seq]
                quat = f.quat_wxyz.copy()
                quat[i] = q
                f = dataclasses.replace(f, quat_wxyz=quat)
            out.append(f)
        return out


def test_non_finite_and_absurd_reports(tmp_path, sim):
    rec, _ = sim
    values = {
        10: (1, [math.nan, 0, 0, 1]),  # in the calibration window
        20: (0, [1e7, 0, 0, 0]),
        60: (0, [math.inf, 0, 0, 0]),
        61: (1, [1e300, 1e300, 0, 0]),
        75: (1, [0, 0, 0, 0]),
    }
    board = Board(_stream(rec.quat_wxyz)[0])
    warned, status = [], []
    try:
        with TamperedStream(board.port, values, n_imus=2, stall_timeout=2.0) as stream:
            board.start()
            stats = run_live(
                stream,
                make_estimator("ekf"),
                rec.robot,
                RATE,
                DURATION,
                tmp_path / "run",
                calibration_s=CAL,
                report=status.append,
                report_every=0.0,
                warn=warned.append,
            )
    finally:
        board.close()
    assert stats.bad == [2, 3] and stats.frames == _frames_in_run()
    assert "bad reports per IMU [2 3]" in stats.summary()
    assert any(re.search(r"bad \[\d \d\]$", line) for line in status)
    # the window says what to do, and no estimate line shows a latency it does not have
    assert "calibrating: keep the arm straight and still" in status[0]
    assert not any("nan ms" in line for line in status)
    assert len(warned) == 2
    assert "imu2: non-finite quaternion at t=0.200 s (frame 10)" in warned[0]
    assert "imu1: absurd quaternion (norm > 1e6) at t=0.400 s (frame 20)" in warned[1]
    live = _same_as_reprocess(tmp_path, tmp_path / "run", "ekf")
    assert np.flatnonzero(live["valid"] == 0).tolist() == sorted(values)


def test_reader_and_live_share_the_check(tmp_path, sim):
    """What the live loop calls a bad report, the recording reader calls a bad row."""
    rec, _ = sim
    cases = [[0, 0, 0, 0], [1e-7, 0, 0, 0], [math.nan, 1, 0, 0], [math.inf, 0, 0, 0]]
    cases += [[1e7, 0, 0, 0], [1e308, 1e308, 0, 0], [2e-6, 0, 0, 0], [1e5, 1e5, 0, 0]]
    frames = rec.frames.copy()
    rows = list(range(60, 60 + len(cases)))
    for r, q in zip(rows, cases, strict=True):
        frames.loc[r, ["imu1_qw", "imu1_qx", "imu1_qy", "imu1_qz"]] = q
    path = tmp_path / "rec"
    path.mkdir()
    (path / "meta.json").write_text(json.dumps(rec.meta.to_dict()))
    frames.to_csv(path / "frames.csv", index=False)
    back = read_recording(path, skip_bad=True)
    faults = quaternion_faults(np.array(cases))
    assert faults.tolist() == [2, 2, 1, 1, 3, 3, 0, 0]
    assert (~back.valid[rows]).tolist() == (faults > 0).tolist()
    reasons = [b.reason for b in back.bad_rows]
    assert reasons[-2:] == [QUAT_FAULTS[3]] * 2 and reasons[0] == QUAT_FAULTS[2]


def test_raw_mode_zero_signals_while_starting(tmp_path, capsys, monkeypatch, sim):
    """AMG mode: a board that sends all-zero raw blocks at first cannot initialise the host's
    Mahony filter; those frames are bad reports, the filter starts on the first real one."""
    rec, raw = sim
    raw = [v.copy() for v in raw]
    for v in raw:
        v[:3] = 0.0  # both IMUs, frames 0..2
    raw[1][3, 1] = 0.0  # imu2's accelerometer once more: no gravity to start its filter from
    raw[1][5:7, 1] = 0.0  # ... and once its filter runs: it coasts on the gyro, no bad report
    data, _ = _stream(np.zeros_like(rec.quat_wxyz), raw=raw)
    rc, out, err, folder = _live(tmp_path, capsys, monkeypatch, rec, data, "--raw")
    assert rc == 0, err
    assert "bad reports per IMU [3 4]" in out
    assert len(err) == 2 and "imu2: non-finite quaternion at t=0.000 s" in err[1]
    live = _same_as_reprocess(tmp_path, folder)
    assert np.flatnonzero(live["valid"] == 0).tolist() == [0, 1, 2, 3]
    back = read_recording(folder, skip_bad=True)
    assert back.has("imu1_gx") and (back.frames.loc[:2, "imu1_az"] == 0).all()


def test_calibration_window_without_good_reports_names_the_imu(tmp_path, capsys, monkeypatch, sim):
    rec, _ = sim
    q = rec.quat_wxyz.copy()
    q[:45, 1] = 0.0  # imu2 silent for 0.9 s of the 1 s window: 6 of 51 frames left, 10 needed
    q[3, 0] = 0.0
    rc, _, err, _ = _live(tmp_path, capsys, monkeypatch, rec, _stream(q)[0])
    assert rc == 2 and len(err) == 3  # the two warnings and the error
    assert re.fullmatch(
        r"pcc: error: \S+: calibration window: 6 of 51 frames have a good report from every "
        r"IMU, 10 needed; bad reports: imu1 1 \(zero quaternion\), imu2 45 \(zero quaternion\); "
        r"keep the robot straight and still until the IMUs report \(the window is t <= 1 s\)",
        err[-1],
    ), err[-1]


# ------------------------------------------------------------------- the board itself --
@pytest.mark.parametrize("n", [1, 3])
def test_board_with_another_imu_count(tmp_path, capsys, monkeypatch, sim, n):
    rec, _ = sim
    q = np.concatenate([rec.quat_wxyz, rec.quat_wxyz[:, :1]], axis=1)  # 3 IMUs to choose from
    board = Board(_stream(q[:20], n=n)[0])
    rc, _, err, _ = _live(tmp_path, capsys, monkeypatch, rec, b"", board=board)
    assert rc == 2
    assert err == [
        f"pcc: error: {board.port}: the board reports {n} IMU(s) per frame, the meta declares 2"
    ]


def test_board_resets_and_clock_wrap(tmp_path, capsys, monkeypatch, sim):
    """Two resets (counter and clock back to zero) and a uint32 wrap of the board clock."""
    rec, _ = sim
    t0 = 2**32 - round(0.5e6)  # the board's micros() wraps 0.5 s into the run
    data, seqs = _stream(rec.quat_wxyz, t0_us=t0, restarts=(40, 80))
    rc, out, err, folder = _live(tmp_path, capsys, monkeypatch, rec, data)
    assert rc == 0, err
    assert len(err) == 2 and "2 board restart(s)" in out
    assert re.search(
        r"the IMU board restarted \(frame 0, board time 0\.000 s\) after t=0\.780 s", err[0]
    )
    assert "after t=1.580 s" in err[1]
    frames = pd.read_csv(folder / "frames.csv")
    assert len(frames) == _frames_in_run()
    np.testing.assert_array_equal(frames["mcu_seq"], seqs[: len(frames)])
    # every step one frame interval: across the wrap, and bridging each reset
    np.testing.assert_allclose(np.diff(frames["t"]), 1 / RATE, atol=1e-9)
    live = _same_as_reprocess(tmp_path, folder)
    assert live["valid"].all()


def test_corruption_and_bad_reports_together(tmp_path, capsys, monkeypatch, sim, rng):
    """Garbage, a corrupted and a torn frame (lost: no row) among zero reports (kept: a row)."""
    rec, _ = sim
    q = rec.quat_wxyz.copy()
    q[[5, 66], 1] = 0.0
    dt_us = round(1e6 / RATE)
    data = bytearray()
    lost = {30, 31, 72}
    for k in range(len(q)):
        f = bytearray(frame(k, k * dt_us, q[k]))
        if k == 20:
            data += rng.integers(0, 256, 40, dtype=np.uint8).tobytes() + b"\xa5"
        if k == 30:
            f[14] ^= 0x40  # a flipped bit: the CRC rejects it
        if k == 31 or k == 72:
            f = f[: len(f) // 2]  # torn
        data += f
    rc, out, err, folder = _live(tmp_path, capsys, monkeypatch, rec, bytes(data))
    assert rc == 0, err
    assert "bad reports per IMU [0 2]" in out and len(err) == 1
    frames = pd.read_csv(folder / "frames.csv")
    kept = [k for k in range(_frames_in_run() + len(lost)) if k not in lost][: len(frames)]
    np.testing.assert_array_equal(frames["mcu_seq"], kept)
    live = _same_as_reprocess(tmp_path, folder)
    assert np.flatnonzero(live["valid"] == 0).tolist() == [
        5,
        64,
    ]  # rows: frame 66 after 2 lost ones


def test_unplugged_mid_run(tmp_path, capsys, monkeypatch, sim):
    rec, _ = sim
    data, _ = _stream(rec.quat_wxyz)
    cut = 70 * len(frame(0, 0, rec.quat_wxyz[0]))  # 70 whole frames, then gone
    board = Board(data, disconnect_after=cut)
    rc, _, err, folder = _live(tmp_path, capsys, monkeypatch, rec, b"", board=board)
    assert rc == 2 and len(err) == 1
    assert re.fullmatch(rf"pcc: error: {board.port}: IMU device disconnected \(.*\)", err[0])
    back = read_recording(folder)
    assert len(back) == 70  # everything received is kept
    # a board on a port is hardware: its recording claims no truth (the meta's source had it)
    assert rec.gt_q() is not None and back.gt_q() is None
    assert not [c for c in back.frames.columns if c.startswith(("gt_", "target_"))]


def test_run_shorter_than_calibration_is_an_error(tmp_path, capsys, monkeypatch, sim):
    rec, _ = sim
    rc, _, err, folder = _live(
        tmp_path, capsys, monkeypatch, rec, _stream(rec.quat_wxyz)[0], "--duration", "0.5"
    )
    assert rc == 2 and len(err) == 1
    assert "--straight-until (1 s) must end before --duration (0.5 s)" in err[0]
    assert not folder.exists()  # refused before any device or file was opened


# ------------------------------------------------------------------------------ memory --
def test_latency_stats_are_bounded_and_exact_while_small():
    stats = LatencyStats(capacity=100, recent=5, seed=1)
    for k in range(50):
        stats.add(k * 1e-3)
    assert stats.sample().tolist() == [k * 1e-3 for k in range(50)]
    for k in range(50, 20_000):
        stats.add(k * 1e-3)
    assert stats.count == 20_000 and stats.max == 19.999 and len(stats.sample()) == 100
    assert stats.recent() == [k * 1e-3 for k in range(19_995, 20_000)]
    assert 7.0 < np.median(stats.sample()) < 13.0  # uniform over the whole run, not the start


class _MemoryProbe:
    """Stands where the 3D view does (offered every estimate): hands the board one token per
    frame estimated as it arrives, and measures memory growth from estimate ``marks[0]`` to
    ``marks[3]`` (Python objects) and ``marks[1]`` to ``marks[2]`` (all allocations, numpy's
    too, made by the package's own code: traced from ``marks[0]`` on, so that free lists are
    full by then; what pytest, other threads and earlier tests allocate meanwhile is noise of
    several kB and not the loop's)."""

    def __init__(self, tokens: threading.Semaphore, marks: tuple[int, int, int, int]) -> None:
        self.tokens, self.k, self.marks = tokens, 0, marks
        self.blocks = self.traced = 0
        self._snapshot = None

    def offer(self, est) -> None:
        self.k += 1
        if est.t > CAL:  # not for the window's frames, estimated late all at once
            self.tokens.release()
        start, m1, m2, stop = self.marks
        if self.k in (start, stop):
            gc.collect()
            self.blocks = sys.getallocatedblocks() - self.blocks
        if self.k == start:
            tracemalloc.start()
        elif self.k in (m1, m2):
            ours = [tracemalloc.Filter(True, "*pcc_estimation*")]
            snapshot = tracemalloc.take_snapshot().filter_traces(ours)
            if self._snapshot is not None:
                diff = snapshot.compare_to(self._snapshot, "filename")
                self.traced = sum(d.size_diff for d in diff)
            self._snapshot = snapshot
        if self.k == m2:
            tracemalloc.stop()


def test_memory_flat_over_a_long_run(tmp_path, sim):
    """Memory may not grow with the frames (the latency list grew by 44 B a frame): Python
    objects over 2000 frames, all allocations (slower: traced) over 500."""
    rec, _ = sim
    marks = start, m1, m2, stop = 300, 400, 900, 2300
    q = np.resize(rec.quat_wxyz, (stop + 1, rec.n, 4))
    data, _ = _stream(q)
    window = int(CAL * RATE) + 1  # frames read before the first estimate
    tokens = threading.Semaphore(window + 4)  # so at most 4 frames wait in the pty
    board = Board(data, tokens=tokens, frame_len=len(data) // len(q))
    probe = _MemoryProbe(tokens, marks)
    try:
        with ImuStream(board.port, n_imus=rec.n, stall_timeout=5.0) as stream:
            board.start()
            run_live(
                stream,
                make_estimator("baseline"),
                rec.robot,
                RATE,
                stop / RATE - 1e-9,
                tmp_path / "run",
                calibration_s=CAL,
                report=lambda line: None,
                report_every=0.0,
                view=probe,
            )
    finally:
        tracemalloc.stop()
        board.close()
    assert probe.k == stop
    # Noise (free lists, what other threads and earlier tests hold): up to a few hundred blocks
    # in a full run, and under 1.5 kB of the package's own allocations; one object a frame would
    # be 2000 blocks, the old latency list 22 kB.
    assert probe.blocks < 0.5 * (stop - start), probe.blocks
    assert probe.traced < 8 * (m2 - m1), probe.traced
