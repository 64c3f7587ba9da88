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

One bad report never stops a run. A zero, non-finite or absurd quaternion (the one check,
:func:`~pcc_estimation.recording.quaternion_faults`, that the recording reader applies too) is
recorded as received, counted for its IMU and warned about once per IMU; that frame's estimate
is NaN and marked invalid while the estimator keeps its state, so ``pcc reprocess --skip-bad`` of
the recording gives the same rows. The calibration window leaves such frames out (as
``--skip-bad`` does). A board reset (counter and clock back to zero) is warned about and
bridged by one frame interval, so time stays strictly increasing. Memory stays flat however
long the run: latency statistics are bounded (:class:`LatencyStats`), nothing else is kept per
frame.
"""

from __future__ import annotations

import math
import queue
import random
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .calibration import CalibrationError, calibrate_tendons, calibrate_window
from .control import ControllerParams, TendonMap, control_step, target_at
from .drivers.imu import DeviceError, ImuStream, imu_count_error
from .drivers.imu_protocol import ImuFrame
from .drivers.motors import TendonMotors
from .estimators.base import Estimate, Estimator, Frame
from .kinematics import matrix_to_quat_wxyz
from .mahony import MahonyFilter
from .recorder import Recorder
from .recording import QUAT_FAULTS, CalibrationSpec, Meta, RobotSpec, imu_columns, quaternion_faults
from .viewer import ShapeView

__all__ = ["LatencyStats", "LiveStats", "ShapeLoop", "run_live"]


class LatencyStats:
    """Latency samples in memory that does not grow with the run.

    Count and maximum are exact; the median and percentiles come from a uniform reservoir of
    ``capacity`` samples (exact while the run has fewer; Vitter's algorithm R, seeded), the
    status line's from the last ``recent``.

    Parameters
    ----------
    capacity : int
        Reservoir size (4096 floats: 32 kB).
    recent : int
        Samples kept for the status line.
    seed : int
        Of the reservoir's replacement choices.
    """

    def __init__(self, capacity: int = 4096, recent: int = 50, seed: int = 0) -> None:
        self.count = 0
        self.max = math.nan
        self._reservoir = np.empty(capacity)
        self._recent: deque[float] = deque(maxlen=recent)
        self._rng = random.Random(seed)

    def add(self, seconds: float) -> None:
        """One sample, s."""
        self.count += 1
        if not seconds <= self.max:  # also the first (max NaN)
            self.max = seconds
        self._recent.append(seconds)
        cap = len(self._reservoir)
        if self.count <= cap:
            self._reservoir[self.count - 1] = seconds
        else:
            j = self._rng.randrange(self.count)
            if j < cap:
                self._reservoir[j] = seconds

    def sample(self) -> np.ndarray:
        """The reservoir: every sample so far, or a uniform subset of ``capacity`` of them, s."""
        return self._reservoir[: min(self.count, len(self._reservoir))].copy()

    def recent(self) -> list[float]:
        """The last ``recent`` samples, s."""
        return list(self._recent)


@dataclass
class LiveStats:
    """What a live run measured."""

    frames: int = 0
    latency: LatencyStats = field(default_factory=LatencyStats)  # last byte read -> estimate
    behind: int = 0  # frames whose estimate came later than one frame interval after arrival
    bad: list[int] = field(default_factory=list)  # bad reports per IMU
    restarts: int = 0  # board resets bridged
    started: float = field(default_factory=time.monotonic)

    def summary(self) -> str:
        """One line: frames, rate, latency median / p99 / max, frames behind, bad reports per
        IMU, board restarts."""
        lat = self.latency.sample() * 1e3 if self.latency.count else np.array([math.nan])
        dur = time.monotonic() - self.started
        line = (
            f"{self.frames} frames in {dur:.1f} s ({self.frames / max(dur, 1e-9):.1f} Hz); "
            f"latency median {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
            f"max {1e3 * self.latency.max:.2f} ms; {self.behind} frame(s) behind; "
            f"bad reports per IMU {_counts(self.bad)}"
        )
        if self.restarts:
            line += f"; {self.restarts} board restart(s)"
        return line


def _counts(bad: list[int]) -> str:
    return "[" + " ".join(str(b) for b in bad) + "]"


def _warn(line: str) -> None:
    print(f"pcc: warning: {line}", file=sys.stderr, flush=True)


class _StreamClock:
    """The board's clock as stream time, s, from 0 at the first frame: uint32 wraps unrolled,
    restarts (:attr:`ImuFrame.restarted`) bridged by one frame interval. Integer microseconds,
    so the times are exact however long the run."""

    def __init__(self, period_us: int) -> None:
        self.period_us = period_us
        self._us: int | None = None
        self._last = 0

    def __call__(self, frame: ImuFrame) -> float:
        if self._us is None:
            self._us = 0
        elif frame.restarted:
            self._us += self.period_us
        else:
            self._us += (frame.t_us - self._last) & 0xFFFFFFFF
        self._last = frame.t_us
        return self._us * 1e-6


def _mahony_step(flt: MahonyFilter, dt: float, gyro, accel, mag) -> np.ndarray:
    """One filter update, or NaN (a bad report) with the filter's state kept: for raw signals
    that are not finite, or an update that would leave it non-finite (the first reading
    initialises it, and an all-zero one, as a board sends while starting, cannot)."""
    nan = np.full((3, 3), np.nan)
    if not (np.isfinite(gyro).all() and np.isfinite(accel).all() and np.isfinite(mag).all()):
        return nan
    R0, bias0 = flt.R, flt.bias.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        R = flt.update(dt, gyro, accel, mag)
    if np.isfinite(R).all():
        return R
    flt.R, flt.bias = R0, bias0
    return nan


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
    warn: Callable[[str], None] = _warn,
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
    warn : callable
        Receives one line per event worth a warning: the first bad report of each IMU, each
        board restart (default: stderr, ``pcc: warning: ...``).

    Returns
    -------
    LiveStats

    Raises
    ------
    DeviceError
        From the stream (stalled, disconnected), or frames of another IMU count than the
        robot's.
    ValueError
        The calibration window has too few frames with good reports from every IMU (naming the
        IMUs), or the run ended before the window did.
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
    filtered_at = [0.0] * n  # time of each filter's last update
    stats = LiveStats(bad=[0] * n)
    status = _Reporter(report) if report is not None else None
    pending: list[tuple[Frame, ImuFrame]] = []
    recorder: Recorder | None = None
    est_file = None
    est_columns: list[str] | None = None
    last_report = time.monotonic()
    period = 1.0 / rate_hz
    clock = _StreamClock(max(1, round(1e6 / rate_hz)))
    t = -math.inf
    recorded = robot
    if tendon_of is None:  # no tendon readings: a meta declaring them would not be readable
        recorded = replace(robot, segments=tuple(replace(s, tendons=()) for s in robot.segments))
    meta = Meta(rate_hz, recorded, CalibrationSpec(straight_until=calibration_s), name=name)
    try:
        if record is not None:
            recorder = Recorder(record, meta, columns)
            est_file = open(Path(record) / "estimates.csv", "w", buffering=1)  # noqa: SIM115
        calibrated = False
        while True:
            frames = stream.read()
            if len(frames) > 1:
                stats.behind += len(frames) - 1
            for f in frames:
                if f.quat_wxyz.shape[0] != n:
                    raise imu_count_error(stream.port, f.quat_wxyz.shape[0], n)
                t_prev, t = t, clock(f)
                if f.restarted:
                    stats.restarts += 1
                    warn(
                        f"{stream.port}: the IMU board restarted (frame {f.seq}, board time "
                        f"{f.t_us * 1e-6:.3f} s) after t={t_prev:.3f} s; time goes on from there "
                        "by one frame interval"
                    )
                if t > duration:
                    if not calibrated:
                        raise DeviceError(
                            f"{stream.port}: the run ended at t={t_prev:.2f} s, before the "
                            f"calibration window (t <= {calibration_s:g} s) was complete: "
                            "no estimates"
                        )
                    return stats
                quat = f.quat_wxyz
                if raw:
                    if f.gyro is None:
                        raise DeviceError(
                            f"{stream.port}: raw mode expected, the board sends fused"
                        )
                    R = []
                    for i, flt in enumerate(filters):
                        dt = t - filtered_at[i] if flt.R is not None else 0.0
                        R.append(_mahony_step(flt, dt, f.gyro[i], f.accel[i], f.mag[i]))
                        if flt.R is not None and np.isfinite(R[-1]).all():
                            filtered_at[i] = t
                    R = np.array(R)
                    ok = np.isfinite(R).all(axis=(1, 2))
                    quat = np.full((n, 4), np.nan)
                    if ok.any():
                        quat[ok] = matrix_to_quat_wxyz(R[ok])
                faults = quaternion_faults(quat)
                for i in np.flatnonzero(faults):
                    if not stats.bad[i]:
                        warn(
                            f"{stream.port}: imu{i + 1}: {QUAT_FAULTS[faults[i]]} at t={t:.3f} s "
                            f"(frame {f.seq}); frames with a bad report are skipped and counted"
                        )
                    stats.bad[i] += 1
                lengths = None
                if motors is not None:
                    lengths = motors.read_lengths()
                tendons = None if tendon_of is None else lengths[tendon_of]
                frame = Frame(t, quat, valid=not faults.any(), tendon_lengths=tendons)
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
                    window = [p for p, _ in pending if p.t <= calibration_s]
                    try:
                        cal = calibrate_window(np.array([p.quat_wxyz for p in window]), robot)
                    except CalibrationError as e:
                        raise DeviceError(
                            f"{stream.port}: {e}; keep the robot straight and still until the "
                            f"IMUs report (the window is t <= {calibration_s:g} s)"
                        ) from None
                    if tendon_of is not None:  # the tendons' zeros, from the same window
                        zeros = [p.tendon_lengths for p in window if p.valid]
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
                        stats.latency.add(lat)
                        if lat > period:
                            stats.behind += 1
                    if est_file is not None:
                        row = est.row()
                        if est_columns is None:
                            est_columns = list(row)
                            est_file.write(",".join(est_columns) + "\n")
                        est_file.write(
                            ",".join(_cell(row.get(c, math.nan)) for c in est_columns) + "\n"
                        )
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
    lat = stats.latency.recent() or [math.nan]
    return (
        f"t={est.t:7.2f} s  frames {stats.frames}  latency {1e3 * np.median(lat):.2f} ms  "
        f"drift [deg] {drift}  behind {stats.behind}  bad {_counts(stats.bad)}"
    )
