"""Every column name of ``pcc-recording/1`` and the constants the modules share, defined once.

The column families follow ``shared/recording-format.md`` (``frames.csv`` and the estimate CSV);
indices are 1-based, as in the files. Each family is a function of the segment, IMU, tendon or
body it names; the ``*_columns(n)`` forms list a family for a whole robot, in file order.
Nothing here imports from the rest of the package.
"""

from __future__ import annotations

__all__ = [
    "AXES",
    "DEFAULT_CALIBRATION_S",
    "FORMAT",
    "MIN_QUAT_NORM",
    "QUAT_AXES",
    "RAW_SENSORS",
    "T",
    "TIP",
    "VALID",
    "estimate_columns",
    "gt_drift",
    "gt_heading_disturbance",
    "gt_length",
    "gt_q",
    "gt_torsion",
    "gt_twist",
    "imu_diagnostic",
    "imu_quat",
    "imu_quat_columns",
    "imu_raw",
    "imu_raw_columns",
    "mc_position",
    "mc_quat",
    "est_drift",
    "est_drift_std",
    "est_length",
    "est_q",
    "est_q_std",
    "seg_diagnostic",
    "target_q",
    "tendon_length",
]

#: ``meta.json``'s ``format``.
FORMAT = "pcc-recording/1"
#: Time, s (frames.csv and estimates).
T = "t"
#: Quaternion component order, scalar first, in every name and file (conventions.md).
QUAT_AXES = "wxyz"
#: Cartesian axes of positions and raw vectors.
AXES = "xyz"
#: Raw sensor prefixes: gyro (rad/s), accelerometer (m/s^2), magnetometer (uT), sensor frame.
RAW_SENSORS = "gam"
#: Estimated last-segment tip in W, m.
TIP = ("tip_x", "tip_y", "tip_z")
#: Estimate rows: 1 where the frame was estimated, 0 where it was skipped (all values NaN).
VALID = "valid"

#: A quaternion shorter than this is "zero" (no orientation: bad input, or an occluded
#: motion-capture body); readers normalise all others.
MIN_QUAT_NORM = 1e-6
#: Straight, still calibration window at the start of live runs and control runs, s.
DEFAULT_CALIBRATION_S = 2.0


# --------------------------------------------------------------------------------------------
# frames.csv
# --------------------------------------------------------------------------------------------
def imu_quat(i: int) -> list[str]:
    """Reported orientation of IMU ``i``: ``imu{i}_qw .. imu{i}_qz``."""
    return [f"imu{i}_q{a}" for a in QUAT_AXES]


def imu_quat_columns(n: int) -> list[str]:
    """:func:`imu_quat` of IMUs 1..n, in order."""
    return [c for i in range(1, n + 1) for c in imu_quat(i)]


def imu_raw(i: int, sensor: str) -> list[str]:
    """Raw signals of IMU ``i``, ``sensor`` one of ``g``, ``a``, ``m``: ``imu{i}_gx`` .."""
    return [f"imu{i}_{sensor}{a}" for a in AXES]


def imu_raw_columns(n: int) -> list[str]:
    """Every raw column of IMUs 1..n: per IMU gyro, accelerometer, magnetometer."""
    return [c for i in range(1, n + 1) for s in RAW_SENSORS for c in imu_raw(i, s)]


def mc_position(body: str) -> list[str]:
    """Motion-capture position of ``body`` (``base``, ``seg1``..), m, in W."""
    return [f"mc_{body}_{a}" for a in AXES]


def mc_quat(body: str) -> list[str]:
    """Motion-capture orientation of ``body``, ``wxyz``, in W."""
    return [f"mc_{body}_q{a}" for a in QUAT_AXES]


def tendon_length(j: int) -> str:
    """Tendon (or wire, length sensor) ``j``'s reading, m."""
    return f"tendon{j}_length"


def target_q(i: int) -> list[str]:
    """Controller set-point of segment ``i``: ``target_seg{i}_dx, _dy``, rad."""
    return [f"target_seg{i}_d{a}" for a in "xy"]


def gt_q(i: int) -> list[str]:
    """Simulation truth ``q`` of segment ``i``, rad."""
    return [f"gt_seg{i}_d{a}" for a in "xy"]


def gt_drift(i: int) -> str:
    """Simulation truth drift of IMU ``i``, rad."""
    return f"gt_imu{i}_drift"


def gt_twist(i: int) -> str:
    """Simulation truth board twist of IMU ``i`` about the backbone, rad."""
    return f"gt_imu{i}_twist"


def gt_torsion(i: int) -> str:
    """Simulation truth torsion of segment ``i``, rad."""
    return f"gt_seg{i}_torsion"


def gt_length(i: int) -> str:
    """Simulation truth length of segment ``i``, m."""
    return f"gt_seg{i}_length"


def gt_heading_disturbance() -> str:
    """Simulation truth heading disturbance common to every IMU, rad."""
    return "gt_heading_disturbance"


# --------------------------------------------------------------------------------------------
# Estimates
# --------------------------------------------------------------------------------------------
def est_q(i: int) -> list[str]:
    """Estimated ``q`` of segment ``i``: ``seg{i}_dx, seg{i}_dy``, rad."""
    return [f"seg{i}_d{a}" for a in "xy"]


def est_q_std(i: int) -> list[str]:
    """Their standard deviations, rad."""
    return [f"seg{i}_d{a}_std" for a in "xy"]


def est_drift(i: int) -> str:
    """Estimated drift of IMU ``i``, rad."""
    return f"imu{i}_drift"


def est_drift_std(i: int) -> str:
    """Its standard deviation, rad."""
    return f"imu{i}_drift_std"


def est_length(i: int) -> str:
    """Estimated length of segment ``i``, m."""
    return f"seg{i}_length"


def imu_diagnostic(i: int, name: str) -> str:
    """A per-IMU diagnostic column of an estimator (``imu{i}_gated``, ``imu{i}_torsion``, ..)."""
    return f"imu{i}_{name}"


def seg_diagnostic(i: int, name: str) -> str:
    """A per-segment diagnostic column (``seg{i}_iterations``, ``seg{i}_converged``, ..)."""
    return f"seg{i}_{name}"


def estimate_columns(n: int) -> list[str]:
    """The required estimate columns for n segments, in order."""
    cols = [T, *[c for i in range(1, n + 1) for c in est_q(i)]]
    return [*cols, *[est_drift(i) for i in range(1, n + 1)], *TIP]
