"""``frames.csv``: the validated :class:`Recording`, and reading and writing whole recording
folders.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import schema
from ..model.so3 import quat_wxyz_to_matrix
from ..schema import MIN_QUAT_NORM as _MIN_QUAT_NORM
from .checks import (
    _IMU_QUAT,
    ABSURD,
    QUAT_FAULTS,
    RECORDING_FILES,
    RecordingError,
    absurd,
    imu_columns,
    quaternion_faults,
    read_column,
)
from .meta import Meta, RobotSpec, _decode_problem, _err, read_meta

# Rate check: the median frame interval may differ from 1/rate_hz by this fraction before the
# meta.json is called inconsistent with the CSV (live recordings jitter; a wrong rate is 2x off).
_RATE_TOLERANCE = 0.25
# Exact decimal-to-double parsing, so a live run is reproducible from its recording to the bit:
# pandas 3 does it by default (and deprecates the option); pandas 2's fast parser can be an ulp
# off.
_EXACT_FLOATS = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}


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
        return mc_pose(self.frames, body)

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


def mc_pose(
    frames: pd.DataFrame, body: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Motion-capture pose of ``body`` in a frame table (:meth:`Recording.mc_pose`).

    Parameters
    ----------
    frames : pandas.DataFrame
        Numeric ``mc_{body}_x..z`` (m, W) and ``mc_{body}_qw..qz`` columns.
    body : str
        ``base``, ``seg1``, ...

    Returns
    -------
    (ndarray, ndarray) or None
        Positions (frames, 3), m, in W, and unit ``quat_wxyz`` (frames, 4); both NaN where
        occluded (blank or zero quaternion). None if the columns are absent.
    """
    pcols, qcols = schema.mc_position(body), schema.mc_quat(body)
    if not all(c in frames.columns for c in pcols + qcols):
        return None
    p = frames[pcols].to_numpy(float, copy=True)
    quat = frames[qcols].to_numpy(float)
    norm = np.linalg.norm(quat, axis=1)
    # Exporters write zeros or blanks when a body is lost: both become NaN (occluded).
    lost = ~np.isfinite(norm) | (norm < _MIN_QUAT_NORM)
    with np.errstate(invalid="ignore", divide="ignore"):
        quat = quat / norm[:, None]
    quat[lost] = np.nan
    p[lost] = np.nan
    return p, quat


class _BadRows:
    """The first problem of each bad row, in the order found; raises on the first unless
    ``skip_bad`` (then the row is kept in place and marked invalid).

    ``offset`` is the number of data rows before these (a chunk of a longer file: rows are
    named by their place in the file). ``stage`` is set by each check as it runs (the order of
    :func:`_validate`), so that a reader of chunks can tell which of its chunks' first
    problems the reader of the whole file would have met first (``first_stage``)."""

    def __init__(self, skip_bad: bool, source: str, offset: int = 0) -> None:
        self.skip_bad = skip_bad
        self.source = source
        self.offset = offset
        self.rows: dict[int, BadRow] = {}  # 0-based row of these -> first problem
        self.stage = 0
        self.first_stage: int | None = None  # the stage of the first problem found

    def mark(self, rows: NDArray[np.intp], column: str, reason_of: Callable[[int], str]) -> None:
        """Record ``reason_of(r)`` for each row ``r`` that has no problem yet."""
        for r in rows:
            r = int(r)
            if r not in self.rows:
                self.rows[r] = BadRow(self.offset + r + 1, column, reason_of(r))
                if self.first_stage is None:
                    self.first_stage = self.stage
                if not self.skip_bad:
                    raise _err(self.source, str(self.rows[r]))

    def good(self, n_rows: int) -> NDArray[np.bool_]:
        """Rows without a problem so far, shape (n_rows,)."""
        return np.array([r not in self.rows for r in range(n_rows)])


def _validate(meta: Meta, raw: pd.DataFrame, skip_bad: bool, source: str) -> Recording:
    """The checks of :meth:`Recording.from_frames`, in order: columns, cells, quaternions, time,
    then the rate and the calibration window over the valid rows."""
    _check_columns(meta, raw, source)
    bad = _BadRows(skip_bad, source)
    rec, _ = _validate_rows(meta, raw, bad)
    _check_rate_and_calibration(meta, rec.t[rec.valid], source)
    return rec


def _validate_rows(
    meta: Meta, raw: pd.DataFrame, bad: _BadRows, last_t: float = -np.inf
) -> tuple[Recording, float]:
    """The row checks of :func:`_validate` (cells, quaternions, time order after ``last_t``,
    the last valid time before these rows, s), each a stage of ``bad`` (0: cells, 1: time,
    1 + i: IMU i's quaternions, n + 2: time order).

    Returns the rows as a recording (bad rows invalid) and the last valid time, s."""
    n = meta.robot.n
    frames = raw.copy()
    _check_cells(meta.robot, frames, bad)
    t = frames[schema.T].to_numpy(float)
    bad.stage = 1
    bad.mark(np.flatnonzero(~np.isfinite(t)), schema.T, lambda r: "missing or non-finite time")
    quat = _read_quaternions(frames, n, bad)
    bad.stage = n + 2
    last_t = _check_time_order(t, bad, last_t)
    valid = bad.good(len(frames))
    quat[~valid] = np.nan
    rec = Recording(
        meta=meta,
        t=t,
        quat_wxyz=quat,
        frames=frames,
        valid=valid,
        bad_rows=tuple(bad.rows[r] for r in sorted(bad.rows)),
        source=bad.source,
    )
    return rec, last_t


