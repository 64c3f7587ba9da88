"""Static (one frame at a time) estimators, base to tip: baseline, reference and closed form.

All three walk the chain from the base: with ``R_W_{i-1}`` known from the segments already solved,
the relative reading of IMU i is (conventions.md, "Per-segment inverse kinematics")

    M_i = R_W_{i-1}^T R~_W_imu_i R_mount_i^T = Exp(theta_i g_i) R(s_i q_i),   g_i = R_W_{i-1}^T e_z

and each estimator solves this one 3x3 equation for ``q_i`` (and the drift ``theta_i``) its own way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numpy.typing import NDArray

from .. import schema
from ..calibration import Calibration, calibrate
from ..model.imu import relative_readings, remove_drift
from ..model.pcc import (
    rotation_to_q,
    rotation_to_q_single,
    segment_pose_single,
    segment_rotation,
    segment_rotation_and_jacobian_single,
    segment_translation,
)
from ..model.so3 import sinc, skew, wrap_angle, wrap_angle_single
from ..recording import Recording
from .base import Estimate, Estimator
from .lengths import TendonParams, TendonReading
from .params import param

__all__ = [
    "baseline_q",
    "closed_form_roots",
    "remove_drift",
    "BaselineEstimator",
    "ReferenceParams",
    "reference_solve",
    "ReferenceEstimator",
    "ClosedFormParams",
    "ClosedFormEstimator",
]

Array = NDArray[np.float64]
_I3 = np.eye(3)


# --------------------------------------------------------------------------------------------
# Baseline: seed ref [10], eq. 7 (no drift model)
# --------------------------------------------------------------------------------------------
def baseline_q(M: Array, s: float | Array = 1.0) -> Array:
    """Seed eq. 7 in this convention: ``q`` from a relative rotation, drift ignored.

    ``b = arccos(M[2,2])``, ``dx = (M[0,2] - M[2,0]) / 2 * b / sin b``,
    ``dy = (M[1,2] - M[2,1]) / 2 * b / sin b`` (0-based indices), divided by ``s``.

    Parameters
    ----------
    M : ndarray, shape (..., 3, 3)
        Relative reading ``R_W_{i-1}^T R~_W_imu_i R_mount_i^T``.
    s : float or ndarray, shape (...)
        IMU arc fraction.

    Returns
    -------
    ndarray, shape (..., 2)
        ``(dx, dy)``, rad.
    """
    b = np.arccos(np.clip(M[..., 2, 2], -1.0, 1.0))
    f = 1.0 / sinc(b)  # b / sin(b), analytic at b = 0
    dx = 0.5 * (M[..., 0, 2] - M[..., 2, 0]) * f
    dy = 0.5 * (M[..., 1, 2] - M[..., 2, 1]) * f
    return np.stack([dx, dy], axis=-1) / np.asarray(s, dtype=float)[..., None]


@dataclass(frozen=True)
class ChainState:
    """State of a static estimator: the last valid estimate (used for continuity only)."""

    q: Array  # (n, 2), rad
    drift: Array  # (n,), rad
    # Closed form only: which root each IMU follows (+1: atan2(B, A) + arccos, -1: minus, 0: not
    # chosen yet) and whether its drift is held (unobservable), for the hysteresis.
    branch: Array | None = None  # (n,)
    held: Array | None = None  # (n,), 0/1


class _ChainEstimator(Estimator):
    """Common base-to-tip walk; subclasses solve one segment in :meth:`_solve`."""

    def _initial_state(self, calibration: Calibration) -> ChainState:
        n = calibration.n
        return ChainState(np.zeros((n, 2)), np.zeros(n))

    def _solve(
        self, M: Array, g: Array, s: float, i: int, state: ChainState
    ) -> tuple[Array, float, dict[str, float]]:
        raise NotImplementedError

    def _start_batch(
        self, recording: Recording, calibration: Calibration | None
    ) -> tuple[Calibration, Array, Array]:
        """Reset for a vectorised ``run``: calibration, world orientations (F, n, 3, 3), valid
        mask (F,)."""
        cal = calibrate(recording) if calibration is None else calibration
        self.reset(cal)
        R_W_imu, ok = _world_orientations(recording, cal)
        return cal, R_W_imu, ok

    def _step(
        self, state: ChainState, t: float, R_W_imu: Array, tendons: TendonReading | None = None
    ) -> tuple[ChainState, Estimate]:
        # The live path: one frame, scalar-lean helpers (numpy's per-call overhead dominates
        # 3x3 work); ``run`` overrides use the vectorised kernels, and the tests hold both to
        # the same numbers.
        cal = self.calibration
        n = cal.n
        q = np.empty((n, 2))
        drift = np.empty(n)
        diag: dict[str, float] = {}
        R_prev = cal.R_W_0
        p = np.zeros(3)
        # The closed form updates branch/held per IMU: it writes into these copies, which become
        # the new state (the old state is never changed).
        work = replace(
            state,
            branch=None if state.branch is None else state.branch.copy(),
            held=None if state.held is None else state.held.copy(),
        )
        for i in range(n):
            M = R_prev.T @ R_W_imu[i] @ cal.R_mount[i].T
            g = R_prev[2, :]  # R_prev^T e_z
            q[i], drift[i], d = self._solve(M, g, float(cal.imu_s[i]), i, work)
            diag.update(d)
            R_i, t_i = segment_pose_single(float(q[i, 0]), float(q[i, 1]), float(cal.lengths[i]))
            p = p + R_prev @ t_i
            R_prev = R_prev @ R_i
        new = ChainState(q, drift, work.branch, work.held)
        return new, Estimate(t, q, drift, p, diagnostics=diag)


@dataclass(frozen=True)
class BaselineParams(TendonParams):
    """Parameters of the baseline: only how it uses tendon lengths."""


class BaselineEstimator(_ChainEstimator):
    """Drift-blind baseline (seed ref [10], eq. 7).

    Assumes the IMUs do not drift: each relative reading is taken as a pure PCC bend and
    projected with eq. 7. Any heading drift shows up as shape error that grows with drift and
    bending (the seed's Fig. 6: about ``0.6 |q|`` for its drift levels).
    """

    name = "baseline"
    assumptions = (
        "No drift model: relative IMU readings are taken as pure PCC bends (seed eq. 7). "
        "Heading drift becomes shape error."
    )
    Params = BaselineParams

    def _solve(self, M, g, s, i, state):
        return baseline_q(M, s), 0.0, {}

    def run(
        self, recording: Recording, calibration: Calibration | None = None, progress: bool = False
    ):
        """Vectorised over frames; same numbers as stepping frame by frame."""
        cal, R_W_imu, ok = self._start_batch(recording, calibration)
        F, n = len(recording), cal.n
        q = np.full((F, n, 2), np.nan)
        R_prev = np.broadcast_to(cal.R_W_0, (ok.sum(), 3, 3))
        for i in range(n):
            M, _ = relative_readings(R_prev, R_W_imu[ok, i], cal.R_mount[i])
            q[ok, i] = baseline_q(M, cal.imu_s[i])
            R_prev = R_prev @ segment_rotation(q[ok, i])
        drift = np.where(ok[:, None], 0.0, np.full((F, n), np.nan))
        if ok.any():
            self._state = ChainState(q[ok][-1].copy(), np.zeros(n))
        return _frame_table(recording, cal, q, drift, {}, self.lengths_of_batch(recording, q))


# --------------------------------------------------------------------------------------------
# Reference: seed Algorithm 1 (Gauss-Newton on [dx, dy, theta], gain 0.5)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReferenceParams(TendonParams):
    """Parameters of the seed's Algorithm 1."""

    # Step gain alpha of seed eq. 10: a fraction of the Gauss-Newton step (above 1 overshoots).
    gain: float = param(0.5, gt=0, le=1)
    # Stop when the residual norm |Delta R| (Frobenius) falls below this
    tol: float = param(1e-9, ge=0)
    step_tol: float = param(1e-10, "rad", ge=0)  # ... or when the update |Delta q| does
    max_iter: int = param(100, ge=1)  # iteration cap; reaching it is reported as non-convergence
    # Pseudo-inverse cut-off: singular values of J below rcond * the largest are dropped, so a
    # direction the reading does not determine (drift where it looks like bending) is not
    # stepped along, instead of diverging on noise. 0: no cut-off; 1 would drop all but one.
    rcond: float = param(1e-2, ge=0, lt=1)
    # Torsion allowance, deg: as the closed form's (a dead band on the drift's change from the
    # previous frame, scaled by the reading's observability). 0, the default, is the seed's
    # Algorithm 1 as printed: every frame solved afresh, nothing carried over.
    torsion_deg: float = param(0.0, "deg", ge=0)


def _solve_sym3(
    A: list[list[float]], b: list[float], min_ratio: float
) -> tuple[float, float, float] | None:
    """Solve a 3x3 symmetric positive semi-definite system by cofactors (scalar code: numpy's
    LAPACK call costs more than the arithmetic at this size).

    Returns None when ``det(A) / tr(A)^3 <= min_ratio``: that ratio bounds
    ``lambda_min / lambda_max`` from below, so None flags a possibly ill-conditioned system.
    """
    (a, b_, c), (_, d, e), (_, _, f) = A
    c00 = d * f - e * e
    c01 = c * e - b_ * f
    c02 = b_ * e - c * d
    det = a * c00 + b_ * c01 + c * c02
    tr = a + d + f
    if not det > min_ratio * tr * tr * tr:
        return None
    c11 = a * f - c * c
    c12 = b_ * c - a * e
    c22 = a * d - b_ * b_
    x, y, z = b
    return (
        (c00 * x + c01 * y + c02 * z) / det,
        (c01 * x + c11 * y + c12 * z) / det,
        (c02 * x + c12 * y + c22 * z) / det,
    )


def reference_solve(
    M: Array, g: Array, s: float, params: ReferenceParams
) -> tuple[Array, float, int, float, bool]:
    """Seed Algorithm 1 for one segment.

    Gauss-Newton on ``x = [dx, dy, theta]`` minimising the vectorised displacement from the
    manifold ``Delta R = M - Exp(theta g) R(s q)`` (seed eq. 9, drift written on the left as in
    conventions.md), from the eq. 7 start and ``theta = 0``, with ``x <- x + alpha J^+ Delta R``
    (eq. 10; ``J`` the 9x3 Jacobian of the model, eq. 8). The printed algorithm's two slips are
    fixed as conventions.md says: it stops on the residual norm (or a vanishing step), not on
    ``|dx|``, and it uses the left pseudo-inverse ``(J^T J)^-1 J^T``, not ``J^T (J J^T)^-1``.
    The printed update subtracts ``Delta q``; with ``Delta R`` = measurement minus model (eq. 9)
    descent adds it, which is what is done here.

    Parameters
    ----------
    M : ndarray, shape (3, 3)
        Relative reading.
    g : ndarray, shape (3,)
        Gravity axis in the segment base frame (unit).
    s : float
        IMU arc fraction.
    params : ReferenceParams

    Returns
    -------
    q : ndarray, shape (2,)
        rad.
    theta : float
        Drift, rad.
    iterations : int
    residual : float
        Final ``|Delta R|`` (Frobenius).
    converged : bool
        False if the iteration cap was reached.
    """
    q0 = baseline_q(M, s)
    dx, dy, th = float(q0[0]), float(q0[1]), 0.0
    G = skew(g)
    gg = np.outer(g, g)
    P = _I3 - gg
    converged = False
    it = 0
    res = math.inf
    J = np.empty((3, 9))
    # |M - Exp(theta g) R| = |Exp(-theta g) M - R| (rotations are isometries), and in that frame
    # the theta column of the Jacobian is [g]x R: so each iteration needs one rotation of M.
    for it in range(1, params.max_iter + 1):  # noqa: B007 (it is reported)
        c, sn = math.cos(th), math.sin(th)
        Dt_M = (c * P - sn * G + gg) @ M  # Exp(-theta g) M
        R, Ru, Rv = segment_rotation_and_jacobian_single(dx, dy, s)
        r = (Dt_M - R).reshape(9)
        res = math.sqrt(float(r @ r))
        if res <= params.tol:
            converged = True
            break
        J[0] = Ru.reshape(9)
        J[1] = Rv.reshape(9)
        J[2] = (G @ R).reshape(9)
        sol = _solve_sym3((J @ J.T).tolist(), (J @ r).tolist(), params.rcond**2)
        if sol is None:  # ill-conditioned: the truncated-SVD pseudo-inverse of seed eq. 10
            sol = np.linalg.lstsq(J.T, r, rcond=params.rcond)[0].tolist()
        e0, e1, e2 = sol
        k = params.gain
        dx += k * e0
        dy += k * e1
        th += k * e2
        if k * math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) <= params.step_tol:
            converged = True
            break
    return np.array([dx, dy]), th, it, res, converged


