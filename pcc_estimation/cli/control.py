"""``pcc control``: closed-loop shape control (seed eq. 11), simulated or on hardware."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import numpy as np

from ..argtypes import finite_float, int_at_least, nonneg_float, number, positive_float
from ..devices import DEFAULT_MAX_BEND_DEG
from ..estimators import ESTIMATORS
from ..recording import RECORDING_FILES
from ..schema import DEFAULT_CALIBRATION_S
from .common import (
    SIM_BUS_STATE_ENV,
    STREAMED_FILES,
    CliError,
    _check_output,
    _estimator,
    _parse_kv,
    add_force,
    motor_ids,
)


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``control`` and its options."""
    ct = sub.add_parser(
        "control",
        help="closed-loop shape control (seed eq. 11), simulated or on hardware",
        description="Drive a simulated tendon-driven robot to bending targets with "
        "l_dot = alpha J^+ (q_target - q_hat), q_hat from an estimator (closed loop) or f(l) "
        "(open-loop); with IMU drift, a jump, noise and an optional tip load. The run is "
        "recorded.",
    )
    ct.add_argument("--sim", action="store_true", help="the simulated plant")
    ct.add_argument("--imu-port", metavar="PORT", help="serial port of the IMU board (hardware)")
    ct.add_argument(
        "--baud",
        type=int_at_least(1, "baud"),
        default=115200,
        metavar="BAUD",
        help="IMU port baud rate, baud",
    )
    ct.add_argument(
        "--motor-port", metavar="PORT", help="serial port of the Dynamixel motors (hardware)"
    )
    ct.add_argument(
        "--motor-ids",
        type=motor_ids,
        metavar="ID,...",
        help="comma-separated motor IDs, in tendon order (hardware)",
    )
    ct.add_argument(
        "--target",
        nargs="+",
        type=finite_float("deg"),
        required=True,
        metavar="DEG",
        help="DX DY per segment for each target, deg (e.g. --target 30 0 45 0)",
    )
    ct.add_argument(
        "--estimator",
        default="smoother",
        choices=["open-loop", *ESTIMATORS],
        help="what q_hat comes from: an estimator (closed loop), or open-loop: f(l) of the "
        "commanded tendon lengths",
    )
    ct.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (see pcc reprocess --help; with open-loop, of the "
        "closed-form estimates it records)",
    )
    ct.add_argument(
        "--meta",
        metavar="FILE",
        help="meta.json (or its folder) giving the robot: segments, lengths and tendons as it "
        "declares them, routed ones included (motor j drives tendon{j}_length; a segment "
        "declaring none gets three at 0/120/240 deg); instead of --segments and --length",
    )
    ct.add_argument(
        "--segments",
        type=int_at_least(1),
        metavar="N",
        help=f"equal segments, three tendons each (default: {DEFAULT_SEGMENTS})",
    )
    ct.add_argument(
        "--length",
        type=positive_float("m"),
        metavar="M",
        help=f"total length, m (default: {DEFAULT_LENGTH_M:g})",
    )
    ct.add_argument(
        "--hold", type=positive_float("s"), default=8.0, metavar="S", help="time per target, s"
    )
    ct.add_argument(
        "--duration",
        type=positive_float("s"),
        metavar="S",
        help="total run time, s, calibration window included: then the run stops cleanly "
        "(motors torque off, recording closed); the last target is held to the end, targets "
        f"starting after it are not driven (default: {DEFAULT_CALIBRATION_S:g} s of calibration "
        "plus --hold per target)",
    )
    ct.add_argument(
        "--rate",
        type=positive_float("Hz"),
        default=20.0,
        metavar="HZ",
        help="control rate, Hz",
    )
    _add_plant_options(ct)
    ct.add_argument(
        "--spool-radius",
        type=positive_float("m"),
        default=0.01,
        metavar="M",
        help="motor spool radius, m",
    )
    ct.add_argument(
        "--max-bend",
        type=number("deg", gt=0.0, le=180.0),
        default=DEFAULT_MAX_BEND_DEG,
        metavar="DEG",
        help="largest bend per segment, deg: targets beyond it are refused, and the tendons' "
        "soft limits are the travel it needs from straight",
    )
    ct.add_argument(
        "--in-process",
        action="store_true",
        help="step plant, IMUs and controller in one loop as fast as possible, instead of in "
        "real time through the emulated IMU board and motors",
    )
    ct.add_argument("--record", required=True, metavar="DIR", help="recording folder to write")
    add_force(ct)
    ct.set_defaults(func=run)
    return ct


#: ``--segments`` and ``--length`` (m) without ``--meta``: the seed's single segment.
DEFAULT_SEGMENTS, DEFAULT_LENGTH_M = 1, 0.375


