"""Scenes and live estimates sent to rerun (``rerun-sdk``, the ``view`` extra).

rerun is imported only here and only when something is sent (:func:`import_rerun`), so the
package works without it and says how to get it. Everything is logged in columns
(``send_columns``: one call per entity for all its frames, not one per frame) on a ``time``
timeline in seconds from the frames' stamps. Entities (``{name}`` is an estimate's name):

- ``world/truth/shape`` (line strip, simulated truth) or ``world/truth/bodies`` (points, motion
  capture); ``world/estimates/{name}/shape`` (line strip) and ``world/estimates/{name}/tip``
  (point), m, in W; ``world/imus`` (one red-green-blue x-y-z arrow triad per IMU: its measured
  orientation in W at its position on the truth or the first estimate);
- ``q_deg/seg{i}/dx/{name}`` and ``.../dy/{name}``, ``drift_deg/imu{i}/{name}`` (deg; ``truth``
  as a name where the recording has it) and ``tip_error_pct/{name}`` (% of the total length).

A stream goes to a file (:class:`Sink` ``save``: written beside the target and renamed over it
when complete, as every output of the package), to a running viewer (``connect``) or to a viewer
it starts (``spawn``).
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import sys
import threading
import uuid
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import PccError, UsageError
from ..model.pcc import backbone_points
from ..output import atomic_path
from .scene import SAMPLES_PER_SEGMENT, LiveEstimate, Scene

__all__ = [
    "RERUN_INSTALL",
    "RerunLiveView",
    "Sink",
    "ViewerError",
    "grpc_url",
    "import_rerun",
    "log_scene",
    "log_series",
    "log_track",
    "rerun_stream",
]

#: How to get rerun, in every message that needs it.
RERUN_INSTALL = "pip install 'pcc-estimation[view]'"
#: rerun's own timeline of every entity: the frames' stamps, s.
TIMELINE = "time"
#: Longest wait for a viewer to take the data at the end, s (a gRPC viewer that does not answer
#: would otherwise hold the command for ever).
FLUSH_TIMEOUT_S = 10.0
#: Estimates' colours (RGB), in order; the truth is light grey, IMU triads red-green-blue.
PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
)
TRUTH_COLOR = (200, 200, 200)
AXIS_COLORS = ((230, 40, 40), (40, 200, 40), (60, 90, 255))


class ViewerError(PccError):
    """A viewer that cannot be reached, started or written (one line saying which)."""


@dataclass(frozen=True)
class Sink:
    """Where a rerun stream goes: exactly one of a file, a running viewer, or a new viewer.

    Attributes
    ----------
    save : path, optional
        ``.rrd`` file to write (checked beforehand: :func:`~pcc_estimation.output.check_output`).
    connect : str, optional
        Address of a running viewer: ``HOST:PORT`` or a ``rerun+http://...`` URL.
    """

    save: Path | None = None
    connect: str | None = None

    @property
    def spawn(self) -> bool:
        """True when a viewer is started (neither a file nor a running viewer named)."""
        return self.save is None and self.connect is None


def import_rerun(what: str) -> Any:
    """The ``rerun`` module, or a one-line error naming ``what`` needs it and how to get it.

    Raises
    ------
    UsageError
        ``{what} needs rerun-sdk: pip install 'pcc-estimation[view]'``.
    """
    try:
        import rerun
    except ImportError:
        raise UsageError(f"{what} needs rerun-sdk: {RERUN_INSTALL}") from None
    return rerun


def grpc_url(address: str) -> str:
    """A viewer's gRPC URL from ``HOST:PORT`` (or a ``rerun://``/``rerun+http(s)://`` URL, as
    given)."""
    if "://" in address:
        return address
    return f"rerun+http://{address}/proxy"


def _display_error() -> str | None:
    """Why no viewer window can open here (Linux without a display), or None."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display to open a rerun viewer on (DISPLAY and WAYLAND_DISPLAY unset)"
    return None


def _viewer_executable() -> str | None:
    """The ``rerun`` viewer program: on PATH, or beside this Python (an unactivated venv)."""
    found = shutil.which("rerun")
    if found:
        return found
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.is_file() else None


def _blueprint(rr: Any, n: int, title: str) -> Any:
    """The default layout: the 3-D scene beside q (one plot per segment), drift, tip error."""
    rrb = rr.blueprint
    plots = [
        rrb.TimeSeriesView(origin=f"q_deg/seg{i}", name=f"q seg{i} (deg)") for i in range(1, n + 1)
    ]
    plots += [
        rrb.TimeSeriesView(origin="drift_deg", name="drift (deg)"),
        rrb.TimeSeriesView(origin="tip_error_pct", name="tip error (% of length)"),
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name=title),
            rrb.Vertical(*plots),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


