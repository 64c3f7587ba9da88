"""The factor-graph estimators: exactness, consistency of *_std, acceptance on hard cases."""

from __future__ import annotations

import math
from dataclasses import replace

import gtsam
import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from pcc_estimation import evaluation as ev
from pcc_estimation.estimators import frames_of, make_estimator
from pcc_estimation.estimators.graph import joint_covariances
from pcc_estimation.simulate import SCENARIOS, DriftJump, resize_scenario, simulate_recording

from .synth import make_recording

GRAPH = ("graph", "smoother")
HORIZONTAL = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)  # base along -y


def _q_drift(df: pd.DataFrame, n: int) -> tuple[np.ndarray, np.ndarray]:
    q = df[[f"seg{i}_d{a}" for i in range(1, n + 1) for a in "xy"]].to_numpy().reshape(-1, n, 2)
    return q, df[[f"imu{i}_drift" for i in range(1, n + 1)]].to_numpy()


@pytest.mark.parametrize("name", GRAPH)
def test_noise_free_matches_closed_form(rng, name):
    """Noise-free data and a (near) noise-free IMU model: the closed form's exact answer."""
    frames, n = 40, 2
    t = np.linspace(0, 1, frames)[:, None, None]
    q = 0.6 * np.sin(2 * np.pi * t + rng.uniform(0, 6, (1, n, 2)))
    drift = np.linspace(0, 0.4, frames)[:, None] * np.array([1.0, -0.7])
    rec = make_recording(q, drift, seed=11)
    # No torsion allowance: the exact model, as the closed form without its dead band.
    params = {"orientation_sigma_deg": 1e-6, "min_orientation_sigma_deg": 1e-9, "torsion_deg": 0}
    if name == "smoother":  # ISAM2 takes one step per update: relinearise and settle each frame
        params |= {"relinearize_threshold": 1e-9, "iterate_above_deg": 0.0, "settle_tol": 1e-10}
    df = make_estimator(name, **params).run(rec)
    cf = make_estimator("closed-form", torsion_deg=0).run(rec)
    q_g, d_g = _q_drift(df, n)
    q_c, d_c = _q_drift(cf, n)
    np.testing.assert_allclose(q_g, q_c, atol=1e-6)
    np.testing.assert_allclose(d_g, d_c, atol=1e-6)


@pytest.mark.parametrize("name", [*GRAPH, "ekf"])
def test_std_columns(name):
    """(Live equals offline for every estimator: test_static_estimators.test_step_equals_run.)"""
    rec = simulate_recording(replace(SCENARIOS["seed-static"], duration=8.0, hold=2.0))
    df = make_estimator(name).run(rec)
    for col in ("seg1_dx_std", "seg2_dy_std", "imu1_drift_std", "imu2_drift_std"):
        assert (df[col] > 0).all()


def test_batch_mode_is_offline_only():
    rec = simulate_recording(replace(SCENARIOS["seed-static"], duration=6.0, hold=2.0))
    est = make_estimator("smoother", batch="true")
    df = est.run(rec)
    assert len(df) == len(rec) and df["seg1_dx"].notna().all()
    with pytest.raises(RuntimeError, match="offline only"):
        est.step(next(iter(frames_of(rec))))


@pytest.mark.parametrize("name", GRAPH)
def test_invalid_rows_keep_alignment(name):
    rec = simulate_recording(replace(SCENARIOS["seed-static"], duration=6.0, hold=2.0))
    rec.quat_wxyz[50] = np.nan
    rec.valid[50] = False
    df = make_estimator(name).run(rec)
    assert len(df) == len(rec) and np.isnan(df.loc[50, "seg1_dx"])
    assert df.drop(index=50)["seg2_dy"].notna().all()


def test_constant_velocity_model_runs():
    rec = simulate_recording(replace(SCENARIOS["seed-dynamic"], duration=10.0))
    df = make_estimator("smoother", motion="constant-velocity").run(rec)
    s = ev.summarize(ev.frame_errors(rec, df), rec)
    assert s["tip_err_pct"] < 0.6
    with pytest.raises(ValueError, match="motion=spline: must be one of random-walk"):
        make_estimator("graph", motion="spline").run(rec)


