"""Board mountings beyond the straight window: bends in known planes and motion capture
(conventions.md, "Board twist"; recording-format.md, calibration.bends / mocap_until)."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.calibration import (
    calibrate,
    estimate_mounting_from_mocap,
    estimate_twist_from_bends,
    with_mountings,
)
from pcc_estimation.cli import main
from pcc_estimation.estimators import make_estimator
from pcc_estimation.kinematics import drift_rotation, log_so3, quat_wxyz_to_matrix
from pcc_estimation.recording import Recording, RecordingError, read_recording
from pcc_estimation.simulate import SCENARIOS, DriftJump, simulate, simulate_recording

from .conftest import TOL_EXACT

# The twisted-arm preset, shortened; exact (noise-, drift- and skew-free) or as simulated.
SHORT = replace(
    SCENARIOS["twisted-arm"], duration=40.0, jumps=(DriftJump(30.0, 2, 20.0),), mocap_until=14.0
)
EXACT = replace(
    SHORT,
    noise_deg=0.0,
    drift_rate_deg_per_min=0.0,
    drift_walk_deg_per_sqrt_min=0.0,
    imu_skew=0.0,
)
TILTED_MOUNTS = ((0.98, 0.1, -0.15, 0.05), (0.95, -0.2, 0.1, 0.2))


def _true_mounts(rec: Recording) -> np.ndarray:
    psi = rec.frames[[f"gt_imu{i}_twist" for i in range(1, rec.n + 1)]].to_numpy()[0]
    return drift_rotation(psi) @ rec.robot.R_mount


def _angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    return np.degrees(np.linalg.norm(log_so3(np.swapaxes(R_a, -1, -2) @ R_b), axis=-1))


def _declared(rec: Recording, R_mount: np.ndarray) -> Recording:
    """The same frames with other declared mountings."""
    meta = replace(rec.meta, robot=with_mountings(rec.robot, R_mount))
    return Recording.from_frames(meta, rec.frames, source=rec.source)


def test_bends_recover_the_twist_exactly_without_noise() -> None:
    rec = simulate_recording(EXACT)
    est = estimate_twist_from_bends(rec)
    psi = rec.frames[["gt_imu1_twist", "gt_imu2_twist"]].to_numpy()[0]
    np.testing.assert_allclose(est.twist, psi, atol=TOL_EXACT)
    np.testing.assert_allclose(est.R_mount, _true_mounts(rec), atol=TOL_EXACT)
    assert est.method == "bends" and np.all(est.frames == 240)


def test_bends_with_noise_drift_and_skew() -> None:
    rec = simulate_recording(SHORT)
    est = estimate_twist_from_bends(rec)
    psi = rec.frames[["gt_imu1_twist", "gt_imu2_twist"]].to_numpy()[0]
    err = np.degrees(np.abs(est.twist - psi))
    assert np.all(err < 0.3), err
    std = np.degrees(est.twist_std)
    assert np.all((std > 0.005) & (std < 0.3)), std
    assert np.all(est.residual_deg < 1.0)


def test_twist_estimate_does_not_depend_on_the_declared_mounting() -> None:
    """Calibration invariance: declaring 5 deg more twist changes the estimate by 5 deg and
    leaves the estimated mounting (and so every estimate) the same."""
    rec = simulate_recording(SHORT)
    other = _declared(rec, drift_rotation(np.radians([5.0, -8.0])) @ rec.robot.R_mount)
    a, b = estimate_twist_from_bends(rec), estimate_twist_from_bends(other)
    np.testing.assert_allclose(b.twist, a.twist - np.radians([5.0, -8.0]), atol=1e-7)
    np.testing.assert_allclose(b.R_mount, a.R_mount, atol=1e-7)


def test_twist_is_resolved_within_90_degrees_of_the_declared_mounting() -> None:
    """A bend of either sign fits its plane: psi and psi + 180 deg explain the bends alike;
    the one within 90 deg of the declaration is taken."""
    sc = replace(EXACT, board_twist_deg=(75.0, -80.0))
    est = estimate_twist_from_bends(simulate_recording(sc))
    np.testing.assert_allclose(np.degrees(est.twist), [75.0, -80.0], atol=1e-6)


def test_mocap_recovers_full_tilted_mountings_exactly_without_noise() -> None:
    """Tilted boards declared as identity: motion capture finds the whole mounting."""
    sc = replace(EXACT, imu_mount_wxyz=TILTED_MOUNTS, mocap_occlusion=0.0)
    rec = simulate_recording(sc)
    truth = _true_mounts(rec)
    blind = _declared(rec, np.broadcast_to(np.eye(3), (2, 3, 3)))
    # exact data, but the mocap bodies still carry their 0.05 deg noise
    est = estimate_mounting_from_mocap(blind)
    assert np.all(_angle_deg(est.R_mount, truth) < 0.05)
    assert est.method == "mocap" and np.all(est.frames == 281)


def test_mocap_with_noise_and_drift_is_within_its_uncertainty() -> None:
    rec = simulate_recording(replace(SHORT, imu_mount_wxyz=TILTED_MOUNTS, mocap_occlusion=0.05))
    truth = _true_mounts(rec)
    blind = _declared(rec, np.broadcast_to(np.eye(3), (2, 3, 3)))
    est = estimate_mounting_from_mocap(blind)
    err = log_so3(np.swapaxes(truth, -1, -2) @ est.R_mount)  # per axis, IMU frame
    assert np.all(np.abs(err) < 4.0 * est.rotation_std + np.radians(0.05)), (err, est.rotation_std)
    assert np.all(_angle_deg(est.R_mount, truth) < 0.5)


def test_calibrate_applies_what_the_meta_declares() -> None:
    rec = simulate_recording(SHORT)
    auto = calibrate(rec)
    assert auto.mounting is not None and auto.mounting.method == "mocap"  # mocap over bends
    bends = calibrate(rec, method="bends")
    straight = calibrate(rec, method="straight")
    assert straight.mounting is None
    np.testing.assert_allclose(straight.R_mount, rec.robot.R_mount)
    for cal in (auto, bends):
        assert np.all(_angle_deg(cal.R_mount, _true_mounts(rec)) < 0.5)
    no_mocap = Recording.from_frames(
        replace(rec.meta, calibration=replace(rec.meta.calibration, mocap_until=None)), rec.frames
    )
    assert calibrate(no_mocap).mounting.method == "bends"


def test_missing_windows_are_one_line_errors() -> None:
    rec = simulate_recording(replace(SCENARIOS["seed-static"], duration=10.0))
    assert calibrate(rec).mounting is None  # nothing declared: the declared mountings
    with pytest.raises(RecordingError, match="declares no calibration.bends") as e:
        calibrate(rec, method="bends")
    assert "\n" not in str(e.value)
    with pytest.raises(RecordingError, match="declares no calibration.mocap_until"):
        calibrate(rec, method="mocap")
    with pytest.raises(ValueError, match="calibration method"):
        calibrate(rec, method="magic")
    meta, frames = simulate(replace(SHORT, mocap=False, mocap_until=None))
    meta = replace(meta, calibration=replace(meta.calibration, mocap_until=10.0))
    with pytest.raises(RecordingError, match="mc_seg1_qw"):
        calibrate(Recording.from_frames(meta, frames), method="mocap")


def test_pcc_calibrate_writes_a_meta_that_reprocess_applies(tmp_path, capsys) -> None:
    """pcc calibrate --write-meta, then a copy of the recording with that meta (mountings
    declared, windows dropped): pcc reprocess gives the estimates of the auto-calibrated
    original."""
    from pcc_estimation.simulate import write_simulation

    src = write_simulation(replace(SHORT, mocap_until=None), tmp_path / "rec")
    assert main(["calibrate", str(src), "--write-meta", str(tmp_path / "cal")]) == 0
    out = capsys.readouterr().out
    assert "mountings estimated from calibration.bends" in out and "+/-" in out
    meta = json.loads((tmp_path / "cal" / "meta.json").read_text())
    assert meta["mounting_calibration"]["method"] == "bends"
    rec = read_recording(src)
    mounts = quat_wxyz_to_matrix(np.array([s["imu_mount_wxyz"] for s in meta["robot"]["segments"]]))
    np.testing.assert_allclose(mounts, calibrate(rec).R_mount, atol=1e-9)
    assert meta["calibration"]["bends"] == [] and meta["calibration"]["mocap_until"] is None
    assert len(meta["mounting_calibration"]["bends"]) == 2
    copy = tmp_path / "copy"
    copy.mkdir()
    shutil.copy(src / "frames.csv", copy / "frames.csv")
    (copy / "meta.json").write_text(json.dumps(meta))
    for path, name in ((src, "a.csv"), (copy, "b.csv")):
        args = ["reprocess", str(path), "--estimator", "closed-form", "--out", str(tmp_path / name)]
        assert main(args) == 0
    a, b = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "b.csv")
    np.testing.assert_allclose(a["tip_x"], b["tip_x"], atol=1e-9)
    with pytest.raises(SystemExit):
        main(["calibrate", str(src), "--calibration", "nonsense"])
    assert main(["calibrate", str(src), "--write-meta", str(src / "meta.json")]) != 0


def test_estimators_run_on_the_calibrated_mountings() -> None:
    rec = simulate_recording(SHORT)
    for cal in (calibrate(rec, method="straight"), calibrate(rec)):
        df = make_estimator("closed-form").run(rec, cal)
        assert np.isfinite(df["tip_x"]).all()
