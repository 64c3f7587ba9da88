"""SO(3): series coefficients, skew, Exp, Log, Jacobians, drift rotation, quaternions, angles.

One copy of the rotation maths of the project (conventions.md, "Frames and rotations"). Each
function comes in two forms side by side, tested equal:

- the batch form (no suffix) broadcasts over leading axes (frames, segments, ...), so a whole
  recording is one call;
- the single form (``_single``) takes one rotation in scalar arithmetic: for 3x3 work numpy's
  per-call overhead dominates, and the live step, the reference's Gauss-Newton loop and the GTSAM
  callbacks run one frame at a time.

The coefficient functions of the angle are analytic at 0: below ``|x| = 1e-2`` they are
evaluated with Taylor series, so values and Jacobians are finite and continuous at the identity
(conventions.md, "One PCC segment").
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "E_Z",
    "SERIES_BELOW",
    "coefficients_single",
    "cosc",
    "dcosc_over_x",
    "dsinc_over_x",
    "exp_so3",
    "exp_so3_single",
    "left_jacobian_inverse_single",
    "log_so3",
    "log_so3_single",
    "matrix_to_quat_wxyz",
    "project_to_so3",
    "quat_wxyz_to_matrix",
    "quat_wxyz_to_matrix_single",
    "right_jacobian_single",
    "rot_z",
    "rot_z_single",
    "sinc",
    "skew",
    "skew_single",
    "wrap_angle",
    "wrap_angle_single",
]

Array = NDArray[np.float64]

#: The z axis, ``e_z``: gravity is ``-e_z`` in W (conventions.md).
E_Z = np.array([0.0, 0.0, 1.0])
_I3 = np.eye(3)

#: Below this ``|x|`` the series are used: truncated after ``x^4``, their error there is below
#: ``x^6 / 5040 ~ 2e-16`` relative. Above it the exact forms lose at most ~1e-11 relative to
#: cancellation (the derivative forms, whose numerators vanish like ``x^3`` and ``x^4``).
SERIES_BELOW = 1e-2
_SERIES_BELOW_SQ = SERIES_BELOW * SERIES_BELOW

# Above this rotation angle (rad) the axis is not taken from the antisymmetric part, which
# vanishes at pi.
_LOG_NEAR_PI = np.pi - 1e-2
_TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------------
# Coefficients of the angle, all even and analytic at 0
# --------------------------------------------------------------------------------------------


def _rotation() -> type:
    """scipy's ``Rotation``, imported where it is used: ``scipy.spatial`` takes ~0.5 s to
    import (``scipy.special``, the distance functions), which every ``pcc`` command paid."""
    from scipy.spatial.transform import Rotation

    return Rotation


def _safe_div(num: Array, den: Array, small: Array) -> Array:
    """``num / den`` where ``small`` is False, else 0 (the caller supplies the series)."""
    out = np.zeros(np.broadcast(num, den).shape)
    np.divide(num, den, out=out, where=~small)
    return out


def _one_minus_cos(x: Array) -> Array:
    """``1 - cos x`` as ``2 sin^2(x/2)``, free of cancellation for small x."""
    return 2.0 * np.sin(0.5 * x) ** 2


def sinc(x: ArrayLike) -> Array:
    """``sin(x) / x``, shape of ``x``."""
    x = np.asarray(x, dtype=float)
    x2 = x * x
    small = np.abs(x) < SERIES_BELOW
    return np.where(small, 1.0 - x2 / 6.0 + x2 * x2 / 120.0, _safe_div(np.sin(x), x, small))


def cosc(x: ArrayLike) -> Array:
    """``(1 - cos x) / x^2``, shape of ``x``."""
    x = np.asarray(x, dtype=float)
    x2 = x * x
    small = np.abs(x) < SERIES_BELOW
    return np.where(
        small, 0.5 - x2 / 24.0 + x2 * x2 / 720.0, _safe_div(_one_minus_cos(x), x2, small)
    )


def dsinc_over_x(x: ArrayLike) -> Array:
    """``(d/dx sinc(x)) / x = (x cos x - sin x) / x^3``, shape of ``x``."""
    x = np.asarray(x, dtype=float)
    x2 = x * x
    small = np.abs(x) < SERIES_BELOW
    exact = _safe_div(x * np.cos(x) - np.sin(x), x2 * x, small)
    return np.where(small, -1.0 / 3.0 + x2 / 30.0 - x2 * x2 / 840.0, exact)


def dcosc_over_x(x: ArrayLike) -> Array:
    """``(d/dx cosc(x)) / x = (x sin x - 2 (1 - cos x)) / x^4``, shape of ``x``."""
    x = np.asarray(x, dtype=float)
    x2 = x * x
    small = np.abs(x) < SERIES_BELOW
    exact = _safe_div(x * np.sin(x) - 2.0 * _one_minus_cos(x), x2 * x2, small)
    return np.where(small, -1.0 / 12.0 + x2 / 180.0 - x2 * x2 / 6720.0, exact)


def coefficients_single(
    x2: float,
) -> tuple[float, float, float, float, float, float]:
    """Every coefficient of the angle the single forms need, from ``x^2`` (one angle).

    Returns
    -------
    tuple of float
        ``sinc(x)``, ``cosc(x)``, ``cos x``, ``(x - sin x) / x^3`` (the SO(3) Jacobians'),
        ``dsinc_over_x(x)`` and ``dcosc_over_x(x)``; series below ``|x| = 1e-2``.
    """
    if x2 < _SERIES_BELOW_SQ:
        S = 1.0 - x2 / 6.0 + x2 * x2 / 120.0
        Cc = 0.5 - x2 / 24.0 + x2 * x2 / 720.0
        return (
            S,
            Cc,
            1.0 - x2 * Cc,
            1.0 / 6.0 - x2 / 120.0 + x2 * x2 / 5040.0,
            -1.0 / 3.0 + x2 / 30.0 - x2 * x2 / 840.0,
            -1.0 / 12.0 + x2 / 180.0 - x2 * x2 / 6720.0,
        )
    x = math.sqrt(x2)
    sn, c = math.sin(x), math.cos(x)
    omc = 2.0 * math.sin(0.5 * x) ** 2  # 1 - cos x without cancellation
    return (
        sn / x,
        omc / x2,
        c,
        (x - sn) / (x2 * x),
        (x * c - sn) / (x2 * x),
        (x * sn - 2.0 * omc) / (x2 * x2),
    )


# --------------------------------------------------------------------------------------------
# Skew, Exp, Log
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


def skew_single(w0: float, w1: float, w2: float) -> Array:
    """:func:`skew` of one vector given by its components, (3, 3)."""
    return np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])


def exp_so3(w: ArrayLike) -> Array:
    """SO(3) exponential (Rodrigues).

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
    a = sinc(theta)[..., None, None]
    b = cosc(theta)[..., None, None]
    return np.eye(3) + a * K + b * (K @ K)


def exp_so3_single(w: Array) -> Array:
    """:func:`exp_so3` of one rotation vector (3,), rad -> (3, 3)."""
    w0, w1, w2 = float(w[0]), float(w[1]), float(w[2])
    a, b = coefficients_single(w0 * w0 + w1 * w1 + w2 * w2)[:2]
    K = skew_single(w0, w1, w2)
    return _I3 + a * K + b * (K @ K)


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
    w = v / sinc(theta)[..., None]
    near_pi = theta > _LOG_NEAR_PI
    if np.any(near_pi):
        w[near_pi] = _rotation().from_matrix(R[near_pi]).as_rotvec()
    return w


def log_so3_single(R: Array) -> Array:
    """:func:`log_so3` of one rotation (3, 3) -> (3,), rad (near pi the axis from the
    symmetric part instead of scipy)."""
    v0 = 0.5 * (R[2, 1] - R[1, 2])
    v1 = 0.5 * (R[0, 2] - R[2, 0])
    v2 = 0.5 * (R[1, 0] - R[0, 1])
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    t = math.atan2(s, c)
    if t <= _LOG_NEAR_PI:
        f = 1.0 / coefficients_single(t * t)[0]
        return np.array([f * v0, f * v1, f * v2])
    # Near pi: R + R^T = 2 cos t I + 2 (1 - cos t) u u^T gives the axis; the antisymmetric part
    # only its sign.
    B = 0.5 * (R + R.T) - c * _I3
    j = int(np.argmax(np.diag(B)))
    u = B[:, j] / math.sqrt(max(B[j, j], 1e-300))
    if u @ np.array([v0, v1, v2]) < 0:
        u = -u
    return t * u / np.linalg.norm(u)


def right_jacobian_single(w: Array) -> Array:
    """Right Jacobian of SO(3): ``Exp(w + d) ~ Exp(w) Exp(J_r(w) d)``, (3,) -> (3, 3)."""
    w0, w1, w2 = float(w[0]), float(w[1]), float(w[2])
    _, b, _, c, _, _ = coefficients_single(w0 * w0 + w1 * w1 + w2 * w2)
    K = skew_single(w0, w1, w2)
    return _I3 - b * K + c * (K @ K)


def left_jacobian_inverse_single(e: Array) -> Array:
    """``J_l^{-1}(e)``: ``Log(Exp(a) Exp(e)) ~ e + J_l^{-1}(e) a``, (3,) -> (3, 3)."""
    e0, e1, e2 = float(e[0]), float(e[1]), float(e[2])
    t2 = e0 * e0 + e1 * e1 + e2 * e2
    if t2 < _SERIES_BELOW_SQ:
        c = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    else:
        t = math.sqrt(t2)
        c = 1.0 / t2 - (1.0 + math.cos(t)) / (2.0 * t * math.sin(t))
    K = skew_single(e0, e1, e2)
    return _I3 - 0.5 * K + c * (K @ K)


def project_to_so3(M: ArrayLike) -> Array:
    """Nearest rotation matrix (Frobenius norm) to ``M`` via SVD, shape (..., 3, 3)."""
    M = np.asarray(M, dtype=float)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


# --------------------------------------------------------------------------------------------
# Rotations about e_z: the drift (seed eqs. 3, 5 in world form) and the twist about a backbone
# --------------------------------------------------------------------------------------------
def rot_z(angle: ArrayLike) -> Array:
    """``Exp(angle e_z)``, shape (..., 3, 3): a heading drift (counter-clockwise seen from
    above) or a twist about the backbone.

    Parameters
    ----------
    angle : array_like, shape (...)
        rad.
    """
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 1] = -s
    R[..., 1, 0] = s
    R[..., 1, 1] = c
    R[..., 2, 2] = 1.0
    return R


