"""The devices of a live or closed-loop run, wired together: IMU board, tendon motors, plant.

``pcc live`` and ``pcc control`` only parse their options and call these functions; the wiring
(which emulator stands in for which device, the tendon soft limits, the order devices close in)
lives here, with plain parameters, so a script can run the same set-ups without the command line.

Every device is closed on the way out of its run in any way (end, exception, signal), last
opened first: the view, the motors (torque off) before their bus, the board. The driver and
emulator classes are looked up when a run starts (not at import), so a test may stand faulty
ones in for them.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import schema
from .schema import DEFAULT_CALIBRATION_S

if TYPE_CHECKING:  # the viewer is imported only when a run shows one
    from .viewer import Sink

__all__ = [
    "DEFAULT_MAX_BEND_DEG",
    "ControlRun",
    "LiveRig",
    "control_on_devices",
    "control_on_hardware",
    "hardware_rig",
    "limited",
    "run_on_rig",
    "simulated_rig",
    "tendon_limits",
]

#: Largest bend of a segment the tendon soft limits allow by default, deg (``--max-bend``).
DEFAULT_MAX_BEND_DEG = 90.0
#: Retries of a transaction on an emulated motor bus (the hardware's: 3). The emulated bus is a
#: thread of this process: on a loaded machine it can wait longer for its turn than a motor's
#: answer takes (seen with two test suites beside: "motor 1 does not answer ... 4 tries" at
#: start-up); 6 retries wait 10 ms to 320 ms, 0.63 s in all, before a motor counts as silent.
EMULATED_BUS_RETRIES = 6

#: Seconds without a valid IMU frame after which a live run stops (the motors go off with it).
STALL_TIMEOUT_S = 2.0

Report = Callable[[str], Any] | None


def tendon_limits(
    robot, n_motors: int, zero: np.ndarray, max_bend_deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """Soft limits of the motors' tendons, m.

    Parameters
    ----------
    robot : RobotSpec
        The robot; its declared tendon radii and spans are used where it declares them.
    n_motors : int
        Number of motors; motor j drives column ``tendon{j}_length``.
    zero : ndarray, shape (n_motors,)
        Each tendon's zero (straight) length, m: for a routed tendon the sum of the segment
        lengths it spans (:meth:`~pcc_estimation.control.TendonMap.straight_lengths`), or 0
        for motors zeroed where they start.
    max_bend_deg : float
        Largest bend of a segment, deg.

    Returns
    -------
    lo, hi : ndarray, shape (n_motors,)
        ``zero -+ r * max_bend * k``: the most bends of ``max_bend_deg`` in each of the ``k``
        segments a tendon at radius r runs through change it (conventions.md, "Routed tendons
        and length sensors"); r and k as meta.json declares them, else the controller's default
        radius over one segment.
    """
    from .control import DEFAULT_TENDON_RADIUS

    # a declared radius 0 (a length sensor) falls back to the default radius too, as before
    declared = {
        t.column: (t.radius or DEFAULT_TENDON_RADIUS, i - a + 1)
        for t, (a, i) in zip(robot.tendons, robot.tendon_spans, strict=True)
    }
    radius, spanned = (
        np.array(
            [
                declared.get(schema.tendon_length(j), (DEFAULT_TENDON_RADIUS, 1))
                for j in range(1, n_motors + 1)
            ],
            dtype=float,
        )
        .reshape(n_motors, 2)
        .T
    )
    travel = radius * np.radians(max_bend_deg) * spanned
    zero = np.asarray(zero, dtype=float)
    return zero - travel, zero + travel


def limited(lo: np.ndarray, hi: np.ndarray):
    """Controller parameters that saturate the commands at the soft limits ``lo``, ``hi`` (the
    driver refuses anything beyond them, and stops the run)."""
    from .control import ControllerParams

    return ControllerParams(min_length=lo, max_length=hi)


# --------------------------------------------------------------------------------------------
# pcc live: a rig (IMU board and optional motors) and the live loop on it
# --------------------------------------------------------------------------------------------
@dataclass
class LiveRig:
    """What a live run reads from and drives: the IMU port and the robot behind it."""

    port: str
    robot: Any
    rate_hz: float
    calibration_s: float
    name: str
    #: The emulated IMU board of a simulated rig (started once the stream is open), else None.
    board: Any = None
    #: The tendon motors, if any.
    motors: Any = None
    #: The simulated robot's truth of each frame (:class:`~pcc_estimation.live.FrameTruth`),
    #: recorded beside it; None on hardware.
    truth: Any = None


def simulated_rig(
    stack: contextlib.ExitStack,
    scenario: str,
    duration: float,
    *,
    raw: bool = False,
    rate_hz: float | None = None,
    with_motors: bool = False,
    spool_radius: float = 0.01,
    max_bend_deg: float = DEFAULT_MAX_BEND_DEG,
    bus_state_file: str | None = None,
    report: Report = print,
    straight_until: float | None = None,
) -> LiveRig:
    """A simulated robot behind an emulated IMU board (and emulated Dynamixel motors).

    The rig carries the simulation's truth (its ``gt_`` columns), so a recording of a run on it
    is evaluable as a simulated recording is.

    Parameters
    ----------
    stack : contextlib.ExitStack
        Every device opened is registered on it, to be closed with it.
    scenario : str
        Simulator preset (``SCENARIOS``) to play; its rate and straight window are the rig's.
    duration : float
        Seconds the run will last (one more is simulated, so the board never runs dry).
    raw : bool
        The board sends raw gyro, accelerometer and magnetometer signals (AMG mode).
    rate_hz : float, optional
        Frame rate instead of the preset's, Hz.
    with_motors : bool
        Also emulated tendon motors, ``3 n`` of them (IDs 1..3n), zero at straight.
    spool_radius, max_bend_deg : float
        Motor spool radius, m, and the bend their soft limits allow, deg.
    bus_state_file : str, optional
        File where the emulated bus keeps every motor's torque state (for tests and scripts).
    report : callable, optional
        Receives one line per device set up.
    straight_until : float, optional
        End of the straight calibration window instead of the preset's, s (the simulated arm
        stays straight and drift-free until then).
    """
    from .drivers.emulators import EmulatedImuBoard
    from .live import FrameTruth
    from .simulate import SCENARIOS, simulate_recording

    # tendon lengths come from the motor driver (with_motors), not the simulator
    sc = replace(SCENARIOS[scenario], duration=duration + 1.0, raw=raw, tendons=False)
    if rate_hz:
        sc = replace(sc, rate_hz=rate_hz)
    if straight_until is not None:
        sc = replace(sc, straight_until=straight_until)
    rec = simulate_recording(sc)
    signals = None
    if raw:
        signals = tuple(
            rec.frames[[c for i in range(1, rec.n + 1) for c in schema.imu_raw(i, s)]]
            .to_numpy()
            .reshape(len(rec), rec.n, 3)
            for s in schema.RAW_SENSORS
        )
    board = EmulatedImuBoard(rec.quat_wxyz, rate_hz=sc.rate_hz, raw=signals)
    stack.callback(board.stop)
    if report:
        report(f"simulated robot {sc.name!r} behind an emulated IMU board on {board.port}")
    motors = None
    if with_motors:
        from .drivers.dynamixel_bus import EmulatedDynamixelBus

        ids = list(range(1, 3 * rec.n + 1))
        bus = EmulatedDynamixelBus(ids, state_file=bus_state_file)
        stack.callback(bus.stop)
        motors = _open_motors(
            stack, bus.port, ids, rec.robot, spool_radius, max_bend_deg, EMULATED_BUS_RETRIES
        )
        if report:
            report(f"emulated tendon motors {ids} on {bus.port}")
    truth = FrameTruth.of_frames(rec.frames, board.period_us)
    return LiveRig(
        board.port, rec.robot, sc.rate_hz, sc.straight_until, "live-sim", board, motors, truth
    )


def hardware_rig(
    stack: contextlib.ExitStack,
    imu_port: str,
    meta,
    calibration_s: float,
    *,
    motor_port: str | None = None,
    motor_ids: Sequence[int] | None = None,
    spool_radius: float = 0.01,
    max_bend_deg: float = DEFAULT_MAX_BEND_DEG,
) -> LiveRig:
    """The IMU board on ``imu_port`` and, with ``motor_port``, the Dynamixel tendon motors
    ``motor_ids`` (in tendon order, zero at their start lengths), of the robot ``meta``
    (:class:`~pcc_estimation.recording.Meta`) declares."""
    motors = None
    if motor_port:
        ids = list(motor_ids)
        motors = _open_motors(stack, motor_port, ids, meta.robot, spool_radius, max_bend_deg)
    return LiveRig(imu_port, meta.robot, meta.rate_hz, calibration_s, meta.name, motors=motors)


def _open_motors(stack, port, ids, robot, spool_radius, max_bend_deg, retries=3):
    """Tendon motors on ``port``, zero where they start, soft limits from ``max_bend_deg``."""
    from .drivers.motors import TendonMotors

    lo, hi = tendon_limits(robot, len(ids), np.zeros(len(ids)), max_bend_deg)
    return stack.enter_context(
        TendonMotors(
            port, ids, spool_radius=spool_radius, min_length=lo, max_length=hi, retries=retries
        )
    )


def run_on_rig(
    rig: LiveRig,
    estimator,
    duration: float,
    record: str | Path | None = None,
    *,
    baud: int = 115200,
    raw: bool = False,
    view: bool = False,
    view_png: str | None = None,
    view_rerun: Sink | None = None,
    report: Report = print,
    replace_recording: bool = False,
):
    """The live loop (:func:`~pcc_estimation.live.run_live`) on ``rig`` for ``duration`` s,
    recorded into ``record`` (an existing recording there replaced when the new one starts, if
    ``replace_recording``); with ``view`` or ``view_png`` a live 3D view (a window, or drawn
    off-screen into that PNG file), with ``view_rerun`` (a :class:`~pcc_estimation.viewer.Sink`)
    the estimates streamed to rerun. Returns the run's statistics."""
    from .drivers.imu import ImuStream
    from .live import run_live

    with contextlib.ExitStack() as stack:  # the view closes before the rig's devices
        shape_view = None
        if view or view_png:
            from .viewer import ShapeView

            shape_view = ShapeView(rig.robot.lengths, rig.robot.R_W_0, png=view_png)
            stack.callback(shape_view.close)
        elif view_rerun is not None:
            from .viewer import RerunLiveView

            robot = rig.robot
            label = type(estimator).name or "live"
            shape_view = RerunLiveView(view_rerun, robot.lengths, robot.R_W_0, rig.name, label)
            stack.callback(shape_view.close)
        with ImuStream(rig.port, baud, n_imus=rig.robot.n, stall_timeout=STALL_TIMEOUT_S) as stream:
            if raw and rig.board is None:
                stream.send(b"r")  # firmware command: AMG (raw) mode
            if rig.board is not None:
                rig.board.start()
            return run_live(
                stream,
                estimator,
                rig.robot,
                rig.rate_hz,
                duration,
                record,
                calibration_s=rig.calibration_s,
                report=report,
                name=rig.name,
                raw=raw,
                motors=rig.motors,
                view=shape_view,
                replace_recording=replace_recording,
                truth=rig.truth,
            )


