"""The live loop: one frame at a time from the board to the recording and the estimate.

:class:`LiveConfig` holds a run's settings, :class:`LiveRun` the run (one method per concern:
a frame read and clocked, its orientations and bad reports, the tendons, the recording, the
calibration window and its late estimates, estimating, control and reporting), and
:func:`run_live` is the entry point with every setting as a parameter.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from .. import schema
from ..calibration import CalibrationError, calibrate_tendons, calibrate_window
from ..drivers.imu import DeviceError, ImuStream, imu_count_error
from ..drivers.imu_protocol import ImuFrame
from ..drivers.motors import TendonMotors
from ..estimators.base import Estimate, Estimator, Frame
from ..recorder import Recorder
from ..recording import (
    QUAT_FAULTS,
    CalibrationSpec,
    Meta,
    RobotSpec,
    quaternion_faults,
    quaternions_good_single,
)
from .frames import RawOrientations, StreamClock
from .report import Reporter, status_line, warn_stderr
from .shape_loop import ShapeLoop
from .stats import LiveStats
from .truth import FrameTruth

if TYPE_CHECKING:  # a viewer is imported only by a run that shows one
    from ..viewer import RerunLiveView, ShapeView

__all__ = ["LiveConfig", "LiveRun", "run_live"]

#: Extra frames.csv columns of live recordings: the host's arrival time (monotonic clock, s)
#: and the board's frame counter.
HOST_T = "host_t"
MCU_SEQ = "mcu_seq"


@dataclass(frozen=True)
class LiveConfig:
    """A live run's settings (see :func:`run_live` for each)."""

    robot: RobotSpec
    rate_hz: float
    duration: float
    record: str | Path | None = None
    calibration_s: float = schema.DEFAULT_CALIBRATION_S
    report_every: float = 1.0
    name: str = "live"
    raw: bool = False
    replace_recording: bool = False


def _tendon_positions(robot: RobotSpec, motor_cols: list[str]) -> list[int] | None:
    """Position in the motors' reading of each tendon the robot's meta declares, or None when
    it declares none or one the motors do not read."""
    wanted = [t.column for seg in robot.segments for t in seg.tendons]
    if wanted and all(c in motor_cols for c in wanted):
        return [motor_cols.index(c) for c in wanted]
    return None


