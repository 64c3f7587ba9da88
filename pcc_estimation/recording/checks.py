"""What counts as bad input in a recording: the error type, the plausibility limits, the quaternion
faults and the columns the project reads (shared by the meta.json and frames.csv readers, the
ROS bag import and the live loop).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import schema
from ..errors import PccError
from ..schema import MIN_QUAT_NORM as _MIN_QUAT_NORM

if TYPE_CHECKING:
    from .meta import Meta


RECORDING_FILES = ("meta.json", "frames.csv")
#: Largest plausible magnitude of a number the project reads, by kind: ``"time"`` (s: a clock
#: in seconds since 1970 is 1.8e9) and ``"value"`` (everything else: quaternion components, m,
#: rad, rad/s, m/s^2, uT, Hz; squares stay far from overflow). Beyond it a value is bad input.
ABSURD = {"time": 1e10, "value": 1e6}
_IMU_QUAT = re.compile(r"^imu\d+_q[wxyz]$")
# The frames.csv columns the project reads (recording-format.md's table); others pass through.
_READ_COLUMNS = re.compile(
    r"^(t|imu\d+_[qgam][wxyz]|mc_\w+_(?:[xyz]|q[wxyz])|gt_\w+|target_\w+|tendon\d+_length)$"
)
# ... and longer than this are absurd: no sensor scale comes near it, so it is a corrupted value
# (a unit quaternion in any fixed-point or float encoding has a norm of order 1).
_MAX_QUAT_NORM = ABSURD["value"]
#: Why a quaternion is bad, by the codes :func:`quaternion_faults` returns (0: good).
QUAT_FAULTS = ("", "non-finite quaternion", "zero quaternion", "absurd quaternion (norm > 1e6)")


def quaternion_faults(quat: ArrayLike) -> NDArray[np.int8]:
    """Which quaternions are bad input, and why: the one check every reader of IMU reports uses.

    Parameters
    ----------
    quat : array_like, shape (..., 4)
        Quaternions as reported (any norm and hemisphere; readers normalise the good ones).

    Returns
    -------
    ndarray of int8, shape (...)
        0 for a usable quaternion, else an index into :data:`QUAT_FAULTS`: 1 a NaN or infinite
        component, 2 a norm below ``1e-6`` (BNO055 boards send zeros while fusion starts), 3 a
        norm above ``1e6``.
    """
    q = np.asarray(quat, dtype=float)
    # einsum does not warn on overflow: a 1e308 component squares to inf, which is absurd.
    sq = np.einsum("...i,...i->...", q, q)
    good = (sq >= _MIN_QUAT_NORM**2) & (sq <= _MAX_QUAT_NORM**2)  # False for NaN
    out = np.zeros(sq.shape, dtype=np.int8)
    if good.all():  # the live path: one cheap test per frame
        return out
    finite = np.isfinite(q).all(axis=-1)
    out[~good] = np.where(~finite, 1, np.where(sq < _MIN_QUAT_NORM**2, 2, 3))[~good]
    return out


def quaternions_good_single(quat: NDArray[np.float64]) -> bool:
    """:func:`quaternion_faults` of one frame's few reports (n, 4), as one flag: True when
    every report is usable. Scalar arithmetic: the live step calls it for every frame, where
    numpy's per-call overhead would cost more than the check."""
    lo, hi = _MIN_QUAT_NORM**2, _MAX_QUAT_NORM**2
    for w, x, y, z in quat.tolist():
        sq = w * w + x * x + y * y + z * z  # inf on overflow, NaN for NaN: both fail below
        if not lo <= sq <= hi:
            return False
    return True


class RecordingError(PccError, ValueError):
    """Bad input in a recording; ``str()`` is one line naming file, row and column.

    Also a ``ValueError``, as it was before :class:`~pcc_estimation.errors.PccError` existed.
    """


#: Motion-capture rigid bodies of the ``mc_`` columns: the base and the segment tips.
MC_BODY = re.compile(r"^(base|seg[1-9][0-9]*)$")
#: Motion-capture markers (position only, ``mc_{name}_x, y, z``): other identifiers.
MC_MARKER = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def check_body(name: str, n: int | None, what: str) -> None:
    """Raise :class:`RecordingError` unless ``name`` is a rigid body of an ``n``-segment robot
    (``base``, ``seg1``..``seg{n}``; any ``segN`` when ``n`` is None); ``what`` starts the
    message (the option or file it came from)."""
    if not MC_BODY.match(name):
        raise RecordingError(f"{what}: the body must be base or seg1, seg2, ..., got {name!r}")
    if n is not None and name != "base" and int(name[3:]) > n:
        raise RecordingError(f"{what}: body {name}: the robot has {n} segment(s)")


def read_column(column: str, meta: Meta | None = None) -> bool:
    """True if the project reads ``column`` of ``frames.csv`` (it must then hold numbers)."""
    if _READ_COLUMNS.match(column):
        return True
    return meta is not None and any(
        t.column == column for seg in meta.robot.segments for t in seg.tendons
    )


def absurd(values: NDArray[np.float64], kind: str = "value") -> NDArray[np.bool_]:
    """Where finite ``values`` are beyond :data:`ABSURD` for ``kind`` (``"time"``, ``"value"``)."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(values) & (np.abs(values) >= ABSURD[kind])


def imu_columns(i: int) -> list[str]:
    """Quaternion columns of IMU ``i`` (1-based), in ``w, x, y, z`` order."""
    return schema.imu_quat(i)
