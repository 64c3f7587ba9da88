"""Old import path of the model's maths, kept for one release: use :mod:`pcc_estimation.model`.

``pcc_estimation.kinematics.X`` is the same object as in :mod:`~pcc_estimation.model.so3`,
:mod:`~pcc_estimation.model.pcc` or :mod:`~pcc_estimation.model.tendons`; ``drift_rotation`` is
:func:`~pcc_estimation.model.so3.rot_z` and ``sinc_cosc_single`` the first three of
:func:`~pcc_estimation.model.so3.coefficients_single`.
"""

from __future__ import annotations

from .model.pcc import (
    ChainPose,
    backbone_points,
    bending_axis,
    chain_tip_single,
    forward_kinematics,
    imu_orientations,
    rotation_to_q,
    segment_pose_single,
    segment_rotation,
    segment_rotation_jacobian,
    segment_translation,
    segment_translation_jacobian,
)
from .model.so3 import (
    E_Z,
    coefficients_single,
    exp_so3,
    log_so3,
    matrix_to_quat_wxyz,
    project_to_so3,
    quat_wxyz_to_matrix,
    quat_wxyz_to_matrix_single,
    skew,
)
from .model.so3 import rot_z as drift_rotation
from .model.tendons import q_from_tendon_lengths, tendon_lengths, tendon_matrix

__all__ = [
    "E_Z",
    "skew",
    "exp_so3",
    "log_so3",
    "project_to_so3",
    "quat_wxyz_to_matrix",
    "matrix_to_quat_wxyz",
    "segment_rotation",
    "segment_translation",
    "segment_rotation_jacobian",
    "segment_translation_jacobian",
    "bending_axis",
    "rotation_to_q",
    "ChainPose",
    "forward_kinematics",
    "chain_tip_single",
    "segment_pose_single",
    "sinc_cosc_single",
    "imu_orientations",
    "backbone_points",
    "drift_rotation",
    "tendon_matrix",
    "tendon_lengths",
    "q_from_tendon_lengths",
    "quat_wxyz_to_matrix_single",
]


def sinc_cosc_single(d2: float) -> tuple[float, float, float]:
    """``sin D / D``, ``(1 - cos D) / D^2`` and ``cos D`` from ``D^2`` (old name)."""
    return coefficients_single(d2)[:3]
