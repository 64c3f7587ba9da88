"""``pcc import rosbag``: convert ROS 1 or ROS 2 bags into a recording."""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from .. import schema
from ..argtypes import nonneg_float, number, positive_float
from ..recording import RECORDING_FILES
from .common import CliError, _check_output, add_force

#: The epilog of ``pcc import rosbag --help``: stream syntax, conventions and an example.
EPILOG = textwrap.dedent(
    """\
    stream syntax: TOPIC[:FIELD][@ID_FIELD=ID[,ID...]]
      FIELD     dotted path of the quaternion (--imu), pose (--mocap) or point
                (--marker) in the message; default: the only one it has
                (sensor_msgs/Imu: orientation, QuaternionStamped: quaternion,
                PoseStamped: pose, TransformStamped: transform, PointStamped: point;
                float fields w, x, y, z of the message itself are a quaternion,
                named by TOPIC: with an empty FIELD)
      ID_FIELD  scalar field telling several sensors on one topic apart; with
                --imu, a list of ids makes one IMU per id, in the order given

    Quaternions are ROS (x, y, z, w) in the bag and (w, x, y, z) in the recording.
    Poses are taken as body poses in W: their frame must be the world, z up (REP 103).
    t = 0 is the first grid time; its ROS time is source.t0_ros in meta.json.

    --geometry FILE is meta.json's layout in YAML or JSON (format optional) and may
    hold the streams too (options given here replace them):
      rate_hz: 20
      robot: {segments: [{length: 0.375}, {length: 0.375, imu_s: 0.5}]}
      calibration: {straight_until: 2.0}
      rosbag: {imus: [/imu_base, "/imus@sensor_id=5"], mocap: {seg2: /tip/pose}}

    example:
      pcc import rosbag run.bag --out rec --imu /imu_base \\
          --imu "/imus:data.orientation@sensor_id=3,5" --mocap base=/vrpn/base/pose \\
          --lengths 0.375 0.375 0.375 --rate 20 --straight-until 2"""
)


def add_parser(isub) -> argparse.ArgumentParser:
    """Add the format ``rosbag`` of ``pcc import`` (:mod:`.imports`) and its options."""
    rb = isub.add_parser(
        "rosbag",
        help="ROS 1 .bag files or a ROS 2 bag (sqlite3 or mcap), no ROS installation needed",
        description="Read IMU orientations (and optional motion capture) from a ROS bag, "
        "resample every stream onto one grid at the recording's rate over the time they share "
        "(slerp for orientations), and write a pcc-recording/1 folder. Needs the rosbags "
        "package (pip install 'pcc-estimation[rosbag]').",
        epilog=EPILOG,
    )
    rb.add_argument("bag", nargs="+", help="ROS 2 bag folder (or its .db3/.mcap), or ROS 1 .bag(s)")
    rb.add_argument("--out", metavar="DIR", help="recording folder to write")
    rb.add_argument("--list", action="store_true", help="list the bag's topics and types, and exit")
    rb.add_argument(
        "--imu",
        action="append",
        metavar="TOPIC[:FIELD][@ID_FIELD=ID,...]",
        help="IMU orientation stream (repeatable, in IMU order: segment i has IMU i)",
    )
    rb.add_argument(
        "--mocap",
        action="append",
        metavar="BODY=TOPIC[:FIELD][@ID_FIELD=ID]",
        help="motion-capture pose of body base, seg1, ... -> mc_BODY_x..qz (repeatable)",
    )
    rb.add_argument(
        "--marker",
        action="append",
        metavar="NAME=TOPIC[:FIELD][@ID_FIELD=ID]",
        help="motion-capture marker position -> mc_NAME_x, y, z (repeatable)",
    )
    _add_grid_options(rb)
    add_force(rb)
    rb.set_defaults(func=run)
    return rb


def _add_grid_options(rb: argparse.ArgumentParser) -> None:
    """The options of the recording's geometry and grid, and of the bag's faults."""
    rb.add_argument("--geometry", metavar="FILE", help="robot, rate, calibration (YAML or JSON)")
    rb.add_argument(
        "--lengths", nargs="+", type=positive_float("m"), metavar="M", help="segment lengths, m"
    )
    rb.add_argument(
        "--imu-s",
        nargs="+",
        type=number(gt=0, le=1),
        metavar="FRACTION",
        help="IMU arc fractions in (0, 1], one per segment",
    )
    rb.add_argument(
        "--rate", type=positive_float("Hz"), metavar="HZ", help="frame rate of the recording, Hz"
    )
    rb.add_argument(
        "--straight-until",
        type=nonneg_float("s"),
        metavar="S",
        help="straight calibration window, s",
    )
    rb.add_argument(
        "--mocap-until", type=nonneg_float("s"), metavar="S", help="mc_seg bodies valid up to, s"
    )
    rb.add_argument("--name", help="recording name (default: the bag's)")
    rb.add_argument(
        "--stamp",
        choices=["header", "receive"],
        help="message time: header.stamp (default; messages without a header use the receive "
        "time) or the bag's receive time",
    )
    rb.add_argument(
        "--max-gap",
        type=nonneg_float("s"),
        default=0.5,
        metavar="S",
        help="do not interpolate across gaps between messages longer than this, s (frames there "
        "are blank; 0: no limit)",
    )
    rb.add_argument(
        "--skip-bad",
        action="store_true",
        help="skip IMU messages with a zero or non-finite quaternion (counted and reported; "
        "the frames around them are blank) instead of stopping at the first",
    )
    rb.add_argument(
        "--ignore-unmapped",
        action="store_true",
        help="skip messages whose ID_FIELD value no stream names instead of stopping",
    )
    rb.add_argument(
        "--msg-def",
        action="append",
        metavar="TYPE=FILE.msg",
        help="definition of a custom message type the bag does not carry (ROS 2 before Iron)",
    )


