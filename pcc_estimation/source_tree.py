"""The folders the source tree keeps at its top that install inside the package.

``pyproject.toml``'s ``package-dir`` maps ``factors/`` to ``pcc_estimation.factors`` and
``datasets/`` to ``pcc_estimation.data``, so nothing as generic as ``factors`` lands in
site-packages. Installed, they are inside the package (an editable install finds them through
setuptools' own finder). A checkout imported as it is has them beside it: Python run from the
repository root (``python -c``, a notebook, the interpreter) finds the checkout's
``pcc_estimation/`` before an installed copy, and :func:`install` lets ``pcc_estimation.factors``
be found in the checkout's ``factors/`` then. Nothing here imports from the rest of the package.
"""

from __future__ import annotations

import importlib.util
import sys
from importlib.machinery import ModuleSpec
from pathlib import Path

__all__ = ["MAPPED", "PACKAGE", "folder", "install"]

#: The package's own folder.
PACKAGE = Path(__file__).resolve().parent
#: Subpackage name -> its folder at the top of the source tree (pyproject.toml's package-dir).
MAPPED = {"factors": "factors", "data": "datasets"}


def folder(name: str) -> Path:
    """Where the mapped subpackage ``name`` (a key of :data:`MAPPED`) is: inside the package
    when installed, else the source tree's folder beside the package."""
    inside = PACKAGE / name
    return inside if inside.is_dir() else PACKAGE.parent / MAPPED[name]


class _SourceTreeFinder:
    """Finds a mapped subpackage that has code (``__init__.py``) in the source tree's folder;
    asked only after the ordinary finders have not found it in the package."""

    @staticmethod
    def find_spec(fullname: str, path=None, target=None) -> ModuleSpec | None:
        parent, _, name = fullname.rpartition(".")
        if parent != __package__ or name not in MAPPED:
            return None
        init = folder(name) / "__init__.py"
        if not init.is_file():
            return None
        return importlib.util.spec_from_file_location(
            fullname, init, submodule_search_locations=[str(init.parent)]
        )


def install() -> None:
    """Let the mapped subpackages be imported from the source tree when the package has them
    not (a checkout imported as it is); nothing for an installed package, or a second time."""
    if all((PACKAGE / name).is_dir() for name in MAPPED):
        return
    if not any(f is _SourceTreeFinder for f in sys.meta_path):
        sys.meta_path.append(_SourceTreeFinder)