class ReferenceEstimator(_ChainEstimator):
    """The seed's Algorithm 1: drift-aware manifold projection by Gauss-Newton, base to tip.

    Assumes PCC segments without torsion and IMU drift purely about gravity, and nothing about
    time: every frame and segment starts afresh from eq. 7 and ``theta = 0`` (``torsion_deg``
    > 0 adds the closed form's torsion dead band against the previous frame's drift; the
    default 0 is Algorithm 1 as printed). The gravity axis in
    the segment base frame comes from the already-corrected chain (exact, conventions.md) rather
    than the seed's eq. 4 previous-step estimate. Writes per segment ``seg{i}_iterations``,
    ``seg{i}_residual`` and ``seg{i}_converged`` (0 where the iteration cap was hit).
    """

    name = "reference"
    assumptions = (
        "PCC without torsion; drift only about gravity; each frame solved afresh (seed "
        "Algorithm 1, Gauss-Newton, gain 0.5; torsion_deg > 0 adds the closed form's dead "
        "band). Non-convergence is reported per segment."
    )
    Params = ReferenceParams

    def diagnostic_columns(self) -> list[str]:
        n = self.calibration.n
        keys = ("iterations", "residual", "converged")
        return [schema.seg_diagnostic(i, k) for i in range(1, n + 1) for k in keys]

    def _solve(self, M, g, s, i, state):
        q, th, it, res, ok = reference_solve(M, g, s, self.params)
        if self.params.torsion_deg > 0:
            prev = float(state.drift[i])
            d = wrap_angle_single(th - prev)
            _, _, obs = closed_form_roots(M, g)
            band = math.radians(self.params.torsion_deg) / max(float(obs), 0.05)
            th = prev if abs(d) <= band else prev + (d - band if d > 0 else d + band)
            q = np.array(rotation_to_q(remove_drift(M, g, th), s)[0])
        col = partial(schema.seg_diagnostic, i + 1)
        return q, th, {col("iterations"): it, col("residual"): res, col("converged"): float(ok)}


