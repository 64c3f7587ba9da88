"""Piecewise-constant-curvature kinematics, SO(3) helpers, drift and tendon maps.

Everything here is a pure function on numpy arrays and follows ``shared/conventions.md``:
``R_a_b`` maps b-coordinates into a, ``q = (dx, dy)`` in rad per segment, ``s`` the arc fraction,
quaternions ``quat_wxyz`` scalar first. Functions broadcast over any leading "batch" axes (frames,
segments, ...), so a whole recording is one call.

The segment maps are analytic in ``q``: near the straight pose ``D = |q| -> 0`` they are evaluated
with Taylor series instead of a division, so values and Jacobians are finite and continuous at
``q = 0`` exactly (conventions.md, "One PCC segment").
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "E_Z",
    "skew",
    "exp_so3",
    "log_so3",
    "project_to_so3",
    "quat_wxyz_to_matrix",
    "matrix_to_quat_wxyz",
    "segment_rotation",
    "segment_translation",
    "segment_rotation_jacobian",
    "segment_translation_jacobian",
    "bending_axis",
    "rotation_to_q",
    "ChainPose",
    "forward_kinematics",
    "chain_tip_single",
    "segment_pose_single",
    "sinc_cosc_single",
    "imu_orientations",
    "backbone_points",
    "drift_rotation",
    "tendon_matrix",
    "tendon_lengths",
    "q_from_tendon_lengths",
    "quat_wxyz_to_matrix_single",
]

E_Z = np.array([0.0, 0.0, 1.0])

# Below this |x| the series (1-cos x)/x^2 etc. are used: truncated after x^4, their error there is
# below x^6/5040 ~ 2e-16 relative. Above it the exact forms lose at most ~1e-11 relative to
# cancellation (the derivative forms, whose numerators vanish like x^3 and x^4).
_SERIES_BELOW = 1e-2

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# Scalar helper functions of x (vectorised), all even and analytic at 0.
# --------------------------------------------------------------------------------------------
def _safe_div(num: Array, den: Array, small: Array) -> Array:
    """``num / den`` where ``small`` is False, else 0 (the caller supplies the series)."""
    out = np.zeros(np.broadcast(num, den).shape)
    np.divide(num, den, out=out, where=~small)
    return out


def _one_minus_cos(x: Array) -> Array:
    """``1 - cos x`` as ``2 sin^2(x/2)``, free of cancellation for small x."""
    return 2.0 * np.sin(0.5 * x) ** 2


def _sinc(x: Array) -> Array:
    """``sin(x) / x``."""
    x2 = x * x
    small = np.abs(x) < _SERIES_BELOW
    return np.where(small, 1.0 - x2 / 6.0 + x2 * x2 / 120.0, _safe_div(np.sin(x), x, small))


def _cosc(x: Array) -> Array:
    """``(1 - cos x) / x^2``."""
    x2 = x * x
    small = np.abs(x) < _SERIES_BELOW
    return np.where(
        small, 0.5 - x2 / 24.0 + x2 * x2 / 720.0, _safe_div(_one_minus_cos(x), x2, small)
    )


def _dsinc_over_x(x: Array) -> Array:
    """``(d/dx sinc(x)) / x = (x cos x - sin x) / x^3``."""
    x2 = x * x
    small = np.abs(x) < _SERIES_BELOW
    exact = _safe_div(x * np.cos(x) - np.sin(x), x2 * x, small)
    return np.where(small, -1.0 / 3.0 + x2 / 30.0 - x2 * x2 / 840.0, exact)


def _dcosc_over_x(x: Array) -> Array:
    """``(d/dx cosc(x)) / x = (x sin x - 2 (1 - cos x)) / x^4``."""
    x2 = x * x
    small = np.abs(x) < _SERIES_BELOW
    exact = _safe_div(x * np.sin(x) - 2.0 * _one_minus_cos(x), x2 * x2, small)
    return np.where(small, -1.0 / 12.0 + x2 / 180.0 - x2 * x2 / 6720.0, exact)


def _sinc_minus_one_over_x2(x: Array) -> Array:
    """``(1 - sinc(x)) / x^2 = (x - sin x) / x^3``, used by the SO(3) left Jacobian."""
    x2 = x * x
    small = np.abs(x) < _SERIES_BELOW
    exact = _safe_div(x - np.sin(x), x2 * x, small)
    return np.where(small, 1.0 / 6.0 - x2 / 120.0 + x2 * x2 / 5040.0, exact)


# --------------------------------------------------------------------------------------------
# SO(3)
# --------------------------------------------------------------------------------------------
def skew(v: ArrayLike) -> Array:
    """Skew-symmetric matrix ``[v]x``.

    Parameters
    ----------
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``[v]x`` with ``[v]x @ u = cross(v, u)``.
    """
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def exp_so3(w: ArrayLike) -> Array:
    """SO(3) exponential (Rodrigues), plain numpy so it is cheap in hot loops.

    Parameters
    ----------
    w : array_like, shape (..., 3)
        Rotation vectors, rad.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)
    K = skew(w)
    a = _sinc(theta)[..., None, None]
    b = _cosc(theta)[..., None, None]
    return np.eye(3) + a * K + b * (K @ K)


