"""``pcc live``: live estimation from the IMUs (or a simulated robot), recorded."""

from __future__ import annotations

import argparse
import contextlib
import os

from ..argtypes import int_at_least, number, positive_float, renamed
from ..control import DEFAULT_TENDON_RADIUS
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
    _estimator_help,
    _parse_kv,
    add_force,
    motor_ids,
)


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``live`` and its options."""
    from ..simulate import SCENARIOS

    lv = sub.add_parser(
        "live",
        help="live estimation from the IMUs (or a simulated robot), recorded",
        description="Read the IMU stream, calibrate from the first seconds (robot straight and "
        "still), estimate every frame and print rate, latency and drift. --sim runs a "
        "simulated robot behind an emulated IMU board on a pseudo-terminal, through the real "
        "driver.",
        epilog=_estimator_help(),
    )
    lv.add_argument("--sim", action="store_true", help="simulated robot and emulated IMU board")
    lv.add_argument(
        "--scenario",
        default="seed-dynamic",
        choices=sorted(SCENARIOS),
        metavar="NAME",
        help=f"simulator preset for --sim, one of {', '.join(sorted(SCENARIOS))}",
    )
    lv.add_argument(
        "--rate",
        type=positive_float("Hz"),
        metavar="HZ",
        help="frame rate for --sim, Hz (default: the scenario's)",
    )
    lv.add_argument("--imu-port", metavar="PORT", help="serial port of the IMU board (hardware)")
    lv.add_argument(
        "--baud",
        type=int_at_least(1, "baud"),
        default=115200,
        metavar="BAUD",
        help="IMU port baud rate, baud",
    )
    lv.add_argument("--meta", metavar="FILE", help="meta.json giving the robot geometry (hardware)")
    lv.add_argument(
        "--straight-until",
        type=positive_float("s"),
        metavar="S",
        help="end of the straight calibration window at the start (arm straight and still), s "
        f"(default: {DEFAULT_CALIBRATION_S:g} on hardware; with --sim, the scenario's)",
    )
    lv.add_argument(  # the name until 0.x: one more release, then gone
        "--calibration",
        type=positive_float("s"),
        dest="straight_until",
        action=renamed("--straight-until"),
        help=argparse.SUPPRESS,
    )
    lv.add_argument(
        "--raw", action="store_true", help="raw IMU mode (AMG): Mahony filter on the host"
    )
    lv.add_argument(
        "--motor-port", metavar="PORT", help="serial port of the Dynamixel tendon motors"
    )
    lv.add_argument(
        "--motor-ids",
        type=motor_ids,
        metavar="ID,...",
        help="comma-separated motor IDs, in tendon order",
    )
    lv.add_argument(
        "--spool-radius",
        type=positive_float("m"),
        default=0.01,
        metavar="M",
        help="motor spool radius, m",
    )
    lv.add_argument(
        "--max-bend",
        type=number("deg", gt=0.0, le=180.0),
        default=DEFAULT_MAX_BEND_DEG,
        metavar="DEG",
        help="tendon soft limits: each motor's tendon within the travel a bend of DEG per segment "
        "needs from its start length (radius from meta.json's tendons, else "
        f"{DEFAULT_TENDON_RADIUS:g} m), deg",
    )
    lv.add_argument(
        "--view",
        nargs="?",
        const="mpl",
        choices=("mpl", "rerun"),
        help="live 3D view of the shape: mpl (the default of a bare --view) a matplotlib "
        "window, rerun the estimates streamed to a rerun viewer (spawned, or --view-connect, "
        "or --view-save; needs the view extra)",
    )
    lv.add_argument(
        "--view-png", metavar="FILE", help="the mpl view drawn off-screen into FILE (headless)"
    )
    lv.add_argument(
        "--view-save",
        metavar="FILE.rrd",
        help="the rerun view written into FILE.rrd instead of a viewer (implies --view rerun)",
    )
    lv.add_argument(
        "--view-connect",
        metavar="ADDR",
        help="the rerun view sent to a running viewer at HOST:PORT or a rerun+http:// URL "
        "(implies --view rerun)",
    )
    lv.add_argument(
        "--sim-motors",
        action="store_true",
        help="with --sim: record tendon lengths from emulated Dynamixel motors",
    )
    lv.add_argument(
        "--duration",
        type=positive_float("s"),
        default=10.0,
        metavar="S",
        help="total run time, s, calibration window included: then the run stops cleanly "
        "(motors torque off, recording closed)",
    )
    lv.add_argument(
        "--estimator",
        default="closed-form",
        choices=list(ESTIMATORS),
        help="the estimator run on every frame (assumptions below)",
    )
    lv.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (see pcc reprocess --help)",
    )
    lv.add_argument("--record", metavar="DIR", help="record frames and estimates into DIR")
    lv.add_argument("--quiet", action="store_true", help="no status lines")
    add_force(lv)
    lv.set_defaults(func=run)
    return lv


def run(args: argparse.Namespace) -> int:
    """Set up the rig (simulated or hardware) and run the live loop on it."""
    from .. import devices

    if args.straight_until is not None and not args.straight_until < args.duration:
        raise CliError(
            f"--straight-until ({args.straight_until:g} s) must end before --duration "
            f"({args.duration:g} s): the calibration window is part of the run"
        )
    if args.record:  # before any device starts
        _check_output(
            args,
            args.record,
            writes=(*RECORDING_FILES, *STREAMED_FILES),
            inputs=[args.meta] if args.meta else [],
        )
    rerun_sink = _rerun_sink(args)
    est = _estimator(args.estimator, _parse_kv(args.param))
    # Leaving this block in any way (end, exception, signal) closes every device it opened.
    with contextlib.ExitStack() as stack:
        if args.sim:
            rig = devices.simulated_rig(
                stack,
                args.scenario,
                args.duration,
                raw=args.raw,
                rate_hz=args.rate,
                with_motors=args.sim_motors,
                spool_radius=args.spool_radius,
                max_bend_deg=args.max_bend,
                bus_state_file=os.environ.get(SIM_BUS_STATE_ENV),
                straight_until=args.straight_until,
            )
        else:
            rig = _hardware_rig(stack, args)
        stats = devices.run_on_rig(
            rig,
            est,
            args.duration,
            args.record,
            baud=args.baud,
            raw=args.raw,
            view=args.view == "mpl",
            view_png=args.view_png,
            view_rerun=rerun_sink,
            report=None if args.quiet else print,
            replace_recording=args.force,
        )
    print(stats.summary())
    if args.record:
        print(f"recording and estimates.csv in {args.record}")
    return 0


def _rerun_sink(args: argparse.Namespace):
    """Where ``--view rerun`` streams (None without it), checked before any device starts."""
    from ..viewer import Sink, import_rerun

    to_rerun = args.view_save or args.view_connect
    if args.view == "mpl" and to_rerun:
        raise CliError("--view-save and --view-connect are for --view rerun, not --view mpl")
    if args.view_png and (args.view == "rerun" or to_rerun):
        raise CliError("--view-png draws the mpl view; it does not go with --view rerun")
    if args.view != "rerun" and not to_rerun:
        return None
    if args.view_save and args.view_connect:
        raise CliError("--view-save and --view-connect: give one")
    import_rerun("pcc live --view rerun")  # before any device starts
    save = None
    if args.view_save:
        inputs = [args.meta] if args.meta else []
        save = _check_output(args, args.view_save, kind="file", inputs=inputs)
    return Sink(save=save, connect=args.view_connect)


def _hardware_rig(stack: contextlib.ExitStack, args: argparse.Namespace):
    """The IMU board (and motors) the options name, after checking they are named together."""
    from ..devices import hardware_rig
    from ..recording import read_meta

    if not args.imu_port or not args.meta:
        raise CliError("pcc live needs --sim, or --imu-port PORT with --meta META.json")
    meta = read_meta(args.meta)
    if args.motor_port and not args.motor_ids:
        raise CliError("--motor-port needs --motor-ids ID,ID,...")
    return hardware_rig(
        stack,
        args.imu_port,
        meta,
        DEFAULT_CALIBRATION_S if args.straight_until is None else args.straight_until,
        motor_port=args.motor_port,
        motor_ids=args.motor_ids,
        spool_radius=args.spool_radius,
        max_bend_deg=args.max_bend,
    )
