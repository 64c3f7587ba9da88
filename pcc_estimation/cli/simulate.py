"""``pcc simulate``: write a simulated recording, or IMUs made from a motion-capture one."""

from __future__ import annotations

import argparse
import sys

from ..recording import RECORDING_FILES, read_recording, write_recording
from .common import _check_output, add_force


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``simulate`` and its options (the simulator's own, from :mod:`..simulate`)."""
    from ..simulate import add_scenario_arguments

    s = sub.add_parser(
        "simulate",
        help="write a simulated recording",
        description="Simulate a tendon-driven PCC robot with drifting IMUs and write a "
        "pcc-recording/1 folder (seeded, reproducible). With --from-mocap, the robot is a "
        "motion-capture recording's: its rigid bodies' tip frames become drifting IMU reports "
        "(the sensor options below apply, the motion and geometry are the recording's).",
    )
    s.add_argument("--out", required=True, metavar="DIR", help="recording folder to write")
    s.add_argument(
        "--from-mocap",
        metavar="REC",
        default=None,
        help="make the IMU reports from the mc_base/mc_seg{i} bodies of recording folder REC "
        "(IMU columns optional); the straight window is --straight-until, REC's "
        "calibration.straight_until, or the first straight, still stretch found (the output "
        "starts there)",
    )
    add_scenario_arguments(s)
    add_force(s)
    s.set_defaults(func=run)
    return s


def run(args: argparse.Namespace) -> int:
    """Simulate the scenario the options describe and write it to ``--out``."""
    if args.from_mocap is not None:
        return _from_mocap(args)
    from ..simulate import scenario_from_args, write_simulation

    _check_output(args, args.out, writes=RECORDING_FILES)
    scenario = scenario_from_args(args)
    path = write_simulation(scenario, args.out, force=args.force)
    rec = read_recording(path)
    print(
        f"wrote {path} ({len(rec)} frames, {rec.n} segments, {rec.t[-1] - rec.t[0]:.1f} s "
        f"at {rec.meta.rate_hz:g} Hz, scenario {scenario.name!r}, seed {scenario.seed})"
    )
    return 0


def _from_mocap(args: argparse.Namespace) -> int:
    """``--from-mocap REC``: IMUs from REC's rigid bodies, written to ``--out``."""
    from ..recording import Recording, read_mocap_recording
    from ..simulate import from_mocap_settings, imus_from_mocap
    from ..simulate.straight_window import STRAIGHT_DEG

    _check_output(args, args.out, writes=RECORDING_FILES)
    rec = read_mocap_recording(args.from_mocap)
    settings = from_mocap_settings(args, rec.n)
    made = imus_from_mocap(rec, settings, straight_until=args.straight_until)
    # Validated as every reader will see it (blank IMU cells are bad rows there).
    Recording.from_frames(made.meta, made.frames, skip_bad=True, source=str(args.out))
    path = write_recording(args.out, made.meta, made.frames, force=args.force)
    win = made.window
    if win.how != "found" and win.max_angle_deg > STRAIGHT_DEG:
        print(
            f"pcc: note: the {win.how} straight window is not straight: a chord is up to "
            f"{win.max_angle_deg:.1f} deg off the base axis (a found one keeps within "
            f"{STRAIGHT_DEG:g} deg); marker offsets and lengths assume it is",
            file=sys.stderr,
        )
    if made.trimmed:
        print(
            f"pcc: note: the straight window starts at t = {win.start:g} s: the first "
            f"{made.trimmed} frames of {rec.source} are left out",
            file=sys.stderr,
        )
    lengths = ", ".join(f"{v * 1e3:.1f}" for v in made.meta.robot.lengths)
    print(
        f"wrote {path} ({len(made.frames)} frames, {rec.n} IMUs from motion capture of "
        f"{args.from_mocap}, seed {settings.seed})"
    )
    print(
        f"  straight window ({win.how}): {win.start:g} .. {win.until:g} s, chords within "
        f"{win.max_angle_deg:.1f} deg of the base axis, bodies below "
        f"{win.max_speed * 1e3:.0f} mm/s; segment lengths {lengths} mm"
    )
    offsets = ", ".join(f"{b} {v:.1f}" for b, v in made.offsets_deg.items())
    flips = ", ".join(f"{b} {v}" for b, v in made.flipped.items())
    occluded = ", ".join(f"{b} {v}" for b, v in made.occluded.items())
    print(f"  marker offsets removed (deg): {offsets}")
    print(f"  labelling flips repaired (frames): {flips}; occluded: {occluded}")
    blank = int(made.blank_imus.sum())
    if blank:
        per = ", ".join(f"imu{i + 1} {v}" for i, v in enumerate(made.blank_imus))
        print(f"{blank} IMU orientation(s) blank ({per}): pcc reprocess needs --skip-bad here")
    return 0