@contextmanager
def rerun_stream(sink: Sink, name: str, n: int, *, what: str) -> Iterator[Any]:
    """A rerun recording stream to ``sink``, flushed and closed when the block ends.

    Parameters
    ----------
    sink : Sink
    name : str
        The recording's name in the viewer.
    n : int
        Segments of the robot (the layout has one q plot per segment).
    what : str
        The command, for messages (``pcc view``).

    Yields
    ------
    rerun.RecordingStream

    Raises
    ------
    UsageError
        rerun is not installed.
    ViewerError
        No display or viewer program to spawn, or the viewer did not take the data in
        ``FLUSH_TIMEOUT_S``.
    """
    rr = import_rerun(what)
    if sink.spawn:
        why = _display_error()
        exe = _viewer_executable()
        if why is None and exe is None:
            why = "no rerun viewer program found (rerun-sdk installs one named rerun)"
        if why is not None:
            raise ViewerError(f"{what}: {why}; pass --save FILE.rrd or --connect HOST:PORT")
    stream = rr.RecordingStream("pcc-estimation", recording_id=str(uuid.uuid4()))
    blueprint = _blueprint(rr, n, name)
    with ExitStack() as stack:
        if sink.save is not None:
            tmp = stack.enter_context(atomic_path(sink.save))
            stream.save(tmp, default_blueprint=blueprint)
        elif sink.connect is not None:
            stream.connect_grpc(grpc_url(sink.connect), default_blueprint=blueprint)
        else:
            rr.spawn(recording=stream, executable_path=exe, default_blueprint=blueprint)
        try:
            stream.send_recording_name(name)
            yield stream
            try:
                stream.flush(timeout_sec=FLUSH_TIMEOUT_S)
            except RuntimeError as e:  # rerun's word for a sink that did not take the data
                where = sink.save or grpc_url(sink.connect or "127.0.0.1:9876")
                raise ViewerError(f"{where}: the data did not reach rerun ({e})") from None
        finally:
            stream.disconnect()  # before the file is renamed into place


