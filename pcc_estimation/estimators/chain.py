"""What the static estimators share: the base-to-tip walk over one frame, its state, and the
batch helpers of their vectorised ``run`` (conventions.md, "Per-segment inverse kinematics").

With ``R_W_{i-1}`` known from the segments already solved, the relative reading of IMU i is

    M_i = R_W_{i-1}^T R~_W_imu_i R_mount_i^T = Exp(theta_i g_i) R(s_i q_i),   g_i = R_W_{i-1}^T e_z

and each estimator solves this one 3x3 equation for ``q_i`` (and the drift ``theta_i``) its own way.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from .. import schema
from ..calibration import Calibration
from ..model.pcc import segment_pose_single
from ..model.so3 import sinc
from ..recording import Recording
from .base import Estimate, Estimator
from .lengths import TendonReading

Array = NDArray[np.float64]

__all__ = ["ChainState", "baseline_q"]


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
        self, recording: Recording, calibration: Calibration | None, resume: bool = False
    ) -> tuple[Calibration, Array, Array]:
        """Reset for a vectorised ``run`` (or keep the state, ``resume``): calibration, world
        orientations (F, n, 3, 3), valid mask (F,)."""
        cal = self._begin(recording, calibration, resume)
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

    from ..model.pcc import forward_kinematics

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
