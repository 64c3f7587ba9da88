"""The IMU measurement model (conventions.md, "Chain of n segments", "Drift", "Per-segment inverse
kinematics") with its Jacobians: one copy for the static estimators, the EKF and the GTSAM factors.

IMU i, at arc fraction ``s_i`` of segment i with board mounting ``R_mount_i``, reports (after the
calibration's alignment) ``R~_W_imu_i = Exp(theta_i e_z) R_W_{i-1} R(s_i q_i) R_mount_i``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .so3 import (
    E_Z,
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
    "imu_residual_single",
    "noise_rotations",
    "relative_readings",
    "remove_drift",
    "reported_orientations",
]

Array = NDArray[np.float64]
_I3 = np.eye(3)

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