# --------------------------------------------------------------------------------------------
# Closed form (conventions.md): exact one-step solution
# --------------------------------------------------------------------------------------------
def closed_form_roots(M: Array, g: Array) -> tuple[Array, Array, Array]:
    """Both drift angles that make ``N(theta) = Exp(-theta g) M`` torsion free.

    Torsion free means ``N[1,0] = N[0,1]``; with
    ``Exp(-theta g) = cos(theta) (I - g g^T) - sin(theta) [g]x + g g^T`` this is
    ``A cos(theta) + B sin(theta) + C = 0``, where ``A, B, C`` are the ``[1,0] - [0,1]`` entries of
    ``M - g g^T M``, ``-[g]x M`` and ``g g^T M``.

    Parameters
    ----------
    M : ndarray, shape (..., 3, 3)
        Relative readings.
    g : ndarray, shape (..., 3)
        Unit gravity axes in the segment base frames.

    Returns
    -------
    root1, root2 : ndarray, shape (...)
        ``atan2(B, A) +/- arccos(-C / hypot(A, B))`` (argument clipped for noise), rad.
    observability : ndarray, shape (...)
        ``hypot(A, B) / 2`` in [0, 1]: 1 when gravity lies along the segment (drift is pure
        torsion, fully visible), 0 when it lies in the bending plane's normal set (drift looks like
        bending: unobservable from one frame).
    """
    gM = np.einsum("...i,...ij->...j", g, M)  # g^T M, (..., 3)
    ggM = g[..., :, None] * gM[..., None, :]
    GM = skew(g) @ M

    def tau(X: Array) -> Array:
        return X[..., 1, 0] - X[..., 0, 1]

    C = tau(ggM)
    A = tau(M) - C
    B = -tau(GM)
    h = np.hypot(A, B)
    phi = np.arctan2(B, A)
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.arccos(np.clip(np.where(h > 0, -C / h, 1.0), -1.0, 1.0))
    return phi + delta, phi - delta, 0.5 * h


