"""Write a ``pcc-recording/1`` while it is being recorded.

``meta.json`` is written (atomically) when the recording opens, with the calibration window
marked; every frame is one ``frames.csv`` line, flushed to the operating system as soon as it is
written, so a recording stopped by Ctrl-C or a crash is valid up to its last complete frame (the
reader drops an incomplete last line). Floats are written with ``repr`` precision, so reading the
recording back gives the estimator exactly the numbers it saw live.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

from . import schema
from .recording import Meta

__all__ = ["Recorder"]


class Recorder:
    """Streaming writer of one recording folder.

    Parameters
    ----------
    folder : str or Path
        Created if needed; an existing ``frames.csv`` there is an error (nothing recorded is ever
        overwritten) unless ``replace``.
    meta : Meta
        Geometry, rate and calibration window (``calibration.straight_until``).
    columns : sequence of str
        ``frames.csv`` header, ``t`` first.
    fsync_every : int
        Also ``os.fsync`` every this many frames (0: never), against power loss, not just a
        crash of this process.
    replace : bool
        Replace an existing recording there (``--force``): its ``frames.csv`` is truncated
        here, when the new recording starts.
    """

    def __init__(
        self,
        folder: str | Path,
        meta: Meta,
        columns: Sequence[str],
        fsync_every: int = 0,
        replace: bool = False,
    ) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        csv = self.folder / "frames.csv"
        if csv.exists() and not replace:
            raise FileExistsError(f"{csv}: exists; choose a new folder (recordings are kept)")
        if not columns or columns[0] != schema.T:
            raise ValueError("the first column must be t")
        self.columns = list(columns)
        self.meta = meta
        self.write_meta(meta)
        self._fh: IO[str] | None = open(csv, "w", buffering=1, encoding="ascii")  # noqa: SIM115
        self._fh.write(",".join(self.columns) + "\n")
        self._fh.flush()
        self.fsync_every = fsync_every
        self.frames = 0

    def write_meta(self, meta: Meta) -> None:
        """(Re)write ``meta.json`` atomically (e.g. once the calibration window is known)."""
        tmp = self.folder / "meta.json.tmp"
        tmp.write_text(json.dumps(meta.to_dict(), indent=2) + "\n")
        os.replace(tmp, self.folder / "meta.json")
        self.meta = meta

    def write(self, row: Mapping[str, float]) -> None:
        """Append one frame (missing columns are blank) and flush it."""
        if self._fh is None:
            raise ValueError(f"{self.folder}: recorder is closed")
        cells = []
        for c in self.columns:
            v = row.get(c)
            cells.append(
                "" if v is None or (isinstance(v, float) and math.isnan(v)) else repr(float(v))
            )
        self._fh.write(",".join(cells) + "\n")
        self._fh.flush()
        self.frames += 1
        if self.fsync_every and self.frames % self.fsync_every == 0:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Flush, sync and close (idempotent)."""
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