# Above this rotation angle (rad) the axis is taken from scipy's quaternion route: the
# antisymmetric part, which carries the axis elsewhere, vanishes at pi.
_LOG_NEAR_PI = np.pi - 1e-2


def log_so3(R: ArrayLike) -> Array:
    """SO(3) logarithm as a rotation vector.

    ``theta = atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)`` keeps full precision near 0 (unlike
    ``arccos``); within 0.01 rad of pi scipy's quaternion-based conversion takes over.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrices (orthonormal to rounding).

    Returns
    -------
    ndarray, shape (..., 3)
        Rotation vectors with norm in [0, pi], rad.
    """
    R = np.asarray(R, dtype=float)
    v = 0.5 * np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin_t = np.linalg.norm(v, axis=-1)
    cos_t = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    theta = np.arctan2(sin_t, cos_t)
    w = v / _sinc(theta)[..., None]
    near_pi = theta > _LOG_NEAR_PI
    if np.any(near_pi):
        w[near_pi] = Rotation.from_matrix(R[near_pi]).as_rotvec()
    return w


def project_to_so3(M: ArrayLike) -> Array:
    """Nearest rotation matrix (Frobenius norm) to ``M`` via SVD, shape (..., 3, 3)."""
    M = np.asarray(M, dtype=float)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def quat_wxyz_to_matrix(quat_wxyz: ArrayLike) -> Array:
    """Rotation matrices from quaternions ``(w, x, y, z)``; they need not be unit length.

    Parameters
    ----------
    quat_wxyz : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    q = np.asarray(quat_wxyz, dtype=float)
    # Hamilton product written out (as scipy's from_quat(..., scalar_first=True).as_matrix(),
    # which the tests compare against): numpy only, so a single frame costs a few microseconds.
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (yy + zz)
    R[..., 0, 1] = 2.0 * (xy - wz)
    R[..., 0, 2] = 2.0 * (xz + wy)
    R[..., 1, 0] = 2.0 * (xy + wz)
    R[..., 1, 1] = 1.0 - 2.0 * (xx + zz)
    R[..., 1, 2] = 2.0 * (yz - wx)
    R[..., 2, 0] = 2.0 * (xz - wy)
    R[..., 2, 1] = 2.0 * (yz + wx)
    R[..., 2, 2] = 1.0 - 2.0 * (xx + yy)
    return R


def matrix_to_quat_wxyz(R: ArrayLike) -> Array:
    """Unit quaternions ``(w, x, y, z)`` with ``w >= 0`` from rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    flat = np.array(R.reshape(-1, 3, 3))  # a writable copy: scipy < 1.15 rejects read-only
    quat = Rotation.from_matrix(flat).as_quat(canonical=True, scalar_first=True)
    return quat.reshape(R.shape[:-2] + (4,))


# --------------------------------------------------------------------------------------------
# One PCC segment
# --------------------------------------------------------------------------------------------
def bending_axis(q: ArrayLike) -> Array:
    """Rotation vector of a segment tip, ``[-dy, dx, 0]`` (conventions.md), shape (..., 3)."""
    q = np.asarray(q, dtype=float)
    zeros = np.zeros(q.shape[:-1])
    return np.stack([-q[..., 1], q[..., 0], zeros], axis=-1)


def segment_rotation(q: ArrayLike, s: ArrayLike = 1.0) -> Array:
    """Orientation of arc fraction ``s`` of a PCC segment in its base frame (seed eq. 1, corrected).

    ``R(q, s) = Exp(s [-dy, dx, 0])``. The seed's printed eq. (1) is the transpose with sign slips;
    this is the orthonormal form of conventions.md.

    Parameters
    ----------
    q : array_like, shape (..., 2)
        ``(dx, dy)``, rad.
    s : array_like, shape (...) or scalar
        Arc fraction in [0, 1].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``R_{i-1}_s``: frame at fraction s in the segment base frame.
    """
    q = np.asarray(q, dtype=float)
    s = np.asarray(s, dtype=float)
    return exp_so3(bending_axis(q) * s[..., None])


