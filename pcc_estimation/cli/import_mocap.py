"""``pcc import-mocap``: add motion-capture poses from an OptiTrack Motive CSV export."""

from __future__ import annotations

import argparse

import pandas as pd

from .. import schema
from ..argtypes import finite_float, positive_float
from ..mocap import FLIP_POLICIES, LENGTH_UNITS
from ..recording import RECORDING_FILES
from .common import CliError, _check_output, _load, add_common, add_force


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``import-mocap`` and its options."""
    im = sub.add_parser(
        "import-mocap",
        help="add motion-capture poses from an OptiTrack Motive CSV export",
        description="Read a Motive CSV export (Motive 1.x, 2.x or 3.x; quaternion or Euler "
        "rotations; lengths in the export's units), drop held (repeated) samples and repair "
        "relabelling flips of each mapped rigid body, align it in time with a recording (given "
        "offset, or estimated from angular speeds, refused when not determined) and write a "
        "copy of the recording with mc_ columns (slerp-resampled; blank where occluded).",
    )
    im.add_argument("csv", help="Motive CSV export")
    im.add_argument("--recording", required=True, metavar="REC", help="IMU recording folder")
    im.add_argument(
        "--map",
        action="append",
        metavar="BODY=NAME",
        help="project body (base, seg1, ...) = Motive rigid body name (repeatable)",
    )
    im.add_argument(
        "--offset",
        type=finite_float("s"),
        metavar="S",
        help="Motive time at the recording's t = 0, s (default: estimated from angular speeds)",
    )
    im.add_argument(
        "--max-offset",
        type=positive_float("s"),
        default=10.0,
        metavar="S",
        help="search range of the estimated offset, +/- s",
    )
    im.add_argument("--up", choices=["y", "z"], default="y", help="Motive's up axis")
    im.add_argument(
        "--units",
        choices=sorted(LENGTH_UNITS),
        help="length unit of an export whose header does not say (default: Meters)",
    )
    im.add_argument(
        "--flips",
        choices=FLIP_POLICIES,
        default="repair",
        help="what to do with samples of a rigid body in a flipped labelling",
    )
    im.add_argument("--out", required=True, metavar="DIR", help="recording folder to write")
    add_common(im, skipped="", progress=False)
    add_force(im)
    im.set_defaults(func=run)
    return im


def run(args: argparse.Namespace) -> int:
    """Align the Motive export with the recording and write the copy with mc_ columns."""
    from ..mocap import (
        check_map,
        clean_track,
        estimate_time_offset,
        mocap_columns,
        read_motive_export,
    )
    from ..output import recording_inputs
    from ..recording import write_recording

    _check_output(
        args,
        args.out,
        writes=RECORDING_FILES,
        inputs=[*recording_inputs(args.recording), args.csv],
    )
    rec = _load(args.recording, args.skip_bad)
    export = read_motive_export(args.csv, up_axis=args.up, length_units=args.units)
    print(f"read {args.csv}: {export.describe()}")
    bodies = dict(export.bodies)
    names = dict(kv.split("=", 1) for kv in _kv_list(args.map, "--map BODY=NAME"))
    check_map(rec, bodies, names)
    for motive_name in dict.fromkeys(names.values()):
        bodies[motive_name], report = clean_track(bodies[motive_name], flips=args.flips)
        print(report.line())
    offset = args.offset
    if offset is None:
        last = max((b for b in names if b.startswith("seg")), default=None)
        if last is None:
            raise CliError("--offset is needed when no segN body is mapped (to align on)")
        fit = estimate_time_offset(rec, bodies[names[last]], int(last[3:]), args.max_offset)
        offset = fit.offset_s
        print(f"time offset from angular speeds of {last}: {fit.describe()}")
    cols = mocap_columns(rec, bodies, names, offset)
    frames = rec.frames.drop(columns=[c for c in cols.columns if c in rec.frames.columns])
    frames = pd.concat([frames.reset_index(drop=True), cols], axis=1)
    out = write_recording(args.out, rec.meta, frames, force=args.force)
    covered = ", ".join(
        f"{b} {int(cols[schema.mc_position(b)[0]].notna().sum())} of {len(rec)}" for b in names
    )
    print(f"wrote {out} with mc_ columns for {', '.join(names)} (frames covered: {covered})")
    return 0


def _kv_list(values: list[str] | None, what: str) -> list[str]:
    """The ``KEY=VALUE`` options ``values`` (at least one; ``what`` names them in errors)."""
    out = []
    for v in values or []:
        if "=" not in v:
            raise CliError(f"{what} expected, got {v!r}")
        out.append(v)
    if not out:
        raise CliError(f"at least one {what} is needed")
    return out