class LiveRun:
    """One live run; :meth:`run` reads the stream until ``config.duration``.

    Parameters
    ----------
    config : LiveConfig
    stream, estimator, motors, view, control, truth, report, warn
        As for :func:`run_live`.
    """

    def __init__(
        self,
        config: LiveConfig,
        stream: ImuStream,
        estimator: Estimator,
        *,
        report: Callable[[str], None] | None = print,
        motors: TendonMotors | None = None,
        view: ShapeView | RerunLiveView | None = None,
        control: ShapeLoop | None = None,
        truth: FrameTruth | None = None,
        warn: Callable[[str], None] = warn_stderr,
    ) -> None:
        self.config, self.stream, self.estimator = config, stream, estimator
        self.motors, self.view, self.control, self.warn = motors, view, control, warn
        self.truth = truth
        self._report = report
        n = self.n = config.robot.n
        self.columns = [schema.T, *schema.imu_quat_columns(n)]
        if config.raw:
            self.columns += schema.imu_raw_columns(n)
        self.tendon_of: list[int] | None = None  # see _tendon_positions
        if motors is not None:
            motor_cols = [schema.tendon_length(j) for j in range(1, len(motors.ids) + 1)]
            self.columns += motor_cols
            self.tendon_of = _tendon_positions(config.robot, motor_cols)
        if control is not None:
            self.columns += [c for i in range(1, n + 1) for c in schema.target_q(i)]
        if truth is not None:
            self.columns += truth.columns
        self.columns += [HOST_T, MCU_SEQ]
        self.raw = RawOrientations(n) if config.raw else None
        self.stats = LiveStats(bad=[0] * n)
        self.period = 1.0 / config.rate_hz
        self.clock = StreamClock(max(1, round(1e6 / config.rate_hz)))
        self.t = -math.inf
        self.calibrated = False
        self._queued = 0  # frames of the current read still to come after this one
        self.pending: list[tuple[Frame, ImuFrame]] = []  # the calibration window, so far
        self.status: Reporter | None = None
        self.recorder: Recorder | None = None
        self.est_file: TextIO | None = None
        self.est_columns: list[str] | None = None
        self.last_report = 0.0

    def meta(self) -> Meta:
        """The recording's meta.json: tendons declared only where they are read, since a meta
        declaring columns that are not there would not be readable."""
        robot = self.config.robot
        if self.tendon_of is None:
            robot = replace(robot, segments=tuple(replace(s, tendons=()) for s in robot.segments))
        spec = CalibrationSpec(straight_until=self.config.calibration_s)
        return Meta(self.config.rate_hz, robot, spec, name=self.config.name)

    def run(self) -> LiveStats:
        """Read, record and estimate until the stream passes ``duration``; see :func:`run_live`
        for what is raised."""
        meta = self.meta()
        self.status = Reporter(self._report) if self._report is not None else None
        self.last_report = time.monotonic()
        try:
            if self.config.record is not None:
                self.recorder = Recorder(
                    self.config.record, meta, self.columns, replace=self.config.replace_recording
                )
                path = Path(self.config.record) / "estimates.csv"
                self.est_file = open(path, "w", buffering=1)  # noqa: SIM115
            while True:
                frames = self.stream.read()
                # frames read together waited for the loop: all but the newest are behind
                self._queued = len(frames) - 1
                for f in frames:
                    if self._frame(f):
                        return self.stats
                    self._queued -= 1
        finally:
            self._close()

    def _close(self) -> None:
        if self.status is not None:
            self.status.close()
        if self.recorder is not None:
            self.recorder.close()
        if self.est_file is not None:
            self.est_file.close()

    def _frame(self, f: ImuFrame) -> bool:
        """One frame through the loop; True when the run is over (this frame not used)."""
        if f.quat_wxyz.shape[0] != self.n:
            raise imu_count_error(self.stream.port, f.quat_wxyz.shape[0], self.n)
        t_prev, t = self._clock(f)
        if t > self.config.duration:
            if not self.calibrated:
                raise DeviceError(
                    f"{self.stream.port}: the run ended at t={t_prev:.2f} s, before the "
                    f"calibration window (t <= {self.config.calibration_s:g} s) was complete: "
                    "no estimates"
                )
            return True
        quat = self._orientations(f, t)
        good = self._reports_good(quat, f, t)
        lengths = self.motors.read_lengths() if self.motors is not None else None
        tendons = None if self.tendon_of is None else lengths[self.tendon_of]
        frame = Frame(t, quat, valid=good, tendon_lengths=tendons)
        if self.recorder is not None:
            self.recorder.write(self._row(f, t, quat, lengths))
        if self.calibrated:
            todo = [(frame, f)]
        else:
            self.pending.append((frame, f))
            if t <= self.config.calibration_s:
                self._report_calibrating(t)
                return False
            todo = self._calibrate()
        for fr, received in todo:
            self._estimate(fr, received, live=received is f)
        return False

    def _clock(self, f: ImuFrame) -> tuple[float, float]:
        """Stream time of the frame (and of the one before), warning of a board restart."""
        t_prev = self.t
        self.t = t = self.clock(f)
        if f.restarted:
            self.stats.restarts += 1
            self.warn(
                f"{self.stream.port}: the IMU board restarted (frame {f.seq}, board time "
                f"{f.t_us * 1e-6:.3f} s) after t={t_prev:.3f} s; time goes on from there "
                "by one frame interval"
            )
        return t_prev, t

    def _orientations(self, f: ImuFrame, t: float) -> np.ndarray:
        """The frame's orientations, (n, 4) wxyz: as reported, or filtered from raw signals."""
        if self.raw is None:
            return f.quat_wxyz
        if f.gyro is None:
            raise DeviceError(f"{self.stream.port}: raw mode expected, the board sends fused")
        return self.raw(f, t)

    def _reports_good(self, quat: np.ndarray, f: ImuFrame, t: float) -> bool:
        """True if every report of the frame is usable; bad ones counted per IMU and the first
        of each IMU warned. The scalar check first: it is every frame's cost."""
        if quaternions_good_single(quat):
            return True
        faults = quaternion_faults(quat)
        for i in np.flatnonzero(faults):
            if not self.stats.bad[i]:
                self.warn(
                    f"{self.stream.port}: imu{i + 1}: {QUAT_FAULTS[faults[i]]} at t={t:.3f} s "
                    f"(frame {f.seq}); frames with a bad report are skipped and counted"
                )
            self.stats.bad[i] += 1
        return False

    def _row(self, f: ImuFrame, t: float, quat: np.ndarray, lengths) -> dict[str, float]:
        """The frames.csv row: orientations as used (raw signals too), tendon readings."""
        row = {schema.T: t, HOST_T: f.host_time, MCU_SEQ: float(f.seq)}
        for i in range(self.n):
            row |= dict(zip(schema.imu_quat(i + 1), quat[i].tolist(), strict=True))
            if self.raw is not None:
                for s, v in zip(schema.RAW_SENSORS, (f.gyro, f.accel, f.mag), strict=True):
                    cols = schema.imu_raw(i + 1, s)
                    row |= {c: float(v[i, j]) for j, c in enumerate(cols)}
        if lengths is not None:
            for j, length in enumerate(lengths.tolist(), start=1):
                row[schema.tendon_length(j)] = length
        if self.control is not None:  # the set-point the loop acts on at this frame's time
            for i, q in enumerate(self.control.target(t), start=1):
                row |= dict(zip(schema.target_q(i), q.tolist(), strict=True))
        if self.truth is not None:
            row |= self.truth(f)
        return row

    def _calibrate(self) -> list[tuple[Frame, ImuFrame]]:
        """Window complete: calibrate from exactly the frames reprocessing will use, and return
        them (to be estimated late) and this one, in order."""
        robot, window_s = self.config.robot, self.config.calibration_s
        window = [p for p, _ in self.pending if p.t <= window_s]
        try:
            cal = calibrate_window(np.array([p.quat_wxyz for p in window]), robot)
        except CalibrationError as e:
            raise DeviceError(
                f"{self.stream.port}: {e}; keep the robot straight and still until the "
                f"IMUs report (the window is t <= {window_s:g} s)"
            ) from None
        if self.tendon_of is not None:  # the tendons' zeros, from the same window
            zeros = [p.tendon_lengths for p in window if p.valid]
            cal = replace(cal, tendons=calibrate_tendons(robot, np.array(zeros)))
            for note in () if cal.tendons is None else cal.tendons.notes:
                self.warn(note)
        self.estimator.reset(cal)
        self.calibrated = True
        todo, self.pending = self.pending, []
        return todo

    def _estimate(self, frame: Frame, received: ImuFrame, live: bool) -> None:
        """Estimate one frame; ``live`` for the frame just read (not one of the window's late
        ones): only those count for latency and lateness, and only those are controlled on."""
        est = self.estimator.step(frame)
        lat = time.monotonic() - received.host_time
        self.stats.frames += 1
        if live:
            self.stats.latency.add(lat)
            # each frame counted once: queued behind a newer one, or estimated late
            if self._queued > 0 or lat > self.period:
                self.stats.behind += 1
        if self.est_file is not None:
            self._write_estimate(est)
        if self.view is not None:
            self.view.offer(est)
        if self.control is not None and live:
            self.control.act(est)
        due = time.monotonic() - self.last_report > self.config.report_every
        if self.status is not None and due and live:  # not the window's catch-up
            self.last_report = time.monotonic()
            self.status.offer(status_line(est, self.stats))

    def _report_calibrating(self, t: float) -> None:
        """The status line of the calibration window: what the operator must do, not the
        latency of estimates that do not exist yet."""
        due = time.monotonic() - self.last_report > self.config.report_every
        if self.status is not None and due:
            self.last_report = time.monotonic()
            left = max(self.config.calibration_s - t, 0.0)
            self.status.offer(
                f"t={t:7.2f} s  calibrating: keep the arm straight and still ({left:.1f} s)"
            )

    def _write_estimate(self, est: Estimate) -> None:
        """One estimates.csv row, the header (the first estimate's columns) before the first."""
        row = est.row()
        if self.est_columns is None:
            self.est_columns = list(row)
            self.est_file.write(",".join(self.est_columns) + "\n")
        self.est_file.write(",".join(_cell(row.get(c, math.nan)) for c in self.est_columns) + "\n")


