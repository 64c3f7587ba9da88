"""The model's single forms equal its batch forms (one copy of the maths, two speeds), and the
old import paths are the same objects."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcc_estimation.model import imu, pcc, so3, tendons
from tests.conftest import TOL_TWINS

# Angles on both sides of the series switch, at it, at 0 and large.
ANGLES = np.array([0.0, 1e-9, 1e-5, 0.5e-2, 1e-2 - 1e-12, 1e-2, 1e-2 + 1e-12, 0.03, 0.7, 2.0, 3.1])


def _x_minus_sin_over_x3(x: float) -> float:
    """``(x - sin x) / x^3`` by its full Taylor series (exact to rounding for |x| < pi)."""
    return math.fsum((-1) ** k * x ** (2 * k) / math.factorial(2 * k + 3) for k in range(30))


def test_coefficients_single_equal_batch():
    for x in ANGLES:
        S, Cc, c, E, dS, dC = so3.coefficients_single(x * x)
        assert S == pytest.approx(float(so3.sinc(x)), abs=TOL_TWINS)
        assert Cc == pytest.approx(float(so3.cosc(x)), abs=TOL_TWINS)
        assert c == pytest.approx(math.cos(x), abs=TOL_TWINS)
        # just above the series switch the exact form's cancellation costs up to ~1e-11
        assert E == pytest.approx(_x_minus_sin_over_x3(x), rel=1e-11)
        assert dS == pytest.approx(float(so3.dsinc_over_x(x)), abs=TOL_TWINS)
        assert dC == pytest.approx(float(so3.dcosc_over_x(x)), abs=TOL_TWINS)


def _vectors(rng, count=40):
    axes = rng.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([ANGLES, rng.uniform(0, np.pi - 0.02, count - len(ANGLES))])
    return axes * angles[:, None]


def test_exp_log_single_equal_batch(rng):
    for w in _vectors(rng):
        R = so3.exp_so3_single(w)
        np.testing.assert_allclose(R, so3.exp_so3(w), atol=TOL_TWINS)
        np.testing.assert_allclose(so3.log_so3_single(R), so3.log_so3(R), atol=1e-10)
    # within 0.01 rad of pi the single form takes the axis from the symmetric part, the batch form
    # from scipy: the same rotation vector
    for t in (math.pi - 5e-3, math.pi - 1e-6, math.pi):
        w = t * np.array([0.48, -0.6, 0.64])
        R = so3.exp_so3(w)
        np.testing.assert_allclose(so3.log_so3_single(R), so3.log_so3(R), atol=1e-7)


def test_skew_rot_z_wrap_quat_single_equal_batch(rng):
    v = rng.normal(size=3)
    np.testing.assert_array_equal(so3.skew_single(*v), so3.skew(v))
    for a in (-7.0, -math.pi, -1.0, 0.0, 0.3, math.pi, 10.0):
        np.testing.assert_allclose(so3.rot_z_single(a), so3.rot_z(a), atol=TOL_TWINS)
        assert so3.wrap_angle_single(a) == pytest.approx(float(so3.wrap_angle(a)), abs=TOL_TWINS)
        assert -math.pi < so3.wrap_angle_single(a) <= math.pi
    quat = rng.normal(size=(3, 4))
    np.testing.assert_allclose(
        so3.quat_wxyz_to_matrix_single(quat), so3.quat_wxyz_to_matrix(quat), atol=TOL_TWINS
    )


@pytest.mark.parametrize("s", [1.0, 0.5])
def test_segment_singles_equal_batch(rng, s):
    qs = np.concatenate(
        [[[0.0, 0.0], [1e-7, -2e-7], [7e-3, 7e-3]], rng.uniform(-1.2, 1.2, (20, 2))]
    )
    for q in qs:
        R, R_dx, R_dy = pcc.segment_rotation_and_jacobian_single(q[0], q[1], s)
        np.testing.assert_allclose(R, pcc.segment_rotation(q, s), atol=TOL_TWINS)
        J = pcc.segment_rotation_jacobian(q, s)
        np.testing.assert_allclose(R_dx, J[0], atol=TOL_TWINS)
        np.testing.assert_allclose(R_dy, J[1], atol=TOL_TWINS)
        q_back = pcc.rotation_to_q_single(R, s)
        np.testing.assert_allclose(q_back, pcc.rotation_to_q(R, s)[0], atol=1e-12)
        np.testing.assert_allclose(q_back, q, atol=1e-9)
        R1, t1 = pcc.segment_pose_single(q[0], q[1], 0.3)
        np.testing.assert_allclose(R1, pcc.segment_rotation(q), atol=TOL_TWINS)
        np.testing.assert_allclose(t1, pcc.segment_translation(q, 0.3), atol=TOL_TWINS)


def test_imu_residual_is_zero_on_the_model_and_relative_reading_inverts_it(rng):
    n = 3
    q = rng.uniform(-0.8, 0.8, (n, 2))
    R_W_0 = so3.exp_so3(rng.normal(size=3) * 0.3)
    s = np.array([1.0, 0.5, 0.8])
    mount = so3.rot_z(rng.uniform(-0.3, 0.3, n))
    theta = rng.uniform(-1, 1, n)
    R_true = pcc.imu_orientations(q, R_W_0, s, mount)
    R_meas = so3.rot_z(theta) @ R_true
    pose = pcc.forward_kinematics(q, np.ones(n), R_W_0)
    for i in range(n):
        e, _ = imu.imu_residual_single(
            R_meas[i], R_W_0, s[i], mount[i], list(q[: i + 1]), theta[i], False
        )
        np.testing.assert_allclose(e, 0.0, atol=1e-12)
        M, g = imu.relative_readings(pose.R_W_i[i], R_meas[i], mount[i])
        N = imu.remove_drift(M, g, theta[i])
        np.testing.assert_allclose(pcc.rotation_to_q(N, s[i])[0], q[i], atol=1e-12)


def test_tendon_matrix_of_declared_tendons():
    class T:
        def __init__(self, radius, angle_deg):
            self.radius, self.angle_deg = radius, angle_deg

    declared = [T(0.03, a) for a in tendons.DEFAULT_TENDON_ANGLES_DEG]
    np.testing.assert_array_equal(
        tendons.tendon_matrix_of(declared),
        tendons.tendon_matrix(0.03, np.radians(tendons.DEFAULT_TENDON_ANGLES_DEG)),
    )


def test_old_import_paths_are_the_model():
    from pcc_estimation import factors, kinematics

    assert kinematics.exp_so3 is so3.exp_so3
    assert kinematics.drift_rotation is so3.rot_z
    assert kinematics.forward_kinematics is pcc.forward_kinematics
    assert kinematics.tendon_matrix is tendons.tendon_matrix
    assert factors.rodrigues is so3.exp_so3_single
    assert factors.so3_log is so3.log_so3_single
    assert factors.imu_residual is imu.imu_residual_single
    assert kinematics.sinc_cosc_single(0.25) == so3.coefficients_single(0.25)[:3]


def test_single_frame_report_check_equals_the_batch_one():
    from pcc_estimation.recording import quaternion_faults, quaternions_good_single

    cases = [[1, 0, 0, 0], [0, 0, 0, 0], [1e-7, 0, 0, 0], [2e-6, 0, 0, 0], [np.nan, 1, 0, 0]]
    cases += [[np.inf, 0, 0, 0], [1e7, 0, 0, 0], [1e308, 1e308, 0, 0], [1e5, 1e5, 0, 0]]
    for a in cases:
        for b in cases[:2]:
            frame = np.array([a, b], dtype=float)
            assert quaternions_good_single(frame) == (not quaternion_faults(frame).any())
