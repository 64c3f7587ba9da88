"""Board twists nobody measured (issue 15): the mismatch check, self-calibration from
ordinary motion, and drift estimates that stay bounded under an undeclared twist."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pandas as pd
import pytest

from pcc_estimation import evaluation as ev
from pcc_estimation.calibration import (
    GAUGE_FIRST,
    GAUGE_TENDONS,
    calibrate,
    estimate_twist_from_motion,
    twist_mismatch,
)
from pcc_estimation.cli import main
from pcc_estimation.estimators import make_estimator
from pcc_estimation.recording import read_recording
from pcc_estimation.simulate import SCENARIOS, simulate_recording, write_simulation
from tests.conftest import TOL_JACOBIAN, TOL_SELF_TIP_PCT, TOL_SELF_TWIST_DEG, TOL_TWINS

# The presets the check must stay silent on, each with the calibration its meta declares.
PRESETS = (
    "seed-static",
    "seed-dynamic",
    "three-segment",
    "horizontal-base",
    "mid-segment-imus",
    "extensible-arm",
    "pneumatic-arm",
    "twisted-arm",
)


def _undeclared(name: str, twist: tuple[float, ...], **kw):
    """A preset with undeclared board twists and no calibration bends."""
    return dataclasses.replace(
        SCENARIOS[name], board_twist_deg=twist, calibration_bend_planes_deg=(), **kw
    )


def _tip_pct(rec, est_name: str, method: str) -> float:
    df = make_estimator(est_name).run(rec, calibrate(rec, method=method))
    return float(ev.summarize(ev.frame_errors(rec, df), rec)["tip_err_pct"])


@pytest.mark.parametrize("name", PRESETS)
def test_check_silent_on_presets(name):
    rec = simulate_recording(SCENARIOS[name])
    check = twist_mismatch(rec, calibrate(rec))
    assert not check.flagged.any(), np.degrees(check.relative_twist)
    assert np.all(np.abs(np.degrees(check.relative_twist)) < 2.0)


@pytest.mark.parametrize(
    ("name", "twist", "flags"),
    [
        ("seed-static", (0.0, 10.0), [0, 1]),
        ("horizontal-base", (0.0, 10.0), [0, 1]),
        ("three-segment", (0.0, 10.0, -10.0), [0, 1, 1]),
        ("extensible-arm", (3.0, 3.0), [0, 0]),  # a common twist: no torsion, nothing to see
    ],
)
def test_check_fires_on_undeclared_twists(name, twist, flags):
    rec = simulate_recording(dataclasses.replace(SCENARIOS[name], board_twist_deg=twist))
    check = twist_mismatch(rec, calibrate(rec))
    assert check.flagged.astype(int).tolist() == flags
    # The check's coarser fit sizes the mismatch; the self-calibration refines it.
    truth = np.diff(twist, prepend=twist[0])
    assert np.degrees(check.relative_twist) == pytest.approx(truth, abs=2 * TOL_SELF_TWIST_DEG)


def test_reprocess_warns_once_per_imu_and_self_calibrates(tmp_path, capsys):
    rec_dir = tmp_path / "rec"
    write_simulation(_undeclared("three-segment", (0.0, 12.0, -9.0), duration=60.0), rec_dir)
    est = tmp_path / "cf.csv"
    argv = ["reprocess", str(rec_dir), "--estimator", "closed-form", "--out", str(est)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if line.startswith("pcc: warning:")]
    assert [w.split(":")[2].strip() for w in warnings] == ["imu2", "imu3"]
    assert "relative to imu1" in warnings[0] and "--calibration self" in warnings[0]
    sizes = [float(re.search(r"apparent twist of ([-+0-9.]+)", w).group(1)) for w in warnings]
    assert sizes == pytest.approx([12.0, -21.0], abs=2.0)
    # Self-calibrated: the mountings printed with the gauge, and no warning any more.
    est2 = tmp_path / "cf_self.csv"
    argv = ["reprocess", str(rec_dir), "--estimator", "closed-form", "--out", str(est2)]
    assert main(argv + ["--calibration", "self"]) == 0
    cap = capsys.readouterr()
    assert "self-calibration; gauge:" in cap.out and "pcc: warning" not in cap.err
    rec = read_recording(rec_dir)
    tips = [
        float(ev.summarize(ev.frame_errors(rec, pd.read_csv(p)), rec)["tip_err_pct"])
        for p in (est, est2)
    ]
    assert tips[1] < 0.5 * tips[0]
    # pcc calibrate --write-meta declares them: a recording headed by it is quiet.
    meta = tmp_path / "calibrated.json"
    argv = ["calibrate", str(rec_dir), "--calibration", "self", "--write-meta", str(meta)]
    assert main(argv) == 0
    assert "gauge" in meta.read_text()


def test_self_calibration_two_segments_reaches_bend_calibration():
    """twisted-arm without its bends or torsion: the twists from the motion (the tendons fix
    the common one) and the tip error of the same arm calibrated from declared bends."""
    kw = dict(torsion_deg=0.0)
    sc = dataclasses.replace(SCENARIOS["twisted-arm"], **kw)
    rec_bends = simulate_recording(sc)
    rec = simulate_recording(_undeclared("twisted-arm", sc.board_twist_deg, **kw))
    m = estimate_twist_from_motion(rec)
    assert m.method == "self" and m.gauge == GAUGE_TENDONS
    err = np.degrees(m.twist) - np.array(sc.board_twist_deg)
    assert np.all(np.abs(err) < TOL_SELF_TWIST_DEG), err
    assert np.all(np.abs(err) < 4 * np.degrees(m.twist_std))
    for name in ("closed-form", "ekf"):
        straight = _tip_pct(rec, name, "straight")
        self_cal = _tip_pct(rec, name, "self")
        bends = _tip_pct(rec_bends, name, "bends")
        assert self_cal < bends + TOL_SELF_TIP_PCT, (name, self_cal, bends)
        assert straight > 4 * self_cal


@pytest.mark.parametrize("n", [4, 5])
def test_self_calibration_many_segments_without_tendons(n):
    """4-5 short segments (a 0.75 m arm), random poses for 90 s, no tendons: the twists
    relative to IMU 1's (held: the gauge)."""
    rng = np.random.default_rng(15 + n)
    twist = tuple(float(v) for v in rng.uniform(-25.0, 25.0, n))
    sc = _undeclared(
        "three-segment",
        twist,
        n_segments=n,
        lengths=None,
        duration=90.0,
        hold=4.0,
        tendons=False,
        seed=20 + n,
    )
    rec = simulate_recording(sc)
    m = estimate_twist_from_motion(rec)
    assert m.gauge == GAUGE_FIRST and m.twist[0] == 0.0
    rel_truth = np.array(twist) - twist[0]
    err = np.degrees(m.twist) - rel_truth
    assert np.all(np.abs(np.diff(err)) < TOL_SELF_TWIST_DEG), err
    assert np.all(np.abs(err) < TOL_SELF_TWIST_DEG), err
    assert np.all(np.abs(err[1:]) < 4 * np.degrees(m.twist_std[1:])), err
    # With the twists relative to IMU 1 the shape is right up to IMU 1's own twist, a turn
    # about the vertical base axis: the drift estimates are physical again.
    df = make_estimator("closed-form").run(rec, calibrate(rec, method="self"))
    drift_err = ev.summarize(ev.frame_errors(rec, df), rec)["drift_err_deg"]
    assert drift_err < 1.0