def run(args: argparse.Namespace) -> int:
    """Import the bag (or, with ``--list``, describe its topics)."""
    try:
        from .. import rosbag as rb
    except ImportError as e:
        if (e.name or "").split(".")[0] in ("rosbags", "ruamel"):
            raise CliError(
                "pcc import rosbag needs the rosbags package: pip install 'pcc-estimation[rosbag]'"
            ) from None
        raise
    if args.list:
        print(rb.describe_topics(args.bag))
        return 0
    if not args.out:
        raise CliError("--out DIR is needed (or --list to see the bag's topics)")
    inputs = [*args.bag, *([args.geometry] if args.geometry else [])]
    inputs += [kv.partition("=")[2] for kv in args.msg_def or []]
    _check_output(args, args.out, writes=RECORDING_FILES, inputs=inputs)
    geometry = rb.load_geometry(args.geometry) if args.geometry else {}
    source = args.geometry or "command line"
    section = rb.geometry_streams(geometry, source)
    specs = [*rb.parse_imu_specs(args.imu or section.imus)]
    specs += [rb.parse_named_spec(t, "body") for t in (args.mocap or section.mocap)]
    specs += [rb.parse_named_spec(t, "marker") for t in (args.marker or section.markers)]
    n_imus = sum(s.kind == "imu" for s in specs)
    meta = rb.build_meta(
        geometry,
        n_imus,
        rate_hz=args.rate,
        lengths=args.lengths,
        imu_s=args.imu_s,
        straight_until=args.straight_until,
        mocap_until=args.mocap_until,
        name=args.name,
        source=source,
    )
    msg_defs = {}
    for kv in args.msg_def or []:
        typename, sep, file = kv.partition("=")
        if not sep or not typename or not file:
            raise CliError(f"--msg-def expects TYPE=FILE.msg, got {kv!r}")
        try:
            msg_defs[typename.strip()] = Path(file).read_text()
        except UnicodeDecodeError:
            raise CliError(f"{file}: not a text file (a ROS .msg definition expected)") from None
    return _import(rb, args, meta, specs, section, msg_defs)


def _import(rb, args: argparse.Namespace, meta, specs, section, msg_defs) -> int:
    """Import with the streams ``specs`` into ``meta``'s recording, and report on every stream."""
    n_imus = sum(s.kind == "imu" for s in specs)
    res = rb.import_rosbag(
        args.bag,
        args.out,
        meta,
        specs,
        stamp=args.stamp or section.stamp or "header",
        skip_bad=args.skip_bad,
        ignore_unmapped=args.ignore_unmapped,
        max_gap=None if args.max_gap <= 0 else args.max_gap,
        msg_defs=msg_defs,
        force=args.force,
    )
    for note in res.notes:
        print(f"pcc: note: {note}", file=sys.stderr)
    for tr in res.tracks:
        if tr.invalid:
            what = "bad message(s)" if tr.spec.kind == "imu" else "occluded sample(s)"
            more = f" (+{len(tr.invalid) - 1} more)" if len(tr.invalid) > 1 else ""
            print(
                f"pcc: skipped {len(tr.invalid)} {what} of {tr.spec.label}: {tr.invalid[0]}{more}",
                file=sys.stderr,
            )
    n = len(res.frames)
    others = "".join(f", {s.kind} {s.name}" for s in specs if s.kind != "imu")
    print(
        f"wrote {res.path}: {n} frames at {meta.rate_hz:g} Hz "
        f"({res.frames[schema.T].iloc[-1]:.3f} s from ROS time {rb.format_ros_time(res.t0_ns)}), "
        f"{n_imus} IMU(s){others}"
    )
    for tr in res.tracks:
        print(
            f"  {tr.spec.name} <- {tr.spec.text()} ({tr.msgtype}, {tr.field or 'the message'}): "
            f"{len(tr.stamp_ns)} messages, {tr.stamp} stamps, "
            f"{res.blank[tr.spec.name]} blank frame(s)"
        )
    blank_imu = sum(res.blank[s.name] for s in specs if s.kind == "imu")
    if blank_imu:
        print(f"{blank_imu} IMU orientation(s) blank: pcc reprocess needs --skip-bad here")
    return 0