def segment_translation(q: ArrayLike, length: ArrayLike, s: ArrayLike = 1.0) -> Array:
    """Position of arc fraction ``s`` of a PCC segment in its base frame (seed eq. 2).

    ``t = L / D^2 [(1 - cos sD) dx, (1 - cos sD) dy, D sin sD]``, evaluated as
    ``L s [s cosc(sD) dx, s cosc(sD) dy, sinc(sD)]`` so it is analytic at ``D = 0``.

    Parameters
    ----------
    q : array_like, shape (..., 2)
        ``(dx, dy)``, rad.
    length : array_like, shape (...) or scalar
        Segment length L, m.
    s : array_like, shape (...) or scalar
        Arc fraction in [0, 1].

    Returns
    -------
    ndarray, shape (..., 3)
        ``p_{i-1}_s``, m.
    """
    q = np.asarray(q, dtype=float)
    s = np.asarray(s, dtype=float)
    L = np.asarray(length, dtype=float)
    x = np.hypot(q[..., 0], q[..., 1]) * s
    c = _cosc(x) * s * s
    si = _sinc(x) * s
    return L[..., None] * np.stack([c * q[..., 0], c * q[..., 1], si], axis=-1)


def segment_rotation_jacobian(q: ArrayLike, s: ArrayLike = 1.0) -> Array:
    """Derivative of ``R(q, s)`` with respect to ``q``.

    Parameters
    ----------
    q : array_like, shape (..., 2)
        ``(dx, dy)``, rad.
    s : array_like, shape (...) or scalar
        Arc fraction.

    Returns
    -------
    ndarray, shape (..., 2, 3, 3)
        ``[..., k, :, :] = dR / dq_k``.
    """
    q = np.asarray(q, dtype=float)
    s = np.asarray(s, dtype=float)
    # R = I + a K + b K^2 with K = [w]x, w = s [-dy, dx, 0], theta = |w| = s D.
    w = bending_axis(q) * s[..., None]
    theta = np.linalg.norm(w, axis=-1)
    K = skew(w)
    K2 = K @ K
    a = _sinc(theta)
    b = _cosc(theta)
    da = _dsinc_over_x(theta)  # da/dtheta / theta
    db = _dcosc_over_x(theta)
    # dw/dq_k: dw/ddx = s e_y, dw/ddy = -s e_x.  d theta / dq_k = (w . dw/dq_k) / theta, so
    # d a / dq_k = da * (w . dw_k).
    dw = np.zeros(q.shape[:-1] + (2, 3))
    dw[..., 0, 1] = s
    dw[..., 1, 0] = -s
    wdot = np.einsum("...j,...kj->...k", w, dw)  # (..., 2)
    dK = skew(dw)  # (..., 2, 3, 3)
    Kx = K[..., None, :, :]
    dK2 = dK @ Kx + Kx @ dK
    return (
        da[..., None, None, None] * wdot[..., :, None, None] * Kx
        + a[..., None, None, None] * dK
        + (db[..., None] * wdot)[..., :, None, None] * K2[..., None, :, :]
        + b[..., None, None, None] * dK2
    )


def segment_translation_jacobian(q: ArrayLike, length: ArrayLike, s: ArrayLike = 1.0) -> Array:
    """Derivative of ``t(q, L, s)`` with respect to ``q``.

    Parameters
    ----------
    q : array_like, shape (..., 2)
    length : array_like, shape (...) or scalar, m
    s : array_like, shape (...) or scalar

    Returns
    -------
    ndarray, shape (..., 3, 2)
        ``[..., :, k] = dt / dq_k``, m/rad.
    """
    q = np.asarray(q, dtype=float)
    s = np.asarray(s, dtype=float)
    L = np.asarray(length, dtype=float)
    dx, dy = q[..., 0], q[..., 1]
    x = np.hypot(dx, dy) * s
    c = _cosc(x)
    dc = _dcosc_over_x(x)  # (dc/dx)/x; dx/dq_k = s^2 q_k / x so dc/dq_k = dc * s^2 q_k
    dsn = _dsinc_over_x(x)
    s2 = s * s
    s3 = s2 * s
    # t = L [s^2 c dx, s^2 c dy, s sinc]
    J = np.empty(q.shape[:-1] + (3, 2))
    J[..., 0, 0] = s2 * (c + dc * s2 * dx * dx)
    J[..., 0, 1] = s2 * dc * s2 * dx * dy
    J[..., 1, 0] = J[..., 0, 1]
    J[..., 1, 1] = s2 * (c + dc * s2 * dy * dy)
    J[..., 2, 0] = s3 * dsn * dx
    J[..., 2, 1] = s3 * dsn * dy
    return L[..., None, None] * J


