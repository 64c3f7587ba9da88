"""Motive CSV import: header parsing, Y-up, occlusion, resampling and time alignment."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcc_estimation.mocap import estimate_time_offset, mocap_columns, read_motive_csv
from pcc_estimation.recording import RecordingError
from pcc_estimation.simulate import SCENARIOS, simulate_recording

Y_UP_INV = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # Z-up -> Motive Y-up


def _write_motive(path, rec, offset, rate=120.0, occlude=()):
    """A Motive-style export of the recording's mc_seg2 body (as 'Tip'), Y-up, at 120 Hz."""
    t_m = np.arange(0, rec.t[-1] + 2 * abs(offset) + 1, 1 / rate)
    t_rec = t_m - offset
    keep = (t_rec >= rec.t[0]) & (t_rec <= rec.t[-1])
    p_w, q_w = rec.mc_pose("seg2")
    lines = [
        "Format Version,1.23,Take Name,test,Export Frame Rate,120,Rotation Type,Quaternion",
        "",
        ",Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body",
        ",Name,Tip,Tip,Tip,Tip,Tip,Tip,Tip",
        ",ID,1,1,1,1,1,1,1",
        ",,Rotation,Rotation,Rotation,Rotation,Position,Position,Position",
        "Frame,Time (Seconds),X,Y,Z,W,X,Y,Z",
    ]
    for k, (tm, tr) in enumerate(zip(t_m, t_rec, strict=True)):
        if not keep[k] or any(a <= tr < b for a, b in occlude):
            lines.append(f"{k},{tm:.6f},,,,,,,")
            continue
        p = np.array([np.interp(tr, rec.t, p_w[:, a]) for a in range(3)])
        j = min(int(np.searchsorted(rec.t, tr)), len(rec.t) - 1)
        R = Y_UP_INV @ Rotation.from_quat(q_w[j], scalar_first=True).as_matrix() @ Y_UP_INV.T
        qx, qy, qz, qw = Rotation.from_matrix(R).as_quat()
        pm = Y_UP_INV @ p
        lines.append(
            f"{k},{tm:.6f},{qx:.8f},{qy:.8f},{qz:.8f},{qw:.8f},{pm[0]:.6f},{pm[1]:.6f},{pm[2]:.6f}"
        )
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def rec():
    sc = replace(SCENARIOS["seed-dynamic"], duration=30.0, rate_hz=20.0, raw=False, noise_deg=0.1)
    return simulate_recording(sc)


def test_import_align_and_occlusion(tmp_path, rec):
    csv = tmp_path / "take.csv"
    _write_motive(csv, rec, offset=1.3, occlude=[(10.0, 11.0)])
    bodies = read_motive_csv(csv)
    assert list(bodies) == ["Tip"]
    off = estimate_time_offset(rec, bodies["Tip"], imu=2, max_offset=3.0)
    assert off == pytest.approx(1.3, abs=0.02)
    cols = mocap_columns(rec, bodies, {"seg2": "Tip"}, time_offset=off)
    p_true, q_true = rec.mc_pose("seg2")
    occluded = (rec.t > 9.95) & (rec.t < 11.05)
    assert np.isnan(cols.loc[occluded, "mc_seg2_x"]).all()
    ok = ~occluded & (rec.t > 0.5) & (rec.t < rec.t[-1] - 0.5)
    p = cols[["mc_seg2_x", "mc_seg2_y", "mc_seg2_z"]].to_numpy()
    np.testing.assert_allclose(p[ok], p_true[ok], atol=2e-3)  # Y-up undone, times aligned
    q = cols[["mc_seg2_qw", "mc_seg2_qx", "mc_seg2_qy", "mc_seg2_qz"]].to_numpy()
    dots = np.abs((q[ok] * q_true[ok]).sum(axis=1))
    assert np.degrees(2 * np.arccos(np.clip(dots, -1, 1))).max() < 3.0


def test_bad_exports_are_one_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("hello,world\n1,2\n")
    with pytest.raises(RecordingError, match="not a Motive CSV export"):
        read_motive_csv(bad)


def test_cli_import(tmp_path, rec, capsys):
    from pcc_estimation.cli import main
    from pcc_estimation.recording import read_recording, write_recording

    folder = write_recording(
        tmp_path / "rec",
        rec.meta,
        rec.frames.drop(columns=[c for c in rec.frames.columns if c.startswith("mc_")]),
    )
    csv = tmp_path / "take.csv"
    _write_motive(csv, rec, offset=0.7)
    out = tmp_path / "with-mocap"
    argv = [
        "import-mocap",
        str(csv),
        "--recording",
        str(folder),
        "--map",
        "seg2=Tip",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert line.startswith("time offset from angular speeds of seg2:")
    assert float(line.split()[-2]) == pytest.approx(0.7, abs=0.05)  # within one frame
    again = read_recording(out)
    p, _ = again.mc_pose("seg2")
    assert np.isfinite(p[10:-20]).all()
    assert main([*argv[:-4], "--map", "seg2", "--out", str(out)]) == 2
