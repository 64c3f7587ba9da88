"""The streaming recorder: valid while and after it runs, also when killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from pcc_estimation.recorder import Recorder
from pcc_estimation.recording import (
    CalibrationSpec,
    Meta,
    RobotSpec,
    SegmentSpec,
    imu_columns,
    read_recording,
)

META = Meta(
    rate_hz=100.0,
    robot=RobotSpec((SegmentSpec(0.375), SegmentSpec(0.375))),
    calibration=CalibrationSpec(straight_until=0.05),
    name="recorder-test",
)
COLUMNS = ["t", *imu_columns(1), *imu_columns(2)]


def _row(k: int) -> dict[str, float]:
    q = np.array([np.cos(0.01 * k), np.sin(0.01 * k), 0.0, 0.0]) * 1.0000001
    row = {"t": k / 100.0}
    for i in (1, 2):
        row |= dict(zip(imu_columns(i), q.tolist(), strict=True))
    return row


def test_roundtrip_exact(tmp_path):
    with Recorder(tmp_path / "rec", META, COLUMNS) as r:
        rows = [_row(k) for k in range(50)]
        for row in rows:
            r.write(row)
    rec = read_recording(tmp_path / "rec")
    assert rec.meta == META and len(rec) == 50 and not rec.notes
    np.testing.assert_array_equal(rec.frames["imu1_qx"], [row["imu1_qx"] for row in rows])


def test_readable_while_recording_and_partial_line(tmp_path):
    r = Recorder(tmp_path / "rec", META, COLUMNS)
    for k in range(30):
        r.write(_row(k))
    assert len(read_recording(tmp_path / "rec")) == 30  # flushed as written
    r._fh.write("0.31,0.99,0.0")  # a frame torn by a crash mid-write
    r._fh.flush()
    rec = read_recording(tmp_path / "rec")
    assert len(rec) == 30 and "last line incomplete" in rec.notes[0]
    r.close()


def test_never_overwrites(tmp_path):
    Recorder(tmp_path / "rec", META, COLUMNS).close()
    with pytest.raises(FileExistsError, match="recordings are kept"):
        Recorder(tmp_path / "rec", META, COLUMNS)


def test_survives_sigkill(tmp_path):
    """A recording process killed mid-run leaves every frame it finished."""
    folder = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import time, numpy as np
        from tests.test_recorder import META, COLUMNS, _row
        from pcc_estimation.recorder import Recorder
        r = Recorder({str(folder)!r}, META, COLUMNS)
        k = 0
        while True:
            r.write(_row(k)); k += 1
            if k == 200:
                open({str(tmp_path / "ready")!r}, "w").close()
            time.sleep(0.001)
    """)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=root)
    deadline = time.monotonic() + 30
    while not (tmp_path / "ready").exists():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    rec = read_recording(folder)
    assert len(rec) >= 200
    np.testing.assert_allclose(np.diff(rec.t), 0.01)
