"""Board mountings beyond the straight window.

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
from functools import partial

import numpy as np
from numpy.typing import NDArray

from ..model.pcc import rotation_to_q, segment_rotation
from ..model.so3 import exp_so3, log_so3, quat_wxyz_to_matrix
from ..model.so3 import rot_z as drift_rotation
from ..recording import Recording, RecordingError
from .mounting_types import MountingEstimate
from .window import Calibration, calibrate_window, mean_rotation

__all__ = ["MountingEstimate", "estimate_mounting_from_mocap", "estimate_twist_from_bends"]


def _straight(recording: Recording) -> Calibration:
    """The straight-window calibration with the declared mountings."""
    return calibrate_window(recording.quat_wxyz[recording.calibration_mask], recording.robot)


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
    base = _straight(recording) if base is None else base
    n = base.n
    use, normal = _bend_frames(recording)
    R_all = recording.R_imu()
    R_rep = R_all[use]  # (K, n, 3, 3)
    R_straight = R_all[recording.calibration_mask]
    R_prev = np.broadcast_to(base.R_W_0, (len(R_rep), 3, 3))
    psi = np.zeros(n)
    std = np.zeros(n)
    resid = np.zeros(n)
    R_mount = base.R_mount.copy()
    for i in range(n):
        mean_rep, _ = mean_rotation(R_straight[:, i])
        args = (R_rep[:, i], mean_rep, base.R_W_0, base.R_mount[i], R_prev, normal, base.imu_s[i])
        psi[i], std[i], resid[i], M = _fit_twist(args)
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


def _bend_frames(recording: Recording) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The valid frames inside the bend windows (frames,) and each one's plane normal (K, 2):
    ``q`` must be parallel to ``(cos, sin)`` of the plane, so its component along the normal is
    the residual."""
    t = recording.t
    inside = np.zeros(len(t), dtype=bool)
    plane = np.zeros(len(t))
    for w in recording.meta.calibration.bends:
        m = (t > w.start) & (t <= w.end)
        inside |= m
        plane[m] = math.radians(w.plane_deg)
    use = inside & recording.valid
    if use.sum() < 10:
        raise RecordingError(
            f"{recording.source}: calibration.bends: {int(use.sum())} valid frames in the bend "
            "windows, need at least 10"
        )
    return use, np.stack([-np.sin(plane[use]), np.cos(plane[use])], axis=-1)


def _fit_twist(args: tuple) -> tuple[float, float, float, NDArray[np.float64]]:
    """One IMU's twist from its bend frames (:func:`_bend_residuals`'s ``args``): a 1 deg grid
    over (-90, 90] deg, then a bounded refinement.

    Returns the twist (rad), its std (rad: the larger of the formal one and a block jackknife),
    the RMS out-of-plane residual (deg) and the frames' relative readings ``M`` (K, 3, 3).
    """

    def cost(x: float) -> float:
        r, _ = _bend_residuals(x, *args)
        return float(r @ r)

    grid = np.radians(np.arange(-89.0, 91.0, 1.0))
    costs = np.array([cost(x) for x in grid])
    k = int(np.argmin(costs))
    step = grid[1] - grid[0]
    from scipy.optimize import minimize_scalar  # here: scipy.optimize takes 0.7 s to import

    best = minimize_scalar(
        cost,
        bounds=(grid[k] - step, grid[k] + step),
        method="bounded",
        options={"xatol": 1e-9},
    )
    psi = float(best.x)
    r, M = _bend_residuals(psi, *args)
    h = 1e-6
    J = (_bend_residuals(psi + h, *args)[0] - _bend_residuals(psi - h, *args)[0]) / (2 * h)
    info = float(J @ J)
    dof = max(len(r) - 1, 1)
    sigma2 = float(r @ r) / dof
    formal = math.sqrt(sigma2 / info * len(r) / _effective_count(r)) if info > 0 else math.inf
    std = max(formal, _block_jackknife_std(J, r))
    return psi, std, math.degrees(math.sqrt(float(r @ r) / len(r))), M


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
    base = _straight(recording) if base is None else base
    n = base.n
    use = recording.valid & (recording.t <= until)
    bodies = _mocap_bodies(recording, base)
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
        # Drift since the straight window, as a polynomial in time (no constant: zero there).
        tau = np.maximum(recording.t[ok] - recording.meta.calibration.straight_until, 0.0)
        basis = np.stack([tau**k for k in range(1, drift_order + 1)], axis=-1)  # (K, order)
        R_mount[i], rot_std[i], resid[i] = _fit_mounting(
            R_S, R_rep_all[ok, i], basis, base.R_mount[i], iterations
        )
        frames[i] = int(ok.sum())
        twist[i] = float(log_so3(R_mount[i] @ base.R_mount[i].T)[2])
    return MountingEstimate(
        method="mocap",
        R_mount=R_mount,
        twist=twist,
        twist_std=rot_std[:, 2].copy(),
        rotation_std=rot_std,
        frames=frames,
        residual_deg=resid,
    )


def _mocap_bodies(recording: Recording, base: Calibration) -> list[NDArray[np.float64]]:
    """``R_W_i`` of the base and every segment tip from the ``mc_`` bodies, (frames, 3, 3) each,
    NaN where occluded (the declared base orientation where there is no ``mc_base``)."""
    bodies = []
    for i in range(base.n + 1):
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
    return bodies


def _fit_mounting(
    R_S: NDArray[np.float64],
    Y: NDArray[np.float64],
    basis: NDArray[np.float64],
    X0: NDArray[np.float64],
    iterations: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """One IMU's mounting from its frames ``R_S`` (K, 3, 3) and reports ``Y`` (K, 3, 3), the
    drift polynomial's ``basis`` (K, order), started from the declared mounting ``X0``.

    Returns the mounting (3, 3), its per-axis std (3,), rad, and the RMS residual, deg.
    """
    B0, _ = mean_rotation(Y @ X0.T @ np.swapaxes(R_S, -1, -2))
    residuals = partial(_mocap_residuals, B0=B0, X0=X0, R_S=R_S, Y=Y, basis=basis)
    from scipy.optimize import least_squares  # here: scipy.optimize takes 0.7 s to import

    sol = least_squares(
        residuals,
        np.zeros(6 + basis.shape[1]),
        method="lm",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=iterations,
    )
    r = sol.fun.reshape(-1, 3)
    J = sol.jac
    s2 = float(sol.fun @ sol.fun) / max(len(sol.fun) - len(sol.x), 1)
    cov = np.linalg.pinv(J.T @ J)[3:6, 3:6] * s2  # Gauss-Newton covariance of x
    # Correlated residuals (slow errors) carry fewer independent frames than K.
    inflate = [len(r) / _effective_count(r[:, a]) for a in range(3)]
    rms = math.degrees(math.sqrt(float(np.mean(np.sum(r * r, axis=1)))))
    return X0 @ exp_so3(sol.x[3:6]), np.sqrt(np.diag(cov) * inflate), rms