def _nees(rec, df) -> tuple[float, tuple[float, float]]:
    """Mean NEES per dimension over frames thinned to 1 s (errors are correlated over the
    estimators' memory), and its chi-square 95% band."""
    n = rec.n
    q, d = _q_drift(df, n)
    qs = df[[f"seg{i}_d{a}_std" for i in range(1, n + 1) for a in "xy"]].to_numpy()
    ds = df[[f"imu{i}_drift_std" for i in range(1, n + 1)]].to_numpy()
    z = np.hstack([(q - rec.gt_q()).reshape(len(rec), -1) / qs, (d - rec.gt_drift()) / ds])
    step = int(round(rec.meta.rate_hz))
    z = z[rec.t > rec.meta.calibration.straight_until][::step]
    dof = z.size
    return float(np.mean(z**2)), (chi2.ppf(0.025, dof) / dof, chi2.ppf(0.975, dof) / dof)


@pytest.mark.parametrize("name", GRAPH)
def test_std_is_consistent(name):
    """NEES within the chi-square band, the noise model matched to the simulation: its IMU noise,
    and a drift walk that covers its 0.2 deg/sqrt(min) walk plus 1 deg/min ramp."""
    sc = replace(SCENARIOS["seed-static"], duration=150.0, hold=15.0, random_jumps=1, seed=21)
    rec = simulate_recording(sc)
    # The model matched to the simulation: its noise, its drift walk, no torsion.
    df = make_estimator(
        name, orientation_sigma_deg=sc.noise_deg, drift_walk_deg=0.05, torsion_deg=0
    ).run(rec)
    nees, (lo, hi) = _nees(rec, df)
    assert lo < nees < hi, (nees, lo, hi)


ACCEPTANCE = {
    # drift jumps: two scripted and two random magnetometer-loss jumps
    "jumps": replace(
        SCENARIOS["seed-static"],
        duration=90.0,
        hold=9.0,
        random_jumps=2,
        seed=31,
        jumps=(DriftJump(30.0, 2, 25.0), DriftJump(55.0, 1, -20.0)),
    ),
    # three segments, fast smooth motion, a jump
    "three-fast": replace(
        SCENARIOS["three-segment"],
        motion="dynamic",
        motion_bandwidth_hz=0.5,
        max_bend_deg=40.0,
        duration=60.0,
        jumps=(DriftJump(30.0, 3, 25.0),),
        seed=32,
    ),
    # horizontally mounted base, random poses (straight ones among them), a jump
    "horizontal": replace(
        SCENARIOS["seed-static"],
        motion="random",
        base_orientation_wxyz=HORIZONTAL,
        duration=90.0,
        hold=6.0,
        jumps=(DriftJump(45.0, 2, 25.0),),
        seed=33,
    ),
}


@pytest.fixture(scope="module", params=list(ACCEPTANCE))
def acceptance(request):
    rec = simulate_recording(ACCEPTANCE[request.param])
    out = {}
    for name in ("closed-form", "smoother"):
        out[name] = ev.summarize(ev.frame_errors(rec, make_estimator(name).run(rec)), rec)
    # The exact per-frame solution, without the dead band that steadies the closed form
    exact = make_estimator("closed-form", torsion_deg=0).run(rec)
    out["exact"] = ev.summarize(ev.frame_errors(rec, exact), rec)
    return request.param, out


def test_smoother_accuracy(acceptance):
    label, res = acceptance
    assert res["smoother"]["tip_err_pct"] < 0.6, label
    if label == "horizontal":  # where a per-frame exact solution breaks down
        assert res["smoother"]["tip_err_pct"] < 0.5 * res["exact"]["tip_err_pct"]
        assert res["closed-form"]["tip_err_pct"] < 1.0  # the dead band holds it


@pytest.mark.parametrize("name", GRAPH)
def test_joint_covariances_equal_per_key(name):
    """The *_std columns come from one joint marginal per frame: the same blocks as
    ``marginalCovariance`` key by key (4 segments, so the frame has 16 keys)."""
    sc = replace(SCENARIOS["seed-dynamic"], duration=4.0, rate_hz=20.0)
    rec = simulate_recording(resize_scenario(sc, 4))
    est = make_estimator(name, **({"solver": "isam2"} if name == "smoother" else {}))
    df = est.run(rec)
    assert np.isfinite(df["seg1_dx_std"]).any()
    state = est._state
    keys = est._frame_keys(state.k)
    if name == "smoother":
        source = state.smoother.getISAM2()
    else:
        prior = gtsam.NonlinearFactorGraph()
        for f in state.prior:
            prior.add(f)
        source = gtsam.Marginals(prior.linearize(state.values), state.values)
    joint = joint_covariances(source, keys)
    for key in keys:
        np.testing.assert_allclose(joint[key], source.marginalCovariance(key), rtol=1e-10)