def rotation_to_q(R: ArrayLike, s: ArrayLike = 1.0) -> tuple[Array, Array]:
    """Log-projection of a rotation onto the PCC manifold (conventions.md, inverse of R(q)).

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Segment-relative rotation ``R(s q)`` (possibly with torsion).
    s : array_like, shape (...) or scalar
        IMU arc fraction; the result is divided by it.

    Returns
    -------
    q : ndarray, shape (..., 2)
        ``(w_y, -w_x) / s``, rad.
    torsion : ndarray, shape (...)
        ``w_z`` (zero on the manifold), rad.
    """
    w = log_so3(R)
    s = np.asarray(s, dtype=float)
    q = np.stack([w[..., 1], -w[..., 0]], axis=-1) / s[..., None]
    return q, w[..., 2]


# Single-frame versions for live loops: numpy's per-call overhead dominates 3x3 work, so these
# use scalar math and build one array each. Tests hold them to the vectorised forms.
def sinc_cosc_single(d2: float) -> tuple[float, float, float]:
    """``sin D / D``, ``(1 - cos D) / D^2`` and ``cos D`` from ``D^2`` (series below D = 1e-2)."""
    if d2 < 1e-4:
        S = 1.0 - d2 / 6.0 + d2 * d2 / 120.0
        Cc = 0.5 - d2 / 24.0 + d2 * d2 / 720.0
        return S, Cc, 1.0 - d2 * Cc
    D = math.sqrt(d2)
    return math.sin(D) / D, 2.0 * math.sin(0.5 * D) ** 2 / d2, math.cos(D)


