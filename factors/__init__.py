"""Custom GTSAM factors of the drift-aware PCC model (installed as ``pcc_estimation.factors``).

Variables, per frame k (keys from :func:`q_key`, :func:`drift_key`, :func:`velocity_key`):

- ``q_i^k`` (gtsam Vector, 2): configuration ``(dx, dy)`` of segment i, rad;
- ``theta_i^k`` (double): heading drift of IMU i, rad;
- ``v_i^k`` (gtsam Vector, 2, constant-velocity model only): ``dq_i/dt``, rad/s.

Factors, each one error function with the measurement bound by :func:`functools.partial`:

- :func:`imu_orientation_factor`: IMU i's calibrated reading against
  ``Exp(theta_i e_z) R_W_0 R(q_1)...R(q_{i-1}) R(s_i q_i) R_mount_i`` (conventions.md), residual
  ``Log(R_hat^T R_measured)`` in the IMU frame, analytic Jacobians;
- :func:`frame_orientation_factor`: the same residuals for all IMUs of a frame in one callback
  (what the estimators use: fewer Python callbacks);
- :func:`constant_velocity_factor`: ``q^k - q^{k-1} - dt v^{k-1}``;
- random walks and priors are gtsam's own ``BetweenFactorVector``/``BetweenFactorDouble`` and
  ``PriorFactor*`` (no Python callback), built by :func:`q_random_walk_factor`,
  :func:`drift_random_walk_factor` (robust noise: Huber or Cauchy) and :func:`prior_factors`.
"""

from pcc_estimation.model.imu import B_BEND
from pcc_estimation.model.so3 import exp_so3_single as rodrigues
from pcc_estimation.model.so3 import log_so3_single as so3_log
from pcc_estimation.model.so3 import right_jacobian_single as right_jacobian

from .pcc_factors import (
    constant_velocity_error,
    constant_velocity_factor,
    drift_key,
    drift_random_walk_factor,
    frame_orientation_error,
    frame_orientation_factor,
    frame_residuals,
    imu_orientation_error,
    imu_orientation_factor,
    imu_residual,
    left_jacobian_inverse,
    prime_frame_caches,
    prior_factors,
    q_key,
    q_random_walk_factor,
    rot_z,
    torsion_factors,
    torsion_key,
    velocity_key,
)

__all__ = [
    "B_BEND",
    "constant_velocity_error",
    "constant_velocity_factor",
    "drift_key",
    "drift_random_walk_factor",
    "frame_residuals",
    "frame_orientation_error",
    "frame_orientation_factor",
    "imu_orientation_error",
    "imu_orientation_factor",
    "imu_residual",
    "left_jacobian_inverse",
    "prime_frame_caches",
    "prior_factors",
    "q_key",
    "q_random_walk_factor",
    "right_jacobian",
    "rodrigues",
    "rot_z",
    "so3_log",
    "torsion_factors",
    "torsion_key",
    "velocity_key",
]
