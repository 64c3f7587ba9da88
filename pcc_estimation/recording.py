"""Read, validate and write ``pcc-recording/1`` folders (``shared/recording-format.md``).

A recording is a folder with ``meta.json`` (geometry, rate, calibration windows) and ``frames.csv``
(one row per frame). :func:`read_recording` turns it into a typed :class:`Recording`; every problem
in the input raises :class:`RecordingError` with one line naming the file, the row and the column,
unless ``skip_bad=True``, in which case bad rows are kept in place (so outputs stay aligned with the
input), marked invalid, counted and described in :attr:`Recording.bad_rows`.

Only the columns the project reads (:func:`read_column`: ``t``, the IMU, motion-capture, truth,
target and tendon columns of the format) must hold numbers; every other column is carried
through untouched, text included. A number the project reads must also be plausible: finite and
below :data:`ABSURD` in magnitude for its kind (``1e308`` is bad input, not a value to square).
"""

from __future__ import annotations

import io
import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from . import schema
from .errors import PccError
from .kinematics import quat_wxyz_to_matrix
from .schema import FORMAT
from .schema import MIN_QUAT_NORM as _MIN_QUAT_NORM

__all__ = [
    "FORMAT",
    "RECORDING_FILES",
    "RecordingError",
    "TendonSpec",
    "SegmentSpec",
    "RobotSpec",
    "BendWindow",
    "CalibrationSpec",
    "Meta",
    "Recording",
    "read_meta",
    "read_recording",
    "write_recording",
    "imu_columns",
    "quaternion_faults",
    "QUAT_FAULTS",
    "read_column",
    "MC_BODY",
    "MC_MARKER",
    "check_body",
    "absurd",
    "ABSURD",
]

#: The files of a recording folder (what a writer replaces).
RECORDING_FILES = ("meta.json", "frames.csv")
# Rate check: the median frame interval may differ from 1/rate_hz by this fraction before the
# meta.json is called inconsistent with the CSV (live recordings jitter; a wrong rate is 2x off).
_RATE_TOLERANCE = 0.25
# Exact decimal-to-double parsing, so a live run is reproducible from its recording to the bit:
# pandas 3 does it by default (and deprecates the option); pandas 2's fast parser can be an ulp
# off.
_EXACT_FLOATS = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}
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


# --------------------------------------------------------------------------------------------
# meta.json
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TendonSpec:
    """One tendon of a segment (conventions.md, "Tendons")."""

    column: str  # frames.csv column with its length, m
    angle_deg: float  # angle in the segment base frame's xy-plane, deg
    radius: float  # distance from the backbone, m


@dataclass(frozen=True)
class SegmentSpec:
    """Geometry of one segment and its IMU."""

    length: float  # backbone length L, m
    imu_s: float = 1.0  # arc fraction of the IMU, in (0, 1]
    imu_mount_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # R_Si_imu
    tendons: tuple[TendonSpec, ...] = ()


@dataclass(frozen=True)
class RobotSpec:
    """Geometry of the whole chain."""

    segments: tuple[SegmentSpec, ...]
    base_orientation_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # R_W_0

    @property
    def n(self) -> int:
        """Number of segments (and IMUs)."""
        return len(self.segments)

    @property
    def lengths(self) -> NDArray[np.float64]:
        """Segment lengths, shape (n,), m."""
        return np.array([s.length for s in self.segments])

    @property
    def total_length(self) -> float:
        """Sum of segment lengths, m."""
        return float(self.lengths.sum())

    @property
    def imu_s(self) -> NDArray[np.float64]:
        """IMU arc fractions, shape (n,)."""
        return np.array([s.imu_s for s in self.segments])

    @property
    def R_W_0(self) -> NDArray[np.float64]:
        """Base orientation, shape (3, 3)."""
        return quat_wxyz_to_matrix(self.base_orientation_wxyz)

    @property
    def R_mount(self) -> NDArray[np.float64]:
        """Board mountings ``R_Si_imu``, shape (n, 3, 3)."""
        return quat_wxyz_to_matrix(np.array([s.imu_mount_wxyz for s in self.segments]))