def quat_wxyz_to_matrix_single(quat_wxyz: Array) -> Array:
    """:func:`quat_wxyz_to_matrix` of one frame's few quaternions (n, 4) -> (n, 3, 3), in
    scalar arithmetic (the live path: a third of the vectorised form's time for n = 2)."""
    out = []
    for w, x, y, z in quat_wxyz.tolist():
        s = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w * s, x * s, y * s, z * s
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
        out.append(
            [
                [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
                [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
                [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
            ]
        )
    return np.array(out)


def segment_pose_single(dx: float, dy: float, length: float) -> tuple[Array, Array]:
    """``R(q)`` and ``t(q, L)`` of one segment (seed eqs. 1-2, conventions.md), scalar-lean."""
    S, Cc, c = sinc_cosc_single(dx * dx + dy * dy)
    xy = dx * dy * Cc
    R = np.array(
        [
            [1.0 - dx * dx * Cc, -xy, dx * S],
            [-xy, 1.0 - dy * dy * Cc, dy * S],
            [-dx * S, -dy * S, c],
        ]
    )
    return R, np.array([length * Cc * dx, length * Cc * dy, length * S])


def chain_tip_single(q: ArrayLike, lengths: ArrayLike, R_W_0: ArrayLike) -> Array:
    """Last tip position in W for one configuration (n, 2), m: :func:`forward_kinematics`'s
    ``tip`` without its batch machinery."""
    q = np.asarray(q, dtype=float)
    R = np.asarray(R_W_0, dtype=float)
    p = np.zeros(3)
    for i in range(q.shape[0]):
        R_i, t_i = segment_pose_single(float(q[i, 0]), float(q[i, 1]), float(lengths[i]))
        p = p + R @ t_i
        R = R @ R_i
    return p


# --------------------------------------------------------------------------------------------
# Chains
# --------------------------------------------------------------------------------------------
class ChainPose:
    """Tip frames of every segment of a chain, for a batch of configurations.

    Attributes
    ----------
    R_W_i : ndarray, shape (..., n + 1, 3, 3)
        ``R_W_i[..., 0]`` is ``R_W_0`` (base), ``R_W_i[..., i]`` the tip of segment i.
    p_W_i : ndarray, shape (..., n + 1, 3)
        Origins in W, m; ``p_W_i[..., 0]`` is the base position.
    """

    __slots__ = ("R_W_i", "p_W_i")

    def __init__(self, R_W_i: Array, p_W_i: Array) -> None:
        self.R_W_i = R_W_i
        self.p_W_i = p_W_i

    @property
    def tip(self) -> Array:
        """Last segment tip position in W, shape (..., 3), m."""
        return self.p_W_i[..., -1, :]


def forward_kinematics(
    q: ArrayLike,
    lengths: ArrayLike,
    R_W_0: ArrayLike | None = None,
    p_W_0: ArrayLike | None = None,
) -> ChainPose:
    """Chain forward kinematics (conventions.md, "Chain of n segments").

    ``R_W_i = R_W_0 R(q_1)...R(q_i)`` and ``p_W_i = p_W_{i-1} + R_W_{i-1} t(q_i)``.

    Parameters
    ----------
    q : array_like, shape (..., n, 2)
        Configuration of every segment, rad (e.g. ``(frames, n, 2)``).
    lengths : array_like, shape (n,) or (..., n)
        Segment lengths, m.
    R_W_0 : array_like, shape (3, 3) or (..., 3, 3), optional
        Base orientation in W (default identity).
    p_W_0 : array_like, shape (3,) or (..., 3), optional
        Base position in W, m (default origin).

    Returns
    -------
    ChainPose
        Frames ``0..n`` of every configuration.
    """
    q = np.asarray(q, dtype=float)
    n = q.shape[-2]
    batch = q.shape[:-2]
    lengths = np.broadcast_to(np.asarray(lengths, dtype=float), batch + (n,))
    R0 = np.eye(3) if R_W_0 is None else np.asarray(R_W_0, dtype=float)
    p0 = np.zeros(3) if p_W_0 is None else np.asarray(p_W_0, dtype=float)
    R_rel = segment_rotation(q)  # (..., n, 3, 3)
    t_rel = segment_translation(q, lengths)  # (..., n, 3)
    R_W_i = np.empty(batch + (n + 1, 3, 3))
    p_W_i = np.empty(batch + (n + 1, 3))
    R_W_i[..., 0, :, :] = R0
    p_W_i[..., 0, :] = p0
    for i in range(n):
        R_prev = R_W_i[..., i, :, :]
        p_W_i[..., i + 1, :] = p_W_i[..., i, :] + np.einsum(
            "...ab,...b->...a", R_prev, t_rel[..., i, :]
        )
        R_W_i[..., i + 1, :, :] = R_prev @ R_rel[..., i, :, :]
    return ChainPose(R_W_i, p_W_i)


def imu_orientations(
    q: ArrayLike,
    R_W_0: ArrayLike | None = None,
    imu_s: ArrayLike | None = None,
    R_mount: ArrayLike | None = None,
) -> Array:
    """True orientation of every IMU: ``R_W_imu_i = R_W_{i-1} R(q_i, s_i) R_mount_i``.

    Parameters
    ----------
    q : array_like, shape (..., n, 2)
        rad.
    R_W_0 : array_like, shape (3, 3) or (..., 3, 3), optional
        Base orientation (default identity).
    imu_s : array_like, shape (n,), optional
        IMU arc fractions (default 1).
    R_mount : array_like, shape (n, 3, 3), optional
        Board mountings ``R_Si_imu`` (default identity).

    Returns
    -------
    ndarray, shape (..., n, 3, 3)
        ``R_W_imu_i``.
    """
    q = np.asarray(q, dtype=float)
    n = q.shape[-2]
    s = np.ones(n) if imu_s is None else np.asarray(imu_s, dtype=float)
    pose = forward_kinematics(q, np.ones(n), R_W_0)
    R_imu = pose.R_W_i[..., :-1, :, :] @ segment_rotation(q, s)
    if R_mount is not None:
        R_imu = R_imu @ np.asarray(R_mount, dtype=float)
    return R_imu


def backbone_points(
    q: ArrayLike,
    lengths: ArrayLike,
    R_W_0: ArrayLike | None = None,
    p_W_0: ArrayLike | None = None,
    samples_per_segment: int = 20,
) -> Array:
    """Points along the backbone for plotting.

    Parameters
    ----------
    q : array_like, shape (..., n, 2)
        rad.
    lengths : array_like, shape (n,)
        m.
    R_W_0, p_W_0 : optional
        Base pose (default identity, origin).
    samples_per_segment : int
        Points per segment, including its tip (the base point is added once).

    Returns
    -------
    ndarray, shape (..., n * samples_per_segment + 1, 3)
        Backbone points in W, m, from base to tip.
    """
    q = np.asarray(q, dtype=float)
    n = q.shape[-2]
    pose = forward_kinematics(q, lengths, R_W_0, p_W_0)
    s = np.linspace(0.0, 1.0, samples_per_segment + 1)[1:]  # (S,)
    lengths = np.broadcast_to(np.asarray(lengths, dtype=float), q.shape[:-1])
    # (..., n, S, 3) local points
    local = segment_translation(q[..., :, None, :], lengths[..., :, None], s)
    R_prev = pose.R_W_i[..., :-1, None, :, :]
    pts = pose.p_W_i[..., :-1, None, :] + np.einsum("...ab,...b->...a", R_prev, local)
    pts = pts.reshape(q.shape[:-2] + (n * samples_per_segment, 3))
    return np.concatenate([pose.p_W_i[..., :1, :], pts], axis=-2)


def drift_rotation(theta: ArrayLike) -> Array:
    """Heading drift ``Exp(theta e_z)`` (seed eqs. 3, 5 in world form), shape (..., 3, 3).

    Parameters
    ----------
    theta : array_like, shape (...)
        Drift angle, rad, counter-clockwise seen from above.
    """
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 1] = -s
    R[..., 1, 0] = s
    R[..., 1, 1] = c
    R[..., 2, 2] = 1.0
    return R


# --------------------------------------------------------------------------------------------
# Tendons (conventions.md, "Tendons")
# --------------------------------------------------------------------------------------------
def tendon_matrix(radius: ArrayLike, angles: ArrayLike) -> Array:
    """Linear map ``dl = -r [cos psi_j, sin psi_j] q`` of a segment's tendons.

    Parameters
    ----------
    radius : array_like, shape (m,) or scalar
        Distance of each tendon from the backbone, m.
    angles : array_like, shape (m,)
        Tendon angles ``psi_j`` in the segment base frame's xy-plane, rad.

    Returns
    -------
    ndarray, shape (m, 2)
        ``B`` with ``l = L + B q``, m/rad.
    """
    angles = np.asarray(angles, dtype=float)
    r = np.broadcast_to(np.asarray(radius, dtype=float), angles.shape)
    return -r[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)


def tendon_lengths(q: ArrayLike, length: ArrayLike, radius: ArrayLike, angles: ArrayLike) -> Array:
    """Tendon lengths of one segment, ``l_j = L - r (dx cos psi_j + dy sin psi_j)``.

    Parameters
    ----------
    q : array_like, shape (..., 2)
        rad.
    length : array_like, shape (...) or scalar
        Backbone length L, m.
    radius, angles
        See :func:`tendon_matrix`.

    Returns
    -------
    ndarray, shape (..., m)
        m.
    """
    B = tendon_matrix(radius, angles)
    q = np.asarray(q, dtype=float)
    return np.asarray(length, dtype=float)[..., None] + q @ B.T


def q_from_tendon_lengths(
    lengths: ArrayLike, radius: ArrayLike, angles: ArrayLike, length: ArrayLike | None = None
) -> tuple[Array, Array]:
    """Least-squares inverse of :func:`tendon_lengths` (the map ``q = f(l)`` of seed sec. VII).

    Parameters
    ----------
    lengths : array_like, shape (..., m)
        Measured tendon lengths, m.
    radius, angles
        See :func:`tendon_matrix`.
    length : array_like, optional
        Known backbone length L, m. If omitted, L is estimated with q (needs m >= 3).

    Returns
    -------
    q : ndarray, shape (..., 2)
        rad.
    L : ndarray, shape (...)
        Backbone length used or estimated, m.
    """
    lengths = np.asarray(lengths, dtype=float)
    B = tendon_matrix(radius, angles)
    m = B.shape[0]
    if length is None:
        if m < 3:
            raise ValueError(f"estimating L and q needs at least 3 tendons, got {m}")
        A = np.hstack([np.ones((m, 1)), B])
        sol = lengths @ np.linalg.pinv(A).T
        return sol[..., 1:], sol[..., 0]
    L = np.asarray(length, dtype=float)
    q = (lengths - L[..., None]) @ np.linalg.pinv(B).T
    return q, np.broadcast_to(L, q.shape[:-1]).copy()
