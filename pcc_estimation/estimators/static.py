"""Static (one frame at a time) estimators, base to tip: the baseline here; the reference
(:mod:`.reference`) and the closed form (:mod:`.closed_form`) in modules of their own, their
names importable from here too.

All three walk the chain from the base: with ``R_W_{i-1}`` known from the segments already solved,
the relative reading of IMU i is (conventions.md, "Per-segment inverse kinematics")

    M_i = R_W_{i-1}^T R~_W_imu_i R_mount_i^T = Exp(theta_i g_i) R(s_i q_i),   g_i = R_W_{i-1}^T e_z

and each estimator solves this one 3x3 equation for ``q_i`` (and the drift ``theta_i``) its own way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..calibration import Calibration
from ..model.imu import relative_readings, remove_drift
from ..model.pcc import segment_rotation
from ..progress import Progress
from ..recording import Recording
from .chain import ChainState, _ChainEstimator, _frame_table, baseline_q
from .closed_form import (  # the old import path of the closed form's names
    CLOSED_FORM_TORSION_DEG,  # noqa: F401
    ClosedFormEstimator,
    ClosedFormParams,
    _choose_root,  # noqa: F401
    closed_form_roots,
)
from .lengths import TendonParams
from .reference import ReferenceEstimator, ReferenceParams, reference_solve

Array = NDArray[np.float64]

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
        R_prev = np.broadcast_to(cal.R_W_0, (ok.sum(), 3, 3))
        for i in range(n):
            M, _ = relative_readings(R_prev, R_W_imu[ok, i], cal.R_mount[i])
            q[ok, i] = baseline_q(M, cal.imu_s[i])
            R_prev = R_prev @ segment_rotation(q[ok, i])
        drift = np.where(ok[:, None], 0.0, np.full((F, n), np.nan))
        if ok.any():
            self._state = ChainState(q[ok][-1].copy(), np.zeros(n))
        return _frame_table(recording, cal, q, drift, {}, self.lengths_of_batch(recording, q))
