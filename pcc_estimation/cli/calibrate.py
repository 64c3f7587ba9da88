"""``pcc calibrate``: show (and optionally write) the calibration of a recording."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from .common import (
    _check_output,
    _describe_mounting,
    _describe_tendons,
    _load,
    _report_tendon_notes,
    _report_twist_mismatch,
    add_calibration_method,
    add_common,
    add_force,
)


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``calibrate`` and its options."""
    k = sub.add_parser(
        "calibrate",
        help="show (and optionally write) the calibration of a recording",
        description="Compute each IMU's alignment from the straight calibration window and, "
        "where meta.json declares calibration.bends (bends in known planes) or "
        "calibration.mocap_until (motion capture), each IMU's board mounting with its "
        "standard deviation (conventions.md, 'Board twist'; --calibration self: the twists "
        "from the recording's own motion, relative to imu1's), and from the same window the "
        "gains of tendons and wire encoders that declare none. --write-meta writes a copy of "
        "meta.json with the estimates, for this or other recordings of the same arm.",
    )
    k.add_argument("recording", metavar="REC", help="recording folder")
    k.add_argument(
        "--mocap-base", action="store_true", help="take R_W_0 from mc_base in the straight window"
    )
    add_calibration_method(k)
    k.add_argument(
        "--write-meta",
        metavar="PATH",
        help="write a copy of the recording's meta.json with the estimated mountings "
        "(imu_mount_wxyz; the estimate and the windows it came from under "
        "mounting_calibration, the windows themselves dropped) and the fitted tendon gains "
        "(each tendon's gain; the fit under tendon_calibration) to PATH (a .json file, or a "
        "folder to hold meta.json); never the recording's own. Use it as --meta of pcc live "
        "or for other recordings of the same arm.",
    )
    add_common(k, skipped="they are left out of the calibration", progress=False)
    add_force(k)
    k.set_defaults(func=run)
    return k


def run(args: argparse.Namespace) -> int:
    """Print the calibration; with ``--write-meta``, write the calibrated meta.json."""
    from ..calibration import calibrate
    from ..model.so3 import log_so3
    from ..output import atomic_write_text, recording_inputs

    out = None
    if args.write_meta:
        out = Path(args.write_meta)
        if out.suffix != ".json":  # a folder (a recording's, or one to hold meta.json)
            out = out / "meta.json"
        _check_output(args, out, kind="file", inputs=recording_inputs(args.recording))
    rec = _load(args.recording, args.skip_bad)
    cal = calibrate(rec, use_mocap_base=args.mocap_base, method=args.calibration)
    until = rec.meta.calibration.straight_until
    print(f"{rec.source}: {cal.frames} straight frames (t <= {until} s)")
    for i in range(cal.n):
        yaw = np.degrees(log_so3(cal.A[i])[2])
        print(
            f"  imu{i + 1}: alignment A = Exp({np.round(log_so3(cal.A[i]), 5).tolist()}) "
            f"(heading offset {yaw:+.2f} deg), window spread {cal.spread_deg[i]:.3f} deg RMS"
        )
    for line in _describe_mounting(cal):
        print(line)
    for line in _describe_tendons(cal, rec.tendon_columns):
        print(line)
    _report_tendon_notes(cal)
    _report_twist_mismatch(rec, cal)
    if out is not None:
        meta = rec.meta if cal.mounting is None else _calibrated_meta(rec.meta, cal, args.recording)
        meta = _with_fitted_gains(meta, cal, args.recording)
        atomic_write_text(out, json.dumps(meta.to_dict(), indent=2) + "\n")
        what = "mountings and tendon gains" if cal.gains is not None else "mountings"
        print(f"wrote {out} (meta.json with the calibrated {what})")
    return 0


def _with_fitted_gains(meta, cal, source: str):
    """A copy of ``meta`` declaring the tendon gains ``cal`` fitted (from ``source``), the fit
    under ``tendon_calibration``; ``meta`` itself without a fit."""
    tc, fit = cal.tendons, cal.gains
    if tc is None or fit is None:
        return meta
    gains = iter(tc.gain.tolist())
    segments = tuple(
        replace(seg, tendons=tuple(replace(t, gain=round(next(gains), 6)) for t in seg.tendons))
        for seg in meta.robot.segments
    )
    record = {
        "method": fit.method,
        "from": str(source),
        "gain": np.round(tc.gain, 6).tolist(),
        "gain_std": [None if not np.isfinite(s) else round(float(s), 6) for s in tc.gain_std],
        "source": list(tc.gain_source),
        "frames": fit.frames,
        "residual_mm": round(fit.residual_mm, 6),
    }
    return replace(
        meta,
        robot=replace(meta.robot, segments=segments),
        extra={**meta.extra, "tendon_calibration": record},
    )


def _calibrated_meta(meta, cal, source: str):
    """A copy of ``meta`` declaring the mountings ``cal`` estimated (from ``source``), the
    estimate under ``mounting_calibration``."""
    from ..calibration import with_mountings

    m = cal.mounting
    record = {
        "method": m.method,
        "from": str(source),
        "twist_deg": np.degrees(m.twist).round(6).tolist(),
        "twist_std_deg": np.degrees(m.twist_std).round(6).tolist(),
        "residual_deg": np.round(m.residual_deg, 6).tolist(),
        "frames": m.frames.tolist(),
    }
    if m.gauge is not None:
        record["gauge"] = m.gauge
    spec = meta.calibration
    record["bends"] = [{"from": b.start, "to": b.end, "plane_deg": b.plane_deg} for b in spec.bends]
    record["mocap_until"] = spec.mocap_until
    # The mountings are now known: the copy declares them and no windows to estimate them from
    # again (it may head other recordings of the same arm, live ones too).
    return replace(
        meta,
        robot=with_mountings(meta.robot, m.R_mount),
        calibration=replace(spec, bends=(), mocap_until=None),
        extra={**meta.extra, "mounting_calibration": record},
    )
