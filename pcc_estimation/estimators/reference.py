"""The reference estimator: seed Algorithm 1 (Gauss-Newton on ``[dx, dy, theta]``), base to tip."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import NDArray

from .. import schema
from ..model.imu import remove_drift
from ..model.pcc import (
    rotation_to_q,
    segment_rotation_and_jacobian_single,
)
from ..model.so3 import skew, wrap_angle_single
from .chain import _ChainEstimator, baseline_q
from .closed_form import closed_form_roots
from .lengths import TendonParams
from .params import param

Array = NDArray[np.float64]
_I3 = np.eye(3)

__all__ = ["ReferenceEstimator", "ReferenceParams", "reference_solve"]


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
        # Gauss-Newton can step whole turns along a poorly observable drift: the same q.
        th = wrap_angle_single(th)
        if self.params.torsion_deg > 0:
            prev = float(state.drift[i])
            d = wrap_angle_single(th - prev)
            _, _, obs = closed_form_roots(M, g)
            band = math.radians(self.params.torsion_deg) / max(float(obs), 0.05)
            th = prev if abs(d) <= band else prev + (d - band if d > 0 else d + band)
            q = np.array(rotation_to_q(remove_drift(M, g, th), s)[0])
        col = partial(schema.seg_diagnostic, i + 1)
        # A float like every estimate column: as an int, the column's CSV text ("23" or
        # "23.0") would depend on whether any row of the table is invalid (NaN).
        return (
            q,
            th,
            {col("iterations"): float(it), col("residual"): res, col("converged"): float(ok)},
        )