def _path_part(name: str) -> str:
    """An estimate's name as one entity-path part (rerun escapes anything else)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "_"


def _color(k: int) -> tuple[int, int, int]:
    return PALETTE[k % len(PALETTE)]


def _rows(stream: Any, rr: Any, path: str, t: NDArray, keep: NDArray[np.bool_], columns) -> None:
    """``send_columns`` of the kept rows at their times (nothing when none is kept)."""
    if keep.any():
        index = [rr.TimeColumn(TIMELINE, duration=t[keep])]
        stream.send_columns(path, indexes=index, columns=columns)


def log_series(
    stream: Any,
    path: str,
    t: NDArray,
    values: NDArray,
    label: str,
    color: Sequence[int],
    styles: bool = True,
) -> None:
    """One time series (rerun Scalars) at ``path``: ``values`` (frames,) at ``t`` (frames,), s;
    non-finite values are left out (a gap). ``styles``: also its legend label and RGB colour
    (static: once per entity is enough)."""
    import rerun as rr

    keep = np.isfinite(values) & np.isfinite(t)
    if styles:
        stream.log(path, rr.SeriesLines(colors=[color], names=[label]), static=True)
    _rows(stream, rr, path, t, keep, rr.Scalars.columns(scalars=values[keep]))


def log_track(
    stream: Any,
    name: str,
    t: NDArray,
    q: NDArray,
    drift: NDArray,
    shape: NDArray,
    tip_err_pct: NDArray | None,
    color: Sequence[int],
    styles: bool = True,
) -> None:
    """One estimate's entities (module docstring), all its frames at once.

    Parameters
    ----------
    stream : rerun.RecordingStream
    name : str
        The estimate's name.
    t : ndarray, shape (frames,)
        s.
    q : ndarray, shape (frames, n, 2)
        rad (logged in deg); NaN frames are left out.
    drift : ndarray, shape (frames, n)
        rad (logged in deg).
    shape : ndarray, shape (frames, points, 3)
        Backbone polylines in W, m; frames with NaN are left out.
    tip_err_pct : ndarray, shape (frames,), or None
        % of the total length.
    color : sequence of int
        RGB.
    styles : bool
        Also send the entities' colours and labels (static; the live view sends them with its
        first batch only).
    """
    import rerun as rr

    part = _path_part(name)
    keep = np.isfinite(shape).all(axis=(1, 2)) & np.isfinite(t)
    base = f"world/estimates/{part}"
    if styles:
        stream.log(f"{base}/shape", rr.LineStrips3D.from_fields(colors=[color]), static=True)
        tip_style = rr.Points3D.from_fields(colors=[color], radii=[0.008])
        stream.log(f"{base}/tip", tip_style, static=True)
    # A list of (points, 3) arrays: rerun converts it ~20 times faster than one 3-D array.
    strips = list(shape[keep])
    rows = [1] * len(strips)
    _rows(
        stream, rr, f"{base}/shape", t, keep, rr.LineStrips3D.columns(strips=strips).partition(rows)
    )
    tips = shape[keep, -1]
    _rows(stream, rr, f"{base}/tip", t, keep, rr.Points3D.columns(positions=tips).partition(rows))
    for i in range(q.shape[1]):
        for k, axis in enumerate(("dx", "dy")):
            path = f"q_deg/seg{i + 1}/{axis}/{part}"
            label = f"{name} {axis}"
            log_series(stream, path, t, np.degrees(q[:, i, k]), label, color, styles)
        path = f"drift_deg/imu{i + 1}/{part}"
        log_series(stream, path, t, np.degrees(drift[:, i]), name, color, styles)
    if tip_err_pct is not None:
        log_series(stream, f"tip_error_pct/{part}", t, tip_err_pct, name, color, styles)


def _log_truth(stream: Any, rr: Any, scene: Scene) -> None:
    t, truth = scene.t, scene.truth
    if scene.truth_shape is not None:
        path = "world/truth/shape"
        keep = np.isfinite(scene.truth_shape).all(axis=(1, 2)) & np.isfinite(t)
        stream.log(path, rr.LineStrips3D.from_fields(colors=[TRUTH_COLOR]), static=True)
        strips = list(scene.truth_shape[keep])
        cols = rr.LineStrips3D.columns(strips=strips).partition([1] * len(strips))
        _rows(stream, rr, path, t, keep, cols)
    if scene.truth_bodies is not None:
        path = "world/truth/bodies"
        keep = np.isfinite(t) & np.isfinite(scene.truth_bodies).any(axis=(1, 2))
        seen = np.isfinite(scene.truth_bodies).all(axis=2)[keep]  # (rows, bodies)
        points = scene.truth_bodies[keep][seen]
        stream.log(path, rr.Points3D.from_fields(colors=[TRUTH_COLOR], radii=[0.01]), static=True)
        cols = rr.Points3D.columns(positions=points).partition(seen.sum(axis=1).tolist())
        _rows(stream, rr, path, t, keep, cols)
    n = scene.tracks[0].q.shape[1] if scene.tracks else 0
    if truth.q is not None:
        for i in range(n):
            for k, axis in enumerate(("dx", "dy")):
                path = f"q_deg/seg{i + 1}/{axis}/truth"
                log_series(
                    stream, path, t, np.degrees(truth.q[:, i, k]), f"truth {axis}", TRUTH_COLOR
                )
    if truth.drift is not None:
        for i in range(truth.drift.shape[1]):
            path = f"drift_deg/imu{i + 1}/truth"
            log_series(stream, path, t, np.degrees(truth.drift[:, i]), "truth", TRUTH_COLOR)


def _log_imus(stream: Any, rr: Any, scene: Scene) -> None:
    """One x-y-z arrow triad per IMU and frame, 20 % of a mean segment long."""
    p, R, t = scene.imu_p, scene.imu_R, scene.t
    n = p.shape[1]
    keep = np.isfinite(p).all(axis=(1, 2)) & np.isfinite(R).all(axis=(1, 2, 3)) & np.isfinite(t)
    scale = 0.2 * float(np.mean(scene.lengths))
    # Arrow k of IMU i is column k of R_W_imu_i (its axis k in W).
    vectors = scale * np.swapaxes(R[keep], -1, -2).reshape(-1, 3)
    origins = np.repeat(p[keep], 3, axis=1).reshape(-1, 3)
    colors = np.tile(np.array(AXIS_COLORS, dtype=np.uint8), (n, 1))
    stream.log("world/imus", rr.Arrows3D.from_fields(colors=colors, radii=[0.002]), static=True)
    cols = rr.Arrows3D.columns(vectors=vectors, origins=origins).partition(
        [3 * n] * int(keep.sum())
    )
    _rows(stream, rr, "world/imus", t, keep, cols)


def log_scene(stream: Any, scene: Scene) -> None:
    """Send the whole scene (module docstring) to ``stream``, entity by entity in columns."""
    import rerun as rr

    if scene.truth is not None:
        _log_truth(stream, rr, scene)
    for k, track in enumerate(scene.tracks):
        log_track(
            stream,
            track.name,
            scene.t,
            track.q,
            track.drift,
            track.shape,
            track.tip_err_pct,
            _color(k),
        )
    if scene.imu_p is not None and scene.imu_R is not None:
        _log_imus(stream, rr, scene)


class RerunLiveView:
    """Live estimates streamed to rerun in small batches (the live loop's ``view``).

    Each estimate is kept until ``batch_s`` of stream time has gathered; the batch is then
    handed to a thread of the view's own that computes its shapes and sends it in columns
    (:func:`log_track`), so the loop never waits for a send (~6 ms for 20 frames on a loaded
    2-core machine) nor for a viewer. :meth:`close` sends the rest, waits for the thread and
    closes the stream.

    Parameters
    ----------
    sink : Sink
    lengths : array_like, shape (n,)
        Nominal segment lengths, m (where an estimate has none).
    R_W_0 : array_like, shape (3, 3)
        Base orientation in W.
    name : str
        The run's name in the viewer (the recording's).
    label : str
        The estimate's name (the estimator's).
    batch_s : float
        Stream time gathered per send, s.
    """

    def __init__(
        self,
        sink: Sink,
        lengths: NDArray[np.float64],
        R_W_0: NDArray[np.float64],
        name: str = "live",
        label: str = "live",
        batch_s: float = 0.2,
    ) -> None:
        self.lengths = np.asarray(lengths, dtype=float)
        self.R_W_0 = np.asarray(R_W_0, dtype=float)
        self.name, self.label, self.batch_s = name, label, batch_s
        self._stack = ExitStack()
        self._stream = self._stack.enter_context(
            rerun_stream(sink, name, len(self.lengths), what="pcc live --view rerun")
        )
        self._batch: list[tuple[float, NDArray, NDArray, NDArray]] = []
        self._todo: queue.SimpleQueue = queue.SimpleQueue()
        self._failed: BaseException | None = None
        self.sent = 0
        self._worker = threading.Thread(target=self._work, name="rerun-view", daemon=True)
        self._worker.start()

    def offer(self, est: LiveEstimate) -> None:
        """Keep the estimate; hand the batch to the sender once it spans ``batch_s``."""
        L = self.lengths if est.lengths is None else np.asarray(est.lengths, dtype=float)
        self._batch.append((float(est.t), np.asarray(est.q, float), np.asarray(est.drift), L))
        if self._batch[-1][0] - self._batch[0][0] >= self.batch_s:
            self._todo.put(self._batch)
            self._batch = []

    def _work(self) -> None:
        while (batch := self._todo.get()) is not None:
            if self._failed is None:
                try:
                    self._send(batch)
                except Exception as e:  # kept for close(), which raises it in the loop's thread
                    self._failed = e

    def _send(self, batch: list[tuple[float, NDArray, NDArray, NDArray]]) -> None:
        t = np.array([b[0] for b in batch])
        q, drift, lengths = (np.array([b[k] for b in batch]) for k in (1, 2, 3))
        ok = np.isfinite(q).all(axis=(1, 2)) & np.isfinite(lengths).all(axis=1)
        q0 = np.where(ok[:, None, None], q, 0.0)
        L0 = np.where(ok[:, None], lengths, 1.0)
        pts = backbone_points(q0, L0, self.R_W_0, samples_per_segment=SAMPLES_PER_SEGMENT)
        shape = np.where(ok[:, None, None], pts, np.nan)
        first = self.sent == 0
        log_track(self._stream, self.label, t, q, drift, shape, None, _color(0), styles=first)
        self.sent += len(t)

    def close(self) -> None:
        """Send what is left, flush and close the stream (a file is renamed into place).

        Raises
        ------
        ViewerError
            The data did not reach the viewer (from :func:`rerun_stream`).
        """
        try:
            if self._batch:
                self._todo.put(self._batch)
                self._batch = []
            self._todo.put(None)
            self._worker.join()
            if self._failed is not None:
                raise self._failed
        finally:
            self._stack.close()
