"""``pcc import table``: a lab's own log (CSV, TSV, whitespace) into a recording, by a spec."""

from __future__ import annotations

import argparse
import sys
import textwrap

from .. import schema
from ..recording import RECORDING_FILES
from .common import _check_output, add_force

#: The epilog of ``pcc import table --help``: the spec's layout and an example.
EPILOG = textwrap.dedent(
    """\
    The spec (YAML or JSON) is meta.json's layout (robot, tendons, calibration;
    rate_hz optional: else the median interval of the time column) plus a table
    section; columns are 0-based indices or header names:
      robot: {segments: [{length: 0.25, tendons: [{column: tendon1_length,
              angle_deg: 0, radius: 0.02}]}, {length: 0.25}]}
      calibration: {straight_until: 2.0}
      table:
        delimiter: auto        # auto, ",", "\\t", ";", whitespace
        header: auto           # auto, true, false
        time: {column: 0, unit: ms}          # or {rate_hz: 100}
        start: 12.5            # log time window kept, s (optional; also stop)
        imus:                  # one per segment, or: imus: none (mocap-only folder)
          - {quaternion: [1, 2, 3, 4], order: wxyz}
          - {quaternion: [qx2, qy2, qz2, qw2], order: xyzw}
        mocap:
          seg2: {position: [9, 10, 11], unit: mm, quaternion: [12, 13, 14, 15],
                 order: xyzw}
        tendons:               # m = scale * value + offset
          tendon1_length: {column: 16, scale: 0.2, offset: 0.0}
        carry: {pressure_psi: 17}

    t is re-zeroed at the first frame kept (its log time: source.t0_log_s in
    meta.json); calibration windows are in that time. A bad cell stops with one
    line naming the row, line and column (--skip-bad skips such rows, counted).

    example (datasets/specs/):
      pcc import table datasets/specs/example-lab-log.txt \\
          --spec datasets/specs/example-lab-log.yaml --out rec"""
)


def add_parser(isub) -> argparse.ArgumentParser:
    """Add the format ``table`` of ``pcc import`` (:mod:`.imports`) and its options."""
    tp = isub.add_parser(
        "table",
        help="a lab log (CSV, TSV or whitespace-separated text) by a YAML/JSON spec",
        description="Read a lab's own log as a spec says (columns, units, quaternion order, "
        "encoder scales, the robot and its calibration windows) and write a pcc-recording/1 "
        "folder. Rows are kept as logged (no resampling).",
        epilog=EPILOG,
    )
    tp.add_argument("log", help="the log: CSV, TSV, semicolon- or whitespace-separated text")
    tp.add_argument("--spec", required=True, metavar="FILE", help="import spec, YAML or JSON")
    tp.add_argument("--out", required=True, metavar="DIR", help="recording folder to write")
    tp.add_argument("--name", help="recording name (default: the spec's name, else the log's)")
    tp.add_argument(
        "--skip-bad",
        action="store_true",
        help="skip rows with a bad cell (counted and reported) instead of stopping at the first",
    )
    add_force(tp)
    tp.set_defaults(func=run)
    return tp


def run(args: argparse.Namespace) -> int:
    """Import the log and report what was written."""
    from ..tables import import_table

    _check_output(args, args.out, writes=RECORDING_FILES, inputs=[args.log, args.spec])
    res = import_table(
        args.log, args.spec, args.out, skip_bad=args.skip_bad, force=args.force, name=args.name
    )
    for note in res.notes:
        print(f"pcc: note: {note}", file=sys.stderr)
    if res.skipped:
        more = f" (+{len(res.skipped) - 1} more)" if len(res.skipped) > 1 else ""
        print(
            f"pcc: skipped {len(res.skipped)} bad row(s) of {res.rows} in {args.log}: "
            f"{res.skipped[0]}{more}",
            file=sys.stderr,
        )
    f, meta = res.frames, res.meta
    bodies = sorted({c[3:].rsplit("_", 1)[0] for c in f.columns if c.startswith("mc_")})
    tendons = [c for c in f.columns if c in {t.column for t in meta.robot.tendons}]
    imus = f"{meta.robot.n} IMU(s)" if res.has_imus else "no IMUs (a mocap-only folder)"
    print(
        f"wrote {res.path}: {len(f)} frames at {meta.rate_hz:g} Hz "
        f"({f[schema.T].iloc[-1]:.3f} s from log time {res.t0_log:g} s), {imus}, "
        f"motion capture: {', '.join(bodies) or 'none'}, tendons: {', '.join(tendons) or 'none'}"
    )
    if not res.has_imus:
        print(f"  pcc simulate --from-mocap {res.path} synthesises the IMUs from the mc_ bodies")
    return 0