# The closed form's dead band (ClosedFormParams.torsion_deg), deg: the drift moves only by what
# exceeds this much torsion per unit of observability. It also stops noise at poorly observable
# poses from walking the drift (horizontal base: 2.5 % -> 0.8 % mean tip error).
CLOSED_FORM_TORSION_DEG = 1.0


@dataclass(frozen=True)
class ClosedFormParams(TendonParams):
    """Parameters of the closed-form estimator."""

    # Observability is hypot(A, B) / 2, dimensionless in [0, 1]. Below min_observability the
    # drift of that IMU is not re-estimated: the previous estimate is held (imu{i}_held), and it
    # is re-estimated again only once observability exceeds resume_observability (hysteresis,
    # so a pose near the threshold does not toggle between held and solved on noise). At
    # 0.3 deg orientation noise, 0.05 bounds the per-frame drift noise near 0.1 rad.
    min_observability: float = param(0.05, ge=0, le=1)
    resume_observability: float = param(0.08, ge=0, le=1)
    # Each IMU follows one of the two roots (branch); it changes to the other only when that one
    # is nearer the previous drift by more than this margin, deg, so noise cannot flip roots
    # where the two are close.
    switch_margin_deg: float = param(5.0, "deg", ge=0)
    # Torsion allowance, deg: a reading's torsion up to this (per unit of observability) is
    # taken as torsion, not drift; the drift moves only by what exceeds it (a dead band that
    # keeps a few degrees of real torsion out of the drift). 0: exact per-frame solution.
    torsion_deg: float = param(CLOSED_FORM_TORSION_DEG, "deg", ge=0)
    # Root gaps (deg) below this are reported as ambiguous (imu{i}_ambiguous), the two exact
    # explanations of the reading being too close to tell apart on noise (gaps are at most 180).
    ambiguous_gap_deg: float = param(10.0, "deg", ge=0, le=180)


