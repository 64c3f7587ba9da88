"""The smoother's numpy window (estimators/window.py, issue 17) against gtsam's factors.

The window solves the model the gtsam factors define: at its optimum every frame equals the
optimum gtsam finds for the same factor graph, and the newest frame's covariance equals gtsam's
marginal; marginalising frames at a linearisation point leaves the Gauss-Newton step of the
frames kept as it was (a Schur complement is exact there); and over a recording it gives what
the ISAM2 window gives, to a fraction of the estimate's own standard deviation.
"""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, replace

import gtsam
import numpy as np
import pytest

from pcc_estimation import factors as F
from pcc_estimation.calibration import calibrate
from pcc_estimation.estimators import frames_of, make_estimator
from pcc_estimation.estimators.smoother_batch import gauss_newton
from pcc_estimation.estimators.window import WindowSolver
from pcc_estimation.simulate import SCENARIOS, simulate_recording

from .conftest import TOL_WINDOW_COV, TOL_WINDOW_OPTIMUM, TOL_WINDOW_VS_ISAM2_STD


def _recording(name: str = "seed-dynamic", seconds: float = 3.0, **changes):
    sc = replace(SCENARIOS[name], duration=seconds, raw=False, mocap=False, **changes)
    return simulate_recording(sc)


def _stepped(rec, **params):
    """The window smoother after every frame of ``rec``, lag longer than the recording (nothing
    marginalised), iterated to its optimum."""
    est = make_estimator("smoother", lag=1e3, **params)
    est.reset(calibrate(rec))
    for f in frames_of(rec):
        est.step(f)
    solver: WindowSolver = est._window
    s = est.state.smoother
    for _ in range(30):
        x, cb, _, _ = solver.step(s)
        moved = np.abs(x - s.x).max()
        s = replace(s, x=x)
        if moved < 1e-13:
            break
    return est, s, solver.newest_covariance(cb)


def _gtsam_optimum(est, rec):
    """The same model as gtsam factors (the ISAM2 smoother's), solved to its optimum from the
    window's start values."""
    cal = est.calibration
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    R_all = rec.R_imu()
    t_prev = None
    for k, f in enumerate(frames_of(rec)):
        dt = None if t_prev is None else max(f.t - t_prev, 1e-6)
        reading = est._tendon_reading(f)
        R_W_imu = cal.world_orientations(R_all[k])
        graph.push_back(est._frame_factors(k, dt, R_W_imu, tendons=reading))
        for key in est._frame_keys(k):
            if gtsam.Symbol(key).chr() in (ord("d"), ord("t")):
                values.insert(key, 0.0)
            else:
                values.insert(key, np.zeros(2))
        t_prev = f.t
    result = gauss_newton(graph, values, 200, rel_tol=1e-15)
    return graph, result


def _window_x(est, result, k):
    """Frame k of a gtsam result in the window's variable order."""
    n = est.calibration.n
    out = [result.atVector(F.q_key(i, k)) for i in range(n)]
    out += [[result.atDouble(F.drift_key(i, k))] for i in range(n)]
    if est._torsion:
        out += [[result.atDouble(F.torsion_key(i, k))] for i in range(n)]
    if est._const_velocity():
        out += [result.atVector(F.velocity_key(i, k)) for i in range(n)]
    return np.concatenate([np.ravel(o) for o in out])


@pytest.mark.parametrize(
    "scenario, params",
    [
        ("seed-dynamic", {}),  # Cauchy drift walk, torsion variables
        ("seed-dynamic", {"motion": "constant-velocity", "robust": "huber"}),
        ("seed-dynamic", {"torsion_deg": 0.0, "robust": "none"}),
        ("extensible-arm", {}),  # the tendons' q as a Huber prior
    ],
)
def test_the_window_optimum_is_the_gtsam_graphs(scenario, params):
    rec = _recording(scenario, 3.0, rate_hz=20.0, straight_until=1.0)
    est, s, cov = _stepped(rec, **params)
    if scenario == "extensible-arm":
        assert np.isfinite(s.tendon_q).all()  # the tendon prior is in the window
    graph, result = _gtsam_optimum(est, rec)
    x_gtsam = np.array([_window_x(est, result, k) for k in range(len(rec))])
    np.testing.assert_allclose(s.x, x_gtsam, rtol=0, atol=TOL_WINDOW_OPTIMUM)
    # the newest frame's covariance: gtsam's joint marginal over its keys
    k = len(rec) - 1
    keys = est._frame_keys(k)
    joint = gtsam.Marginals(graph, result).jointMarginalCovariance(keys)
    blocks = {key: joint.at(key, key) for key in keys}
    n = est.calibration.n
    for i in range(n):
        np.testing.assert_allclose(
            cov[2 * i : 2 * i + 2, 2 * i : 2 * i + 2],
            blocks[F.q_key(i, k)],
            rtol=TOL_WINDOW_COV,
        )
        j = 2 * n + i
        np.testing.assert_allclose(cov[j, j], blocks[F.drift_key(i, k)][0, 0], rtol=TOL_WINDOW_COV)


