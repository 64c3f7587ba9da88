"""One PCC segment and chains of them (conventions.md, "One PCC segment", "Chain of n segments").

``q = (dx, dy)`` in rad per segment, ``s`` the arc fraction, ``R_a_b`` maps b-coordinates into a.
The batch forms broadcast over leading axes (frames, segments, ...); the single forms
(``_single``) take one segment or one chain in scalar arithmetic for the per-frame hot paths, and
are tested equal to the batch forms. The segment maps are analytic in ``q``: near the straight pose
``D = |q| -> 0`` they use the series of :mod:`.so3`, so values and Jacobians are finite and
continuous at ``q = 0`` exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .so3 import (
    coefficients_single,
    cosc,
    dcosc_over_x,
    dsinc_over_x,
    exp_so3,
    log_so3,
    sinc,
    skew,
)

__all__ = [
    "ChainPose",
    "backbone_points",
    "bending_axis",
    "chain_tip_single",
    "forward_kinematics",
    "imu_orientations",
    "rotation_to_q",
    "rotation_to_q_single",
    "segment_pose_single",
    "segment_rotation",
    "segment_rotation_and_jacobian_single",
    "segment_rotation_jacobian",
    "segment_translation",
    "segment_translation_jacobian",
]

Array = NDArray[np.float64]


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
    c = cosc(x) * s * s
    si = sinc(x) * s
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
    a = sinc(theta)
    b = cosc(theta)
    da = dsinc_over_x(theta)  # da/dtheta / theta
    db = dcosc_over_x(theta)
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
    c = cosc(x)
    dc = dcosc_over_x(x)  # (dc/dx)/x; dx/dq_k = s^2 q_k / x so dc/dq_k = dc * s^2 q_k
    dsn = dsinc_over_x(x)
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


# Single forms for the per-frame hot paths: numpy's per-call overhead dominates 3x3 work, so
# these use scalar maths and build one array each. Tests hold them to the batch forms.
def rotation_to_q_single(N: Array, s: float) -> tuple[float, float]:
    """:func:`rotation_to_q`'s ``q`` for one rotation (3, 3), as two floats, rad."""
    vx = 0.5 * (N[2, 1] - N[1, 2])
    vy = 0.5 * (N[0, 2] - N[2, 0])
    vz = 0.5 * (N[1, 0] - N[0, 1])
    cos_t = 0.5 * (N[0, 0] + N[1, 1] + N[2, 2] - 1.0)
    theta = math.atan2(math.sqrt(vx * vx + vy * vy + vz * vz), cos_t)
    if theta > np.pi - 1e-2:  # the axis is lost in the antisymmetric part near pi
        q, _ = rotation_to_q(N, s)
        return float(q[0]), float(q[1])
    f = 1.0 / coefficients_single(theta * theta)[0]
    return f * vy / s, -f * vx / s


def segment_rotation_and_jacobian_single(
    dx: float, dy: float, s: float
) -> tuple[Array, Array, Array]:
    """``R(s q)`` and ``d R(s q) / d dx``, ``/ d dy`` of one segment (the Gauss-Newton hot loop).

    :func:`segment_rotation` and :func:`segment_rotation_jacobian` written out from the
    conventions.md matrix with ``u = s dx``, ``v = s dy``, so each call builds three arrays and no
    more.

    Returns
    -------
    R, R_dx, R_dy : ndarray, shape (3, 3)
    """
    u, v = s * dx, s * dy
    S, Cc, c, _, dS, dC = coefficients_single(u * u + v * v)
    uv = u * v
    R = np.array(
        [
            [1.0 - u * u * Cc, -uv * Cc, u * S],
            [-uv * Cc, 1.0 - v * v * Cc, v * S],
            [-u * S, -v * S, c],
        ]
    )
    Su, Sv, Cu, Cv = dS * u, dS * v, dC * u, dC * v
    a = s * (-v * Cc - uv * Cu)
    Ru = np.array(
        [
            [s * (-2.0 * u * Cc - u * u * Cu), a, s * (S + u * Su)],
            [a, -s * v * v * Cu, s * v * Su],
            [-s * (S + u * Su), -s * v * Su, -s * S * u],
        ]
    )
    b = s * (-u * Cc - uv * Cv)
    Rv = np.array(
        [
            [-s * u * u * Cv, b, s * u * Sv],
            [b, s * (-2.0 * v * Cc - v * v * Cv), s * (S + v * Sv)],
            [-s * u * Sv, -s * (S + v * Sv), -s * S * v],
        ]
    )
    return R, Ru, Rv


def segment_pose_single(dx: float, dy: float, length: float) -> tuple[Array, Array]:
    """``R(q)`` and ``t(q, L)`` of one segment (seed eqs. 1-2, conventions.md), scalar-lean."""
    S, Cc, c = coefficients_single(dx * dx + dy * dy)[:3]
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