def _select_roots(
    r1: Array, r2: Array, obs: Array, prev: float, branch: float, held: float, p: ClosedFormParams
) -> tuple[Array, Array, Array, float, float]:
    """:func:`_choose_root` frame after frame (the choice depends on the frame before).

    Returns the drift per frame (unwrapped), the 0/1 held flag, the branch per frame, and the
    last branch and held flag. Pure-Python scalar loop.
    """
    out = np.empty(len(r1))
    held_out = np.zeros(len(r1))
    branch_out = np.zeros(len(r1))
    for k, (a, b, o) in enumerate(zip(r1.tolist(), r2.tolist(), obs.tolist(), strict=True)):
        prev, branch, held = _choose_root(a, b, o, prev, branch, held, p)
        out[k] = prev
        held_out[k] = held
        branch_out[k] = branch
    return out, held_out, branch_out, branch, held


def _choose_root(
    a: float, b: float, obs: float, prev: float, branch: float, held: float, p: ClosedFormParams
) -> tuple[float, float, float]:
    """One frame of root selection: (drift, branch, held flag).

    ``a``/``b`` are the ``+``/``-`` roots, ``prev`` the previous drift. Gating with hysteresis
    on ``obs``, branch persistence with ``switch_margin_deg``, then the torsion dead band.
    """
    limit = p.resume_observability if held else p.min_observability
    if not obs >= limit:  # also catches NaN
        return prev, branch, 1.0
    da = wrap_angle_single(a - prev)
    db = wrap_angle_single(b - prev)
    if branch == 0.0:
        branch = 1.0 if abs(da) <= abs(db) else -1.0
    same, other = (da, db) if branch > 0 else (db, da)
    if abs(other) + math.radians(p.switch_margin_deg) < abs(same):
        branch, same = -branch, other
    band = math.radians(p.torsion_deg) / obs
    if abs(same) <= band:
        return prev, branch, 0.0
    return prev + (same - band if same > 0 else same + band), branch, 0.0