@dataclass(frozen=True)
class BendWindow:
    """A window ``start < t <= end`` of bends in a known plane (``calibration.bends``)."""

    start: float  # s
    end: float  # s
    plane_deg: float  # azimuth of the bending plane in each segment's base frame, deg


@dataclass(frozen=True)
class CalibrationSpec:
    """Calibration windows of a recording."""

    straight_until: float  # frames with t <= this are straight and drift-free, s
    bends: tuple[BendWindow, ...] = ()
    mocap_until: float | None = None  # s; mc_seg{i} bodies valid up to here


@dataclass(frozen=True)
class Meta:
    """Contents of ``meta.json``. Unknown keys are kept in ``extra`` and written back."""

    rate_hz: float  # nominal frame rate, Hz
    robot: RobotSpec
    calibration: CalibrationSpec
    name: str = ""
    units: dict[str, str] = field(
        default_factory=lambda: {"length": "m", "angle": "rad", "time": "s"}
    )
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary in the ``pcc-recording/1`` layout."""
        segs = []
        for s in self.robot.segments:
            d: dict[str, Any] = {
                "length": s.length,
                "imu_s": s.imu_s,
                "imu_mount_wxyz": list(s.imu_mount_wxyz),
            }
            if s.tendons:
                d["tendons"] = [
                    {"column": t.column, "angle_deg": t.angle_deg, "radius": t.radius}
                    for t in s.tendons
                ]
            segs.append(d)
        cal = self.calibration
        out: dict[str, Any] = {
            "format": FORMAT,
            "name": self.name,
            "rate_hz": self.rate_hz,
            "robot": {
                "base_orientation_wxyz": list(self.robot.base_orientation_wxyz),
                "segments": segs,
            },
            "calibration": {
                "straight_until": cal.straight_until,
                "bends": [
                    {"from": b.start, "to": b.end, "plane_deg": b.plane_deg} for b in cal.bends
                ],
                "mocap_until": cal.mocap_until,
            },
            "units": dict(self.units),
        }
        # Unknown keys are carried through, but never over the ones this format defines.
        out.update({k: v for k, v in self.extra.items() if k not in out})
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "meta.json") -> Meta:
        """Parse and validate a ``meta.json`` dictionary; errors name ``source`` and the key."""
        return _parse_meta(d, source)


def _err(source: str, msg: str) -> RecordingError:
    return RecordingError(f"{source}: {msg}")


def _show(x: Any) -> str:
    """``repr`` of a JSON value for a message, cut to one short line."""
    text = repr(x)
    return text if len(text) <= 40 else text[:37] + "..."


def _number(x: Any, source: str, key: str, positive: bool = False, kind: str = "value") -> float:
    try:
        ok = not isinstance(x, bool) and isinstance(x, int | float) and math.isfinite(x)
    except OverflowError:  # an integer too large for a float
        ok = False
    if not ok:
        raise _err(source, f"{key} must be a finite number, got {_show(x)}")
    if abs(x) >= ABSURD[kind]:
        raise _err(source, f"{key} = {x:g} is absurd (|{key}| must be below {ABSURD[kind]:g})")
    if positive and x <= 0:
        raise _err(source, f"{key} must be positive, got {x!r}")
    return float(x)


def _list(x: Any, source: str, key: str) -> list[Any]:
    """An optional list (absent or null: empty)."""
    if x is None:
        return []
    if not isinstance(x, list):
        raise _err(source, f"{key} must be a list, got {_show(x)}")
    return x


def _quat(x: Any, source: str, key: str) -> tuple[float, float, float, float]:
    if not isinstance(x, list | tuple) or len(x) != 4:
        raise _err(source, f"{key} must be a list of 4 numbers (w, x, y, z), got {x!r}")
    vals = tuple(_number(v, source, key) for v in x)
    norm = math.sqrt(sum(v * v for v in vals))
    if norm < _MIN_QUAT_NORM:
        raise _err(source, f"{key} is a zero quaternion")
    return tuple(v / norm for v in vals)  # type: ignore[return-value]


def _parse_meta(d: Any, source: str) -> Meta:
    if not isinstance(d, dict):
        raise _err(source, "top level must be a JSON object")
    fmt = d.get("format")
    if fmt != FORMAT:
        raise _err(source, f"format must be {FORMAT!r}, got {_show(fmt)}")
    name = d.get("name", "")
    if not isinstance(name, str):
        raise _err(source, f"name must be a string, got {_show(name)}")
    known = {"format", "name", "rate_hz", "robot", "calibration", "units"}
    if "rate_hz" not in d:
        raise _err(source, "missing key rate_hz")
    rate = _number(d["rate_hz"], source, "rate_hz", positive=True)
    robot = d.get("robot")
    if not isinstance(robot, dict):
        raise _err(source, "missing object robot")
    segs_in = robot.get("segments")
    if not isinstance(segs_in, list) or not segs_in:
        raise _err(source, "robot.segments must be a non-empty list")
    segs = []
    for i, s in enumerate(segs_in, start=1):
        key = f"robot.segments[{i - 1}]"
        if not isinstance(s, dict) or "length" not in s:
            raise _err(source, f"{key} must be an object with a length")
        length = _number(s["length"], source, f"{key}.length", positive=True)
        imu_s = _number(s.get("imu_s", 1.0), source, f"{key}.imu_s")
        if not 0.0 < imu_s <= 1.0:
            raise _err(source, f"{key}.imu_s must be in (0, 1], got {imu_s}")
        mount = _quat(s.get("imu_mount_wxyz", [1, 0, 0, 0]), source, f"{key}.imu_mount_wxyz")
        tendons = []
        for j, t in enumerate(_list(s.get("tendons"), source, f"{key}.tendons")):
            tkey = f"{key}.tendons[{j}]"
            if not isinstance(t, dict) or not isinstance(t.get("column"), str):
                raise _err(source, f"{tkey} must be an object with a column name")
            _unsupported_routing(t, i, source, tkey)
            tendons.append(
                TendonSpec(
                    column=t["column"],
                    angle_deg=_number(t.get("angle_deg"), source, f"{tkey}.angle_deg"),
                    radius=_number(t.get("radius"), source, f"{tkey}.radius", positive=True),
                )
            )
        segs.append(SegmentSpec(length, imu_s, mount, tuple(tendons)))
    base = _quat(
        robot.get("base_orientation_wxyz", [1, 0, 0, 0]), source, "robot.base_orientation_wxyz"
    )
    cal = d.get("calibration")
    if not isinstance(cal, dict) or "straight_until" not in cal:
        raise _err(source, "missing calibration.straight_until")
    straight = _number(cal["straight_until"], source, "calibration.straight_until", kind="time")
    bends = []
    for j, b in enumerate(_list(cal.get("bends"), source, "calibration.bends")):
        bkey = f"calibration.bends[{j}]"
        if not isinstance(b, dict):
            raise _err(source, f"{bkey} must be an object")
        start = _number(b.get("from"), source, f"{bkey}.from", kind="time")
        end = _number(b.get("to"), source, f"{bkey}.to", kind="time")
        if end <= start:
            raise _err(source, f"{bkey}: 'to' ({end}) must be after 'from' ({start})")
        bends.append(
            BendWindow(start, end, _number(b.get("plane_deg"), source, f"{bkey}.plane_deg"))
        )
    mocap_until = cal.get("mocap_until")
    if mocap_until is not None:
        mocap_until = _number(mocap_until, source, "calibration.mocap_until", kind="time")
    units = d.get("units") or {"length": "m", "angle": "rad", "time": "s"}
    if not isinstance(units, dict) or not all(isinstance(v, str) for v in units.values()):
        raise _err(source, f"units must be an object of strings, got {_show(units)}")
    return Meta(
        rate_hz=rate,
        robot=RobotSpec(tuple(segs), base),
        calibration=CalibrationSpec(straight, tuple(bends), mocap_until),
        name=name,
        units=dict(units),
        extra={k: v for k, v in d.items() if k not in known},
    )


def _unsupported_routing(t: dict[str, Any], segment: int, source: str, key: str) -> None:
    """``from_segment`` and ``gain`` (recording-format.md) are read but only their defaults are
    modelled: anything else would silently give wrong lengths, so it is refused."""
    if "from_segment" in t:
        a = t["from_segment"]
        if isinstance(a, bool) or not isinstance(a, int) or not 1 <= a <= segment:
            raise _err(source, f"{key}.from_segment must be an integer in 1..{segment}, got {a!r}")
        if a != segment:
            raise _err(
                source,
                f"{key}.from_segment = {a}: tendons routed over several segments are not "
                "supported by this version",
            )
    if "gain" in t and _number(t["gain"], source, f"{key}.gain") != 1.0:
        raise _err(source, f"{key}.gain = {t['gain']!r}: only gain 1 is supported by this version")


def read_meta(path: str | Path) -> Meta:
    """Read and validate ``meta.json`` (a folder or the file itself)."""
    path = Path(path)
    if path.is_dir():
        path = path / "meta.json"
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    try:
        d = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as e:
        raise RecordingError(f"{path}: not UTF-8 text ({_decode_problem(e)})") from None
    except json.JSONDecodeError as e:
        where = f"line {e.lineno}, column {e.colno}"
        raise RecordingError(f"{path}: not valid JSON ({where}: {e.msg})") from None
    except RecursionError:
        raise RecordingError(f"{path}: not valid JSON (nested too deeply)") from None
    return _parse_meta(d, str(path))


def _decode_problem(e: UnicodeDecodeError) -> str:
    bad = e.object[e.start : e.start + 1].hex()
    hint = " (UTF-16? save it as UTF-8)" if e.object[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
    return f"byte 0x{bad} at offset {e.start}{hint}"


# --------------------------------------------------------------------------------------------
# frames.csv
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BadRow:
    """One row that failed validation (kept in place, marked invalid, with ``skip_bad``)."""

    row: int  # 1-based data row (the CSV line is row + 1)
    column: str
    reason: str

    def __str__(self) -> str:
        return f"row {self.row} (line {self.row + 1}), column {self.column}: {self.reason}"


@dataclass(frozen=True, eq=False)
class Recording:
    """A validated recording.

    Attributes
    ----------
    meta : Meta
        Geometry, rate and calibration windows.
    t : ndarray, shape (frames,)
        Time, s.
    quat_wxyz : ndarray, shape (frames, n, 4)
        Orientation each IMU reports in its own reference, normalised, uncalibrated. NaN in
        invalid rows.
    frames : pandas.DataFrame
        Every column of ``frames.csv`` (numeric; blank cells NaN), one row per frame.
    valid : ndarray of bool, shape (frames,)
        False for rows skipped as bad.
    bad_rows : tuple of BadRow
        Why each invalid row was skipped (first problem per row).
    source : str
        Where it was read from (for messages).
    meta_source : str
        Where its meta.json was read from (for messages about what the meta declares).
    """

    meta: Meta
    t: NDArray[np.float64]
    quat_wxyz: NDArray[np.float64]
    frames: pd.DataFrame
    valid: NDArray[np.bool_]
    bad_rows: tuple[BadRow, ...] = ()
    source: str = "<memory>"
    notes: tuple[str, ...] = ()  # things the reader fixed up and wants reported
    meta_source: str = "meta.json"

    @property
    def n(self) -> int:
        """Number of segments."""
        return self.meta.robot.n

    def __len__(self) -> int:
        return len(self.t)

    @property
    def robot(self) -> RobotSpec:
        """Shortcut for ``meta.robot``."""
        return self.meta.robot

    def R_imu(self) -> NDArray[np.float64]:
        """Reported IMU orientations as matrices, shape (frames, n, 3, 3); NaN where invalid."""
        out = np.full(self.quat_wxyz.shape[:-1] + (3, 3), np.nan)
        out[self.valid] = quat_wxyz_to_matrix(self.quat_wxyz[self.valid])
        return out

    def has(self, *columns: str) -> bool:
        """True if every named column is present."""
        return all(c in self.frames.columns for c in columns)

    def gt_q(self) -> NDArray[np.float64] | None:
        """Truth configuration ``(frames, n, 2)`` from ``gt_seg{i}_dx, _dy``, or None."""
        cols = [c for i in range(1, self.n + 1) for c in schema.gt_q(i)]
        if not self.has(*cols):
            return None
        return self.frames[cols].to_numpy(float).reshape(len(self), self.n, 2)

    def gt_drift(self) -> NDArray[np.float64] | None:
        """Truth drift angles ``(frames, n)`` from ``gt_imu{i}_drift``, rad, or None."""
        cols = [schema.gt_drift(i) for i in range(1, self.n + 1)]
        if not self.has(*cols):
            return None
        return self.frames[cols].to_numpy(float)

    def mc_pose(self, body: str) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """Motion-capture pose of ``body`` (``base``, ``seg1``..): positions (frames, 3), m, and
        unit ``quat_wxyz`` (frames, 4); NaN where occluded (blank or zero quaternion). None if the
        columns are absent."""
        pcols, qcols = schema.mc_position(body), schema.mc_quat(body)
        if not self.has(*pcols, *qcols):
            return None
        p = self.frames[pcols].to_numpy(float, copy=True)
        quat = self.frames[qcols].to_numpy(float)
        norm = np.linalg.norm(quat, axis=1)
        # Exporters write zeros or blanks when a body is lost: both become NaN (occluded).
        lost = ~np.isfinite(norm) | (norm < _MIN_QUAT_NORM)
        with np.errstate(invalid="ignore", divide="ignore"):
            quat = quat / norm[:, None]
        quat[lost] = np.nan
        p[lost] = np.nan
        return p, quat

    @property
    def tendon_columns(self) -> list[str]:
        """The meta's tendon columns, segment by segment (empty without tendons)."""
        return [t.column for seg in self.robot.segments for t in seg.tendons]

    def tendon_lengths(self) -> NDArray[np.float64] | None:
        """Tendon lengths (frames, m) in :attr:`tendon_columns` order, m, or None without."""
        cols = self.tendon_columns
        if not cols:
            return None
        return self.frames[cols].to_numpy(float)

    @property
    def calibration_mask(self) -> NDArray[np.bool_]:
        """Valid frames of the straight calibration window, shape (frames,)."""
        return self.valid & (self.t <= self.meta.calibration.straight_until)

    @classmethod
    def from_frames(
        cls,
        meta: Meta,
        frames: pd.DataFrame,
        *,
        skip_bad: bool = False,
        source: str = "<memory>",
    ) -> Recording:
        """Validate a frame table against ``meta`` and build a recording.

        Parameters
        ----------
        meta : Meta
        frames : pandas.DataFrame
            Columns as in ``frames.csv``. Cells may be strings (as read); they are converted.
        skip_bad : bool
            Keep bad rows as invalid instead of raising on the first.
        source : str
            File name used in messages.
        """
        return _validate(meta, frames, skip_bad, source)


