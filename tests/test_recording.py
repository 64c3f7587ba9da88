"""Reading, validating and writing pcc-recording/1 folders."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.estimators import make_estimator
from pcc_estimation.recording import RecordingError, read_meta, read_recording, write_recording
from pcc_estimation.simulate import SCENARIOS, simulate

from .synth import make_recording


@pytest.fixture
def folder(tmp_path):
    """A small simulated recording on disk (2 segments, 6 s at 20 Hz)."""
    meta, frames = simulate(replace(SCENARIOS["seed-static"], duration=6.0, hold=2.0))
    return write_recording(tmp_path / "rec", meta, frames)


def _edit_csv(folder, fn):
    df = pd.read_csv(folder / "frames.csv", dtype=str, keep_default_na=False)
    fn(df)
    df.to_csv(folder / "frames.csv", index=False)


def _edit_meta(folder, fn):
    d = json.loads((folder / "meta.json").read_text())
    fn(d)
    (folder / "meta.json").write_text(json.dumps(d))


def test_roundtrip(folder):
    rec = read_recording(folder)
    assert rec.n == 2 and rec.quat_wxyz.shape == (len(rec), 2, 4)
    np.testing.assert_allclose(np.linalg.norm(rec.quat_wxyz, axis=2), 1.0, atol=1e-12)
    again = write_recording(folder.parent / "copy", rec.meta, rec.frames)
    rec2 = read_recording(again)
    assert rec2.meta == rec.meta
    np.testing.assert_allclose(rec2.quat_wxyz, rec.quat_wxyz, atol=1e-11)
    np.testing.assert_array_equal(rec2.t, rec.t)


def test_unknown_meta_keys_are_kept(folder):
    _edit_meta(folder, lambda d: d.update({"lab": {"robot": "foam-arm"}, "format": d["format"]}))
    meta = read_meta(folder)
    assert meta.extra["lab"] == {"robot": "foam-arm"}
    assert meta.to_dict()["lab"] == {"robot": "foam-arm"}


def test_quaternions_any_norm_and_hemisphere(folder):
    def scale(df):
        for c in "wxyz":
            df[f"imu1_q{c}"] = (-3.0 * df[f"imu1_q{c}"].astype(float)).astype(str)

    before = read_recording(folder).R_imu()
    _edit_csv(folder, scale)
    np.testing.assert_allclose(read_recording(folder).R_imu(), before, atol=1e-11)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (
            lambda df: df.pop("imu2_qx"),
            r"frames.csv: missing column imu2_qx",
        ),
        (lambda df: df.__setitem__("imu3_qw", "1"), r"has column imu3_qw but meta.json declares 2"),
    ],
)
def test_column_errors(folder, edit, pattern):
    _edit_csv(folder, edit)
    with pytest.raises(RecordingError, match=pattern):
        read_recording(folder)


def _set(df, row, col, value):
    df.loc[row, col] = value


@pytest.mark.parametrize(
    ("row", "col", "value", "pattern"),
    [
        (7, "imu1_qy", "abc", r"row 8 \(line 9\), column imu1_qy: not a number \('abc'\)"),
        (3, "imu2_qw", "nan", r"row 4 \(line 5\), column imu2_qw: NaN"),
        (5, "imu1_qz", "", r"row 6 \(line 7\), column imu1_qz: NaN or empty"),
        (9, "t", "0.1", r"row 10 \(line 11\), column t: time 0.1 is not after"),
    ],
)
def test_cell_errors_name_row_and_column(folder, row, col, value, pattern):
    _edit_csv(folder, lambda df: _set(df, row, col, value))
    with pytest.raises(RecordingError, match=pattern) as e:
        read_recording(folder)
    assert "frames.csv" in str(e.value) and "\n" not in str(e.value)


def test_zero_quaternion(folder):
    def zero(df):
        for c in "wxyz":
            df.loc[12, f"imu2_q{c}"] = "0"

    _edit_csv(folder, zero)
    with pytest.raises(
        RecordingError, match=r"row 13 \(line 14\), column imu2_qw: zero quaternion"
    ):
        read_recording(folder)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda d: d.update(rate_hz=100), r"median frame interval 0.05 s disagrees with meta.json"),
        (lambda d: d.update(format="pcc-recording/2"), r"format must be 'pcc-recording/1'"),
        (lambda d: d["robot"]["segments"][1].update(length=-1), r"segments\[1\].length must be"),
        (lambda d: d["robot"]["segments"][0].update(imu_s=1.5), r"imu_s must be in \(0, 1\]"),
        (lambda d: d["robot"]["segments"][0].update(imu_mount_wxyz=[0, 0, 0, 0]), "zero quat"),
        (lambda d: d["calibration"].update(straight_until=-5.0), "nothing to calibrate from"),
        (
            lambda d: d["robot"]["segments"][0]["tendons"][0].update(column="nope"),
            "missing column nope",
        ),
        (lambda d: d.pop("calibration"), "missing calibration.straight_until"),
    ],
)
def test_meta_errors(folder, edit, pattern):
    _edit_meta(folder, edit)
    with pytest.raises(RecordingError, match=pattern):
        read_recording(folder)


def test_bad_json_and_missing_files(tmp_path, folder):
    (folder / "meta.json").write_text("{not json")
    with pytest.raises(RecordingError, match=r"meta.json: not valid JSON \(line 1"):
        read_recording(folder)
    with pytest.raises(RecordingError, match="not a recording folder"):
        read_recording(tmp_path / "nowhere")


def test_skip_bad_counts_and_keeps_rows_aligned(folder):
    def corrupt(df):
        df.loc[50, "imu1_qx"] = "x1"
        df.loc[60, "imu2_qw"] = "nan"
        for c in "wxyz":
            df.loc[70, f"imu1_q{c}"] = "0"
        df.loc[80, "t"] = df.loc[79, "t"]

    _edit_csv(folder, corrupt)
    rec = read_recording(folder, skip_bad=True)
    assert [b.row for b in rec.bad_rows] == [51, 61, 71, 81]
    assert "not a number" in str(rec.bad_rows[0]) and "line 52" in str(rec.bad_rows[0])
    assert (~rec.valid).sum() == 4
    for name in ("baseline", "closed-form", "reference"):
        est = make_estimator(name).run(rec)
        assert len(est) == len(rec)
        assert est.loc[[50, 60, 70, 80], "seg1_dx"].isna().all()
        assert est.drop(index=[50, 60, 70, 80])["seg1_dx"].notna().all()


def test_blank_mocap_cells_are_occlusion(folder):
    _edit_csv(folder, lambda df: _set(df, 10, "mc_seg2_x", ""))
    rec = read_recording(folder)
    p, quat = rec.mc_pose("seg2")
    assert np.isnan(p[10, 0]) and np.isfinite(quat[10]).all()


def test_from_frames_in_memory():
    rec = make_recording(np.zeros((5, 2, 2)), np.zeros((5, 2)))
    assert rec.source == "<memory>" and rec.calibration_mask.sum() == 10
