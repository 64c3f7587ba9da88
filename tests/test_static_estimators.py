"""Baseline, reference and closed-form estimators."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcc_estimation.estimators import ESTIMATORS, make_estimator
from pcc_estimation.estimators.static import (
    ReferenceParams,
    baseline_q,
    closed_form_roots,
    reference_solve,
    remove_drift,
)
from pcc_estimation.kinematics import rotation_to_q

from .conftest import TOL_EXACT, TOL_VECTORS
from .synth import make_recording


def _smooth_q(rng, frames, n, scale=0.8):
    t = np.linspace(0, 1, frames)[:, None, None]
    a, b, ph = rng.normal(scale=scale, size=(3, 1, n, 2))
    return a * np.sin(2 * np.pi * t + ph) + b * t


def _smooth_drift(rng, frames, n, total=0.6):
    return np.linspace(0, 1, frames)[:, None] * rng.uniform(-total, total, n)


def test_drift_ik_vectors(vectors):
    for e in vectors["drift_ik"]:
        R_prev = np.array(e["R_W_prev"])
        M = np.array(e["R_prev_imu_measured"])
        g = R_prev.T @ [0, 0, 1]
        np.testing.assert_allclose(baseline_q(M), e["q_baseline_eq7"], atol=TOL_VECTORS)
        r1, r2, obs = closed_form_roots(M, g)
        th = r1 if abs(r1) < abs(r2) else r2  # root nearest 0
        q, torsion = rotation_to_q(remove_drift(M, g, th))
        np.testing.assert_allclose(th, e["drift_estimated"], atol=TOL_VECTORS)
        np.testing.assert_allclose(q, e["q_drift_aware"], atol=TOL_VECTORS)
        np.testing.assert_allclose(torsion, 0, atol=TOL_VECTORS)
        q_ref, th_ref, _, _, ok = reference_solve(M, g, 1.0, ReferenceParams())
        assert ok
        np.testing.assert_allclose(q_ref, e["q_drift_aware"], atol=1e-8)
        np.testing.assert_allclose(th_ref, e["drift_estimated"], atol=1e-8)


def test_fig6_setting_drift_aware_exact(rng):
    """One segment, vertical base, no noise, |q| up to 2 rad, drift up to 45 deg."""
    q = rng.uniform(-2, 2, size=(300, 1, 2))
    q = q[np.hypot(q[..., 0], q[..., 1])[:, 0] <= 2.0]
    for drift_deg in (0.0, 15.0, 45.0):
        drift = np.full((len(q), 1), np.radians(drift_deg))
        M = Rotation.from_rotvec(
            np.column_stack([0 * q[:, 0, 0], 0 * q[:, 0, 0], drift[:, 0]])
        ).as_matrix()
        from pcc_estimation.kinematics import segment_rotation

        M = M @ segment_rotation(q[:, 0])
        g = np.tile([0.0, 0.0, 1.0], (len(q), 1))
        r1, r2, _ = closed_form_roots(M, g)
        th = np.where(np.abs(r1) < np.abs(r2), r1, r2)
        q_cf, _ = rotation_to_q(remove_drift(M, g, th))
        assert np.abs(q_cf - q[:, 0]).max() < 1e-9
        q_b = baseline_q(M)
        err_b = np.linalg.norm(q_b - q[:, 0], axis=1)
        if drift_deg == 0:
            assert err_b.max() < 1e-9
        else:
            # the baseline's error grows with bending
            big = np.hypot(q[:, 0, 0], q[:, 0, 1]) > 1.5
            small = np.hypot(q[:, 0, 0], q[:, 0, 1]) < 0.5
            assert err_b[big].mean() > 2 * err_b[small].mean()
        for k in range(0, len(q), 25):
            q_r, _, _, _, ok = reference_solve(M[k], g[k], 1.0, ReferenceParams())
            assert ok and np.abs(q_r - q[k, 0]).max() < 1e-6


@pytest.mark.parametrize("n", [1, 2, 3])
def test_chain_noise_free_exact(rng, n):
    frames = 60
    q = _smooth_q(rng, frames, n, 0.6)
    drift = _smooth_drift(rng, frames, n, 0.7)
    R0 = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    s = np.linspace(1.0, 0.5, n)
    mount = Rotation.from_rotvec(rng.normal(scale=0.5, size=(n, 3))).as_quat(scalar_first=True)
    rec = make_recording(q, drift, R_W_0=R0, imu_s=s, mount_wxyz=mount, seed=n)
    gt_q, gt_drift = rec.gt_q(), rec.gt_drift()
    # exact data: no need to hold the drift where it is poorly observable
    cf = make_estimator("closed-form", min_observability=0.0, torsion_deg=0).run(rec)
    observable = (cf[[f"imu{i}_observability" for i in range(1, n + 1)]] > 0.05).all(axis=1)
    for name, df in (("closed-form", cf), ("reference", make_estimator("reference").run(rec))):
        q_hat = df[[f"seg{i}_d{a}" for i in range(1, n + 1) for a in "xy"]].to_numpy()
        d_hat = df[[f"imu{i}_drift" for i in range(1, n + 1)]].to_numpy()
        # Algorithm 1 restarts from theta = 0 every frame: where the drift is barely observable
        # it may land on the other exact root, so it is held to the truth on the rest only.
        rows = slice(None) if name == "closed-form" else observable.to_numpy()
        tol = TOL_EXACT if name == "closed-form" else 1e-7
        q_hat = q_hat.reshape(-1, n, 2)
        np.testing.assert_allclose(q_hat[rows], gt_q[rows], atol=tol, err_msg=name)
        np.testing.assert_allclose(d_hat[rows], gt_drift[rows], atol=tol, err_msg=name)
    base = make_estimator("baseline").run(rec)
    err = np.abs(base[[f"seg{n}_dx", f"seg{n}_dy"]].to_numpy() - gt_q[:, n - 1]).max()
    assert err > 1e-3  # the drift-blind baseline does not see drift


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_step_equals_run(rng, name):
    q = _smooth_q(rng, 40, 2)
    rec = make_recording(q, _smooth_drift(rng, 40, 2), noise_rad=0.005, seed=4)
    est = make_estimator(name)
    offline = est.run(rec)
    from pcc_estimation.calibration import calibrate
    from pcc_estimation.estimators import frames_of

    est.reset(calibrate(rec))
    live = [est.step(f).row() for f in frames_of(rec)]
    import pandas as pd

    live = pd.DataFrame(live)[offline.columns]
    np.testing.assert_allclose(live.to_numpy(), offline.to_numpy(), atol=1e-12, rtol=0)


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_invalid_rows_stay_aligned(rng, name):
    q = _smooth_q(rng, 30, 2)
    rec = make_recording(q, _smooth_drift(rng, 30, 2), seed=5)
    rec.quat_wxyz[15] = np.nan
    rec.valid[15] = False
    df = make_estimator(name).run(rec)
    assert len(df) == len(rec)
    np.testing.assert_array_equal(df["t"].to_numpy(), rec.t)
    assert df.loc[15, ["seg1_dx", "tip_x", "imu1_drift"]].isna().all()
    assert df.loc[15, "valid"] == 0
    assert df.drop(index=15)[["seg1_dx", "seg2_dy", "tip_z"]].notna().all().all()


def test_root_continuity_through_large_drift(rng):
    """Drift ramping to 170 deg: continuity keeps the true root all the way."""
    frames = 200
    q = np.tile([[0.4, 0.2]], (frames, 1, 1)) * np.linspace(0.2, 1, frames)[:, None, None]
    drift = np.linspace(0, np.radians(170), frames)[:, None]
    rec = make_recording(q, drift, seed=6)
    df = make_estimator("closed-form", torsion_deg=0).run(rec)
    np.testing.assert_allclose(df["imu1_drift"], rec.gt_drift()[:, 0], atol=1e-9)


def test_horizontal_base_unobservable_is_held():
    """Base pointing horizontally and the robot straight: drift looks like bending."""
    frames = 20
    R0 = Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix()
    q = np.zeros((frames, 1, 2))
    drift = np.full((frames, 1), 0.1)
    rec = make_recording(q, drift, R_W_0=R0, seed=7)
    df = make_estimator("closed-form").run(rec)
    after = df.iloc[10:]
    assert (after["imu1_observability"] < 0.05).all()
    assert (after["imu1_held"] == 1).all()
    np.testing.assert_allclose(after["imu1_drift"], 0.0)  # held at the calibration value


def test_reference_reports_non_convergence(rng):
    q = _smooth_q(rng, 20, 2)
    rec = make_recording(q, _smooth_drift(rng, 20, 2), seed=8)
    df = make_estimator("reference", max_iter=2).run(rec)
    after = df.iloc[10:]
    assert (after["seg1_converged"] == 0).any()
    assert (after["seg1_iterations"] <= 2).all()
    ok = make_estimator("reference").run(rec)
    assert (ok["seg1_converged"] == 1).all() and (ok["seg2_converged"] == 1).all()


def test_unknown_parameter_is_named():
    with pytest.raises(ValueError, match="no parameter 'gian'"):
        make_estimator("reference", gian=0.4)
    with pytest.raises(ValueError, match="unknown estimator"):
        make_estimator("kalman")
    est = make_estimator("reference", max_iter="7", gain="0.25")
    assert est.params.max_iter == 7 and est.params.gain == 0.25


def test_closed_form_hysteresis_and_dead_band():
    """The closed form's gate resumes only above resume_observability, its branch changes only
    with a margin, and its torsion dead band keeps small torsion out of the drift; the
    reference's optional dead band does the same against the previous frame."""
    from pcc_estimation.estimators.static import ClosedFormParams, _choose_root

    p = ClosedFormParams()
    # held: stays held between the two thresholds, resumes above the upper one
    assert _choose_root(0.5, 2.0, 0.06, 0.0, 1.0, 1.0, p) == (0.0, 1.0, 1.0)
    theta, _, held = _choose_root(0.5, 2.0, 0.09, 0.0, 1.0, 1.0, p)
    assert held == 0.0 and theta == pytest.approx(0.5 - np.radians(1.0) / 0.09)
    assert _choose_root(0.5, 2.0, 0.06, 0.0, 1.0, 0.0, p)[2] == 0.0  # not held: not yet
    # branch: the other root nearer by less than the margin does not take over ...
    r_same, r_other = np.radians(3.0), np.radians(-1.0)
    assert _choose_root(r_same, r_other, 1.0, 0.0, 1.0, 0.0, p)[1] == 1.0
    # ... by more than the margin it does
    assert _choose_root(np.radians(9.0), np.radians(-1.0), 1.0, 0.0, 1.0, 0.0, p)[1] == -1.0
    # dead band: within torsion_deg / observability the drift does not move
    assert _choose_root(np.radians(0.5), 2.0, 1.0, 0.0, 1.0, 0.0, p)[0] == 0.0
    assert _choose_root(np.radians(0.5), 2.0, 1.0, 0.0, 1.0, 0.0, replace(p, torsion_deg=0))[
        0
    ] == pytest.approx(np.radians(0.5))


