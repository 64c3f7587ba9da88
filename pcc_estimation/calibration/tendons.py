"""The tendons' (and length sensors') zeros from the straight window (conventions.md, "Tendons")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model.tendons import tendon_matrix_of
from ..recording import RobotSpec

__all__ = ["TendonCalibration", "calibrate_tendons"]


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
