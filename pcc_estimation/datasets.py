"""The small recordings shipped with the package, by name.

They are the repository's ``datasets/`` folders (made by ``datasets/generate.py``, one imported
from a real lab log), installed inside the package, so they are at hand from anywhere::

    from pcc_estimation import datasets
    from pcc_estimation.recording import read_recording

    rec = read_recording(datasets.path("seed-static-1min"))
"""

from __future__ import annotations

from pathlib import Path

from .errors import PccError
from .source_tree import folder

__all__ = ["DatasetError", "names", "path"]

#: Every file a shipped recording has (recording-format.md).
_RECORDING_FILES = ("meta.json", "frames.csv")


class DatasetError(PccError, LookupError):
    """No shipped dataset of that name; ``str()`` is one line naming the known ones."""


def _root() -> Path:
    return folder("data")


def names() -> list[str]:
    """The shipped datasets' names, sorted (each a ``pcc-recording/1`` folder)."""
    root = _root()
    if not root.is_dir():
        return []
    return sorted(
        p.name for p in root.iterdir() if all((p / f).is_file() for f in _RECORDING_FILES)
    )


def path(name: str) -> Path:
    """The folder of the shipped dataset ``name``, to read with
    :func:`~pcc_estimation.recording.read_recording` or pass to ``pcc``.

    Raises
    ------
    DatasetError
        ``name`` is not one of :func:`names`.
    """
    known = names()
    if name not in known:
        raise DatasetError(
            f"no shipped dataset {name!r}; known: {', '.join(known) or 'none'} (in {_root()})"
        )
    return _root() / name
