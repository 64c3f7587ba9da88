"""Heavy third-party modules imported on first use, so that naming, describing and building
the estimators that do not need them (and ``pcc --help``) never load them."""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

__all__ = ["LazyModule"]


class LazyModule:
    """A module by name, imported at the first attribute read.

    Parameters
    ----------
    name : str
        The absolute module name, e.g. ``"gtsam"``.
    namespace : dict, optional
        The globals of the module that holds this proxy, and ``alias`` its name there: the
        first read replaces the proxy there by the module, so hot paths (the smoother's update)
        then read the module's attributes directly, without a call through the proxy.
    alias : str, optional
    """

    def __init__(
        self, name: str, namespace: dict[str, Any] | None = None, alias: str | None = None
    ) -> None:
        self._name = name
        self._namespace = namespace
        self._alias = alias
        self._module: ModuleType | None = None

    def __getattr__(self, attr: str) -> Any:
        # Only reached for names the proxy itself lacks: the module's.
        d = self.__dict__
        module = d["_module"]
        if module is None:
            module = d["_module"] = importlib.import_module(d["_name"])
            if d["_namespace"] is not None and d["_namespace"].get(d["_alias"]) is self:
                d["_namespace"][d["_alias"]] = module
        return getattr(module, attr)

    def __repr__(self) -> str:
        state = "imported" if self.__dict__["_module"] is not None else "not imported yet"
        return f"<lazy module {self.__dict__['_name']!r} ({state})>"
