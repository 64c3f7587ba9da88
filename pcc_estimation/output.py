"""Outputs that never overwrite: one check for every writer, and atomic whole-file writes.

Every command that writes a recording, an estimate or an output folder checks its target with
:func:`check_output` first (before any work, so a refusal costs nothing), and the library's
writers check again:

- an existing non-empty folder (or an existing non-empty file) is refused, unless ``force``;
- an output that is one of the command's inputs (by resolved path, or the same file through a
  link) is refused even with ``force``: reading and writing it at once would destroy the input.

A file written whole goes through :func:`atomic_path`: it is written to a temporary file in the
same folder and renamed over the target only once complete, so a failure (an exception, a full
disk, a kill) leaves the old file, never half of a new one. Streamed files (the live recorder's
``frames.csv`` and ``estimates.csv``) are not written whole: with ``force`` the recorder replaces
them when the recording starts, not here, so a command that fails before it (a bad parameter, a
device that does not open) leaves the old recording as it was.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

from .errors import OutputError

__all__ = [
    "OutputError",
    "check_output",
    "recording_inputs",
    "atomic_path",
    "atomic_write_text",
    "atomic_to_csv",
    "append_csv",
    "atomic_write",
]

PathLike = str | os.PathLike[str]
# The process umask, read once (reading it means setting it), for the files atomic_path makes.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def recording_inputs(path: PathLike) -> list[Path]:
    """The paths a command reads from a recording folder: the folder and its two files."""
    path = Path(path)
    return [path, path / "meta.json", path / "frames.csv"]


def _same(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output(
    target: PathLike,
    *,
    force: bool,
    kind: Literal["folder", "file"] = "folder",
    writes: Iterable[str] = (),
    inputs: Iterable[PathLike] = (),
) -> Path:
    """Check that ``target`` may be written (nothing is created: a failed command leaves none).

    Parameters
    ----------
    target : path
        The folder (``kind="folder"``) or file (``kind="file"``) the command writes.
    force : bool
        Allow replacing an existing non-empty target (``--force``).
    kind : {"folder", "file"}
    writes : iterable of str
        Names of the files the command writes inside a folder target (checked against the
        inputs).
    inputs : iterable of path
        Everything the command reads; the target and the files it writes may be none of them.

    Returns
    -------
    Path
        The target.

    Raises
    ------
    OutputError
        One line naming the target and why it is refused.
    """
    target = Path(target)
    written = [target] + ([target / w for w in writes] if kind == "folder" else [])
    for src in (Path(p) for p in inputs):
        for out in written:
            if _same(out, src):
                what = "is" if out == target else f"would write {out}, which is"
                raise OutputError(
                    f"{target}: the output {what} an input of this command ({src}); "
                    "choose another output (--force cannot allow this)"
                )
    if kind == "file":
        if target.is_dir():
            raise OutputError(f"{target}: is a folder; give a file name")
        if target.exists() and target.stat().st_size > 0 and not force:
            raise OutputError(f"{target}: exists; choose a new file name or pass --force")
        return target
    if target.exists() and not target.is_dir():
        raise OutputError(f"{target}: exists and is not a folder")
    if target.is_dir() and any(target.iterdir()):
        if not force:
            raise OutputError(
                f"{target}: exists and is not empty; choose a new folder or pass --force"
            )
    return target


@contextmanager
def atomic_path(path: PathLike) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed to ``path`` when the block completes.

    On an exception the temporary file is removed and ``path`` is untouched. The rename is
    atomic (same folder, same file system), and the data is synced before it, so after a
    crash ``path`` holds the old or the new file, whole.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        # mkstemp creates the file private (0600); an output is as readable as any other file
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def atomic_to_csv(frame: Any, path: PathLike, **to_csv: Any) -> Path:
    """``frame.to_csv(path, **to_csv)`` atomically (:func:`atomic_path`).

    With ``index=False`` alone and float64/int64 columns (an estimate) the same bytes are
    written by a faster writer than pandas' (:func:`_write_csv_rows`).
    """
    cols = _plain_csv_columns(frame) if to_csv == {"index": False} else None
    with atomic_path(path) as tmp:
        if cols is None:
            frame.to_csv(tmp, **to_csv)
        else:
            with open(tmp, "wb") as fh:
                _write_csv_rows(cols, [str(c) for c in frame.columns], fh)
    return Path(path)


def append_csv(frame: Any, fh: Any, header: bool) -> None:
    """Append ``frame``'s rows to the binary file ``fh`` (and its header first, ``header``):
    the bytes ``frame.to_csv(index=False)`` would write, by the writer of
    :func:`atomic_to_csv`, so the pieces of a table appended in turn make the file of the
    whole table."""
    cols = _plain_csv_columns(frame)
    if cols is None:
        fh.write(frame.to_csv(index=False, header=header).encode())
    else:
        _write_csv_rows(cols, [str(c) for c in frame.columns], fh, header=header)


def atomic_write(path: PathLike, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` and move ``tmp`` to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


# Estimates are written with the shortest repr of each float (what pandas writes, via numpy's
# str). Measured on a 2.5 h estimate (4.1 million cells, one loaded machine): pandas 6.3 s, the
# rows below 2.7 s with Python's repr, 0.8 s with pyarrow installed (Arrow's shortest digits,
# fixed up to repr's layout). Both paths are byte-identical to ``DataFrame.to_csv(index=False)``
# (tests/test_csv_writer.py); chunks keep the memory bounded and Arrow's offsets 32-bit.
_CHUNK_ROWS = 65536
# Python's repr is positional for 1e-4 <= |x| < 1e16, Arrow's for at least 1e-6 <= |x| < 1e10:
# in the overlap both print the same digits the same way, but for repr's ".0" of whole numbers.
_ARROW_LO, _ARROW_HI = 1e-4, 1e10


def _plain_csv_columns(frame: Any) -> list[Any] | None:
    """The frame's columns as numpy arrays when :func:`_write_csv_rows` can write them exactly
    as pandas would (float64 or int64 columns, names needing no quoting, two columns or more);
    else None."""
    import numpy as np

    if frame.shape[1] < 2 or len(frame) == 0:  # one column: pandas quotes an empty field
        return None
    if frame.columns.nlevels != 1 or frame.columns.has_duplicates:  # one header line
        return None
    names = [str(c) for c in frame.columns]
    if any(not n or any(ch in n for ch in ",\"\r\n'") or n != n.strip() for n in names):
        return None
    cols = []
    for _, col in frame.items():
        if col.dtype not in (np.float64, np.int64):
            return None
        cols.append(col.to_numpy())
    return cols


def _repr_strings(a: Any) -> list[str]:
    """One column's cells as pandas writes them: repr of each float ('' for NaN), str of ints."""
    import numpy as np

    if a.dtype.kind == "i":
        return list(map(str, a.tolist()))
    out = list(map(float.__repr__, a.tolist()))
    for k in np.flatnonzero(np.isnan(a)).tolist():
        out[k] = ""
    return out