def rot_z_single(angle: float) -> Array:
    """:func:`rot_z` of one angle, rad -> (3, 3)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_angle(x: ArrayLike) -> Array:
    """Angles wrapped to ``(-pi, pi]``, rad (same shape as ``x``)."""
    return np.pi - np.mod(np.pi - np.asarray(x, dtype=float), 2.0 * np.pi)


def wrap_angle_single(x: float) -> float:
    """:func:`wrap_angle` of one angle, rad -> float in ``(-pi, pi]``."""
    return math.pi - (math.pi - x) % _TWO_PI


# --------------------------------------------------------------------------------------------
# Quaternions (w, x, y, z), scalar first (conventions.md)
# --------------------------------------------------------------------------------------------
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


def quat_wxyz_to_matrix_single(quat_wxyz: Array) -> Array:
    """:func:`quat_wxyz_to_matrix` of one frame's few quaternions (n, 4) -> (n, 3, 3), in
    scalar arithmetic (the live path: a third of the batch form's time for n = 2)."""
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


def matrix_to_quat_wxyz(R: ArrayLike) -> Array:
    """Unit quaternions ``(w, x, y, z)`` with ``w >= 0`` from rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    flat = np.array(R.reshape(-1, 3, 3))  # a writable copy: scipy < 1.15 rejects read-only
    quat = _rotation().from_matrix(flat).as_quat(canonical=True, scalar_first=True)
    return quat.reshape(R.shape[:-2] + (4,))
