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
    """``frame.to_csv(path, **to_csv)`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, **to_csv)
    return Path(path)


def atomic_write(path: PathLike, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` and move ``tmp`` to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)
