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

from .rerun_log import (
    RERUN_INSTALL,
    RerunLiveView,
    Sink,
    ViewerError,
    grpc_url,
    import_rerun,
    log_scene,
    rerun_stream,
)
from .scene import Scene, Track, build_scene
from .window import ShapeView

__all__ = [
    "RERUN_INSTALL",
    "RerunLiveView",
    "Scene",
    "ShapeView",
    "Sink",
    "Track",
    "ViewerError",
    "build_scene",
    "grpc_url",
    "import_rerun",
    "log_scene",
    "rerun_stream",
]