class ClosedFormEstimator(_ChainEstimator):
    """Exact one-step drift-aware solution (conventions.md, "Closed form"), base to tip.

    Assumes PCC segments and IMU drift purely about gravity; torsion, which PCC does not
    have, is tolerated up to ``torsion_deg`` per unit of observability (a dead band: only what
    exceeds it moves the drift). Each IMU follows one of the two drift angles that explain a
    reading exactly (its branch, starting with the one nearest zero at calibration) and changes
    only when the other is nearer the previous estimate by ``switch_margin_deg``. Where the drift
    is unobservable from one frame (observability below ``min_observability``, e.g. a horizontal
    base near straight) it holds the previous drift until observability is back above
    ``resume_observability``. Writes ``imu{i}_observability``, ``imu{i}_root_gap`` (rad),
    ``imu{i}_held``, ``imu{i}_ambiguous`` and ``imu{i}_branch`` per frame. ``run`` is vectorised
    over frames (same numbers as ``step``).
    """

    name = "closed-form"
    assumptions = (
        "PCC; drift only about gravity; exact per-frame solution with a torsion dead band "
        "(torsion_deg); root kept by continuity with a switch margin (switch_margin_deg); drift "
        "held where unobservable (observability < min_observability, resumed above "
        "resume_observability)."
    )
    Params = ClosedFormParams

    def diagnostic_columns(self) -> list[str]:
        n = self.calibration.n
        keys = ("observability", "root_gap", "held", "ambiguous", "branch")
        return [schema.imu_diagnostic(i, k) for i in range(1, n + 1) for k in keys]

    def _initial_state(self, calibration: Calibration) -> ChainState:
        n = calibration.n
        return ChainState(np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros(n))

    def _segment_batch(
        self, M: Array, g: Array, s: float, prev: float, branch: float, held: float
    ) -> tuple[Array, Array, dict[str, Array], float, float]:
        r1, r2, obs = closed_form_roots(M, g)
        theta, held_k, branch_k, branch, held = _select_roots(
            r1, r2, obs, prev, branch, held, self.params
        )
        q, _ = rotation_to_q(remove_drift(M, g, theta), s)
        gap = np.abs(wrap_angle(r1 - r2))
        amb = (gap < np.radians(self.params.ambiguous_gap_deg)).astype(float)
        diag = {
            "observability": obs,
            "root_gap": gap,
            "held": held_k,
            "ambiguous": amb,
            "branch": branch_k,
        }
        return q, theta, diag, branch, held

    def _solve(self, M, g, s, i, state):
        """One segment of one frame: :func:`closed_form_roots` and :func:`remove_drift` written
        out for a single 3x3 reading (the live path)."""
        g0, g1, g2 = float(g[0]), float(g[1]), float(g[2])
        gM0 = g0 * M[0, 0] + g1 * M[1, 0] + g2 * M[2, 0]
        gM1 = g0 * M[0, 1] + g1 * M[1, 1] + g2 * M[2, 1]
        C = g1 * gM0 - g0 * gM1
        A = (M[1, 0] - M[0, 1]) - C
        B = -(g2 * (M[0, 0] + M[1, 1]) - g0 * M[2, 0] - g1 * M[2, 1])
        h = math.hypot(A, B)
        phi = math.atan2(B, A)
        delta = math.acos(min(1.0, max(-1.0, -C / h))) if h > 0 else 0.0
        r1, r2 = phi + delta, phi - delta
        obs = 0.5 * h
        prev = float(state.drift[i])
        theta, branch, held = _choose_root(
            r1, r2, obs, prev, float(state.branch[i]), float(state.held[i]), self.params
        )
        state.branch[i] = branch  # the working copy _step made for this frame
        state.held[i] = held
        c, sn = math.cos(theta), math.sin(theta)
        gg = np.outer(g, g)
        G = np.array([[0.0, -g2, g1], [g2, 0.0, -g0], [-g1, g0, 0.0]])
        N = (c * (_I3 - gg) - sn * G + gg) @ M
        dx, dy = rotation_to_q_single(N, s)
        gap = abs(wrap_angle_single(r1 - r2))
        col = partial(schema.imu_diagnostic, i + 1)
        return (
            np.array([dx, dy]),
            theta,
            {
                col("observability"): obs,
                col("root_gap"): gap,
                col("held"): held,
                col("ambiguous"): float(gap < math.radians(self.params.ambiguous_gap_deg)),
                col("branch"): branch,
            },
        )

    def _chain(
        self, R_W_imu: Array, state: ChainState
    ) -> tuple[Array, Array, dict[str, Array], Array, ChainState]:
        """Base to tip over a batch of frames (F, n, 3, 3) that follow each other in time.

        Returns q (F, n, 2), drift (F, n), diagnostics by column, the tip (F, 3) in W (the
        chain's forward kinematics accumulated on the way, no second pass) and the state after
        the last frame."""
        cal = self.calibration
        F, n = R_W_imu.shape[0], cal.n
        q = np.empty((F, n, 2))
        drift = np.empty((F, n))
        diag: dict[str, Array] = {}
        R_prev = np.broadcast_to(cal.R_W_0, (F, 3, 3))
        p = np.zeros((F, 3))
        branch = state.branch.copy()
        held = state.held.copy()
        for i in range(n):
            M, g = relative_readings(R_prev, R_W_imu[:, i], cal.R_mount[i])
            q[:, i], drift[:, i], d, branch[i], held[i] = self._segment_batch(
                M, g, float(cal.imu_s[i]), float(state.drift[i]), float(branch[i]), float(held[i])
            )
            for k, v in d.items():
                diag[schema.imu_diagnostic(i + 1, k)] = v
            t_rel = segment_translation(q[:, i], cal.lengths[i])
            p = p + np.einsum("fab,fb->fa", R_prev, t_rel)
            R_prev = R_prev @ segment_rotation(q[:, i])
        last = ChainState(q[-1].copy(), drift[-1].copy(), branch, held)
        return q, drift, diag, p, last

    def run(
        self, recording: Recording, calibration: Calibration | None = None, progress: bool = False
    ):
        """Vectorised over frames; same numbers as stepping frame by frame."""
        cal, R_W_imu, ok = self._start_batch(recording, calibration)
        F, n = len(recording), cal.n
        q = np.full((F, n, 2), np.nan)
        drift = np.full((F, n), np.nan)
        diag_full: dict[str, Array] = {}
        if ok.any():
            qv, dv, diag, _, last = self._chain(R_W_imu[ok], self._state)
            q[ok], drift[ok] = qv, dv
            for k, v in diag.items():
                col = np.full(F, np.nan)
                col[ok] = v
                diag_full[k] = col
            self._state = last
        else:
            diag_full = {k: np.full(F, np.nan) for k in self.diagnostic_columns()}
        return _frame_table(
            recording, cal, q, drift, diag_full, self.lengths_of_batch(recording, q)
        )