def _arrow_strings(a: Any) -> Any:
    """:func:`_repr_strings` as an Arrow string array, from Arrow's cast where it prints what
    repr prints (see ``_ARROW_LO``) and repr elsewhere."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc

    s = pc.cast(pa.array(a), pa.string())
    if a.dtype.kind == "i":
        return s
    mag = np.abs(a)
    with np.errstate(invalid="ignore"):
        arrow_ok = ((mag >= _ARROW_LO) & (mag < _ARROW_HI)) | (a == 0.0)
        whole = arrow_ok & (a == np.trunc(a))
    if whole.any():
        s = pc.if_else(pa.array(whole), pc.binary_join_element_wise(s, ".0", ""), s)
    odd = ~arrow_ok
    if odd.any():
        s = pc.replace_with_mask(s, pa.array(odd), pa.array(_repr_strings(a[odd]), pa.string()))
    return s


def _write_csv_rows(
    cols: list[Any], names: list[str], fh: Any, arrow: bool = True, header: bool = True
) -> None:
    """Write the header (unless not ``header``: more rows of a file begun) and the rows of
    ``cols`` to the binary file ``fh``, in chunks (with pyarrow where ``arrow`` and it is
    installed)."""
    pc = None
    if arrow:
        try:
            import pyarrow.compute as pc
        except ImportError:  # not a dependency: the pure-Python rows are exact too
            pc = None
    if header:
        fh.write((",".join(names) + "\n").encode())
    n = len(cols[0])
    for k in range(0, n, _CHUNK_ROWS):
        part = [c[k : k + _CHUNK_ROWS] for c in cols]
        if pc is not None:
            rows = pc.binary_join_element_wise(*map(_arrow_strings, part), ",")
            rows = pc.binary_join_element_wise(rows, "\n", "")
            offsets, data = rows.buffers()[1:3]
            first, last = memoryview(offsets).cast("i")[rows.offset :: len(rows)]
            fh.write(memoryview(data)[first:last])
        else:
            fh.write(
                (
                    "\n".join(map(",".join, zip(*map(_repr_strings, part), strict=True))) + "\n"
                ).encode()
            )
