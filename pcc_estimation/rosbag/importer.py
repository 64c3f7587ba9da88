"""Resampling the tracks onto one grid and the whole import: :func:`import_rosbag`."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..mocap import resample_track
from ..output import check_output
from ..recording import (
    RECORDING_FILES,
    Meta,
    Recording,
    write_recording,
)
from ..schema import T
from .messages import format_ros_time
from .reader import Track, read_tracks
from .specs import Array, RosbagError, Stamp, StreamSpec, _check_specs


def resample_tracks(
    tracks: Sequence[Track], rate_hz: float, *, max_gap: float | None = None
) -> tuple[int, pd.DataFrame]:
    """All tracks on one uniform grid over the time range they share.

    Parameters
    ----------
    tracks : sequence of Track
    rate_hz : float
        Grid rate, Hz.
    max_gap : float, optional
        Samples further apart than this are not interpolated between, s (the frames between are
        blank).

    Returns
    -------
    t0_ns : int
        ROS time of the first grid time, ns: the latest first valid sample of all tracks.
    frames : pandas.DataFrame
        ``t`` (s from ``t0_ns``, ``k / rate_hz``) and each track's columns
        (:attr:`StreamSpec.columns`); NaN where a track has no value (see
        :func:`~pcc_estimation.mocap.resample_track`).
    """
    if not rate_hz > 0:
        raise RosbagError(f"rate must be positive, got {rate_hz}")
    ranges = []
    for tr in tracks:
        okv = np.flatnonzero(tr.valid)
        if len(okv) < 2:
            raise RosbagError(f"{tr.spec.label}: fewer than two usable messages")
        ranges.append((int(tr.stamp_ns[okv[0]]), int(tr.stamp_ns[okv[-1]])))
    start = max(a for a, _ in ranges)
    end = min(b for _, b in ranges)
    if end <= start:
        origin = min(a for a, _ in ranges)
        spans = "; ".join(
            f"{tr.spec.label} {(a - origin) / 1e9:.3f}..{(b - origin) / 1e9:.3f} s"
            for tr, (a, b) in zip(tracks, ranges, strict=True)
        )
        raise RosbagError(
            f"the streams have no time in common ({spans}, from {format_ros_time(origin)})"
        )
    # The epsilon (a billionth of a frame) keeps a range of exactly k frames from losing one to
    # rounding; it is far below the 1 ns resolution of the stamps.
    n = int(math.floor((end - start) * rate_hz / 1e9 + 1e-9)) + 1
    if n < 2:
        raise RosbagError(
            f"the streams share only {(end - start) / 1e9:.3g} s: less than two frames at "
            f"{rate_hz:g} Hz"
        )
    t = np.arange(n) / rate_hz
    cols: dict[str, Array] = {T: t}
    for tr in tracks:
        # Integer nanoseconds relative to the grid start: exact before the conversion to float.
        ts = (tr.stamp_ns - start).astype(np.float64) / 1e9
        p, q = resample_track(ts, t, p=tr.p, quat_wxyz=tr.quat_wxyz, max_gap=max_gap)
        names = tr.spec.columns
        values = ([] if p is None else list(p.T)) + ([] if q is None else list(q.T))
        cols.update(zip(names, values, strict=True))
    return start, pd.DataFrame(cols)


@dataclass(frozen=True, eq=False)
class ImportResult:
    """What :func:`import_rosbag` did.

    Attributes
    ----------
    path : Path
        The recording folder written.
    meta : Meta
        As written (with ``extra["source"]``).
    frames : pandas.DataFrame
        As written.
    t0_ns : int
        ROS time of ``t = 0``, ns.
    tracks : list of Track
    notes : list of str
    blank : dict
        Stream name -> number of frames without a value (skipped bad or occluded samples, gaps).
    """

    path: Path
    meta: Meta
    frames: pd.DataFrame
    t0_ns: int
    tracks: list[Track]
    notes: list[str]
    blank: dict[str, int]


def import_rosbag(
    bags: Sequence[str | Path],
    out_dir: str | Path,
    meta: Meta,
    specs: Sequence[StreamSpec],
    *,
    stamp: Stamp = "header",
    skip_bad: bool = False,
    ignore_unmapped: bool = False,
    max_gap: float | None = None,
    msg_defs: Mapping[str, str] | None = None,
    force: bool = False,
) -> ImportResult:
    """Read streams from ROS bag(s), resample them at ``meta.rate_hz`` and write a recording.

    Parameters
    ----------
    bags, specs, stamp, skip_bad, ignore_unmapped, msg_defs
        As for :func:`read_tracks`; ``specs`` has one IMU per segment of ``meta``.
    out_dir : path
        Recording folder to write (``meta.json``, ``frames.csv``); an existing non-empty one is
        refused unless ``force``, and it may not be one of the bags.
    meta : Meta
        Geometry, rate and calibration windows (:func:`build_meta`); ``extra["source"]`` is set
        to the bag(s), ``t0_ros`` (s) and ``t0_ros_ns``, the stamp source and the streams.
    max_gap : float, optional
        See :func:`resample_tracks`.
    force : bool
        Replace the files of an existing recording in ``out_dir``.

    Returns
    -------
    ImportResult
        The recording loads with :func:`~pcc_estimation.recording.read_recording` (with
        ``skip_bad=True`` if some IMU frames are blank).
    """
    check_output(out_dir, force=force, writes=RECORDING_FILES, inputs=bags)  # before reading
    imus = [s for s in specs if s.kind == "imu"]
    if len(imus) != meta.robot.n:
        raise RosbagError(f"{len(imus)} IMU stream(s) for {meta.robot.n} segment(s)")
    _check_specs(specs, meta.robot.n)
    tracks, notes = read_tracks(
        bags,
        specs,
        stamp=stamp,
        skip_bad=skip_bad,
        ignore_unmapped=ignore_unmapped,
        msg_defs=msg_defs,
    )
    t0_ns, frames = resample_tracks(tracks, meta.rate_hz, max_gap=max_gap)
    notes += _notes_on(frames, meta, tracks)
    blank = {tr.spec.name: int(frames[tr.spec.columns[-1]].isna().sum()) for tr in tracks}
    meta = Meta(
        rate_hz=meta.rate_hz,
        robot=meta.robot,
        calibration=meta.calibration,
        name=meta.name or Path(bags[0]).stem,
        units=meta.units,
        extra={**meta.extra, "source": _source(bags, t0_ns, stamp, tracks)},
    )
    # Validate before writing, so a bad import leaves no folder behind.
    Recording.from_frames(meta, frames, skip_bad=True, source=str(Path(out_dir) / "frames.csv"))
    path = write_recording(out_dir, meta, frames, force=force)
    return ImportResult(path, meta, frames, t0_ns, tracks, notes, blank)


def _notes_on(frames: pd.DataFrame, meta: Meta, tracks: Sequence[Track]) -> list[str]:
    """What the user should know about the resampled frames: a calibration window past the end,
    motion capture in several frames."""
    notes = []
    if frames[T].iloc[-1] < meta.calibration.straight_until:
        notes.append(
            f"calibration.straight_until ({meta.calibration.straight_until:g} s) is after the "
            f"last frame ({frames[T].iloc[-1]:g} s)"
        )
    frame_ids = {tr.frame_id for tr in tracks if tr.spec.kind != "imu" and tr.frame_id}
    if len(frame_ids) > 1:
        notes.append(
            f"motion-capture streams are in different frames ({', '.join(sorted(frame_ids))}); "
            "all are taken as W"
        )
    return notes


def _source(
    bags: Sequence[str | Path], t0_ns: int, stamp: Stamp, tracks: Sequence[Track]
) -> dict[str, Any]:
    """The meta's ``source``: the bag(s), the ROS time of ``t = 0``, the stamps and the streams."""
    return {
        "rosbag": [str(b) for b in bags],
        "t0_ros": t0_ns / 1e9,
        "t0_ros_ns": t0_ns,
        "stamp": stamp,
        "streams": {
            tr.spec.name: {
                "spec": tr.spec.text(),
                "type": tr.msgtype,
                "field": tr.field,
                "stamp": tr.stamp,
                **({"frame_id": tr.frame_id} if tr.frame_id is not None else {}),
                "messages": len(tr.stamp_ns),
                "invalid": len(tr.invalid),
            }
            for tr in tracks
        },
    }