def test_closed_form_drift_bounded_under_undeclared_twists():
    """Eight IMUs along a 0.65 m arm moving freely, twists undeclared (the public bag's
    case): the closed form's root winds round where the backbone lies across gravity; its
    drift stays an angle (it reached thousands of degrees: 2947 deg in 120 s), and the
    reference's too (963 deg)."""
    twist = (10.0, -20.0, 30.0, -5.0, 15.0, -25.0, 8.0, 20.0)
    sc = _undeclared(
        "twisted-arm",
        twist,
        n_segments=8,
        lengths=(0.65 / 8,) * 8,
        motion="dynamic",
        duration=60.0,
        torsion_deg=0.0,
        heading_disturbance_deg=0.0,
    )
    rec = simulate_recording(sc)
    cal = calibrate(rec)
    for name in ("closed-form", "reference"):
        df = make_estimator(name).run(rec, cal)
        drift = df[[f"imu{i}_drift" for i in range(1, 9)]].to_numpy()
        assert np.nanmax(np.abs(drift)) <= math.pi
    # Self-calibrated, the drift is the physical one (about 1 deg/min and a 20 deg jump).
    df = make_estimator("closed-form").run(rec, calibrate(rec, method="self"))
    assert ev.summarize(ev.frame_errors(rec, df), rec)["drift_err_deg"] < 1.0


def test_twist_slope_is_the_derivative(rng):
    from pcc_estimation.calibration.self_twist import _reading_twist, _twist_and_slope
    from pcc_estimation.model.imu import remove_drift
    from pcc_estimation.model.so3 import exp_so3

    M = exp_so3(rng.normal(0.0, 0.5, (50, 3)))
    g = rng.normal(size=(50, 3))
    g /= np.linalg.norm(g, axis=1)[:, None]
    theta = rng.normal(0.0, 0.3, 50)
    r, d = _twist_and_slope(M, g, theta)
    h = 1e-6
    up = _reading_twist(remove_drift(M, g, theta + h))
    down = _reading_twist(remove_drift(M, g, theta - h))
    np.testing.assert_allclose(d, (up - down) / (2 * h), atol=TOL_JACOBIAN)
    np.testing.assert_allclose(r, _reading_twist(remove_drift(M, g, theta)), atol=TOL_TWINS)


def test_the_check_thins_long_recordings_in_blocks():
    """A long recording is thinned to blocks of consecutive frames, not every k-th frame: with
    one or two frames per drift window each window's drift fitted them exactly and the twist
    came out anything with a std of 0 (every 20th frame here: -0.83 +/- 0.0 deg; on the bench's
    2.5 h recording a false -66 +/- 0.0 deg mismatch)."""
    from pcc_estimation.calibration.self_twist import DEFAULT_WINDOW_S, _motion_frames

    rec = simulate_recording(
        dataclasses.replace(
            SCENARIOS["seed-static"], duration=400.0, hold=40.0, raw=False, mocap=False
        )
    )
    use = _motion_frames(rec, 400)
    assert len(use) <= 400
    per_window = np.bincount(np.floor((rec.t[use] - rec.t[use[0]]) / DEFAULT_WINDOW_S).astype(int))
    assert np.median(per_window[per_window > 0]) >= 8
    check = twist_mismatch(rec, calibrate(rec), max_frames=400)
    assert not check.flagged.any()
    assert np.degrees(check.std[1]) > 0.05  # an honest uncertainty, not a degenerate fit