def test_reference_dead_band_is_optional(rng):
    q = _smooth_q(rng, 40, 2)
    drift = _smooth_drift(rng, 40, 2)
    rec = make_recording(q, drift, noise_rad=np.radians(0.3), seed=9)
    plain = make_estimator("reference").run(rec)
    band = make_estimator("reference", torsion_deg=1.0).run(rec)
    step_plain = np.abs(np.diff(plain["imu1_drift"])).mean()
    step_band = np.abs(np.diff(band["imu1_drift"])).mean()
    assert step_band < step_plain  # the dead band steadies the drift on noise


@pytest.mark.parametrize(
    "changes",
    [{}, {"torsion_deg": 0.0}, {"switch_margin_deg": 0.0}, {"resume_observability": 0.05}],
)
def test_closed_form_root_selection_loop_is_choose_root(changes):
    """The batch's root selection (one written-out loop) gives the same floats, bit for bit, as
    _choose_root frame after frame: roots near each other (ambiguous), winding round, the
    observability crossing both gates and NaN, from a branch not yet chosen."""
    from pcc_estimation.estimators.closed_form import _select_roots
    from pcc_estimation.estimators.static import ClosedFormParams, _choose_root

    p = replace(ClosedFormParams(), **changes)
    rng = np.random.default_rng(1717)
    F = 4000
    walk = np.cumsum(rng.normal(0.0, 0.05, F))
    gap = np.abs(rng.normal(0.0, 0.3, F)) * (rng.random(F) < 0.5) + rng.uniform(0, 0.05, F)
    r1, r2 = walk + gap, walk - gap + 2 * np.pi * rng.integers(-1, 2, F)
    obs = np.clip(0.065 + 0.05 * np.sin(np.arange(F) / 37.0) + rng.normal(0, 0.01, F), 0, 1)
    obs[rng.random(F) < 0.01] = np.nan
    for start in [(0.0, 0.0, 0.0), (0.3, -1.0, 1.0)]:
        theta, held, branch, last_b, last_h = _select_roots(r1, r2, obs, *start, p)
        prev, b, h = start
        want = []
        for a, c, o in zip(r1.tolist(), r2.tolist(), obs.tolist(), strict=True):
            prev, b, h = _choose_root(a, c, o, prev, b, h, p)
            want.append((prev, h, b))
        assert np.array_equal(np.column_stack([theta, held, branch]), np.array(want))
        assert (last_b, last_h) == (b, h)
        assert 0 < held.sum() < F and (branch == -1).any() and (branch == 1).any()
