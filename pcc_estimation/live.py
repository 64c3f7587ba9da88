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
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .calibration import calibrate_tendons, calibrate_window
from .control import ControllerParams, TendonMap, control_step, target_at
from .drivers.imu import ImuStream
from .drivers.imu_protocol import ImuFrame
from .drivers.motors import TendonMotors
from .estimators.base import Estimate, Estimator, Frame
from .kinematics import matrix_to_quat_wxyz
from .mahony import MahonyFilter
from .recorder import Recorder
from .recording import CalibrationSpec, Meta, RobotSpec, imu_columns
from .viewer import ShapeView

__all__ = ["LiveStats", "ShapeLoop", "run_live"]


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
    raw: bool = False,
    motors: TendonMotors | None = None,
    view: ShapeView | None = None,
    control: ShapeLoop | None = None,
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
        Receives one status line every ``report_every`` s (None: silent), from a thread of its
        own through a one-slot queue: a slow consumer loses status lines, never frames.
    raw : bool
        The board sends raw gyro/accelerometer/magnetometer (AMG mode): a Mahony filter per IMU
        turns them into the orientations that are recorded and estimated; the raw signals are
        recorded too.
    motors : TendonMotors, optional
        Present tendon lengths are read every frame and recorded as ``tendon{j}_length``; where
        the robot's meta declares those columns as its tendons, estimators get them too (their
        zeros from the calibration window) and estimate segment lengths from them.
    view : ShapeView, optional
        Offered every estimate (never waits for it).
    control : ShapeLoop, optional
        Closes the loop: after each live estimate, seed eq. 11 sets new tendon lengths.

    Returns
    -------
    LiveStats
    """
    n = robot.n
    columns = ["t", *[c for i in range(1, n + 1) for c in imu_columns(i)]]
    if raw:
        columns += [f"imu{i}_{s}{a}" for i in range(1, n + 1) for s in "gam" for a in "xyz"]
    tendon_of: list[int] | None = None  # position in the motors' reading of each meta tendon
    if motors is not None:
        motor_cols = [f"tendon{j}_length" for j in range(1, len(motors.ids) + 1)]
        columns += motor_cols
        wanted = [t.column for seg in robot.segments for t in seg.tendons]
        if wanted and all(c in motor_cols for c in wanted):
            tendon_of = [motor_cols.index(c) for c in wanted]
    columns += ["host_t", "mcu_seq"]
    filters = [MahonyFilter() for _ in range(n)] if raw else []
    last_t = 0.0
    stats = LiveStats()
    status = _Reporter(report) if report is not None else None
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
                quat = f.quat_wxyz
                if raw:
                    if f.gyro is None:
                        raise ValueError(f"{stream.port}: raw mode expected, the board sends fused")
                    dt = t - last_t if filters[0].R is not None else 0.0
                    R = [
                        flt.update(dt, f.gyro[i], f.accel[i], f.mag[i])
                        for i, flt in enumerate(filters)
                    ]
                    quat = matrix_to_quat_wxyz(np.array(R))
                last_t = t
                lengths = None
                if motors is not None:
                    lengths = motors.read_lengths()
                tendons = None if tendon_of is None else lengths[tendon_of]
                frame = Frame(t, quat, tendon_lengths=tendons)
                if recorder is not None:
                    row = {"t": t, "host_t": f.host_time, "mcu_seq": float(f.seq)}
                    for i in range(n):
                        row |= dict(zip(imu_columns(i + 1), quat[i].tolist(), strict=True))
                        if raw:
                            for s, v in zip("gam", (f.gyro, f.accel, f.mag), strict=True):
                                row |= {
                                    f"imu{i + 1}_{s}{a}": float(v[i, j])
                                    for j, a in enumerate("xyz")
                                }
                    if lengths is not None:
                        for j, length in enumerate(lengths.tolist(), start=1):
                            row[f"tendon{j}_length"] = length
                    recorder.write(row)
                if not calibrated:
                    pending.append((frame, f))
                    if t <= calibration_s:
                        continue
                    # Window complete: calibrate from exactly the frames reprocessing will use,
                    # then estimate them (late) and this one, in order.
                    window = np.array([p.quat_wxyz for p, _ in pending if p.t <= calibration_s])
                    cal = calibrate_window(window, robot)
                    if tendon_of is not None:  # the tendons' zeros, from the same window
                        zeros = [p.tendon_lengths for p, _ in pending if p.t <= calibration_s]
                        cal = replace(cal, tendons=calibrate_tendons(robot, np.array(zeros)))
                    estimator.reset(cal)
                    calibrated = True
                    todo, pending = pending, []
                else:
                    todo = [(frame, f)]
                for fr, received in todo:
                    est = estimator.step(fr)
                    lat = time.monotonic() - received.host_time
                    stats.frames += 1
                    if received is f:
                        stats.latencies_s.append(lat)
                        if lat > period:
                            stats.behind += 1
                    if est_file is not None:
                        row = est.row()
                        if not header_written:
                            est_file.write(",".join(row) + "\n")
                            header_written = True
                        est_file.write(",".join(_cell(v) for v in row.values()) + "\n")
                    if view is not None:
                        view.offer(est.t, est.q, est.lengths)
                    if control is not None and calibrated and received is f:
                        control.act(est)
                    if status is not None and time.monotonic() - last_report > report_every:
                        last_report = time.monotonic()
                        status.offer(_status(est, stats))
    finally:
        if status is not None:
            status.close()
        if recorder is not None:
            recorder.close()
        if est_file is not None:
            est_file.close()


class ShapeLoop:
    """Closed-loop shape control on live estimates (seed eq. 11) through the tendon motors.

    Parameters
    ----------
    motors : TendonMotors
        Commanded in absolute tendon lengths (their ``zero_length`` the straight lengths).
    tendons : TendonMap
    targets : list of (t_start, q_target (n, 2))
        Set points from their start times on, rad.
    params : ControllerParams, optional
    """

    def __init__(
        self,
        motors: TendonMotors,
        tendons: TendonMap,
        targets: list[tuple[float, np.ndarray]],
        params: ControllerParams | None = None,
        open_loop: bool = False,
    ) -> None:
        self.motors = motors
        self.open_loop = open_loop  # q_hat = f(l_cmd) instead of the estimate
        self.tendons = tendons
        self.targets = [(float(t0), np.asarray(q, float)) for t0, q in targets]
        self.params = params
        self.l_cmd = tendons.tendon_lengths(np.zeros((len(tendons.B), 2)))
        self._t = None

    def target(self, t: float) -> np.ndarray:
        """The set point in force at t, (n, 2), rad (straight before the first)."""
        return target_at(self.targets, t, len(self.tendons.B))

    def act(self, est: Estimate) -> None:
        """One control period on an estimate: new lengths to the motors."""
        dt = 0.0 if self._t is None else est.t - self._t
        self._t = est.t
        q_hat = self.tendons.q_of(self.l_cmd) if self.open_loop else est.q
        self.l_cmd = control_step(
            self.tendons, self.target(est.t), q_hat, self.l_cmd, dt, self.params
        )
        self.motors.set_lengths(self.l_cmd)


class _Reporter:
    """Hands status lines to ``fn`` in a thread of its own, through a one-slot queue: when the
    consumer is slow, new lines replace the waiting one and the loop never waits."""

    def __init__(self, fn: Callable[[str], None]) -> None:
        self._fn = fn
        self._q: queue.Queue[str | None] = queue.Queue(maxsize=1)
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def offer(self, line: str) -> None:
        try:
            self._q.put_nowait(line)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while (line := self._q.get()) is not None:
            self._fn(line)

    def close(self) -> None:
        while True:
            try:
                self._q.put(None, timeout=0.5)
                break
            except queue.Full:  # consumer stuck on a line: give up waiting, it is a daemon
                return
        self._thread.join(2.0)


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
