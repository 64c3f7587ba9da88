"""Issue 7's acceptance figures: board twist, torsion and a common heading disturbance.

2 segments, 0.75 m; +/-15 deg of undeclared board twist, +/-3 deg of torsion per segment, a
6 deg heading disturbance common to both IMUs, 0.3 deg noise, 1 deg/min drift and a 20 deg
jump, IMUs read 2 ms apart; calibrated from two bends in known planes (calibration.bends).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pcc_estimation import evaluation as ev
from pcc_estimation.calibration import calibrate
from pcc_estimation.estimators import make_estimator
from pcc_estimation.simulate import SCENARIOS, simulate_recording

DRIFT_AWARE = ("closed-form", "reference", "graph", "smoother", "ekf")
PROBABILISTIC = ("smoother", "ekf")
RECORDINGS = {
    "twisted-arm": SCENARIOS["twisted-arm"],  # 13 and -15 deg, random held 3-D poses
    # random twists within +/-15 deg, smooth random motion, another seed
    "random-twist": replace(
        SCENARIOS["twisted-arm"],
        board_twist_deg=None,
        board_twist_max_deg=15.0,
        motion="dynamic",
        seed=8,
    ),
}
MAX_DRIFT_STEP_DEG = 5.0  # between frames, unless the true drift jumps (within the next 1 s)


def _check_scenario(sc) -> None:
    assert sc.n_segments == 2 and sum(sc.segment_lengths) == pytest.approx(0.75)
    assert sc.torsion_deg == 3.0 and sc.heading_disturbance_deg == 6.0 and sc.noise_deg == 0.3
    assert sc.calibration_bend_planes_deg == (0.0, 90.0) and sc.jumps
    twist = sc.board_twist_deg or (sc.board_twist_max_deg,)
    assert max(abs(v) for v in twist) == 15.0


@pytest.fixture(scope="module", params=list(RECORDINGS))
def case(request):
    sc = RECORDINGS[request.param]
    _check_scenario(sc)
    rec = simulate_recording(sc)
    near_jump = np.zeros(len(rec) - 1, dtype=bool)
    for j in sc.jumps:
        near_jump |= (rec.t[1:] >= j.t) & (rec.t[1:] < j.t + 1.0)
    names = DRIFT_AWARE if request.param == "twisted-arm" else ("closed-form", "ekf")
    out = {}
    for method in ("auto", "straight"):
        cal = calibrate(rec, method=method)
        for name in names if method == "auto" else ("closed-form", "ekf"):
            df = make_estimator(name).run(rec, cal)
            steps = np.degrees(np.abs(np.diff(df[["imu1_drift", "imu2_drift"]].to_numpy(), axis=0)))
            steps[near_jump] = 0.0
            out[method, name] = (ev.summarize(ev.frame_errors(rec, df), rec), steps.max())
    return request.param, out


def test_twist_is_calibrated_from_the_bends(case):
    label, _ = case
    rec = simulate_recording(RECORDINGS[label])
    cal = calibrate(rec)
    assert cal.mounting is not None and cal.mounting.method == "bends"
    truth = rec.frames[["gt_imu1_twist", "gt_imu2_twist"]].to_numpy()[0]
    assert np.all(np.degrees(np.abs(cal.mounting.twist - truth)) < 0.3)


def test_drift_aware_tip_error_with_the_twist_calibration(case):
    label, out = case
    for (method, name), (summary, _) in out.items():
        if method != "auto":
            continue
        limit = 1.0 if name in PROBABILISTIC else 1.5
        assert summary["tip_err_pct"] < limit, (label, name, summary["tip_err_pct"])


def test_without_the_twist_calibration_they_sit_near_four_percent(case):
    label, out = case
    for name in ("closed-form", "ekf"):
        without = out["straight", name][0]["tip_err_pct"]
        with_cal = out["auto", name][0]["tip_err_pct"]
        assert without > 2.0 and without > 4.0 * with_cal, (label, name, without, with_cal)


def test_no_drift_estimate_jumps_unless_the_drift_does(case):
    label, out = case
    for (method, name), (_, step) in out.items():
        if method == "auto":
            assert step < MAX_DRIFT_STEP_DEG, (label, name, step)