def _add_plant_options(ct: argparse.ArgumentParser) -> None:
    """The simulated plant's options: drift, jump, load, noise, seed."""
    ct.add_argument(
        "--drift-rate",
        type=finite_float("deg/min"),
        default=1.0,
        metavar="DEG_PER_MIN",
        help="IMU drift, deg/min",
    )
    ct.add_argument(
        "--jump-deg",
        type=finite_float("deg"),
        default=20.0,
        metavar="DEG",
        help="drift jump of the last IMU, deg",
    )
    ct.add_argument(
        "--jump-at", type=nonneg_float("s"), default=6.0, metavar="S", help="time of the jump, s"
    )
    ct.add_argument(
        "--load",
        type=finite_float("deg"),
        default=0.0,
        metavar="DEG",
        help="bending a tip load adds, deg",
    )
    ct.add_argument(
        "--load-from",
        type=nonneg_float("s"),
        default=DEFAULT_CALIBRATION_S,  # with the first target: the straight window stays straight
        metavar="S",
        help="load from this time, s",
    )
    ct.add_argument(
        "--noise",
        type=nonneg_float("deg"),
        default=0.3,
        metavar="DEG",
        help="IMU orientation noise, deg",
    )
    ct.add_argument(
        "--seed",
        type=int_at_least(0),
        default=0,
        metavar="SEED",
        help="random seed of the plant's noise and drift (integer >= 0)",
    )


def run(args: argparse.Namespace) -> int:
    """Drive the robot (simulated, or the hardware) through the targets; report each one's
    steady error (simulated) and record the run."""
    from .. import devices
    from ..plant import run_closed_loop
    from ..recording import CalibrationSpec, Meta, write_recording

    if not args.sim and not (args.imu_port and args.motor_port and args.motor_ids):
        raise CliError(
            "pcc control needs --sim, or --imu-port, --motor-port and --motor-ids for hardware"
        )
    _check_output(
        args,
        args.record,
        writes=(*RECORDING_FILES, *STREAMED_FILES),
        inputs=[args.meta] if args.meta else [],
    )
    robot = _robot_of(args)
    targets = _targets(args.target, robot.n, args.hold, args.max_bend)
    plant = _plant(args, robot.n)
    open_loop = args.estimator == "open-loop"
    name = "closed-form" if open_loop else args.estimator  # open loop still records estimates
    est = _estimator(name, _parse_kv(args.param))
    duration, targets = _run_time(args.duration, targets, args.hold)
    if not args.sim:
        return _on_hardware(args, robot, targets, est, open_loop, duration)
    if args.in_process:
        res = run_closed_loop(
            robot, targets, duration, None if open_loop else est, rate_hz=args.rate, plant=plant
        )
        t, q_true, q_target = res.t, res.q_true, res.q_target
        calibration = CalibrationSpec(straight_until=DEFAULT_CALIBRATION_S)
        meta = Meta(args.rate, robot, calibration, name="control-sim")
        out = write_recording(
            args.record, meta, res.frames(), float_format="%.17g", force=args.force
        )
    else:
        run_ = devices.control_on_devices(
            robot,
            targets,
            plant,
            est,
            open_loop,
            duration=duration,
            record=args.record,
            rate_hz=args.rate,
            spool_radius=args.spool_radius,
            max_bend_deg=args.max_bend,
            bus_state_file=os.environ.get(SIM_BUS_STATE_ENV),
            replace_recording=args.force,
        )
        print(run_.stats.summary())
        t, q_true, q_target = run_.t, run_.q_true, run_.q_target
        out = Path(args.record)
    err = np.degrees(np.linalg.norm(q_true - q_target, axis=-1))
    for k, (t0, qt) in enumerate(targets):
        sel = (t > t0 + 0.75 * args.hold) & (t <= t0 + args.hold)
        target = ", ".join(f"{math.degrees(v):.1f}" for v in qt.ravel())
        steady = f"{np.median(err[sel]):.2f} deg" if sel.any() else "none (cut short by --duration)"
        print(f"target {k + 1} ({target}) deg: steady error {steady}")
    print(f"recorded the run in {out}")
    return 0


def _run_time(duration: float | None, targets: list, hold: float) -> tuple[float, list]:
    """The run time, s (``--duration``, else the calibration window and ``hold`` s per target),
    and the targets that start within it (a note on stderr for the others)."""
    if duration is None:
        return DEFAULT_CALIBRATION_S + hold * len(targets), targets
    if duration <= DEFAULT_CALIBRATION_S:
        raise CliError(
            f"--duration {duration:g} s ends within the straight calibration window "
            f"(t <= {DEFAULT_CALIBRATION_S:g} s): no target would be driven"
        )
    kept = [(t0, qt) for t0, qt in targets if t0 < duration]
    if len(kept) < len(targets):
        print(
            f"pcc: note: --duration {duration:g} s ends before target {len(kept) + 1} starts "
            f"(t = {targets[len(kept)][0]:g} s): {len(targets) - len(kept)} target(s) not driven",
            file=sys.stderr,
        )
    return duration, kept


