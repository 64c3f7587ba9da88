"""Adaptive torsion level (issue 15): slow torsion of a few degrees is torsion, not drift.

Real foam arms twist under load by a few degrees. With the torsion state's level fixed at its
default (0.15 deg), that torsion is booked as drift; adapting the level to the torsion the
estimates show (``torsion_adapt_time``) moves it back into the torsion state, and on
torsion-free arms leaves the estimates as they were.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pcc_estimation import evaluation as ev
from pcc_estimation.estimators import make_estimator
from pcc_estimation.simulate import SCENARIOS, simulate_recording

from .conftest import TOL_TORSION_FREE_PCT, TOL_TORSION_LEVEL

#: The forgetting time the adaptive level is used with here, s (not the default: see noise.py),
#: and the fixed level (the default).
ADAPT = {"torsion_adapt_time": 30.0}
FIXED = {"torsion_adapt_time": 0.0}


def _summary(rec, name: str, **params) -> dict:
    return ev.summarize(ev.frame_errors(rec, make_estimator(name, **params).run(rec)), rec)


@pytest.fixture(scope="module")
def twisting_arm():
    """The seed's static protocol (nine held poses, drift ramps, a 25 deg jump) on an arm whose
    segments twist slowly by up to 4 deg (0.01-0.1 Hz; std 1.5 and 1.1 deg)."""
    return simulate_recording(replace(SCENARIOS["seed-static"], torsion_deg=4.0))


@pytest.mark.parametrize("name", ["ekf", "graph"])
def test_slow_torsion_is_not_booked_as_drift(twisting_arm, name):
    rec = twisting_arm
    fixed = _summary(rec, name, **FIXED)
    adaptive = _summary(rec, name, **ADAPT)
    # measured: drift 1.15-1.20 -> 0.49-0.64 deg, tip 0.66-0.70 -> 0.48-0.52 % of the length
    assert adaptive["drift_err_deg"] < 0.6 * fixed["drift_err_deg"]
    assert adaptive["tip_err_pct"] < fixed["tip_err_pct"] - 0.15
    assert adaptive["tip_err_pct_p95"] < fixed["tip_err_pct_p95"] - 0.4


def test_the_smoother_adapts_too():
    """The fixed-lag smoother (the graph's adaptation, relinearised windows) on a short run of
    the same arm (40 s: the level has little time, so the gain is smaller)."""
    rec = simulate_recording(
        replace(SCENARIOS["seed-static"], torsion_deg=4.0, duration=40.0, hold=10.0)
    )
    runs = {}
    for label, params in (("fixed", FIXED), ("adaptive", ADAPT)):
        est = make_estimator("smoother", **params)
        runs[label] = (ev.summarize(ev.frame_errors(rec, est.run(rec)), rec), est.state)
    (fixed, fixed_state), (adaptive, adaptive_state) = runs["fixed"], runs["adaptive"]
    # measured: drift 1.12 -> 1.01 deg, tip 0.78 -> 0.72 %, p95 1.85 -> 1.68 %; the tip IMU's
    # level 0.21 -> 1.49 deg (the true accumulated torsion's std: 1.93 deg). (With the ISAM2
    # window: drift 1.29 -> 0.99, tip 0.85 -> 0.78: it books more of the torsion as drift
    # while the level is fixed.)
    assert adaptive["drift_err_deg"] < 0.95 * fixed["drift_err_deg"]
    assert adaptive["tip_err_pct_p95"] < fixed["tip_err_pct_p95"] - 0.1
    assert adaptive["tip_err_pct"] < fixed["tip_err_pct"] - 0.04
    assert adaptive_state.torsion_var[-1] > 16.0 * fixed_state.torsion_var[-1]


def test_the_level_follows_the_torsion_and_stays_bounded(twisting_arm):
    rec = twisting_arm
    est = make_estimator("ekf", **ADAPT)
    df = est.run(rec)
    sigma = np.degrees(np.sqrt(est.state.torsion_var))  # per IMU, after the recording
    truth = np.degrees(rec.frames.filter(regex=r"^gt_seg\d_torsion$").to_numpy())
    # IMU i twists with every segment below it: the accumulated torsion's std
    true_std = truth.cumsum(axis=1).std(axis=0)
    np.testing.assert_allclose(sigma, true_std, rtol=TOL_TORSION_LEVEL)
    bound = est.params.torsion_max_deg * np.sqrt(np.arange(rec.n) + est.calibration.imu_s**2)
    assert np.all(np.radians(sigma) <= np.radians(bound) + 1e-12)
    # the torsion estimate follows the true accumulated torsion once the level has adapted
    late = rec.t > 100.0
    tau = np.degrees(df.filter(regex=r"^imu\d_torsion$").to_numpy())
    err = np.sqrt(np.mean((tau - truth.cumsum(axis=1))[late] ** 2, axis=0))
    assert np.all(err < 0.5 * true_std)
    # a lower bound keeps it there
    capped = make_estimator("ekf", torsion_max_deg=0.5, **ADAPT)
    capped.run(rec)
    cap = np.radians(0.5) * np.sqrt(np.arange(rec.n) + capped.calibration.imu_s**2)
    np.testing.assert_allclose(np.sqrt(capped.state.torsion_var), cap, rtol=1e-12)


@pytest.mark.parametrize(
    ("preset", "name"),
    [
        ("seed-static", "ekf"),
        ("seed-dynamic", "ekf"),
        # the preset where torsion and drift are hardest to tell apart (the graphs share the
        # EKF's adaptation, noise.adapt_torsion_var: their slow-torsion tests above)
        ("horizontal-base", "ekf"),
    ],
)
def test_torsion_free_arms_lose_nothing(preset, name):
    rec = simulate_recording(SCENARIOS[preset])
    fixed = _summary(rec, name, **FIXED)
    adaptive = _summary(rec, name, **ADAPT)
    assert adaptive["tip_err_pct"] <= fixed["tip_err_pct"] + TOL_TORSION_FREE_PCT
    assert adaptive["tip_err_pct_p95"] <= fixed["tip_err_pct_p95"] + TOL_TORSION_FREE_PCT
