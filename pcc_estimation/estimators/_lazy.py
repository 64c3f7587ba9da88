"""Heavy third-party modules imported on first use, so that naming, describing and building
the estimators that do not need them (and ``pcc --help``) never load them."""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

__all__ = ["LazyModule"]


class LazyModule:
    """A module by name, imported at the first attribute read (then every read is the
    module's own attribute, a dictionary look-up more).

    Parameters
    ----------
    name : str
        The absolute module name, e.g. ``"gtsam"``.
    """

    def __init__(self, name: str) -> None:
        self._name = name
        self._module: ModuleType | None = None

    def __getattr__(self, attr: str) -> Any:
        # Only reached for names the proxy itself lacks: the module's.
        module = self.__dict__["_module"]
        if module is None:
            module = importlib.import_module(self.__dict__["_name"])
            self.__dict__["_module"] = module
        return getattr(module, attr)

    def __repr__(self) -> str:
        state = "imported" if self.__dict__["_module"] is not None else "not imported yet"
        return f"<lazy module {self.__dict__['_name']!r} ({state})>"
