"""``frames.csv`` read and validated in chunks of rows: bounded memory for any length.

:class:`FrameChunks` gives a recording as consecutive :class:`~.frames.Recording` pieces of at
most ``rows`` frames each, checked exactly as :func:`~.frames.read_recording` checks the whole
file: the same cells, quaternions and time order (across the chunks' boundaries), rows named by
their place in the file, the same skipped rows with ``skip_bad``, and, without it, the same
first problem: the whole-file reader checks every cell before any quaternion and every
quaternion before the time order, so a chunk's first problem is final only if it is a bad cell;
any other is kept while the rest of the file is checked for one the whole-file reader would have
met first. The rate and the calibration window are checked over the valid rows once all are
read: the median interval from the distinct intervals and their counts (a few values for a
recording at a steady rate; the valid times themselves are not kept).
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .checks import RecordingError
from .frames import (
    _EXACT_FLOATS,
    BadRow,
    Recording,
    _BadRows,
    _check_calibration_frames,
    _check_columns,
    _check_interval,
    _validate_rows,
)
from .meta import _decode_problem, _err, read_meta

__all__ = ["CHUNK_ROWS", "FrameChunks"]

#: Frames per chunk by default. Measured on `pcc reprocess --estimator closed-form` of 2.5 h at
#: 20 Hz (2 segments, 180,001 frames): 8192 frames a chunk peak at 205 MB (145 MB of it the
#: imports) in 4.0 s; 65,536 at 360 MB in 5.1 s (the larger arrays fall out of the caches);
#: 1024 at 176 MB in 6.6 s (pandas' cost per chunk).
CHUNK_ROWS = 8192


class _Prefix(io.RawIOBase):
    """The first ``size`` bytes of a binary file (a recording cut off mid-line, without the
    half line)."""

    def __init__(self, fh: Any, size: int) -> None:
        self._fh, self._left = fh, size

    def readable(self) -> bool:
        return True

    def readinto(self, buf: Any) -> int:
        if self._left <= 0:
            return 0
        view = memoryview(buf)[: self._left]
        got = self._fh.readinto(view)
        self._left -= got
        return got


def _complete_size(csv: Path) -> int | None:
    """The size of ``csv`` up to its last newline if its last line is cut off, else None."""
    with open(csv, "rb") as fh:
        end = fh.seek(0, 2)
        if end == 0:
            return None
        fh.seek(end - 1)
        if fh.read(1) == b"\n":
            return None
        pos = end
        while pos > 0:  # back from the end, a block at a time, to the last newline
            start = max(0, pos - 65536)
            fh.seek(start)
            block = fh.read(pos - start)
            cut = block.rfind(b"\n")
            if cut >= 0:
                return start + cut + 1
            pos = start
        return 0


class FrameChunks:
    """A ``pcc-recording/1`` folder read and validated chunk by chunk (module docstring).

    Parameters
    ----------
    path : str or Path
        The recording folder.
    skip_bad : bool
        As :func:`~.frames.read_recording`: bad rows are kept in their chunk, invalid, and
        listed in :attr:`bad_rows`.
    rows : int
        Frames per chunk (the last may have fewer).

    Attributes
    ----------
    meta : Meta
    source, meta_source : str
        ``frames.csv`` and ``meta.json`` (for messages).
    notes : tuple of str
        What the reader fixed up (a cut-off last line dropped).
    bad_rows : list of BadRow
        The rows skipped so far (``skip_bad``), in file order.
    frames : int
        Frames read so far.

    Iterating gives the chunks (each a :class:`~.frames.Recording`: ``t``, ``quat_wxyz``,
    ``frames`` and ``valid`` of its rows only) and then checks the rate and the calibration
    window; :meth:`finish` checks the rest without giving it (after the caller's own error:
    a problem of the file the whole-file reader would have reported first wins).

    Raises
    ------
    RecordingError
        The message :func:`~.frames.read_recording` gives for the same file.
    """

    def __init__(self, path: str | Path, *, skip_bad: bool = False, rows: int = CHUNK_ROWS):
        if rows < 1:
            raise ValueError(f"rows must be at least 1, got {rows}")
        path = Path(path)
        if not path.is_dir():
            raise RecordingError(
                f"{path}: not a recording folder (expected meta.json and frames.csv)"
            )
        self.meta = read_meta(path)
        csv = path / "frames.csv"
        if not csv.exists():
            raise RecordingError(f"{csv}: no such file")
        self.source = str(csv)
        self.meta_source = str(path / "meta.json")
        self.skip_bad = skip_bad
        self.bad_rows: list[BadRow] = []
        self.frames = 0
        self._csv = csv
        self._rows = rows
        size = _complete_size(csv)
        self.notes: tuple[str, ...] = (
            () if size is None else (f"{csv}: last line incomplete (recording cut short), ignored",)
        )
        self._size = size
        self._raw: Iterator[pd.DataFrame] | None = None
        self._handle: Any = None
        # The intervals between valid frames, distinct values and counts (the rate's median).
        self._intervals = np.empty(0)
        self._counts = np.empty(0, dtype=np.int64)
        self._valid = 0
        self._prev_valid_t = -np.inf
        self._calibration_frames = False  # a valid frame in the straight window
        self._last_t = -np.inf
        self._first: tuple[int, BadRow] | None = None  # without skip_bad: (stage, problem)
        self._done = False

    # -- the file ------------------------------------------------------------------------
    def _open(self) -> Iterator[pd.DataFrame]:
        """The raw chunks as pandas reads them (the options of the whole-file reader)."""
        fh = open(self._csv, "rb")
        self._handle = fh
        source: Any = fh if self._size is None else io.BufferedReader(_Prefix(fh, self._size))
        try:
            reader = pd.read_csv(
                source,
                skipinitialspace=True,
                low_memory=False,
                chunksize=self._rows,
                **_EXACT_FLOATS,
            )
            with reader:  # a header alone gives one empty chunk: "no frames"
                for raw in reader:
                    raw.columns = [str(c).strip() for c in raw.columns]
                    yield raw.reset_index(drop=True)
        except pd.errors.ParserError as e:
            raise RecordingError(
                f"{self._csv}: malformed CSV ({str(e).strip().splitlines()[-1]})"
            ) from None
        except pd.errors.EmptyDataError:
            raise RecordingError(f"{self._csv}: empty file") from None
        except UnicodeDecodeError as e:
            raise RecordingError(f"{self._csv}: not UTF-8 text ({_decode_problem(e)})") from None
        finally:
            fh.close()

    def _next_raw(self) -> pd.DataFrame | None:
        if self._raw is None:
            self._raw = self._open()
        return next(self._raw, None)

    # -- the checks ----------------------------------------------------------------------
    def _check(self, raw: pd.DataFrame) -> Recording:
        """One chunk validated (every row checked, bad ones marked: the first problem is kept
        for the end without ``skip_bad``)."""
        if self.frames == 0:
            _check_columns(self.meta, raw, self.source)
        bad = _BadRows(True, self.source, offset=self.frames)
        rec, self._last_t = _validate_rows(self.meta, raw, bad, self._last_t)
        self.frames += len(rec)
        if bad.rows:
            if self.skip_bad:
                self.bad_rows.extend(rec.bad_rows)
            else:
                stage = bad.first_stage
                first = next(iter(bad.rows.values()))
                if self._first is None or stage < self._first[0]:
                    self._first = (stage, first)
                if self._first[0] == 0:  # a bad cell: nothing after it is met first
                    raise _err(self.source, str(self._first[1]))
        self._count_intervals(rec.t[rec.valid])
        return rec

    def _count_intervals(self, tv: NDArray[np.float64]) -> None:
        """Add the intervals of valid times ``tv``, s (from the last valid frame before)."""
        if not len(tv):
            return
        straight = self.meta.calibration.straight_until
        self._calibration_frames |= bool(tv[0] <= straight)  # times increase: the first says
        dt = np.diff(tv) if self._valid == 0 else np.diff(tv, prepend=self._prev_valid_t)
        self._valid += len(tv)
        self._prev_valid_t = float(tv[-1])
        values, inverse = np.unique(np.concatenate([self._intervals, dt]), return_inverse=True)
        weights = np.concatenate([self._counts, np.ones(len(dt), dtype=np.int64)])
        self._intervals = values
        self._counts = np.bincount(inverse.reshape(-1), weights=weights).astype(np.int64)

    def _median_interval(self) -> float:
        """``np.median(np.diff(valid t))`` from the counted intervals, s (the same float)."""
        total = int(self._counts.sum())
        ends = np.cumsum(self._counts)

        def nth(k: int) -> float:  # the k-th smallest interval, 0-based
            return float(self._intervals[int(np.searchsorted(ends, k, side="right"))])

        if total % 2:
            return nth(total // 2)
        return float(np.mean(np.array([nth(total // 2 - 1), nth(total // 2)])))

    def _end(self) -> None:
        """After the last chunk: the first problem, else the rate and calibration window."""
        self._done = True
        if self._first is not None:
            raise _err(self.source, str(self._first[1]))
        if self._valid >= 3:
            _check_interval(self.meta.rate_hz, self._median_interval(), self.source)
        _check_calibration_frames(self.meta, self._calibration_frames, self.source)

    def __iter__(self) -> Iterator[Recording]:
        while (raw := self._next_raw()) is not None:
            rec = self._check(raw)
            if self._first is None:
                yield rec
        self._end()

    def finish(self) -> None:
        """Check the rest of the file without giving it, then the rate and calibration window
        (what the whole-file reader would have raised before the caller's own error)."""
        if self._done:
            return
        while (raw := self._next_raw()) is not None:
            self._check(raw)
        self._end()

    def close(self) -> None:
        """Close the file (also done when the chunks are exhausted)."""
        if self._raw is not None:
            self._raw.close()