def run_live(
    stream: ImuStream,
    estimator: Estimator,
    robot: RobotSpec,
    rate_hz: float,
    duration: float,
    record: str | Path | None = None,
    calibration_s: float = schema.DEFAULT_CALIBRATION_S,
    report: Callable[[str], None] | None = print,
    report_every: float = 1.0,
    name: str = "live",
    raw: bool = False,
    motors: TendonMotors | None = None,
    view: ShapeView | RerunLiveView | None = None,
    control: ShapeLoop | None = None,
    warn: Callable[[str], None] = warn_stderr,
    replace_recording: bool = False,
    truth: FrameTruth | None = None,
) -> LiveStats:
    """Run the live loop for ``duration`` seconds of stream time.

    Parameters
    ----------
    stream : ImuStream
    estimator : Estimator
    robot : RobotSpec
        Geometry (meta.json of the recording).
    rate_hz : float
        Nominal frame rate, Hz (recorded in meta.json; lateness is judged against it, and a
        board restart is bridged by one interval of it).
    duration : float
        Stop after this much stream time, s (calibration included).
    record : path, optional
        Recording folder (frames.csv, meta.json, estimates.csv).
    calibration_s : float
        Length of the straight calibration window, s.
    report : callable, optional
        Receives one status line every ``report_every`` s (None: silent), from a thread of its
        own through a one-slot queue: a slow consumer loses status lines, never frames.
    report_every : float
        Shortest interval between status lines, s.
    name : str
        The recording's name (meta.json).
    raw : bool
        The board sends raw gyro/accelerometer/magnetometer (AMG mode): a Mahony filter per IMU
        turns them into the orientations that are recorded and estimated; the raw signals are
        recorded too.
    motors : TendonMotors, optional
        Present tendon lengths are read every frame and recorded as ``tendon{j}_length``; where
        the robot's meta declares those columns as its tendons, estimators get them too (their
        zeros from the calibration window) and estimate segment lengths from them.
    view : ShapeView or RerunLiveView, optional
        Offered every estimate (never waits for a viewer).
    control : ShapeLoop, optional
        Closes the loop: after each live estimate, seed eq. 11 sets new tendon lengths. Its
        set-point at each frame is recorded (``target_seg{i}_dx, _dy``, rad).
    warn : callable
        Receives one line per event worth a warning: the first bad report of each IMU, each
        board restart (default: stderr, ``pcc: warning: ...``).
    replace_recording : bool
        Replace an existing recording in ``record`` (``--force``) when the recording starts.
    truth : FrameTruth, optional
        A simulated run's truth, recorded beside each frame (``gt_`` columns), found by the
        frame's stamp; None on hardware, which has no truth to record.

    Returns
    -------
    LiveStats

    Raises
    ------
    DeviceError
        From the stream (stalled, disconnected), or frames of another IMU count than the
        robot's; the calibration window has too few frames with good reports from every IMU
        (naming the IMUs), or the run ended before the window did.
    """
    config = LiveConfig(
        robot,
        rate_hz,
        duration,
        record,
        calibration_s,
        report_every,
        name,
        raw,
        replace_recording=replace_recording,
    )
    run = LiveRun(
        config,
        stream,
        estimator,
        report=report,
        motors=motors,
        view=view,
        control=control,
        truth=truth,
        warn=warn,
    )
    return run.run()


def _cell(v: float) -> str:
    v = float(v)
    return "" if math.isnan(v) else repr(v)
