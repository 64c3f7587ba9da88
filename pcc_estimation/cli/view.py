"""``pcc view``: a recording and its estimates in rerun, to scrub through time."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .common import CliError, _check_output, _load, _read_estimates, add_force


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``view`` and its options."""
    v = sub.add_parser(
        "view",
        help="a recording and its estimates in rerun (3-D shapes, q, drift, tip error)",
        description="Show a recording in rerun on its time timeline (s): each estimate's "
        "backbone by forward kinematics against the truth (simulated) or the motion-capture "
        "bodies, each IMU's measured orientation as an x-y-z triad (red, green, blue), and q, "
        "drift (deg) and tip error (% of length) as time series. Needs the view extra: "
        "pip install 'pcc-estimation[view]'. Without --save or --connect a viewer is "
        "spawned (a display is needed).",
    )
    v.add_argument("recording", help="recording folder (meta.json, frames.csv)")
    v.add_argument(
        "estimates",
        nargs="*",
        metavar="EST.csv",
        help="estimate CSVs of the recording (pcc reprocess, pcc live --record), each shown "
        "under its file name; none: the recording alone",
    )
    where = v.add_mutually_exclusive_group()
    where.add_argument(
        "--save", metavar="FILE.rrd", help="write the rerun recording into FILE.rrd, no viewer"
    )
    where.add_argument(
        "--connect",
        metavar="ADDR",
        help="send to a running rerun viewer at HOST:PORT or a rerun+http:// URL",
    )
    where.add_argument(
        "--spawn",
        action="store_true",
        help="start a rerun viewer and send to it (the default where a display is)",
    )
    v.add_argument(
        "--skip-bad",
        action="store_true",
        help="skip bad rows of the recording (count and report them) instead of stopping",
    )
    add_force(v)
    v.set_defaults(func=run)
    return v


def _names(paths: list[str]) -> list[str]:
    """Each estimate's name: its file's stem, with its folder where two stems are the same."""
    stems = [Path(p).stem for p in paths]
    return [
        f"{Path(p).parent.name}/{s}" if stems.count(s) > 1 else s
        for p, s in zip(paths, stems, strict=True)
    ]


def run(args: argparse.Namespace) -> int:
    """Build the scene, send it to rerun and say where it went."""
    from ..calibration import calibrate
    from ..errors import PccError
    from ..output import recording_inputs
    from ..viewer import Sink, build_scene, import_rerun, log_scene, rerun_stream

    import_rerun("pcc view")  # before any work: the one line that says how to get it
    save = None
    if args.save:
        inputs = [*recording_inputs(args.recording), *args.estimates]
        save = _check_output(args, args.save, kind="file", inputs=inputs)
    if len(set(_names(args.estimates))) < len(args.estimates):
        raise CliError("an estimate file is given twice")
    sink = Sink(save=save, connect=args.connect)
    rec = _load(args.recording, args.skip_bad)
    estimates = {}
    for name, path in zip(_names(args.estimates), args.estimates, strict=True):
        estimates[name] = _read_estimates(path, rec)  # the message names the file
    try:
        calibration = calibrate(rec)
    except PccError as e:  # the shapes and series do not need it; the IMU frames do
        print(f"pcc: note: {rec.source}: no IMU frames ({e})", file=sys.stderr)
        calibration = None
    t0 = time.perf_counter()
    scene = build_scene(rec, estimates, calibration)
    built = time.perf_counter() - t0
    for note in scene.notes:
        print(f"pcc: note: {note}", file=sys.stderr)
    with rerun_stream(sink, scene.name, rec.n, what="pcc view") as stream:
        t1 = time.perf_counter()
        log_scene(stream, scene)
        sent = time.perf_counter() - t1
    where = sink.save or (sink.connect and f"the viewer at {sink.connect}") or "a new viewer"
    print(
        f"{scene.frames} frames, {len(scene.tracks)} estimate(s) of {scene.name} to {where} "
        f"(scene {built:.2f} s, sent in {sent:.2f} s)"
    )
    return 0