def _targets(vals: list[float], n: int, hold: float, max_bend: float):
    """``--target`` values as (start time, q_target (n, 2) rad) pairs, one every ``hold`` s
    after the calibration window; a target bending a segment beyond ``max_bend`` is refused."""
    per = 2 * n
    if len(vals) % per:
        raise CliError(f"--target takes DX DY per segment ({per} numbers per target, deg)")
    targets = [
        (
            DEFAULT_CALIBRATION_S + k * hold,
            np.radians(np.array(vals[k * per : (k + 1) * per])).reshape(n, 2),
        )
        for k in range(len(vals) // per)
    ]
    for k, (_, qt) in enumerate(targets):
        bend = np.degrees(np.linalg.norm(qt, axis=1))
        if not np.all(bend <= max_bend):  # NaN too
            i = int(np.argmax(~(bend <= max_bend)))
            raise CliError(
                f"--target {k + 1}: segment {i + 1} bends {bend[i]:.1f} deg, beyond --max-bend "
                f"{max_bend:g} deg"
            )
    return targets


def _robot_of(args: argparse.Namespace):
    """The robot ``--meta`` declares, or ``--segments`` equal ones over ``--length``."""
    if not args.meta:
        return _robot(args.segments or DEFAULT_SEGMENTS, args.length or DEFAULT_LENGTH_M)
    from .. import schema
    from ..model.tendons import DEFAULT_TENDON_ANGLES_DEG
    from ..recording import read_meta

    if args.segments is not None or args.length is not None:
        raise CliError("--meta gives the segments and their lengths: drop --segments/--length")
    robot = read_meta(args.meta).robot
    # Motor j is recorded as tendon{j}_length and drives the map's tendon j (segment by segment,
    # the declared ones or three defaults): a declared tendon read from another column would be
    # recorded under the wrong name.
    k = 0
    for i, seg in enumerate(robot.segments):
        for t in seg.tendons or [None] * len(DEFAULT_TENDON_ANGLES_DEG):
            k += 1
            if t is not None and t.column != schema.tendon_length(k):
                raise CliError(
                    f"--meta: segment {i + 1} declares tendon {t.column!r} where pcc control's "
                    f"motor {k} records {schema.tendon_length(k)!r} (motor j drives the j-th "
                    "tendon, segment by segment; three for a segment declaring none)"
                )
    # The motors record their tendons' lengths (gain 1), whatever gain a wire encoder of the
    # same arm was declared with: the recorded meta must not rescale them.
    from dataclasses import replace

    return replace(
        robot,
        segments=tuple(
            replace(seg, tendons=tuple(replace(t, gain=None) for t in seg.tendons))
            for seg in robot.segments
        ),
    )


def _robot(n: int, length: float):
    """``n`` equal segments over ``length`` m, three tendons each at the default angles and
    radius (columns ``tendon1_length`` ..)."""
    from .. import schema
    from ..control import DEFAULT_TENDON_RADIUS
    from ..model.tendons import DEFAULT_TENDON_ANGLES_DEG
    from ..recording import RobotSpec, SegmentSpec, TendonSpec

    tendons = tuple(
        TendonSpec(schema.tendon_length(3 * i + j + 1), a, DEFAULT_TENDON_RADIUS)
        for i in range(n)
        for j, a in enumerate(DEFAULT_TENDON_ANGLES_DEG)
    )
    return RobotSpec(
        tuple(SegmentSpec(length / n, tendons=tendons[3 * i : 3 * i + 3]) for i in range(n))
    )


def _plant(args: argparse.Namespace, n: int):
    """The simulated plant's parameters from the options."""
    from ..plant import PlantParams

    return PlantParams(
        drift_rate_deg_per_min=args.drift_rate,
        jump_deg=args.jump_deg,
        jump_at=args.jump_at,
        load_q=tuple(np.radians([args.load] + [0.0] * (2 * n - 1))) if args.load else (),
        load_from=args.load_from,
        noise_deg=args.noise,
        seed=args.seed,
    )


def _on_hardware(args, robot, targets, est, open_loop: bool, duration: float) -> int:
    """The loop on the real IMU board and motors; their statistics and where the run is."""
    from .. import devices
    from ..control import TendonMap

    ids = args.motor_ids
    m = TendonMap.from_robot(robot).m
    if len(ids) != m:
        raise CliError(f"--motor-ids lists {len(ids)} motors, the robot has {m} tendons")
    stats = devices.control_on_hardware(
        robot,
        targets,
        est,
        open_loop,
        imu_port=args.imu_port,
        motor_port=args.motor_port,
        motor_ids=ids,
        duration=duration,
        record=args.record,
        baud=args.baud,
        rate_hz=args.rate,
        spool_radius=args.spool_radius,
        max_bend_deg=args.max_bend,
        replace_recording=args.force,
    )
    print(stats.summary())
    print(f"recorded the run in {args.record}")
    return 0