def _validate(meta: Meta, raw: pd.DataFrame, skip_bad: bool, source: str) -> Recording:
    n = meta.robot.n
    columns = list(raw.columns)
    required = ["t"] + [c for i in range(1, n + 1) for c in imu_columns(i)]
    missing = [c for c in required if c not in columns]
    if missing:
        raise _err(
            source,
            f"missing column {missing[0]}"
            + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""),
        )
    extra_imu = schema.imu_quat(n + 1)[0]
    if extra_imu in columns:
        raise _err(source, f"has column {extra_imu} but meta.json declares {n} segments")
    for seg_i, seg in enumerate(meta.robot.segments, start=1):
        for tnd in seg.tendons:
            if tnd.column not in columns:
                raise _err(
                    source,
                    f"missing column {tnd.column} (a tendon of segment {seg_i} in meta.json)",
                )
    if len(raw) == 0:
        raise _err(source, "no frames")

    frames = raw.copy()
    bad: dict[int, BadRow] = {}  # 0-based row -> first problem

    def mark(rows: NDArray[np.intp], column: str, reason_of) -> None:
        for r in rows:
            r = int(r)
            if r not in bad:
                bad[r] = BadRow(r + 1, column, reason_of(r))
                if not skip_bad:
                    raise _err(source, str(bad[r]))

    # Cells of the columns the project reads: numbers, and plausible ones; first problem in row
    # order wins. Other columns are carried through as they are.
    issues: list[tuple[int, str, str]] = []
    for c in columns:
        if not read_column(c, meta):
            continue
        col = frames[c]
        if not pd.api.types.is_numeric_dtype(col) or pd.api.types.is_bool_dtype(col):
            num = pd.to_numeric(col, errors="coerce")
            txt = col.astype(str).str.strip()
            blank = col.isna() | (txt == "")
            wrong = np.flatnonzero((num.isna() & ~blank).to_numpy())
            for r in wrong:
                issues.append((int(r), c, f"not a number ({str(col.iloc[r])[:40]!r})"))
            frames[c] = col = num.astype(float)
        if _IMU_QUAT.match(c):
            continue  # a report is judged whole, by quaternion_faults, as the live loop does
        kind = "time" if c == "t" else "value"
        values = col.to_numpy(float)
        for r in np.flatnonzero(absurd(values, kind)):
            issues.append(
                (int(r), c, f"absurd value {values[r]:g} (|x| must be below {ABSURD[kind]:g})")
            )
    for r, c, reason in sorted(issues):
        mark(np.array([r]), c, lambda _r, reason=reason: reason)

    t = frames["t"].to_numpy(float)
    mark(np.flatnonzero(~np.isfinite(t)), "t", lambda r: "missing or non-finite time")
    quat = np.empty((len(frames), n, 4))
    for i in range(1, n + 1):
        cols = imu_columns(i)
        qi = frames[cols].to_numpy(float)
        faults = quaternion_faults(qi)
        for r in np.flatnonzero(faults):
            if faults[r] == 1:
                col = cols[int(np.flatnonzero(~np.isfinite(qi[r]))[0])]
                mark(np.array([r]), col, lambda _r: "NaN or empty quaternion component")
            else:  # zero: the report as a whole; absurd: its largest component
                col = cols[int(np.argmax(np.abs(qi[r])))] if faults[r] == 3 else cols[0]
                mark(np.array([r]), col, lambda _r, f=faults[r]: QUAT_FAULTS[f])
        qi = np.where(faults[:, None] == 0, qi, np.nan)
        quat[:, i - 1] = qi / np.linalg.norm(qi, axis=1)[:, None]
    # Strictly increasing time over the rows kept so far.
    ok = np.array([r not in bad for r in range(len(frames))])
    last = -np.inf
    for r in np.flatnonzero(ok):
        if t[r] <= last:
            mark(
                np.array([r]),
                "t",
                lambda _r, tr=float(t[r]), lt=float(last): (
                    f"time {tr!r} is not after the previous {lt!r}"
                ),
            )
        else:
            last = t[r]
    valid = np.array([r not in bad for r in range(len(frames))])
    quat[~valid] = np.nan

    tv = t[valid]
    if len(tv) >= 3:
        dt = float(np.median(np.diff(tv)))
        expected = 1.0 / meta.rate_hz
        if abs(dt - expected) > _RATE_TOLERANCE * expected:
            raise _err(
                source,
                f"column t: median frame interval {dt:.6g} s disagrees with meta.json rate_hz "
                f"{meta.rate_hz:g} (expected {expected:.6g} s)",
            )
    if not np.any(tv <= meta.calibration.straight_until):
        raise _err(
            source,
            f"no valid frame at t <= calibration.straight_until "
            f"({meta.calibration.straight_until} s) in meta.json: nothing to calibrate from",
        )
    return Recording(
        meta=meta,
        t=t,
        quat_wxyz=quat,
        frames=frames,
        valid=valid,
        bad_rows=tuple(bad[r] for r in sorted(bad)),
        source=source,
    )