# --------------------------------------------------------------------------------------------
def _world_orientations(recording: Recording, cal: Calibration) -> tuple[Array, Array]:
    """Calibrated drifting orientations (F, n, 3, 3) and the valid-frame mask (F,)."""
    ok = recording.valid.copy()
    R = recording.R_imu()
    R[ok] = cal.world_orientations(R[ok])
    return R, ok


def _frame_table(
    recording: Recording,
    cal: Calibration,
    q: Array,
    drift: Array,
    diag: dict[str, Array],
    lengths: Array | None = None,
):
    """Estimate-format table from batch results (rows with NaN q are invalid); ``lengths``
    (F, n), m, from the tendons, or the calibration's."""
    import pandas as pd

    from ..kinematics import forward_kinematics

    F, n = q.shape[:2]
    ok = np.isfinite(q).all(axis=(1, 2))
    tip = np.full((F, 3), np.nan)
    L = cal.lengths if lengths is None else lengths[ok]
    if ok.any():
        tip[ok] = forward_kinematics(q[ok], L, cal.R_W_0).tip
    cols: dict[str, Array] = {schema.T: recording.t}
    for i in range(n):
        cols.update(zip(schema.est_q(i + 1), q[:, i].T, strict=True))
    for i in range(n):
        cols[schema.est_drift(i + 1)] = drift[:, i]
    cols.update(zip(schema.TIP, tip.T, strict=True))
    if lengths is not None:
        for i in range(n):
            cols[schema.est_length(i + 1)] = np.where(ok, lengths[:, i], np.nan)
    cols.update(diag)
    cols[schema.VALID] = ok.astype(float)
    return pd.DataFrame(cols)
