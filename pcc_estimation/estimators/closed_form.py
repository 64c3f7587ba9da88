"""The closed form: the exact one-step drift-aware solution of conventions.md, base to tip."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import NDArray

from .. import schema
from ..calibration import Calibration
from ..model.imu import relative_readings, remove_drift
from ..model.pcc import (
    rotation_to_q,
    rotation_to_q_single,
    segment_rotation,
    segment_translation,
)
from ..model.so3 import skew, wrap_angle, wrap_angle_single
from ..progress import Progress
from ..recording import Recording
from .chain import ChainState, _ChainEstimator, _frame_table
from .lengths import TendonParams
from .params import param

Array = NDArray[np.float64]
_I3 = np.eye(3)

__all__ = [
    "CLOSED_FORM_TORSION_DEG",
    "ClosedFormEstimator",
    "ClosedFormParams",
    "closed_form_roots",
]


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

    Returns the drift per frame (in (-pi, pi]), the 0/1 held flag, the branch per frame, and the
    last branch and held flag. The same operations as :func:`_choose_root`, in the same order
    (so the same floats, tested), written out in one loop: its constants hoisted and no call per
    frame (about 0.5 us a frame instead of 0.9 us calling it, measured on 180,000 frames).
    """
    pi, two_pi = math.pi, 2.0 * math.pi  # so3._TWO_PI, the wrap of wrap_angle_single
    lim_held, lim_free = p.resume_observability, p.min_observability
    margin = math.radians(p.switch_margin_deg)
    torsion = math.radians(p.torsion_deg)
    theta_out: list[float] = []
    held_out: list[float] = []
    branch_out: list[float] = []
    for a, b, o in zip(r1.tolist(), r2.tolist(), obs.tolist(), strict=True):
        if not o >= (lim_held if held else lim_free):  # also catches NaN
            held = 1.0
        else:
            held = 0.0
            da = pi - (pi - (a - prev)) % two_pi
            db = pi - (pi - (b - prev)) % two_pi
            if branch == 0.0:
                branch = 1.0 if abs(da) <= abs(db) else -1.0
            same, other = (da, db) if branch > 0 else (db, da)
            if abs(other) + margin < abs(same):
                branch, same = -branch, other
            band = torsion / o
            if abs(same) > band:
                prev = pi - (pi - (prev + (same - band if same > 0 else same + band))) % two_pi
        theta_out.append(prev)
        held_out.append(held)
        branch_out.append(branch)
    return np.array(theta_out), np.array(held_out), np.array(branch_out), branch, held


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
    # Wrapped: a root that winds round as the pose changes (a persistent torsion, e.g. an
    # undeclared board twist, where the backbone lies across gravity) would otherwise pile up
    # turns, thousands of degrees of "drift" that change no q.
    return wrap_angle_single(prev + (same - band if same > 0 else same + band)), branch, 0.0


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
        self,
        recording: Recording,
        calibration: Calibration | None = None,
        progress: bool | Progress = False,
        *,
        resume: bool = False,
    ):
        """Vectorised over frames; same numbers as stepping frame by frame (``resume``: as
        :meth:`Estimator.run`)."""
        cal, R_W_imu, ok = self._start_batch(recording, calibration, resume)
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