def test_marginalising_keeps_the_step_of_the_frames_kept():
    rec = _recording("seed-dynamic", 3.0, rate_hz=20.0, straight_until=1.0)
    est, s, _ = _stepped(rec)
    solver: WindowSolver = est._window
    # a point off the optimum, so that the step is not zero
    rng = np.random.default_rng(7)
    s = replace(s, x=s.x + 1e-3 * rng.standard_normal(s.x.shape))
    x_full, cb_full, lin, _ = solver.step(s)
    lag = s.t[-1] - s.t[12] + 1e-9  # frames 0..11 leave
    short = WindowSolver(replace(solver.model, lag=lag))
    kept = short._marginalise(s, s.x, lin, s.x, None)
    assert len(kept.t) == len(s.t) - 12
    x_kept, cb_kept, _, _ = short.step(kept)
    np.testing.assert_allclose(x_kept, x_full[12:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        short.newest_covariance(cb_kept), solver.newest_covariance(cb_full), rtol=1e-9
    )


def test_the_window_state_is_frozen():
    rec = _recording("seed-dynamic", 2.5, rate_hz=20.0, straight_until=0.5)
    est = make_estimator("smoother")
    est.reset(calibrate(rec))
    for f in frames_of(rec):
        est.step(f)
    s = est.state.smoother
    with pytest.raises(ValueError):
        s.x[0, 0] = 1.0
    with pytest.raises(FrozenInstanceError):
        s.x = s.x  # type: ignore[misc]


def test_the_window_gives_what_the_isam2_window_gives():
    """Over 20 s of motion with a 1 s lag (marginalising every frame after the first second):
    within a fifth of the estimate's own std of the ISAM2 smoother, frame by frame."""
    rec = _recording("seed-dynamic", 20.0, rate_hz=20.0)
    cal = calibrate(rec)
    runs = {s: make_estimator("smoother", solver=s).run(rec, cal) for s in ("isam2", "window")}
    a, b = runs["isam2"], runs["window"]
    for col in ("seg1_dx", "seg2_dy", "imu1_drift", "imu2_drift"):
        ratio = np.abs(a[col] - b[col]) / a[f"{col}_std"]
        assert ratio.max() < TOL_WINDOW_VS_ISAM2_STD, col
        # the windows agree on how sure they are, too
        np.testing.assert_allclose(b[f"{col}_std"], a[f"{col}_std"], rtol=0.1)
    assert math.isfinite(float(b["tip_x"].iloc[-1]))


@pytest.mark.parametrize("scenario", ["seed-dynamic", "extensible-arm"])
def test_the_batch_window_equals_the_gtsam_batch(scenario):
    """``batch=1``: the whole recording as one numpy window gives gtsam's batch solve (the same
    Gauss-Newton on the same factors): estimates and stds, with invalid frames in the middle."""
    rec = _recording(scenario, 8.0, rate_hz=20.0)
    valid = rec.valid.copy()
    valid[[45, 46, 90]] = False
    quat = rec.quat_wxyz.copy()
    quat[~valid] = np.nan
    rec = replace(rec, valid=valid, quat_wxyz=quat)
    cal = calibrate(rec)
    a = make_estimator("smoother", batch=1, solver="isam2").run(rec, cal)
    b = make_estimator("smoother", batch=1).run(rec, cal)
    assert list(a.columns) == list(b.columns)
    assert b.loc[~valid, "seg1_dx"].isna().all()
    np.testing.assert_allclose(b.to_numpy(float), a.to_numpy(float), rtol=0, atol=1e-10)
