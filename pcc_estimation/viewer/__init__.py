"""Viewers of the estimated shape: the live matplotlib window and rerun for recordings and runs.

- :mod:`.window`: :class:`ShapeView`, the live 3-D window (matplotlib, in a process of its own;
  ``pcc live --view``), the fallback that needs nothing beyond the package's dependencies.
- :mod:`.scene`: what the recording viewer shows, as arrays (:func:`build_scene`): each
  estimate's backbone by the package's forward kinematics, the truth or motion capture, the IMU
  frames, the time series. numpy only.
- :mod:`.rerun_log`: the scene and live estimates sent to rerun (``pcc view``, ``pcc live --view
  rerun``), in columns on a ``time`` timeline; rerun (the ``view`` extra) is imported only there
  and only when something is sent.

matplotlib and rerun are imported only when something is drawn or sent.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from .window import ShapeView

#: Where each name lives: imported on first use, so the live window's process (which imports
#: this package to reach :mod:`.window`) starts without the scene's and rerun's imports.
_LAZY = {
    "RERUN_INSTALL": "rerun_log",
    "RerunLiveView": "rerun_log",
    "Sink": "rerun_log",
    "ViewerError": "rerun_log",
    "grpc_url": "rerun_log",
    "import_rerun": "rerun_log",
    "log_scene": "rerun_log",
    "rerun_stream": "rerun_log",
    "LiveEstimate": "scene",
    "Scene": "scene",
    "Track": "scene",
    "build_scene": "scene",
}

__all__ = ["ShapeView", *_LAZY]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f".{_LAZY[name]}", __name__), name)