def _check_columns(meta: Meta, raw: pd.DataFrame, source: str) -> None:
    """The columns the meta.json calls for are there (and no IMU beyond them), with frames."""
    n = meta.robot.n
    columns = list(raw.columns)
    required = [schema.T] + [c for i in range(1, n + 1) for c in imu_columns(i)]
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


def _check_cells(robot: RobotSpec, frames: pd.DataFrame, bad: _BadRows) -> None:
    """Cells of the columns the project reads (``robot``'s tendons included) become floats and
    must be plausible numbers; the first problem in row order wins. Other columns are carried
    through as they are."""
    issues: list[tuple[int, str, str]] = []
    tendons = {t.column for t in robot.tendons}
    for c in list(frames.columns):
        if not (read_column(c) or c in tendons):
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
        kind = "time" if c == schema.T else "value"
        values = col.to_numpy(float)
        for r in np.flatnonzero(absurd(values, kind)):
            issues.append(
                (int(r), c, f"absurd value {values[r]:g} (|x| must be below {ABSURD[kind]:g})")
            )
    for r, c, reason in sorted(issues):
        bad.mark(np.array([r]), c, lambda _r, reason=reason: reason)


def _read_quaternions(frames: pd.DataFrame, n: int, bad: _BadRows) -> NDArray[np.float64]:
    """Unit IMU quaternions, shape (frames, n, 4); NaN where a report is bad (marked)."""
    quat = np.empty((len(frames), n, 4))
    for i in range(1, n + 1):
        bad.stage = 1 + i
        cols = imu_columns(i)
        qi = frames[cols].to_numpy(float)
        faults = quaternion_faults(qi)
        for r in np.flatnonzero(faults):
            if faults[r] == 1:
                col = cols[int(np.flatnonzero(~np.isfinite(qi[r]))[0])]
                bad.mark(np.array([r]), col, lambda _r: "NaN or empty quaternion component")
            else:  # zero: the report as a whole; absurd: its largest component
                col = cols[int(np.argmax(np.abs(qi[r])))] if faults[r] == 3 else cols[0]
                bad.mark(np.array([r]), col, lambda _r, f=faults[r]: QUAT_FAULTS[f])
        qi = np.where(faults[:, None] == 0, qi, np.nan)
        quat[:, i - 1] = qi / np.linalg.norm(qi, axis=1)[:, None]
    return quat


def _check_time_order(t: NDArray[np.float64], bad: _BadRows, last: float = -np.inf) -> float:
    """Strictly increasing time over the rows kept so far, after ``last`` (the last valid time
    before these rows, s); returns the last valid time of these, s."""
    for r in np.flatnonzero(bad.good(len(t))):
        if t[r] <= last:
            bad.mark(
                np.array([r]),
                schema.T,
                lambda _r, tr=float(t[r]), lt=float(last): (
                    f"time {tr!r} is not after the previous {lt!r}"
                ),
            )
        else:
            last = t[r]
    return float(last)


def _check_rate(rate_hz: float, tv: NDArray[np.float64], source: str) -> None:
    """The valid frames' median interval agrees with ``rate_hz``."""
    if len(tv) >= 3:
        _check_interval(rate_hz, float(np.median(np.diff(tv))), source)


def _check_interval(rate_hz: float, dt: float, source: str) -> None:
    """The median frame interval ``dt``, s, agrees with ``rate_hz``."""
    expected = 1.0 / rate_hz
    if abs(dt - expected) > _RATE_TOLERANCE * expected:
        raise _err(
            source,
            f"column t: median frame interval {dt:.6g} s disagrees with meta.json rate_hz "
            f"{rate_hz:g} (expected {expected:.6g} s)",
        )


def _check_rate_and_calibration(meta: Meta, tv: NDArray[np.float64], source: str) -> None:
    """The valid frames' median interval agrees with ``rate_hz``, and some are in the
    calibration window."""
    _check_rate(meta.rate_hz, tv, source)
    _check_calibration_frames(meta, bool(np.any(tv <= meta.calibration.straight_until)), source)


def _check_calibration_frames(meta: Meta, any_valid: bool, source: str) -> None:
    """Some valid frame (``any_valid``) is in the straight calibration window."""
    if not any_valid:
        raise _err(
            source,
            f"no valid frame at t <= calibration.straight_until "
            f"({meta.calibration.straight_until} s) in meta.json: nothing to calibrate from",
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
    raw, notes = _read_frames_csv(path / "frames.csv")
    rec = _validate(meta, raw, skip_bad, str(path / "frames.csv"))
    return replace(rec, notes=notes, meta_source=str(path / "meta.json"))


def _read_frames_csv(csv: Path) -> tuple[pd.DataFrame, tuple[str, ...]]:
    """The cells of ``frames.csv`` as pandas reads them (numeric columns inferred, the others
    text) and what was fixed up on the way (a cut-off last line dropped)."""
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
    return raw, notes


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
    from ..output import atomic_path, check_output

    path = check_output(path, force=force, writes=RECORDING_FILES)
    path.mkdir(parents=True, exist_ok=True)
    with atomic_path(path / "meta.json") as tmp_meta, atomic_path(path / "frames.csv") as tmp_csv:
        tmp_meta.write_text(json.dumps(meta.to_dict(), indent=2) + "\n")
        frames.to_csv(tmp_csv, index=False, float_format=float_format)
    return path
