"""Live estimation: IMU stream -> calibration -> estimator, recorded as it runs.

The loop reads frames from an :class:`~pcc_estimation.drivers.imu.ImuStream`, calibrates from
the first ``calibration_s`` seconds (the robot must be straight and still), then estimates every
frame. The recording (``frames.csv`` + ``meta.json``) and the estimates (``estimates.csv``, the
estimate format) are written and flushed frame by frame. Calibration frames are estimated too,
once the calibration is known, so the live estimates equal ``pcc reprocess`` of the recording
with the same estimator, frame for frame.

Reporting (rate, latency, drift) never blocks the loop: it is throttled to once per
``report_every`` seconds, and the loop says when it falls behind (a frame older than one frame
interval when its estimate is ready, or several frames read at once).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .calibration import calibrate_window
from .drivers.imu import ImuStream
from .drivers.imu_protocol import ImuFrame
from .estimators.base import Estimate, Estimator, Frame
from .recorder import Recorder
from .recording import CalibrationSpec, Meta, RobotSpec, imu_columns

__all__ = ["LiveStats", "run_live"]


@dataclass
class LiveStats:
    """What a live run measured."""

    frames: int = 0
    latencies_s: list[float] = field(default_factory=list)  # last byte read -> estimate ready
    behind: int = 0  # frames whose estimate came later than one frame interval after arrival
    started: float = field(default_factory=time.monotonic)

    def summary(self) -> str:
        """One line: frames, rate, latency median / p99 / max, frames behind."""
        lat = np.array(self.latencies_s) * 1e3 if self.latencies_s else np.array([math.nan])
        dur = time.monotonic() - self.started
        return (
            f"{self.frames} frames in {dur:.1f} s ({self.frames / max(dur, 1e-9):.1f} Hz); "
            f"latency median {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
            f"max {np.max(lat):.2f} ms; {self.behind} frame(s) behind"
        )


def run_live(
    stream: ImuStream,
    estimator: Estimator,
    robot: RobotSpec,
    rate_hz: float,
    duration: float,
    record: str | Path | None = None,
    calibration_s: float = 2.0,
    report: Callable[[str], None] | None = print,
    report_every: float = 1.0,
    name: str = "live",
) -> LiveStats:
    """Run the live loop for ``duration`` seconds of stream time.

    Parameters
    ----------
    stream : ImuStream
    estimator : Estimator
    robot : RobotSpec
        Geometry (meta.json of the recording).
    rate_hz : float
        Nominal frame rate, Hz (recorded in meta.json; lateness is judged against it).
    duration : float
        Stop after this much stream time, s (calibration included).
    record : path, optional
        Recording folder (frames.csv, meta.json, estimates.csv).
    calibration_s : float
        Length of the straight calibration window, s.
    report : callable, optional
        Receives one status line every ``report_every`` s (None: silent).

    Returns
    -------
    LiveStats
    """
    n = robot.n
    columns = ["t", *[c for i in range(1, n + 1) for c in imu_columns(i)], "host_t", "mcu_seq"]
    stats = LiveStats()
    pending: list[tuple[Frame, ImuFrame]] = []
    recorder: Recorder | None = None
    est_file = None
    t_first: int | None = None
    last_t_us = 0
    wraps = 0
    last_report = time.monotonic()
    period = 1.0 / rate_hz
    meta = Meta(rate_hz, robot, CalibrationSpec(straight_until=calibration_s), name=name)
    try:
        if record is not None:
            recorder = Recorder(record, meta, columns)
            est_file = open(Path(record) / "estimates.csv", "w", buffering=1)  # noqa: SIM115
        calibrated = False
        header_written = False
        while True:
            frames = stream.read()
            if len(frames) > 1:
                stats.behind += len(frames) - 1
            for f in frames:
                if f.quat_wxyz.shape[0] != n:
                    raise ValueError(f"frame has {f.quat_wxyz.shape[0]} IMUs, robot has {n}")
                if t_first is None:
                    t_first = f.t_us
                if f.t_us < last_t_us:
                    wraps += 1
                last_t_us = f.t_us
                t = (f.t_us + wraps * 2**32 - t_first) * 1e-6
                if t > duration:
                    return stats
                frame = Frame(t, f.quat_wxyz)
                if recorder is not None:
                    row = {"t": t, "host_t": f.host_time, "mcu_seq": float(f.seq)}
                    for i in range(n):
                        row |= dict(zip(imu_columns(i + 1), f.quat_wxyz[i].tolist(), strict=True))
                    recorder.write(row)
                if not calibrated:
                    pending.append((frame, f))
                    if t <= calibration_s:
                        continue
                    # Window complete: calibrate from exactly the frames reprocessing will use,
                    # then estimate them (late) and this one, in order.
                    window = np.array([p.quat_wxyz for p, _ in pending if p.t <= calibration_s])
                    estimator.reset(calibrate_window(window, robot))
                    calibrated = True
                    todo, pending = pending, []
                else:
                    todo = [(frame, f)]
                for fr, raw in todo:
                    est = estimator.step(fr)
                    lat = time.monotonic() - raw.host_time
                    stats.frames += 1
                    if raw is f:
                        stats.latencies_s.append(lat)
                        if lat > period:
                            stats.behind += 1
                    if est_file is not None:
                        row = est.row()
                        if not header_written:
                            est_file.write(",".join(row) + "\n")
                            header_written = True
                        est_file.write(",".join(_cell(v) for v in row.values()) + "\n")
                    if report is not None and time.monotonic() - last_report > report_every:
                        last_report = time.monotonic()
                        report(_status(est, stats))
    finally:
        if recorder is not None:
            recorder.close()
        if est_file is not None:
            est_file.close()


def _cell(v: float) -> str:
    v = float(v)
    return "" if math.isnan(v) else repr(v)


def _status(est: Estimate, stats: LiveStats) -> str:
    drift = " ".join(f"{math.degrees(d):+.1f}" for d in est.drift)
    lat = stats.latencies_s[-50:] or [math.nan]
    return (
        f"t={est.t:7.2f} s  frames {stats.frames}  latency {1e3 * np.median(lat):.2f} ms  "
        f"drift [deg] {drift}  behind {stats.behind}"
    )
