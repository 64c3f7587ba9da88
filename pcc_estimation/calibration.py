"""Straight-window calibration (seed section V-B, conventions.md "Calibration").

In the window ``t <= straight_until`` the robot is straight and drift-free, so IMU i truly has
orientation ``R_W_0 R_mount_i``. Its reports ``R~_i`` are in its own heading reference (magnetic
north as that sensor sees it); the left alignment

    A_i = R_W_0 R_mount_i mean(R~_i)^T

maps every later report into W: ``R~_W_imu_i(t) = A_i R~_i(t)``.

The straight window cannot see a board twisted about the backbone (conventions.md, "Board
twist"): there a twist equals a heading offset, which ``A_i`` absorbs. Two more kinds of window
make the mounting observable, and :func:`calibrate` uses whichever the meta declares:

``calibration.bends`` (:func:`estimate_twist_from_bends`)
    Every segment bends only in a known plane of its own base frame. A board twisted by
    ``psi_i`` sees the bend rotated by ``-psi_i``; base to tip, the twist that puts every bend
    frame back into its plane is the estimate (mod 180 deg: a bend of either sign fits the plane,
    so the twist nearest the declared mounting is taken, i.e. ``|psi_i| < 90 deg``).
``calibration.mocap_until`` (:func:`estimate_mounting_from_mocap`)
    The ``mc_seg{i}`` tip bodies give the true segment frames; each IMU's full mounting
    ``R_mount_i`` and its alignment ``A_i`` solve ``R~_i = A_i^T R_W_Si R_mount_i`` in least
    squares (alternating chordal means).

Either way the mounting is replaced by the estimate and ``A_i`` recomputed with it, and every
estimate carries a standard deviation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares, minimize_scalar
from scipy.spatial.transform import Rotation

from .errors import PccError
from .kinematics import (
    drift_rotation,
    exp_so3,
    log_so3,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    rotation_to_q,
    segment_rotation,
)
from .model.tendons import tendon_matrix_of
from .recording import QUAT_FAULTS, Recording, RecordingError, RobotSpec, quaternion_faults

__all__ = [
    "CalibrationError",
    "Calibration",
    "MountingEstimate",
    "TendonCalibration",
    "calibrate",
    "calibrate_tendons",
    "calibrate_window",
    "estimate_mounting_from_mocap",
    "estimate_twist_from_bends",
    "mean_rotation",
    "orientation_sigma",
    "with_mountings",
]


class CalibrationError(PccError, ValueError):
    """A calibration that cannot be made from what was recorded (one line saying why)."""


CALIBRATION_METHODS = ("auto", "straight", "bends", "mocap")
#: The straight window must keep at least this many frames with a good report from every IMU
#: once bad reports are left out, or half of its frames if that is fewer: otherwise the
#: alignment would rest on a few samples of noise (or on none).
MIN_WINDOW_FRAMES = 10


@dataclass(frozen=True, eq=False)
class MountingEstimate:
    """Board mountings estimated beyond the straight window, with uncertainties.

    Attributes
    ----------
    method : {"bends", "mocap"}
        Which windows they come from.
    R_mount : ndarray, shape (n, 3, 3)
        Estimated mountings ``R_Si_imu``.
    twist : ndarray, shape (n,)
        Twist about the backbone relative to the declared mounting, rad:
        ``R_mount_i = Exp(twist_i e_z) R_mount_declared_i`` for ``"bends"``; for ``"mocap"``
        the z component of ``Log(R_mount_i R_mount_declared_i^T)``.
    twist_std : ndarray, shape (n,)
        Standard deviation of ``twist``, rad: ``"bends"``, the larger of the formal one (the
        residual scatter, with the effective number of independent frames from its lag-1
        autocorrelation) and a delete-one-block jackknife over time; ``"mocap"``, the
        Gauss-Newton one.
    rotation_std : ndarray, shape (n, 3)
        ``"mocap"``: per-axis std of the full mounting, rad (``"bends"``: NaN but the z axis).
    frames : ndarray of int, shape (n,)
        Frames used per IMU.
    residual_deg : ndarray, shape (n,)
        RMS residual at the solution, deg (out-of-plane bend for ``"bends"``, orientation for
        ``"mocap"``): a quality figure.
    """

    method: str
    R_mount: NDArray[np.float64]
    twist: NDArray[np.float64]
    twist_std: NDArray[np.float64]
    rotation_std: NDArray[np.float64]
    frames: NDArray[np.int_]
    residual_deg: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class TendonCalibration:
    """The tendons of the instrumented segments, zeroed on the straight window.

    Under PCC ``l_j = L + B_j q`` with ``B_j = -r_j [cos psi_j, sin psi_j]`` (conventions.md,
    "Tendons"). In the straight window ``l_j`` should be the declared length; what it reads
    instead (an encoder zero, pretension stretch) is its ``offset``, subtracted from then on.

    Attributes
    ----------
    segments : tuple of int
        0-based segments with at least one tendon.
    index : tuple of ndarray of int
        Per such segment, the positions of its tendons in ``Frame.tendon_lengths``.
    B : tuple of ndarray, shape (m_i, 2)
        Per such segment, ``dl/dq``, m/rad.
    offset : ndarray, shape (m,)
        Straight-window mean minus the declared segment length, per tendon, m.
    spread : ndarray, shape (m,)
        Std of each tendon over the window, m (a quality figure).
    solve : tuple of ndarray
        Per such segment, the least-squares inverse: ``[L, dx, dy] = solve @ l`` with three or
        more tendons, ``[dx, dy] = solve @ (l - L_declared)`` with fewer (fixed: precomputed).
    q_gain : ndarray, shape (k,)
        Per such segment, the largest diagonal entry of the ``q`` block of ``(A^T A)^-1``:
        the tendon-derived q's variance per unit tendon variance, rad^2/m^2.
    """

    segments: tuple[int, ...]
    index: tuple[NDArray[np.intp], ...]
    B: tuple[NDArray[np.float64], ...]
    offset: NDArray[np.float64]
    spread: NDArray[np.float64]
    solve: tuple[NDArray[np.float64], ...] = ()
    q_gain: NDArray[np.float64] | None = None
    B_mean: tuple[tuple[float, float], ...] = ()  # per such segment, the mean row of B, m/rad


def calibrate_tendons(robot: RobotSpec, window: ArrayLike) -> TendonCalibration | None:
    """Tendon zeros from the straight window (``q = 0``: every tendon at its segment's length).

    Parameters
    ----------
    robot : RobotSpec
    window : array_like, shape (k, m)
        Tendon lengths of the window's frames in the meta's order, m (NaN rows are skipped).

    Returns
    -------
    TendonCalibration or None
        None if no segment declares tendons or the window holds no complete row.
    """
    window = np.asarray(window, dtype=float)
    segs, index, Bs, nominal = [], [], [], []
    j = 0
    for i, seg in enumerate(robot.segments):
        m = len(seg.tendons)
        if m:
            segs.append(i)
            index.append(np.arange(j, j + m))
            Bs.append(tendon_matrix_of(seg.tendons))
            nominal += [seg.length] * m
            j += m
    if not segs or window.ndim != 2 or window.shape[1] != j:
        return None
    rows = window[np.isfinite(window).all(axis=1)]
    if len(rows) == 0:
        return None
    solve, gain = [], []
    for B in Bs:
        A = np.hstack([np.ones((len(B), 1)), B]) if len(B) >= 3 else B
        solve.append(np.linalg.pinv(A))
        cov = np.linalg.pinv(A.T @ A)
        gain.append(float(np.max(np.diag(cov)[-2:])))
    return TendonCalibration(
        segments=tuple(segs),
        index=tuple(index),
        B=tuple(Bs),
        offset=rows.mean(axis=0) - np.array(nominal),
        spread=rows.std(axis=0),
        solve=tuple(solve),
        q_gain=np.array(gain),
        B_mean=tuple((float(B[:, 0].mean()), float(B[:, 1].mean())) for B in Bs),
    )


@dataclass(frozen=True, eq=False)
class Calibration:
    """Everything an estimator needs to turn raw reports into world-frame IMU orientations.

    Attributes
    ----------
    R_W_0 : ndarray, shape (3, 3)
        Base orientation.
    R_mount : ndarray, shape (n, 3, 3)
        Board mountings ``R_Si_imu`` (``Si`` the frame at the IMU's arc fraction).
    imu_s : ndarray, shape (n,)
        IMU arc fractions.
    lengths : ndarray, shape (n,)
        Segment lengths, m.
    A : ndarray, shape (n, 3, 3)
        Left alignments ``A_i`` (IMU i's own reference into W).
    spread_deg : ndarray, shape (n,)
        RMS angle of the window's reports about their mean, deg: a quality figure (a robot that
        moved during the "straight" window shows up here).
    frames : int
        Number of frames the window held.
    """

    R_W_0: NDArray[np.float64]
    R_mount: NDArray[np.float64]
    imu_s: NDArray[np.float64]
    lengths: NDArray[np.float64]
    A: NDArray[np.float64]
    spread_deg: NDArray[np.float64]
    frames: int
    mounting: MountingEstimate | None = None  # set when the mounting was estimated, not declared
    tendons: TendonCalibration | None = None  # the tendons' zeros, where the robot has tendons

    @property
    def n(self) -> int:
        """Number of segments."""
        return len(self.lengths)

    def world_orientations(self, R_report: ArrayLike) -> NDArray[np.float64]:
        """Apply the alignment: ``A_i R~_i``.

        Parameters
        ----------
        R_report : array_like, shape (..., n, 3, 3)
            Raw reported orientations.

        Returns
        -------
        ndarray, shape (..., n, 3, 3)
            Drifting orientations in W, ``R~_W_imu_i``.
        """
        return self.A @ np.asarray(R_report, dtype=float)


def orientation_sigma(
    calibration: Calibration, sigma_deg: float | None = None, min_deg: float = 0.1
) -> NDArray[np.float64]:
    """Per-IMU orientation noise per axis, rad, shape (n,).

    ``sigma_deg`` if given; otherwise measured from the calibration window's scatter: its RMS
    angle over sqrt(3) (three independent axes), at least ``min_deg``.
    """
    if sigma_deg is not None:
        return np.full(calibration.n, np.radians(sigma_deg))
    per_axis = calibration.spread_deg / np.sqrt(3.0)
    return np.radians(np.maximum(per_axis, min_deg))


def mean_rotation(R: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Chordal L2 mean of rotations (scipy's ``Rotation.mean``) and the RMS spread about it.

    Parameters
    ----------
    R : array_like, shape (k, 3, 3)

    Returns
    -------
    mean : ndarray, shape (3, 3)
    spread_deg : float
        RMS geodesic angle of the samples from the mean, deg.
    """
    rot = Rotation.from_matrix(np.array(R, dtype=float))  # a copy: scipy < 1.15 needs writable
    mean = rot.mean()
    spread = np.sqrt(np.mean((mean.inv() * rot).magnitude() ** 2))
    return mean.as_matrix(), float(np.degrees(spread))


def calibrate_window(
    quat_wxyz: ArrayLike, robot: RobotSpec, R_W_0: ArrayLike | None = None
) -> Calibration:
    """Calibrate from reports taken while the robot is straight and drift-free.

    Parameters
    ----------
    quat_wxyz : array_like, shape (k, n, 4)
        Raw reports of the window (any norm and hemisphere). Frames with a bad report (zero,
        non-finite or absurd, :func:`~pcc_estimation.recording.quaternion_faults`) are left
        out; ``ValueError`` naming the IMUs if fewer than :data:`MIN_WINDOW_FRAMES` (or half the
        window) remain.
    robot : RobotSpec
        Geometry (lengths, IMU placement and mounting, base orientation).
    R_W_0 : array_like, shape (3, 3), optional
        Base orientation to use instead of the declared one (e.g. from motion capture).

    Returns
    -------
    Calibration
    """
    quat_wxyz = np.asarray(quat_wxyz, dtype=float)
    if quat_wxyz.ndim != 3 or quat_wxyz.shape[1:] != (robot.n, 4):
        raise ValueError(f"expected (frames, {robot.n}, 4) quaternions, got {quat_wxyz.shape}")
    if len(quat_wxyz) == 0:
        raise CalibrationError("empty calibration window")
    # Leave out whole frames with a bad report, as the recording reader does (skip_bad), so a
    # live calibration equals the one reprocessing computes from the recording.
    faults = quaternion_faults(quat_wxyz)
    good = ~faults.any(axis=1)
    need = min(MIN_WINDOW_FRAMES, (len(quat_wxyz) + 1) // 2)
    if good.sum() < need:
        bad = []
        for i in np.flatnonzero(faults.any(axis=0)):
            kinds = np.bincount(faults[:, i], minlength=len(QUAT_FAULTS))
            bad.append(
                f"imu{i + 1} {int(kinds[1:].sum())} ({QUAT_FAULTS[int(kinds[1:].argmax()) + 1]})"
            )
        raise CalibrationError(
            f"calibration window: {int(good.sum())} of {len(quat_wxyz)} frames have a good report "
            f"from every IMU, {need} needed; bad reports: {', '.join(bad)}"
        )
    quat_wxyz = quat_wxyz[good]
    R0 = robot.R_W_0 if R_W_0 is None else np.asarray(R_W_0, dtype=float)
    R_mount = robot.R_mount
    A = np.empty((robot.n, 3, 3))
    spread = np.empty(robot.n)
    for i in range(robot.n):
        mean, spread[i] = mean_rotation(quat_wxyz_to_matrix(quat_wxyz[:, i]))
        A[i] = R0 @ R_mount[i] @ mean.T
    return Calibration(
        R_W_0=R0,
        R_mount=R_mount,
        imu_s=robot.imu_s,
        lengths=robot.lengths,
        A=A,
        spread_deg=spread,
        frames=len(quat_wxyz),
    )


def _mocap_base(recording: Recording, mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Mean ``mc_base`` orientation over ``mask``, (3, 3); a one-line error if there is none."""
    pose = recording.mc_pose("base")
    if pose is None:
        raise RecordingError(
            f"{recording.source}: --mocap-base needs mc_base_qw..qz columns, none found"
        )
    q = pose[1][mask]
    q = q[np.isfinite(q).all(axis=1)]
    if len(q) == 0:
        raise RecordingError(
            f"{recording.source}: column mc_base_qw: no valid motion-capture base pose "
            "in the calibration window"
        )
    return mean_rotation(quat_wxyz_to_matrix(q))[0]


def with_mountings(robot: RobotSpec, R_mount: ArrayLike) -> RobotSpec:
    """A copy of ``robot`` with the board mountings replaced, shape (n, 3, 3) in."""
    quats = matrix_to_quat_wxyz(np.asarray(R_mount, dtype=float))
    quats = quats * np.where(quats[:, :1] < 0, -1.0, 1.0)  # canonical, w >= 0, for the meta
    segments = tuple(
        replace(seg, imu_mount_wxyz=tuple(float(v) for v in quats[i]))
        for i, seg in enumerate(robot.segments)
    )
    return replace(robot, segments=segments)


def _effective_count(r: NDArray[np.float64]) -> float:
    """Independent samples in a residual series: ``K (1 - rho) / (1 + rho)``, rho its lag-1
    autocorrelation (clipped to [0, 0.99]): slowly varying errors (torsion) count once."""
    k = len(r)
    if k < 3:
        return float(k)
    r = r - r.mean()
    den = float(r @ r)
    rho = float(r[:-1] @ r[1:]) / den if den > 0 else 0.0
    rho = min(max(rho, 0.0), 0.99)
    return max(1.0, k * (1.0 - rho) / (1.0 + rho))


def _block_jackknife_std(J: NDArray[np.float64], r: NDArray[np.float64], blocks: int = 10) -> float:
    """Std of a 1-D least-squares estimate by a delete-one-block jackknife, linearised.

    Leaving out contiguous block b moves the estimate by ``-(J_b' r_b') / (J_b' J_b')`` (the
    Gauss-Newton step on the rest); the spread of those moves captures errors that are
    correlated in time or change over the window (a slow drift during the bends), which the
    formal std of white residuals does not.
    """
    k = len(r)
    if k < 2 * blocks:
        return 0.0
    edges = np.linspace(0, k, blocks + 1).astype(int)
    Jr_all, JJ_all = float(J @ r), float(J @ J)
    moves = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        JJ = JJ_all - float(J[a:b] @ J[a:b])
        if JJ <= 0:
            return math.inf
        moves.append(-(Jr_all - float(J[a:b] @ r[a:b])) / JJ)
    moves = np.array(moves)
    return float(math.sqrt((blocks - 1) / blocks * np.sum((moves - moves.mean()) ** 2)))


def _bend_residuals(
    psi: float,
    R_rep: NDArray[np.float64],
    mean_rep: NDArray[np.float64],
    R_W_0: NDArray[np.float64],
    R_decl: NDArray[np.float64],
    R_prev: NDArray[np.float64],
    normal: NDArray[np.float64],
    s: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Out-of-plane bend (rad) of every frame for a trial twist ``psi``, and the frames' ``M``.

    With the mounting ``Exp(psi e_z) R_decl`` the straight window gives
    ``A = R_W_0 Exp(psi e_z) R_decl mean^T``; the relative reading
    ``M = R_prev^T A R~ R_mount^T`` should be ``R(s q)`` with ``q`` in the declared plane
    (drift negligible in bend windows, recording-format.md), so ``q . n_plane = 0``.
    """
    R_m = drift_rotation(psi) @ R_decl
    A = R_W_0 @ R_m @ mean_rep.T
    M = np.swapaxes(R_prev, -1, -2) @ (A @ R_rep) @ R_m.T
    q, _ = rotation_to_q(M, s)
    return np.einsum("ka,ka->k", q, normal), M


def estimate_twist_from_bends(
    recording: Recording, base: Calibration | None = None
) -> MountingEstimate:
    """Board twists from the bend windows (``calibration.bends``), base to tip.

    Segment i's twist ``psi_i`` is the one that makes every bend frame's ``q_i`` (recovered with
    the trial mounting ``Exp(psi_i e_z) R_mount_i`` and the chain of the segments below it)
    parallel to its window's plane: a bounded 1-D least-squares fit, first on a 1 deg grid over
    (-90, 90] deg, then refined. Frames near straight carry no information and weigh nothing
    (their residual does not depend on ``psi``).

    Parameters
    ----------
    recording : Recording
        With ``calibration.bends`` windows; drift is assumed negligible in them.
    base : Calibration, optional
        The straight-window calibration (``R_W_0``, declared mountings); computed if omitted.

    Returns
    -------
    MountingEstimate
        ``method="bends"``; ``twist_std`` from the in-plane fit's residual scatter.

    Raises
    ------
    RecordingError
        No bend windows, or too few valid bent frames in them.
    """
    spec = recording.meta.calibration
    if not spec.bends:
        raise RecordingError(f"{recording.meta_source}: declares no calibration.bends")
    base = calibrate(recording, method="straight") if base is None else base
    n = base.n
    t = recording.t
    inside = np.zeros(len(t), dtype=bool)
    plane = np.zeros(len(t))
    for w in spec.bends:
        m = (t > w.start) & (t <= w.end)
        inside |= m
        plane[m] = math.radians(w.plane_deg)
    use = inside & recording.valid
    if use.sum() < 10:
        raise RecordingError(
            f"{recording.source}: calibration.bends: {int(use.sum())} valid frames in the bend "
            "windows, need at least 10"
        )
    # q must be parallel to (cos, sin) of the plane: its component along the normal is the residual.
    normal = np.stack([-np.sin(plane[use]), np.cos(plane[use])], axis=-1)
    R_all = recording.R_imu()
    R_rep = R_all[use]  # (K, n, 3, 3)
    R_straight = R_all[recording.calibration_mask]
    R_prev = np.broadcast_to(base.R_W_0, (len(R_rep), 3, 3))
    psi = np.zeros(n)
    std = np.zeros(n)
    resid = np.zeros(n)
    R_mount = base.R_mount.copy()
    grid = np.radians(np.arange(-89.0, 91.0, 1.0))
    for i in range(n):
        mean_rep, _ = mean_rotation(R_straight[:, i])
        args = (R_rep[:, i], mean_rep, base.R_W_0, base.R_mount[i], R_prev, normal, base.imu_s[i])

        def cost(x: float, args=args) -> float:
            r, _ = _bend_residuals(x, *args)
            return float(r @ r)

        costs = np.array([cost(x) for x in grid])
        k = int(np.argmin(costs))
        step = grid[1] - grid[0]
        best = minimize_scalar(
            cost,
            bounds=(grid[k] - step, grid[k] + step),
            method="bounded",
            options={"xatol": 1e-9},
        )
        psi[i] = float(best.x)
        r, M = _bend_residuals(psi[i], *args)
        h = 1e-6
        J = (_bend_residuals(psi[i] + h, *args)[0] - _bend_residuals(psi[i] - h, *args)[0]) / (
            2 * h
        )
        info = float(J @ J)
        dof = max(len(r) - 1, 1)
        sigma2 = float(r @ r) / dof
        formal = math.sqrt(sigma2 / info * len(r) / _effective_count(r)) if info > 0 else math.inf
        std[i] = max(formal, _block_jackknife_std(J, r))
        resid[i] = math.degrees(math.sqrt(float(r @ r) / len(r)))
        R_mount[i] = drift_rotation(psi[i]) @ base.R_mount[i]
        q, _ = rotation_to_q(M, base.imu_s[i])
        R_prev = R_prev @ segment_rotation(q)
    rot_std = np.full((n, 3), np.nan)
    rot_std[:, 2] = std
    return MountingEstimate(
        method="bends",
        R_mount=R_mount,
        twist=psi,
        twist_std=std,
        rotation_std=rot_std,
        frames=np.full(n, int(use.sum())),
        residual_deg=resid,
    )


def _mocap_residuals(
    p: NDArray[np.float64],
    B0: NDArray[np.float64],
    X0: NDArray[np.float64],
    R_S: NDArray[np.float64],
    Y: NDArray[np.float64],
    basis: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``Log((B Exp(theta e_z) R_S X)^T R~)`` per frame, IMU frame, flattened (3 K,), rad.

    ``p = [b, x, c]``: ``B = B0 Exp(b)``, ``X = X0 Exp(x)``, drift ``theta = basis @ c``.
    """
    theta = basis @ p[6:]
    pred = (B0 @ exp_so3(p[:3])) @ drift_rotation(theta) @ R_S @ (X0 @ exp_so3(p[3:6]))
    return log_so3(np.swapaxes(pred, -1, -2) @ Y).ravel()


def estimate_mounting_from_mocap(
    recording: Recording,
    base: Calibration | None = None,
    drift_order: int = 2,
    iterations: int = 200,
) -> MountingEstimate:
    """Full mountings and alignments from motion capture (``calibration.mocap_until``).

    Up to ``mocap_until`` the ``mc_seg{i}`` bodies are the true tip frames ``R_W_i`` (and
    ``mc_base`` the base, if present). For an IMU at arc fraction ``s_i`` the frame it sits on is
    ``R_W_{i-1} R(s_i q_i)`` with ``q_i`` the projection of ``R_W_{i-1}^T R_W_i``. The report is
    ``R~_i(t) = B_i Exp(theta_i(t) e_z) R_W_Si(t) R_mount_i`` with ``B_i = A_i^T`` and the drift
    ``theta_i`` zero in the straight window and a polynomial in time after it (a drift that
    is ignored, even a tenth of a degree, tilts a mounting fitted from modest bends by several
    tenths; one free drift per frame instead would leave too little to fit the tilt). ``B_i``,
    the drift coefficients and ``R_mount_i`` are one nonlinear least-squares problem (scipy's
    ``least_squares``) started from the declared mounting; the mounting's covariance is the
    Gauss-Newton one, scaled by the residual variance. The motion must turn every segment
    about at least two axes, and the window should hold no magnetometer-loss jump (the
    residual shows one).

    Parameters
    ----------
    recording : Recording
    base : Calibration, optional
        The straight-window calibration (declared mountings as the start); computed if omitted.
    drift_order : int
        Degree of the drift polynomial over the window (1: a ramp).
    iterations : int
        Most residual evaluations of the least-squares solver.

    Returns
    -------
    MountingEstimate
        ``method="mocap"``; ``rotation_std`` per axis of the mounting from the residual scatter.
    """
    until = recording.meta.calibration.mocap_until
    if until is None:
        raise RecordingError(f"{recording.meta_source}: declares no calibration.mocap_until")
    base = calibrate(recording, method="straight") if base is None else base
    n = base.n
    use = recording.valid & (recording.t <= until)
    bodies = []
    for i in range(n + 1):
        name = "base" if i == 0 else f"seg{i}"
        pose = recording.mc_pose(name)
        if pose is None:
            if i == 0:
                bodies.append(np.broadcast_to(base.R_W_0, (len(recording), 3, 3)))
                continue
            raise RecordingError(
                f"{recording.source}: calibration.mocap_until needs columns mc_{name}_qw..qz"
            )
        R = np.full((len(recording), 3, 3), np.nan)
        ok = np.isfinite(pose[1]).all(axis=1)
        R[ok] = quat_wxyz_to_matrix(pose[1][ok])
        bodies.append(R)
    R_rep_all = recording.R_imu()
    R_mount = base.R_mount.copy()
    twist = np.zeros(n)
    rot_std = np.zeros((n, 3))
    frames = np.zeros(n, dtype=int)
    resid = np.zeros(n)
    for i in range(n):
        R_a, R_b = bodies[i], bodies[i + 1]
        ok = use & np.isfinite(R_a).all(axis=(1, 2)) & np.isfinite(R_b).all(axis=(1, 2))
        if ok.sum() < 10:
            raise RecordingError(
                f"{recording.source}: calibration.mocap_until: {int(ok.sum())} frames with "
                f"mc_seg{i + 1} (and the body below) visible, need at least 10"
            )
        q, _ = rotation_to_q(np.swapaxes(R_a[ok], -1, -2) @ R_b[ok])
        R_S = R_a[ok] @ segment_rotation(q, base.imu_s[i])  # frame at the IMU, (K, 3, 3)
        Y = R_rep_all[ok, i]
        # Drift since the straight window, as a polynomial in time (no constant: zero there).
        tau = np.maximum(recording.t[ok] - recording.meta.calibration.straight_until, 0.0)
        basis = np.stack([tau**k for k in range(1, drift_order + 1)], axis=-1)  # (K, order)
        X0 = base.R_mount[i]
        B0, _ = mean_rotation(Y @ X0.T @ np.swapaxes(R_S, -1, -2))
        residuals = partial(_mocap_residuals, B0=B0, X0=X0, R_S=R_S, Y=Y, basis=basis)
        sol = least_squares(
            residuals,
            np.zeros(6 + drift_order),
            method="lm",
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=iterations,
        )
        X = X0 @ exp_so3(sol.x[3:6])
        r = sol.fun.reshape(-1, 3)
        J = sol.jac
        s2 = float(sol.fun @ sol.fun) / max(len(sol.fun) - len(sol.x), 1)
        cov = np.linalg.pinv(J.T @ J)[3:6, 3:6] * s2  # Gauss-Newton covariance of x
        # Correlated residuals (slow errors) carry fewer independent frames than K.
        inflate = [len(r) / _effective_count(r[:, a]) for a in range(3)]
        rot_std[i] = np.sqrt(np.diag(cov) * inflate)
        frames[i] = int(ok.sum())
        resid[i] = math.degrees(math.sqrt(float(np.mean(np.sum(r * r, axis=1)))))
        R_mount[i] = X
        twist[i] = float(log_so3(X @ base.R_mount[i].T)[2])
    return MountingEstimate(
        method="mocap",
        R_mount=R_mount,
        twist=twist,
        twist_std=rot_std[:, 2].copy(),
        rotation_std=rot_std,
        frames=frames,
        residual_deg=resid,
    )


def calibrate(
    recording: Recording, *, use_mocap_base: bool = False, method: str = "auto"
) -> Calibration:
    """Calibrate a recording as its ``meta.json`` declares.

    The straight window (``calibration.straight_until``) always gives the alignments. With
    ``method="auto"`` (the default, what ``pcc reprocess`` does) the board mountings are then
    estimated from ``calibration.mocap_until`` if declared, else from ``calibration.bends`` if
    declared, and the alignments recomputed with them; otherwise the declared mountings stand.

    Parameters
    ----------
    recording : Recording
    use_mocap_base : bool
        Take ``R_W_0`` from the mean ``mc_base`` orientation over the straight window instead of
        ``meta.json``'s ``base_orientation_wxyz``.
    method : {"auto", "straight", "bends", "mocap"}
        ``"straight"``: declared mountings only; ``"bends"``/``"mocap"``: that estimate (an
        error if the meta does not declare its windows).

    Returns
    -------
    Calibration
        ``mounting`` holds the estimate (None for the declared mountings).
    """
    if method not in CALIBRATION_METHODS:
        raise CalibrationError(
            f"calibration method must be one of {CALIBRATION_METHODS}, got {method!r}"
        )
    mask = recording.calibration_mask
    R_W_0 = _mocap_base(recording, mask) if use_mocap_base else None
    base = calibrate_window(recording.quat_wxyz[mask], recording.robot, R_W_0)
    spec = recording.meta.calibration
    tendons = recording.tendon_lengths()
    tcal = None if tendons is None else calibrate_tendons(recording.robot, tendons[mask])
    if method == "auto":
        method = "mocap" if spec.mocap_until is not None else "bends" if spec.bends else "straight"
    if method == "straight":
        return replace(base, tendons=tcal)
    if method == "mocap":
        est = estimate_mounting_from_mocap(recording, base)
    else:
        est = estimate_twist_from_bends(recording, base)
    robot = with_mountings(recording.robot, est.R_mount)
    cal = calibrate_window(recording.quat_wxyz[mask], robot, base.R_W_0)
    return replace(cal, mounting=est, tendons=tcal)
