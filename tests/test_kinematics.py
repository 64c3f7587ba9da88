"""Kinematics against the reference vectors, numerical derivatives and round trips."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcc_estimation import kinematics as k

from .conftest import SHARED_VECTORS, TOL_EXACT, TOL_JACOBIAN, TOL_VECTORS, VECTORS


def test_vector_copy_matches_shared():
    if not SHARED_VECTORS.exists():
        pytest.skip("shared/ not beside the checkout")
    assert json.loads(VECTORS.read_text()) == json.loads(SHARED_VECTORS.read_text())


def test_segment_vectors(vectors):
    for e in vectors["segment"]:
        R = k.segment_rotation(e["q"], e["s"])
        t = k.segment_translation(e["q"], e["L"], e["s"])
        np.testing.assert_allclose(R, e["R"], rtol=0, atol=TOL_VECTORS)
        np.testing.assert_allclose(t, e["t"], rtol=0, atol=TOL_VECTORS)


def test_segment_vectors_batched(vectors):
    segs = vectors["segment"]
    q = np.array([e["q"] for e in segs])
    s = np.array([e["s"] for e in segs])
    L = np.array([e["L"] for e in segs])
    np.testing.assert_allclose(
        k.segment_rotation(q, s), [e["R"] for e in segs], rtol=0, atol=TOL_VECTORS
    )
    np.testing.assert_allclose(
        k.segment_translation(q, L, s), [e["t"] for e in segs], rtol=0, atol=TOL_VECTORS
    )


def test_chain_vectors(vectors):
    for c in vectors["chain"]:
        pose = k.forward_kinematics(np.array(c["q"]), c["L"], c["R_W_0"])
        for i, tip in enumerate(c["tips"], start=1):
            np.testing.assert_allclose(pose.R_W_i[i], tip["R_W_i"], rtol=0, atol=TOL_VECTORS)
            np.testing.assert_allclose(pose.p_W_i[i], tip["p_W_i"], rtol=0, atol=TOL_VECTORS)


def test_chain_vectorised_over_frames(vectors):
    c = vectors["chain"][0]
    q = np.array(c["q"])
    batch = np.stack([q, q * 0.5, np.zeros_like(q)])
    pose = k.forward_kinematics(batch, c["L"], c["R_W_0"])
    assert pose.R_W_i.shape == (3, len(q) + 1, 3, 3)
    for f in range(3):
        single = k.forward_kinematics(batch[f], c["L"], c["R_W_0"])
        np.testing.assert_allclose(pose.p_W_i[f], single.p_W_i, rtol=0, atol=1e-15)


def test_rotation_matches_closed_form_matrix(rng):
    """The Rodrigues form equals the matrix written out in conventions.md."""
    for _ in range(20):
        dx, dy = rng.normal(size=2)
        s = rng.uniform(0.1, 1)
        D = np.hypot(dx, dy)
        c, si = np.cos(s * D), np.sin(s * D)
        R = [
            [1 - dx**2 / D**2 * (1 - c), -dx * dy / D**2 * (1 - c), dx / D * si],
            [-dx * dy / D**2 * (1 - c), 1 - dy**2 / D**2 * (1 - c), dy / D * si],
            [-dx / D * si, -dy / D * si, c],
        ]
        np.testing.assert_allclose(k.segment_rotation([dx, dy], s), R, atol=1e-14)


def _numerical(f, q, h=1e-6):
    out = []
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        out.append((f(q + e) - f(q - e)) / (2 * h))
    return out


@pytest.mark.parametrize("s", [1.0, 0.6, 0.25])
def test_jacobians_numerical(rng, s):
    points = [np.zeros(2), np.array([1e-9, -2e-9]), np.array([3e-4, -2e-4])]
    points += [rng.normal(scale=1.0, size=2) for _ in range(10)]
    for q in points:
        JR = k.segment_rotation_jacobian(q, s)
        Jt = k.segment_translation_jacobian(q, 0.375, s)
        nR = _numerical(lambda x: k.segment_rotation(x, s), q)
        nt = _numerical(lambda x: k.segment_translation(x, 0.375, s), q)
        for j in range(2):
            np.testing.assert_allclose(JR[j], nR[j], atol=TOL_JACOBIAN)
            np.testing.assert_allclose(Jt[:, j], nt[j], atol=TOL_JACOBIAN)


def test_jacobian_at_zero_exact():
    """At q = 0 exactly: dR/ddx = s [e_y]x, dR/ddy = -s [e_x]x; dt/dq = L s^2 / 2 [I2; 0]."""
    s, L = 0.7, 0.4
    JR = k.segment_rotation_jacobian(np.zeros(2), s)
    np.testing.assert_array_equal(JR[0], s * k.skew([0, 1, 0]))
    np.testing.assert_array_equal(JR[1], -s * k.skew([1, 0, 0]))
    Jt = k.segment_translation_jacobian(np.zeros(2), L, s)
    np.testing.assert_allclose(Jt, L * s * s / 2 * np.array([[1, 0], [0, 1], [0, 0]]), atol=0)
    assert np.all(np.isfinite(k.segment_rotation(np.zeros(2), s)))


def test_continuity_across_series_switch():
    """No jump where the evaluation switches from series to the exact form."""
    for D in (1e-2 * (1 - 1e-9), 1e-2 * (1 + 1e-9)):
        q = np.array([D, 0.0])
        exact = np.array([2 * np.sin(D / 2) ** 2 / D * 0.3, 0, np.sin(D) / D * 0.3])
        np.testing.assert_allclose(k.segment_translation(q, 0.3), exact, rtol=1e-12)


def test_partial_arc_is_scaled_q(rng):
    """R(q, s) = R(s q, 1): an IMU at fraction s sees s q."""
    for _ in range(10):
        q, s = rng.normal(size=2), rng.uniform(0, 1)
        np.testing.assert_allclose(k.segment_rotation(q, s), k.segment_rotation(s * q), atol=1e-15)


def test_tip_tangent_is_third_column(rng):
    q, L, h = rng.normal(size=2), 0.5, 1e-6
    dt = (k.segment_translation(q, L, 1 + h) - k.segment_translation(q, L, 1 - h)) / (2 * h * L)
    np.testing.assert_allclose(dt, k.segment_rotation(q)[:, 2], atol=1e-8)


def test_rotation_to_q_roundtrip(rng):
    qs = rng.uniform(-2.5, 2.5, size=(200, 2))
    qs = qs[np.hypot(qs[:, 0], qs[:, 1]) < 3.0]
    qs = np.vstack([qs, np.zeros((1, 2))])
    for s in (1.0, 0.5):
        q_back, torsion = k.rotation_to_q(k.segment_rotation(qs, s), s)
        np.testing.assert_allclose(q_back, qs, atol=1e-12)
        np.testing.assert_allclose(torsion, 0, atol=1e-12)


def test_exp_log_roundtrip(rng):
    w = rng.normal(size=(100, 3))
    w *= (rng.uniform(0, 3.1, 100) / np.linalg.norm(w, axis=1))[:, None]
    np.testing.assert_allclose(k.log_so3(k.exp_so3(w)), w, atol=1e-12)
    np.testing.assert_allclose(k.exp_so3(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-14)
    assert np.allclose(k.exp_so3(np.zeros(3)), np.eye(3))


def test_quaternion_roundtrip(rng):
    R = Rotation.random(50, random_state=1).as_matrix()
    quat = k.matrix_to_quat_wxyz(R)
    assert np.all(quat[:, 0] >= 0)
    np.testing.assert_allclose(k.quat_wxyz_to_matrix(quat), R, atol=1e-14)
    # any norm, either hemisphere
    np.testing.assert_allclose(k.quat_wxyz_to_matrix(-3.0 * quat), R, atol=1e-14)
    # scalar first: identity
    np.testing.assert_allclose(k.quat_wxyz_to_matrix([1, 0, 0, 0]), np.eye(3))
    # 90 deg about z: w = cos 45, z = sin 45
    Rz = k.quat_wxyz_to_matrix([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(Rz @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_drift_rotation_is_heading():
    R = k.drift_rotation(np.pi / 2)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # counter-clockwise
    np.testing.assert_allclose(k.drift_rotation(0.3), k.exp_so3([0, 0, 0.3]), atol=1e-15)
    assert k.drift_rotation(np.zeros((4, 2))).shape == (4, 2, 3, 3)


def test_drift_equals_seed_local_form(rng):
    """Exp(theta e_z) R == R Exp(theta R^T e_z) (seed eq. 5 with g_local)."""
    R = Rotation.random(random_state=3).as_matrix()
    th = 0.4
    g_local = R.T @ k.E_Z
    np.testing.assert_allclose(k.drift_rotation(th) @ R, R @ k.exp_so3(th * g_local), atol=1e-14)


def test_imu_orientations_placement_and_mount(rng):
    q = rng.normal(scale=0.5, size=(5, 3, 2))
    R0 = Rotation.random(random_state=4).as_matrix()
    s = np.array([1.0, 0.5, 0.3])
    mount = Rotation.random(3, random_state=5).as_matrix()
    R_imu = k.imu_orientations(q, R0, s, mount)
    pose = k.forward_kinematics(q, np.ones(3), R0)
    for i in range(3):
        expected = pose.R_W_i[:, i] @ k.segment_rotation(q[:, i], s[i]) @ mount[i]
        np.testing.assert_allclose(R_imu[:, i], expected, atol=1e-14)


def test_backbone_points_end_at_tips(rng):
    q = rng.normal(scale=0.5, size=(4, 2, 2))
    L = [0.3, 0.45]
    pts = k.backbone_points(q, L, samples_per_segment=10)
    pose = k.forward_kinematics(q, L)
    assert pts.shape == (4, 21, 3)
    np.testing.assert_allclose(pts[:, 0], 0)
    np.testing.assert_allclose(pts[:, 10], pose.p_W_i[:, 1], atol=1e-14)
    np.testing.assert_allclose(pts[:, -1], pose.tip, atol=1e-14)
    # arc length is preserved: polyline length approaches the backbone length from below
    seg = np.linalg.norm(np.diff(k.backbone_points(q, L, samples_per_segment=400), axis=1), axis=2)
    np.testing.assert_allclose(seg.sum(axis=1), sum(L), rtol=1e-5)


def test_tendon_map_roundtrip(rng):
    angles = np.radians([0.0, 120.0, 240.0])
    q = rng.normal(scale=0.5, size=(20, 2))
    lengths = k.tendon_lengths(q, 0.375, 0.03, angles)
    assert lengths.shape == (20, 3)
    # positive dx shortens the tendon at 0 deg most
    l0 = k.tendon_lengths([0.2, 0.0], 0.375, 0.03, angles)
    assert np.argmin(l0) == 0 and l0[0] < 0.375
    q_back, L_back = k.q_from_tendon_lengths(lengths, 0.03, angles)
    np.testing.assert_allclose(q_back, q, atol=TOL_EXACT)
    np.testing.assert_allclose(L_back, 0.375, atol=TOL_EXACT)
    q_known, _ = k.q_from_tendon_lengths(lengths, 0.03, angles, length=0.375)
    np.testing.assert_allclose(q_known, q, atol=TOL_EXACT)
    with pytest.raises(ValueError, match="at least 3 tendons"):
        k.q_from_tendon_lengths(lengths[:, :2], 0.03, angles[:2])


def test_project_to_so3(rng):
    R = Rotation.random(10, random_state=6).as_matrix()
    noisy = R + 1e-3 * rng.normal(size=R.shape)
    P = k.project_to_so3(noisy)
    np.testing.assert_allclose(
        P @ np.swapaxes(P, 1, 2), np.broadcast_to(np.eye(3), P.shape), atol=1e-12
    )
    assert np.all(np.linalg.det(P) > 0)


def test_quat_to_matrix_matches_scipy(rng):
    quat = rng.normal(size=(200, 4)) * rng.uniform(0.1, 10, size=(200, 1))
    np.testing.assert_allclose(
        k.quat_wxyz_to_matrix(quat),
        Rotation.from_quat(quat, scalar_first=True).as_matrix(),
        atol=1e-14,
    )


def test_log_near_pi_and_tiny_angles(rng):
    axis = rng.normal(size=(50, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    for angle in (np.pi - 1e-9, np.pi - 5e-3, np.pi - 2e-2, 1e-9, 1e-5, 0.5):
        w = axis * angle
        back = k.log_so3(k.exp_so3(w))
        np.testing.assert_allclose(back, w, atol=1e-9 if angle > 3 else 1e-14)


def test_single_frame_helpers_match_vectorised(rng):
    for q in [np.zeros((2, 2)), np.array([[1e-5, -3e-6], [2e-3, 0.0]]), rng.normal(size=(3, 2))]:
        L = rng.uniform(0.1, 0.5, len(q))
        R0 = Rotation.random(random_state=int(rng.integers(1000))).as_matrix()
        np.testing.assert_allclose(
            k.chain_tip_single(q, L, R0), k.forward_kinematics(q, L, R0).tip, atol=1e-15
        )
        for i in range(len(q)):
            R, t = k.segment_pose_single(q[i, 0], q[i, 1], L[i])
            np.testing.assert_allclose(R, k.segment_rotation(q[i]), atol=1e-15)
            np.testing.assert_allclose(t, k.segment_translation(q[i], L[i]), atol=1e-15)
