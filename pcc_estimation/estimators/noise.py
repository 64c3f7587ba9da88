"""The IMU and motion model the probabilistic estimators (graph, smoother, EKF) share."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..calibration import Calibration, orientation_sigma
from .lengths import TendonParams
from .params import param

__all__ = ["ImuModelParams", "TORSION_STATE_DEG"]

# Torsion state of the probabilistic estimators (graph, smoother, EKF: torsion_deg): stationary
# std of the twist at each IMU, deg per segment below and at it, mean-reverting over 1 s. PCC has
# no torsion, so torsion that nothing explains is booked as drift (or, at a reading far off the
# model, gated out): on a horizontal arm with +/-3 deg of it, 11 % mean tip error. But a free
# torsion also explains part of every drift (bending and torsion span all rotations), so drift
# is then told apart by time alone. 0.15 deg, measured on the comparison suite and the
# twisted-arm variants (EKF): horizontal twisted arm 11 % -> 2.4 %, twisted-arm 0.58 -> 0.50 %,
# torsion-free horizontal base 0.38 -> 0.44 %, the rest within 0.01 %.
TORSION_STATE_DEG = 0.15


@dataclass(frozen=True)
class ImuModelParams(TendonParams):
    """Noise model shared by graph, smoother and EKF (densities scale with the frame interval)."""

    # IMU orientation noise per axis, deg; None: from the calibration window's scatter
    # (RMS angle / sqrt(3)), floored at min_orientation_sigma_deg.
    orientation_sigma_deg: float | None = param(None, "deg", kind=float, gt=0, optional=True)
    min_orientation_sigma_deg: float = param(0.1, "deg", gt=0)
    # Torsion state per IMU (the material's twist about the backbone, which PCC does not have),
    # a stationary mean-reverting process: std per segment below and at the IMU, deg (0: no
    # torsion state, the PCC model exactly), and correlation time, s. The graphs build it from
    # factors.torsion_factors, the EKF as an Ornstein-Uhlenbeck state: the same model.
    torsion_deg: float = param(TORSION_STATE_DEG, "deg", ge=0)
    torsion_time: float = param(1.0, "s", gt=0)
    # Random walk of q: per-frame sigma = q_walk * sqrt(dt), rad/sqrt(s). The walks and priors
    # are standard deviations of noise models (gtsam's and the EKF's): positive.
    q_walk: float = param(0.5, "rad/sqrt(s)", gt=0)
    # Random walk of each drift angle: per-frame sigma = drift_walk_deg * sqrt(dt), deg/sqrt(s).
    drift_walk_deg: float = param(0.1, "deg/sqrt(s)", gt=0)
    # Priors at calibration (straight, drift zero), deg.
    prior_q_sigma_deg: float = param(0.5, "deg", gt=0)
    prior_drift_sigma_deg: float = param(0.2, "deg", gt=0)

    def orientation_sigma(self, calibration: Calibration) -> NDArray[np.float64]:
        """Per-IMU orientation noise, rad, shape (n,)."""
        return orientation_sigma(
            calibration, self.orientation_sigma_deg, self.min_orientation_sigma_deg
        )

    def torsion_sigma(self, calibration: Calibration) -> NDArray[np.float64]:
        """Stationary torsion std per IMU, rad, shape (n,): IMU i twists with every segment
        below it and the fraction ``s_i`` of its own."""
        n = calibration.n
        return math.radians(self.torsion_deg) * np.sqrt(np.arange(n) + calibration.imu_s**2)
