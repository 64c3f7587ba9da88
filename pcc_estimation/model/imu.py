"""The IMU measurement model (conventions.md, "Chain of n segments", "Drift", "Per-segment inverse
kinematics") with its Jacobians: one copy for the static estimators, the EKF and the GTSAM factors.

IMU i, at arc fraction ``s_i`` of segment i with board mounting ``R_mount_i``, reports (after the
calibration's alignment) ``R~_W_imu_i = Exp(theta_i e_z) R_W_{i-1} R(s_i q_i) R_mount_i``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .so3 import (
    E_Z,
    SERIES_BELOW,
    exp_so3,
    exp_so3_single,
    left_jacobian_inverse_single,
    log_so3_single,
    right_jacobian_single,
    rot_z,
    rot_z_single,
    skew,
)

__all__ = [
    "B_BEND",
    "frame_residuals",
    "imu_residual_single",
    "noise_rotations",
    "relative_readings",
    "remove_drift",
    "reported_orientations",
]

Array = NDArray[np.float64]
_I3 = np.eye(3)
_SERIES_BELOW_SQ = SERIES_BELOW * SERIES_BELOW
# As the single-rotation log: within this of pi the axis comes from the symmetric part.
_LOG_NEAR_PI = math.pi - 1e-2

#: ``d w / d q`` for the bending rotation vector ``w = [-dy, dx, 0]`` (conventions.md).
B_BEND = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 0.0]])


def reported_orientations(
    R_W_imu: Array, drift: Array, heading: Array, noise: Array | None = None
) -> Array:
    """What IMUs report: ``Exp(-h_i e_z) Exp(theta_i e_z) R_W_imu_i Exp(n_i)`` (the sensor model
    of the simulator and the control plant).

    Each IMU reports in its own heading reference (magnetic north, rotated by ``h_i`` from W's x
    axis; the calibration's alignment undoes it), drifted about gravity by ``theta_i``
    (conventions.md, "Drift"), with sensor-frame noise.

    Parameters
    ----------
    R_W_imu : ndarray, shape (..., 3, 3)
        True orientations in W.
    drift : ndarray, shape (...)
        ``theta``, rad.
    heading : ndarray, shape (...)
        ``h``, rad.
    noise : ndarray, shape (..., 3, 3), optional
        Sensor-frame noise rotations ``Exp(n)`` (:func:`noise_rotations`).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Reported orientations, uncalibrated.
    """
    R = rot_z(-np.asarray(heading, dtype=float)) @ rot_z(drift) @ R_W_imu
    return R if noise is None else R @ noise


def noise_rotations(rng: np.random.Generator, shape: tuple[int, ...], std_deg: float) -> Array:
    """``Exp(n)`` with ``n`` Gaussian rotation vectors, ``std_deg`` per axis: (*shape, 3, 3)."""
    return exp_so3(rng.normal(0.0, np.radians(std_deg), shape + (3,)))


def relative_readings(R_W_prev: Array, R_W_imu: Array, R_mount: Array) -> tuple[Array, Array]:
    """The reading of an IMU relative to its segment's base, and gravity there.

    ``M = R_W_{i-1}^T R~_W_imu_i R_mount_i^T = Exp(theta g) R(s_i q_i)`` and
    ``g = R_W_{i-1}^T e_z`` (conventions.md, "Per-segment inverse kinematics").

    Parameters
    ----------
    R_W_prev : ndarray, shape (..., 3, 3)
        ``R_W_{i-1}``, the segment's base in W (drift already removed).
    R_W_imu : ndarray, shape (..., 3, 3)
        ``R~_W_imu_i``, the calibrated, drifting reading.
    R_mount : ndarray, shape (3, 3)
        ``R_mount_i``.

    Returns
    -------
    M : ndarray, shape (..., 3, 3)
    g : ndarray, shape (..., 3)
        Unit gravity axis (up) in the segment base frame.
    """
    Rt = np.swapaxes(R_W_prev, -1, -2)
    return Rt @ R_W_imu @ R_mount.T, Rt[..., :, 2]


def remove_drift(M: Array, g: Array, theta: Array) -> Array:
    """``N = Exp(-theta g) M``, batched: (..., 3, 3), (..., 3), (...) -> (..., 3, 3).

    ``Exp(-theta g) = cos(theta) (I - g g^T) - sin(theta) [g]x + g g^T`` (conventions.md).
    """
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta)[..., None, None], np.sin(theta)[..., None, None]
    gg = g[..., :, None] * g[..., None, :]
    D = c * (_I3 - gg) - s * skew(g) + gg
    return D @ M


def imu_residual_single(
    R_measured: Array,
    R_W_0: Array,
    imu_s: float,
    R_mount: Array,
    qs: list[Array],
    theta: float,
    jacobians: bool,
) -> tuple[Array, list[Array]]:
    """Residual of IMU i's calibrated reading and its Jacobians, for one frame.

    The model ``R_hat = Exp(theta e_z) R_W_0 R(q_1) ... R(q_{i-1}) R(s_i q_i) R_mount_i`` and the
    residual ``e = Log(R_hat^T R_measured)``, the rotation from the prediction to the reading in
    the IMU frame: for a reading ``R_true Exp(n)`` with sensor-frame noise ``n`` it is ``n``.

    Parameters
    ----------
    R_measured : ndarray, shape (3, 3)
        Calibrated drifting reading ``R~_W_imu_i``.
    R_W_0 : ndarray, shape (3, 3)
        Base orientation.
    imu_s : float
        Arc fraction of IMU i on segment i.
    R_mount : ndarray, shape (3, 3)
        Board mounting (with any twist about the backbone already applied).
    qs : list of ndarray, each (2,)
        ``q_1..q_i``, rad.
    theta : float
        Drift of IMU i, rad.
    jacobians : bool
        Also return the Jacobians.

    Returns
    -------
    e : ndarray, shape (3,)
        rad.
    blocks : list of ndarray
        If ``jacobians``: ``[d e/d q_1, ..., d e/d q_i]`` ((3, 2) each), then ``d e/d theta``
        (3, 1); otherwise empty.
    """
    nq = len(qs)
    ws = []
    rots = []
    R_hat = rot_z_single(theta) @ R_W_0
    for j in range(nq):
        q = qs[j]
        scale = imu_s if j == nq - 1 else 1.0
        w = np.array([-q[1] * scale, q[0] * scale, 0.0])
        Rj = exp_so3_single(w)
        ws.append(w)
        rots.append(Rj)
        R_hat = R_hat @ Rj
    R_hat = R_hat @ R_mount
    e = log_so3_single(R_hat.T @ R_measured)
    blocks: list[Array] = []
    if jacobians:
        # R_hat(x + d) = R_hat Exp(J_body d), so e(x + d) = e - J_l^{-1}(e) J_body d.
        M = -left_jacobian_inverse_single(e)
        post = R_mount  # R(q_{j+1}) ... R(s q_i) R_mount, built from the tip backwards
        blocks = [np.empty(0)] * (nq + 1)
        for j in range(nq - 1, -1, -1):
            scale = imu_s if j == nq - 1 else 1.0
            blocks[j] = M @ post.T @ right_jacobian_single(ws[j]) @ (B_BEND * scale)
            post = rots[j] @ post
        blocks[nq] = (M @ (R_hat.T @ E_Z)).reshape(3, 1)
    return e, blocks


# --------------------------------------------------------------------------------------------
# The frame factor's residuals over many frames at once (the smoother's window, the factor)
# --------------------------------------------------------------------------------------------
def _coefficients(x2: Array) -> tuple[Array, Array, Array, Array]:
    """Per angle, from ``x^2`` (m,): ``sinc x``, ``(1 - cos x) / x^2``, ``(x - sin x) / x^3`` and
    the ``J_l^{-1}`` coefficient ``1 / x^2 - (1 + cos x) / (2 x sin x)``, each (m,); the same
    series below ``|x| = 1e-2`` as :func:`pcc_estimation.model.so3.coefficients_single`."""
    small = x2 < _SERIES_BELOW_SQ
    x = np.sqrt(np.where(small, 1.0, x2))  # 1 where the series applies: no 0/0 below
    sn, c = np.sin(x), np.cos(x)
    omc = 2.0 * np.sin(0.5 * x) ** 2  # 1 - cos x without cancellation
    x4 = x2 * x2
    sinc = np.where(small, 1.0 - x2 / 6.0 + x4 / 120.0, sn / x)
    cosc = np.where(small, 0.5 - x2 / 24.0 + x4 / 720.0, omc / np.where(small, 1.0, x2))
    jr = np.where(small, 1.0 / 6.0 - x2 / 120.0 + x4 / 5040.0, (x - sn) / (x * x * x))
    jl = np.where(
        small,
        1.0 / 12.0 + x2 / 720.0 + x4 / 30240.0,
        1.0 / (x * x) - (1.0 + c) / (2.0 * x * np.where(small, 1.0, sn)),
    )
    return sinc, cosc, jr, jl


def _skew(w: Array) -> Array:
    """``[w]x`` of each row of ``w`` (m, 3) -> (m, 3, 3)."""
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return K


def _log(R: Array) -> Array:
    """SO(3) logarithm of each of ``R`` (m, 3, 3) -> (m, 3), rad; within 0.01 rad of pi (where
    the antisymmetric part vanishes) the single-rotation form's axis from the symmetric part."""
    v = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1
    )
    t = np.arctan2(np.sqrt(np.einsum("ij,ij->i", v, v)), 0.5 * (np.trace(R, axis1=1, axis2=2) - 1))
    w = v / _coefficients(t * t)[0][:, None]
    for i in np.flatnonzero(t > _LOG_NEAR_PI):
        w[i] = log_so3_single(R[i])
    return w