# --------------------------------------------------------------------------------------------
# pcc control: seed eq. 11 on the motors, through the real drivers
# --------------------------------------------------------------------------------------------
@dataclass
class ControlRun:
    """A closed-loop run on the emulated devices: the plant's truth and the loop's set-points."""

    #: Times of the plant's frames, s.
    t: np.ndarray
    #: True bending of every segment, rad, shape (frames, n, 2).
    q_true: np.ndarray
    #: Set-point at each frame (zero before the loop starts), rad, shape (frames, n, 2).
    q_target: np.ndarray
    #: True heading drift of every IMU, rad, shape (frames, n).
    drift: np.ndarray
    #: The live loop's statistics (:class:`~pcc_estimation.live.LiveStats`).
    stats: Any


def control_on_hardware(
    robot,
    targets,
    estimator,
    open_loop: bool,
    *,
    imu_port: str,
    motor_port: str,
    motor_ids: Sequence[int],
    duration: float,
    record: str | Path,
    baud: int = 115200,
    rate_hz: float = 20.0,
    spool_radius: float = 0.01,
    max_bend_deg: float = DEFAULT_MAX_BEND_DEG,
    calibration_s: float = DEFAULT_CALIBRATION_S,
    report: Report = print,
    replace_recording: bool = False,
):
    """The loop of :func:`control_on_devices` on the real IMU board and motors.

    The robot must be straight when this starts: that pose is the zero of every tendon.
    ``motor_ids`` lists one motor per tendon of ``robot``, in tendon order. Returns the live
    loop's statistics.
    """
    from .control import TendonMap
    from .drivers.imu import ImuStream
    from .drivers.motors import TendonMotors
    from .live import ShapeLoop, run_live

    tendon_map = TendonMap.from_robot(robot)
    straight = tendon_map.straight_lengths()  # m, each summed over the segments it spans
    ids = list(motor_ids)
    lo, hi = tendon_limits(robot, len(ids), straight, max_bend_deg)
    with (
        TendonMotors(
            motor_port,
            ids,
            spool_radius=spool_radius,
            zero_length=straight,
            min_length=lo,
            max_length=hi,
        ) as motors,
        ImuStream(imu_port, baud, n_imus=robot.n) as stream,
    ):
        loop = ShapeLoop(motors, tendon_map, targets, limited(lo, hi), open_loop=open_loop)
        return run_live(
            stream,
            estimator,
            robot,
            rate_hz,
            duration,
            record,
            calibration_s=calibration_s,
            report=report,
            name="control",
            motors=motors,
            control=loop,
            replace_recording=replace_recording,
        )


