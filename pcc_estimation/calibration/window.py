"""The straight-window calibration (seed section V-B, conventions.md "Calibration").

In the window ``t <= straight_until`` the robot is straight and drift-free, so IMU i truly has
orientation ``R_W_0 R_mount_i``; the left alignment ``A_i = R_W_0 R_mount_i mean(R~_i)^T`` maps
every later report into W: ``R~_W_imu_i(t) = A_i R~_i(t)``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import PccError
from ..model.so3 import log_so3, matrix_to_quat_wxyz, project_to_so3, quat_wxyz_to_matrix
from ..recording import QUAT_FAULTS, Recording, RecordingError, RobotSpec, quaternion_faults
from .mounting_types import MountingEstimate
from .tendons import TendonCalibration

if TYPE_CHECKING:  # gains builds on this module
    from .gains import GainFit

__all__ = [
    "MIN_WINDOW_FRAMES",
    "Calibration",
    "CalibrationError",
    "calibrate_window",
    "mean_rotation",
    "mocap_base",
    "orientation_sigma",
    "with_mountings",
]


class CalibrationError(PccError, ValueError):
    """A calibration that cannot be made from what was recorded (one line saying why)."""


#: The straight window must keep at least this many frames with a good report from every IMU
#: once bad reports are left out, or half of its frames if that is fewer: otherwise the
#: alignment would rest on a few samples of noise (or on none).
MIN_WINDOW_FRAMES = 10


@dataclass(frozen=True, eq=False)
class Calibration:
    """Everything an estimator needs to turn raw reports into world-frame IMU orientations.

    Attributes
    ----------
    R_W_0 : ndarray, shape (3, 3)
        Base orientation.
    R_mount : ndarray, shape (n, 3, 3)
        Board mountings ``R_Si_imu`` (``Si`` the frame at the IMU's arc fraction).
    imu_s : ndarray, shape (n,)
        IMU arc fractions.
    lengths : ndarray, shape (n,)
        Segment lengths, m.
    A : ndarray, shape (n, 3, 3)
        Left alignments ``A_i`` (IMU i's own reference into W).
    spread_deg : ndarray, shape (n,)
        RMS angle of the window's reports about their mean, deg: a quality figure (a robot that
        moved during the "straight" window shows up here).
    frames : int
        Number of frames the window held.
    """

    R_W_0: NDArray[np.float64]
    R_mount: NDArray[np.float64]
    imu_s: NDArray[np.float64]
    lengths: NDArray[np.float64]
    A: NDArray[np.float64]
    spread_deg: NDArray[np.float64]
    frames: int
    mounting: MountingEstimate | None = None  # set when the mounting was estimated, not declared
    tendons: TendonCalibration | None = None  # the tendons' zeros, where the robot has tendons
    gains: GainFit | None = None  # the tendons' gain fit, where one was made (.gains)

    @property
    def n(self) -> int:
        """Number of segments."""
        return len(self.lengths)

    def world_orientations(self, R_report: ArrayLike) -> NDArray[np.float64]:
        """Apply the alignment: ``A_i R~_i``.

        Parameters
        ----------
        R_report : array_like, shape (..., n, 3, 3)
            Raw reported orientations.

        Returns
        -------
        ndarray, shape (..., n, 3, 3)
            Drifting orientations in W, ``R~_W_imu_i``.
        """
        return self.A @ np.asarray(R_report, dtype=float)


def orientation_sigma(
    calibration: Calibration, sigma_deg: float | None = None, min_deg: float = 0.1
) -> NDArray[np.float64]:
    """Per-IMU orientation noise per axis, rad, shape (n,).

    ``sigma_deg`` if given; otherwise measured from the calibration window's scatter: its RMS
    angle over sqrt(3) (three independent axes), at least ``min_deg``.
    """
    if sigma_deg is not None:
        return np.full(calibration.n, np.radians(sigma_deg))
    per_axis = calibration.spread_deg / np.sqrt(3.0)
    return np.radians(np.maximum(per_axis, min_deg))


def mean_rotation(R: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Chordal L2 mean of rotations (as scipy's ``Rotation.mean``) and the RMS spread about it.

    Parameters
    ----------
    R : array_like, shape (k, 3, 3)

    Returns
    -------
    mean : ndarray, shape (3, 3)
    spread_deg : float
        RMS geodesic angle of the samples from the mean, deg.
    """
    # The chordal L2 mean is the rotation nearest (Frobenius) to the samples' arithmetic mean:
    # numpy's SVD, without loading scipy.spatial (0.5 s, which every pcc reprocess paid).
    R = np.asarray(R, dtype=float)
    mean = project_to_so3(R.mean(axis=0))
    spread = np.sqrt(np.mean(np.sum(log_so3(mean.T @ R) ** 2, axis=-1)))
    return mean, float(np.degrees(spread))


def calibrate_window(
    quat_wxyz: ArrayLike, robot: RobotSpec, R_W_0: ArrayLike | None = None
) -> Calibration:
    """Calibrate from reports taken while the robot is straight and drift-free.

    Parameters
    ----------
    quat_wxyz : array_like, shape (k, n, 4)
        Raw reports of the window (any norm and hemisphere). Frames with a bad report (zero,
        non-finite or absurd, :func:`~pcc_estimation.recording.quaternion_faults`) are left
        out; ``ValueError`` naming the IMUs if fewer than :data:`MIN_WINDOW_FRAMES` (or half the
        window) remain.
    robot : RobotSpec
        Geometry (lengths, IMU placement and mounting, base orientation).
    R_W_0 : array_like, shape (3, 3), optional
        Base orientation to use instead of the declared one (e.g. from motion capture).

    Returns
    -------
    Calibration
    """
    quat_wxyz = np.asarray(quat_wxyz, dtype=float)
    if quat_wxyz.ndim != 3 or quat_wxyz.shape[1:] != (robot.n, 4):
        raise ValueError(f"expected (frames, {robot.n}, 4) quaternions, got {quat_wxyz.shape}")
    if len(quat_wxyz) == 0:
        raise CalibrationError("empty calibration window")
    # Leave out whole frames with a bad report, as the recording reader does (skip_bad), so a
    # live calibration equals the one reprocessing computes from the recording.
    faults = quaternion_faults(quat_wxyz)
    good = ~faults.any(axis=1)
    need = min(MIN_WINDOW_FRAMES, (len(quat_wxyz) + 1) // 2)
    if good.sum() < need:
        bad = []
        for i in np.flatnonzero(faults.any(axis=0)):
            kinds = np.bincount(faults[:, i], minlength=len(QUAT_FAULTS))
            bad.append(
                f"imu{i + 1} {int(kinds[1:].sum())} ({QUAT_FAULTS[int(kinds[1:].argmax()) + 1]})"
            )
        raise CalibrationError(
            f"calibration window: {int(good.sum())} of {len(quat_wxyz)} frames have a good report "
            f"from every IMU, {need} needed; bad reports: {', '.join(bad)}"
        )
    quat_wxyz = quat_wxyz[good]
    R0 = robot.R_W_0 if R_W_0 is None else np.asarray(R_W_0, dtype=float)
    R_mount = robot.R_mount
    A = np.empty((robot.n, 3, 3))
    spread = np.empty(robot.n)
    for i in range(robot.n):
        mean, spread[i] = mean_rotation(quat_wxyz_to_matrix(quat_wxyz[:, i]))
        A[i] = R0 @ R_mount[i] @ mean.T
    return Calibration(
        R_W_0=R0,
        R_mount=R_mount,
        imu_s=robot.imu_s,
        lengths=robot.lengths,
        A=A,
        spread_deg=spread,
        frames=len(quat_wxyz),
    )


def mocap_base(recording: Recording, mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Mean ``mc_base`` orientation over ``mask``, (3, 3); a one-line error if there is none."""
    pose = recording.mc_pose("base")
    if pose is None:
        raise RecordingError(
            f"{recording.source}: the base orientation from motion capture needs mc_base_qw..qz "
            "columns, none found"
        )
    q = pose[1][mask]
    q = q[np.isfinite(q).all(axis=1)]
    if len(q) == 0:
        raise RecordingError(
            f"{recording.source}: column mc_base_qw: no valid motion-capture base pose "
            "in the calibration window"
        )
    return mean_rotation(quat_wxyz_to_matrix(q))[0]


def with_mountings(robot: RobotSpec, R_mount: ArrayLike) -> RobotSpec:
    """A copy of ``robot`` with the board mountings replaced, shape (n, 3, 3) in."""
    quats = matrix_to_quat_wxyz(np.asarray(R_mount, dtype=float))
    quats = quats * np.where(quats[:, :1] < 0, -1.0, 1.0)  # canonical, w >= 0, for the meta
    segments = tuple(
        replace(seg, imu_mount_wxyz=tuple(float(v) for v in quats[i]))
        for i, seg in enumerate(robot.segments)
    )
    return replace(robot, segments=segments)