def _rot_z(angle: Array) -> Array:
    """``Exp(angle_i e_z)`` of each angle (m,), rad -> (m, 3, 3)."""
    c, sn = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -sn, sn, c, 1.0
    return R


def frame_residuals(
    R_measured: Array,
    R_W_0: Array,
    imu_s: Array,
    R_mount: Array,
    torsion_axes: Array | None,
    q: Array,
    theta: Array,
    tau: Array | None,
    jacobians: bool = True,
) -> tuple[Array, tuple[Array, Array, Array | None] | None]:
    """The frame factor's residuals (:func:`frame_orientation_error`) of K frames at once.

    The batch form of the factor's maths, vectorised over frames and IMUs: the gtsam factor
    calls it on one frame; the smoother's window solver
    (:mod:`pcc_estimation.estimators.window`) on its whole window in one pass. Pure numpy, so the
    window needs no gtsam.

    Parameters
    ----------
    R_measured : ndarray, shape (K, n, 3, 3)
        Calibrated drifting readings.
    R_W_0 : ndarray, shape (3, 3)
        Base orientation.
    imu_s : ndarray, shape (n,)
        Arc fractions.
    R_mount : ndarray, shape (n, 3, 3)
        Board mountings.
    torsion_axes : ndarray, shape (n, 3), or None
        ``a_i = R_mount_i^T e_z``; None without torsion variables.
    q : ndarray, shape (K, n, 2)
        rad.
    theta : ndarray, shape (K, n)
        Drift angles, rad.
    tau : ndarray, shape (K, n), or None
        Torsion angles, rad (None without torsion variables).
    jacobians : bool
        Also return the Jacobians.

    Returns
    -------
    e : ndarray, shape (K, n, 3)
        rad; ``e[k, i]`` belongs to IMU i+1 in frame k.
    jacobians : tuple or None
        ``(d e_i / d q_j (K, n, n, 3, 2), zero for j > i; d e_i / d theta_i (K, n, 3);
        d e_i / d tau_i (K, n, 3) or None)``.
    """
    nk, n = q.shape[:2]
    s = imu_s
    mount = np.broadcast_to(R_mount, (nk, n, 3, 3))
    if tau is not None:
        mount = _rot_z(tau.reshape(-1)).reshape(nk, n, 3, 3) @ R_mount
    # Rotation vectors of the whole segments (0..n-1) and of IMU i's arc of segment i
    # (n..2n-1): w = (-q_y, q_x, 0) scaled.
    w = np.zeros((nk, 2 * n, 3))
    w[:, :n, 0], w[:, :n, 1] = -q[..., 1], q[..., 0]
    w[:, n:] = s[:, None] * w[:, :n]
    K = _skew(w)
    KK = K @ K
    sinc, cosc, jr, _ = _coefficients(np.einsum("...j,...j->...", w, w))
    R = _I3 + sinc[..., None, None] * K + cosc[..., None, None] * KK
    # C[:, i] = R(q_1) ... R(q_i) (0-based: the first i whole segments), C[:, 0] = I
    C = np.empty((nk, n, 3, 3))
    C[:, 0] = _I3
    for i in range(1, n):
        C[:, i] = C[:, i - 1] @ R[:, i - 1]
    T = R[:, n:] @ mount
    R_hat = _rot_z(theta.reshape(-1)).reshape(nk, n, 3, 3) @ (R_W_0 @ (C @ T))
    R_hat_t = np.swapaxes(R_hat, -1, -2)
    e = _log((R_hat_t @ R_measured).reshape(-1, 3, 3)).reshape(nk, n, 3)
    if not jacobians:
        return e, None
    # R_hat(x + d) = R_hat Exp(J_body d), so e(x + d) = e - J_l^{-1}(e) J_body d.
    Ke = _skew(e)
    jl = _coefficients(np.einsum("...j,...j->...", e, e))[3]
    M = -(_I3 - 0.5 * Ke + jl[..., None, None] * (Ke @ Ke))
    Jr = _I3 - cosc[..., None, None] * K + jr[..., None, None] * KK  # (K, 2n, 3, 3)
    # blocks[:, i, j] = d e_i / d q_j, (3, 2): zero above the diagonal (IMU i sees q_1..q_i)
    A = M @ np.swapaxes(C @ T, -1, -2)  # M_i T_i^T C_i^T
    C_next = np.empty((nk, n, 3, 3))  # C_{j+1}
    C_next[:, : n - 1] = C[:, 1:]
    C_next[:, n - 1] = C[:, n - 1] @ R[:, n - 1]
    G = C_next @ Jr[:, :n] @ B_BEND  # (K, n, 3, 2)
    blocks = np.einsum("kiab,kjbc->kijac", A, G)
    blocks *= np.tril(np.ones((n, n)), -1)[:, :, None, None]
    diag = (M @ np.swapaxes(mount, -1, -2) @ Jr[:, n:] @ B_BEND) * s[:, None, None]
    idx = np.arange(n)
    blocks[:, idx, idx] = diag
    jd = np.einsum("kiab,kib->kia", M, R_hat_t[..., :, 2])
    jt = None
    if torsion_axes is not None:
        jt = np.einsum("kiab,ib->kia", M, torsion_axes)
    return e, (blocks, jd, jt)