def control_on_devices(
    robot,
    targets,
    plant,
    estimator,
    open_loop: bool,
    *,
    duration: float,
    record: str | Path,
    rate_hz: float = 20.0,
    spool_radius: float = 0.01,
    max_bend_deg: float = DEFAULT_MAX_BEND_DEG,
    calibration_s: float = DEFAULT_CALIBRATION_S,
    bus_state_file: str | None = None,
    report: Report = print,
    replace_recording: bool = False,
) -> ControlRun:
    """The closed loop through the real drivers: a simulated plant behind an emulated IMU board
    and an emulated Dynamixel bus, pcc live's loop with eq. 11 acting on the motors.

    ``plant`` (:class:`~pcc_estimation.plant.PlantParams`) sets drift, jump, load and noise.
    The recording holds the set-points (``target_seg{i}_dx, _dy``) and, found by each frame's
    stamp, the plant's truth (``gt_seg{i}_dx, _dy``, ``gt_imu{i}_drift``) beside the frames
    that arrived, so ``pcc evaluate`` reads it. ``report`` receives the line naming the
    devices' ports.
    """
    from .control import TendonMap
    from .drivers.dynamixel_bus import EmulatedDynamixelBus
    from .drivers.emulators import EmulatedImuBoard
    from .drivers.imu import ImuStream
    from .drivers.motors import TendonMotors
    from .live import ShapeLoop, run_live
    from .plant import DevicePlant

    n = robot.n
    tendon_map = TendonMap.from_robot(robot)
    ids = list(range(1, tendon_map.m + 1))  # motor j drives the map's tendon j
    # Closed last to first: the motors (torque off) before their bus, and the board.
    with contextlib.ExitStack() as stack:
        bus = EmulatedDynamixelBus(ids, state_file=bus_state_file)
        stack.callback(bus.stop)
        device_plant = DevicePlant(
            robot, bus, ids, spool_radius, rate_hz, plant, calibration_s=calibration_s
        )
        # two seconds more than the run, so the board never runs dry
        frames = int((duration + 2.0) * rate_hz)
        board = EmulatedImuBoard(np.zeros((frames, n, 4)), rate_hz=rate_hz, source=device_plant)
        stack.callback(board.stop)
        lo, hi = tendon_limits(robot, len(ids), device_plant.straight, max_bend_deg)
        motors = stack.enter_context(
            TendonMotors(
                bus.port,
                ids,
                spool_radius=spool_radius,
                zero_length=device_plant.straight,
                min_length=lo,
                max_length=hi,
                profile_velocity=0,
                retries=EMULATED_BUS_RETRIES,
            )
        )
        if report:
            report(f"simulated plant: IMU board on {board.port}, tendon motors {ids} on {bus.port}")
        loop = ShapeLoop(motors, tendon_map, targets, limited(lo, hi), open_loop=open_loop)
        with ImuStream(board.port, n_imus=n, stall_timeout=STALL_TIMEOUT_S) as stream:
            board.start()
            stats = run_live(
                stream,
                estimator,
                robot,
                rate_hz,
                duration,
                record,
                calibration_s=calibration_s,
                report=None,
                name="control-sim",
                motors=motors,
                control=loop,
                replace_recording=replace_recording,
                truth=_plant_truth(device_plant, n, board.period_us),
            )
    return _truth(device_plant, loop, n, calibration_s, stats)


def _plant_truth(device_plant, n: int, period_us: int):
    """The plant's truth of each frame the board sends: ``gt_seg{i}_dx, _dy, gt_imu{i}_drift``
    per segment, from :attr:`~pcc_estimation.plant.DevicePlant.truth` (one entry per frame, in
    the order they are sent)."""
    from .live import FrameTruth

    columns = [c for i in range(1, n + 1) for c in (*schema.gt_q(i), schema.gt_drift(i))]

    def values(k: int) -> np.ndarray:
        _, q, drift = device_plant.truth[k]  # (t, (n, 2) rad, (n,) rad)
        return np.column_stack([q, drift]).ravel()

    return FrameTruth(columns, period_us, values)


def _truth(device_plant, loop, n: int, calibration_s: float, stats) -> ControlRun:
    """The plant's truth over the run, and the loop's set-point at each of its frames."""
    t = np.array([x[0] for x in device_plant.truth])
    q_true = np.array([x[1] for x in device_plant.truth])
    drift = np.array([x[2] for x in device_plant.truth])
    q_target = np.array([loop.target(tt) if tt > calibration_s else np.zeros((n, 2)) for tt in t])
    return ControlRun(t, q_true, q_target, drift, stats)
