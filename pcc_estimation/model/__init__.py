"""The model: pure numpy maths of the project, one module per concept (conventions.md).

- :mod:`.so3`: rotations (series coefficients, Exp, Log, Jacobians, ``Exp(angle e_z)``,
  quaternions, angle wrapping);
- :mod:`.pcc`: one PCC segment and chains of them, with Jacobians;
- :mod:`.tendons`: the tendon map ``l = L + B q``;
- :mod:`.imu`: the IMU measurement model (relative readings, drift removal, the residual with its
  Jacobians that the EKF and the GTSAM factors share).

Batch forms (broadcasting over leading axes) and single forms (``_single``: one frame in scalar
arithmetic, for the hot paths) stand side by side and are tested equal. Nothing here imports
from the rest of the package.
"""

from . import imu, pcc, so3, tendons

__all__ = ["imu", "pcc", "so3", "tendons"]