def read_recording(path: str | Path, *, skip_bad: bool = False) -> Recording:
    """Read and validate a ``pcc-recording/1`` folder.

    Parameters
    ----------
    path : str or Path
        The recording folder (holding ``meta.json`` and ``frames.csv``).
    skip_bad : bool
        Keep bad rows as invalid (NaN quaternions, ``valid = False``) and list them in
        ``bad_rows`` instead of raising on the first.

    Raises
    ------
    RecordingError
        One line naming the file, row and column of the first problem.
    """
    path = Path(path)
    if not path.is_dir():
        raise RecordingError(f"{path}: not a recording folder (expected meta.json and frames.csv)")
    meta = read_meta(path)
    csv = path / "frames.csv"
    if not csv.exists():
        raise RecordingError(f"{csv}: no such file")
    source: Any = csv
    notes: tuple[str, ...] = ()
    with open(csv, "rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - 1))
        complete = size == 0 or fh.read(1) == b"\n"
    if not complete:
        # A recorder stopped by a crash or Ctrl-C can leave half a line: drop that one line.
        data = csv.read_bytes()
        cut = data.rfind(b"\n") + 1
        source = io.BytesIO(data[:cut])
        notes = (f"{csv}: last line incomplete (recording cut short), ignored",)
    try:
        # Read every cell as text first would be slow on long recordings; pandas infers numeric
        # columns and leaves the others as object, which _validate converts and checks.
        raw = pd.read_csv(source, skipinitialspace=True, low_memory=False, **_EXACT_FLOATS)
    except pd.errors.ParserError as e:
        raise RecordingError(f"{csv}: malformed CSV ({str(e).strip().splitlines()[-1]})") from None
    except pd.errors.EmptyDataError:
        raise RecordingError(f"{csv}: empty file") from None
    except UnicodeDecodeError as e:
        raise RecordingError(f"{csv}: not UTF-8 text ({_decode_problem(e)})") from None
    raw.columns = [str(c).strip() for c in raw.columns]
    rec = _validate(meta, raw, skip_bad, str(csv))
    return replace(rec, notes=notes, meta_source=str(path / "meta.json"))


def write_recording(
    path: str | Path,
    meta: Meta,
    frames: pd.DataFrame,
    float_format: str = "%.12g",
    *,
    force: bool = False,
) -> Path:
    """Write ``meta.json`` and ``frames.csv`` into folder ``path`` (created if needed).

    Parameters
    ----------
    path : str or Path
        Recording folder; an existing non-empty one is refused unless ``force``
        (:func:`~pcc_estimation.output.check_output`).
    meta : Meta
    frames : pandas.DataFrame
        Columns as in ``frames.csv``; ``t`` first is conventional.
    float_format : str
        printf format for floats (12 significant digits keep quaternions exact to ~1e-12).
    force : bool
        Replace the files of an existing recording there.

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    OutputError
        ``path`` exists and is not empty, and ``force`` is not given.

    Both files are written atomically (:func:`~pcc_estimation.output.atomic_path`), and only
    once both are complete: a failure while writing either leaves the old recording as it was.
    """
    from .output import atomic_path, check_output

    path = check_output(path, force=force, writes=RECORDING_FILES)
    path.mkdir(parents=True, exist_ok=True)
    with atomic_path(path / "meta.json") as tmp_meta, atomic_path(path / "frames.csv") as tmp_csv:
        tmp_meta.write_text(json.dumps(meta.to_dict(), indent=2) + "\n")
        frames.to_csv(tmp_csv, index=False, float_format=float_format)
    return path
