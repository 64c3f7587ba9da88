"""Seed Table I in simulation: errors of held static poses under slow drift and a drift jump.

The seed's static experiment bent its two-segment, 0.75 m robot into nine static shapes, held each
for 15 minutes after a single calibration (2.5 h in all) and reported, at the end of every hold,
per segment the orientation error ``Delta R`` and the tip position error (cm) against motion
capture. Here the simulator (:mod:`pcc_estimation.simulate`) produces the same protocol:

- 2 segments of 0.375 m, IMUs at the segment tips, vertical base, 20 Hz;
- a straight, drift-free calibration window, then nine poses, bending angle -30..30 deg in
  7.5 deg steps (``--angles``), both segments bent by that angle in the same plane (``--plane``,
  default the x-z plane), each held ``--hold`` s after a ``--transition`` s min-jerk move;
- drift: a linear ramp of ``--drift-rate`` deg/min per IMU (random sign), a random walk, and one
  ``--jump-deg`` jump on IMU ``--jump-imu`` a quarter into the first hold (the seed's Fig. 9 shows
  an abrupt error at the start of the measurement);
- 0.3 deg orientation noise; motion capture (0.2 mm, 0.05 deg) as the truth, like the seed.

Every estimator runs on the whole recording with
``pcc_estimation.estimators.make_estimator(name).run(rec)``; errors come from
:func:`pcc_estimation.evaluation.frame_errors` against motion capture (the simulator's exact
``gt_`` columns are removed from the evaluated recording, and used only for the q and drift
errors of the summary). Each table row is the mean over the last ``--window`` s of a hold (0: the
last frame only, as in the seed).

The default ``--hold 60`` keeps the run under ~20 s; ``--hold 900`` is the seed's protocol
(2.5 h of data at 20 Hz; the reference estimator then needs a few minutes).

Outputs in ``--out``: ``table1.csv`` (one row per pose) and ``summary.csv`` (one row per
estimator). Run ``python experiments/table1_static_sweep.py --help`` for the options.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pcc_estimation.estimators import ESTIMATORS, make_estimator
from pcc_estimation.evaluation import frame_errors, summarize
from pcc_estimation.recording import Recording
from pcc_estimation.simulate import DriftJump, Scenario, simulate

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "table1"
DEFAULT_ESTIMATORS = ("baseline", "reference", "closed-form")
DEFAULT_ANGLES = tuple(7.5 * k for k in range(-4, 5))  # deg, the seed's nine poses
TOTAL_LENGTH = 0.75  # m, the seed robot without its base attachment
N_SEGMENTS = 2


def pose_list(angles_deg: tuple[float, ...], plane_deg: float = 0.0) -> tuple[tuple[float, ...]]:
    """Flat simulator poses: both segments bent by each angle in the plane at ``plane_deg``.

    Parameters
    ----------
    angles_deg : tuple of float
        Bending angle of every segment, deg.
    plane_deg : float
        Azimuth of the bending plane in every segment's base frame, deg.

    Returns
    -------
    tuple of tuple of float
        ``(dx1, dy1, dx2, dy2)`` per pose, rad.
    """
    c, s = math.cos(math.radians(plane_deg)), math.sin(math.radians(plane_deg))
    out = []
    for a in angles_deg:
        b = math.radians(a)
        out.append((b * c, b * s) * N_SEGMENTS)
    return tuple(out)


def make_scenario(args: argparse.Namespace) -> Scenario:
    """The simulated static experiment of the parsed options."""
    period = args.hold + args.transition
    # With the default angles and plane these equal the simulator's own table_one_poses(2).
    poses = pose_list(tuple(args.angles), args.plane)
    jump_t = args.straight_until + args.transition + 0.25 * args.hold
    jumps = (DriftJump(jump_t, args.jump_imu, args.jump_deg),) if args.jump_deg else ()
    return Scenario(
        name="table1-static",
        n_segments=N_SEGMENTS,
        lengths=(TOTAL_LENGTH / N_SEGMENTS,) * N_SEGMENTS,
        rate_hz=args.rate,
        duration=args.straight_until + len(poses) * period,
        straight_until=args.straight_until,
        motion="static",
        poses=poses,
        hold=args.hold,
        transition=args.transition,
        drift_rate_deg_per_min=args.drift_rate,
        drift_walk_deg_per_sqrt_min=args.drift_walk,
        jumps=jumps,
        noise_deg=args.noise,
        mocap=True,
        tendons=False,
        seed=args.seed,
    )


def hold_windows(sc: Scenario, t: np.ndarray, window: float) -> list[np.ndarray]:
    """Frame masks of the evaluation window at the end of every hold.

    Hold k (0-based) ends at ``straight_until + (k + 1) (hold + transition)``; the mask selects
    the frames of the last ``window`` s before that instant (at least the last frame).
    """
    period = sc.hold + sc.transition
    dt = 1.0 / sc.rate_hz
    masks = []
    for k in range(len(sc.poses)):
        end = sc.straight_until + (k + 1) * period
        # Half a frame of slack so float round-off of t never drops the end frame.
        m = (t <= end + 0.5 * dt) & (t > end - max(window, 0.5 * dt))
        masks.append(m)
    return masks


def pose_table(
    sc: Scenario,
    angles_deg: list[float],
    errors: dict[str, pd.DataFrame],
    gt_drift: np.ndarray,
    t: np.ndarray,
    window: float,
) -> pd.DataFrame:
    """Table I: one row per pose, per estimator and segment ``dR`` and tip error (cm).

    Parameters
    ----------
    sc : Scenario
    angles_deg : list of float
        Bending angle of each pose, deg (the row labels).
    errors : dict of str to DataFrame
        Estimator -> :func:`frame_errors` output (motion-capture truth).
    gt_drift : ndarray, shape (frames, n)
        True drift, rad (reported per pose for context).
    t : ndarray, shape (frames,)
        Frame times, s.
    window : float
        Evaluation window at the end of every hold, s.

    Returns
    -------
    pandas.DataFrame
        ``angle_deg``, ``t_eval_s`` (end of the window), ``imu{i}_drift_deg`` (truth, mean over the
        window), then ``{estimator}_seg{i}_dR`` and ``{estimator}_seg{i}_err_cm``.
    """
    rows = []
    for angle, mask in zip(angles_deg, hold_windows(sc, t, window), strict=True):
        row: dict[str, float] = {"angle_deg": angle, "t_eval_s": float(t[mask].max())}
        for i in range(sc.n_segments):
            row[f"imu{i + 1}_drift_deg"] = float(np.degrees(gt_drift[mask, i]).mean())
        for name, err in errors.items():
            for i in range(1, sc.n_segments + 1):
                row[f"{name}_seg{i}_dR"] = float(err[f"seg{i}_dR"].to_numpy()[mask].mean())
                row[f"{name}_seg{i}_err_cm"] = float(
                    100.0 * err[f"seg{i}_pos_err_m"].to_numpy()[mask].mean()
                )
        rows.append(row)
    return pd.DataFrame(rows)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options (see ``--help``)."""
    p = argparse.ArgumentParser(
        description="Seed Table I in simulation: per-pose Delta R and segment tip errors of "
        "static estimators on a drifting two-segment robot held in nine static shapes.",
    )
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    p.add_argument(
        "--hold",
        type=float,
        default=60.0,
        metavar="S",
        help="time each pose is held, s (default 60; the seed's protocol is 900)",
    )
    p.add_argument("--transition", type=float, default=2.0, metavar="S", help="move time, s")
    p.add_argument(
        "--straight-until", type=float, default=2.0, metavar="S", help="calibration window, s"
    )
    p.add_argument("--rate", type=float, default=20.0, metavar="HZ", help="frame rate, Hz")
    p.add_argument(
        "--angles",
        type=float,
        nargs="+",
        default=list(DEFAULT_ANGLES),
        metavar="DEG",
        help="bending angle of each segment per pose, deg (default -30 -22.5 ... 30)",
    )
    p.add_argument("--plane", type=float, default=0.0, metavar="DEG", help="bending plane, deg")
    p.add_argument(
        "--drift-rate", type=float, default=1.0, metavar="DEG_PER_MIN", help="drift ramp"
    )
    p.add_argument(
        "--drift-walk",
        type=float,
        default=0.2,
        metavar="DEG_PER_SQRT_MIN",
        help="drift random walk",
    )
    p.add_argument("--jump-deg", type=float, default=25.0, metavar="DEG", help="drift jump, deg")
    p.add_argument("--jump-imu", type=int, default=2, metavar="I", help="IMU of the jump (1-based)")
    p.add_argument("--noise", type=float, default=0.3, metavar="DEG", help="IMU noise, deg")
    p.add_argument("--seed", type=int, default=1, help="simulator seed")
    p.add_argument(
        "--window",
        type=float,
        default=1.0,
        metavar="S",
        help="average the errors over the last S s of each hold (0: last frame only)",
    )
    p.add_argument(
        "--estimators",
        nargs="+",
        default=list(DEFAULT_ESTIMATORS),
        choices=sorted(ESTIMATORS),
        metavar="NAME",
        help=f"estimators to run (default {' '.join(DEFAULT_ESTIMATORS)})",
    )
    args = p.parse_args(argv)
    if not args.hold > 0:
        p.error("--hold must be positive")
    if not 1 <= args.jump_imu <= N_SEGMENTS:
        p.error(f"--jump-imu must be in 1..{N_SEGMENTS}")
    return args


def main(argv: list[str] | None = None) -> int:
    """Simulate, run the estimators, write and print Table I and the summary.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status (0).
    """
    args = parse_args(argv)
    start = time.perf_counter()
    sc = make_scenario(args)
    meta, frames = simulate(sc)
    truth_cols = [c for c in frames.columns if c.startswith("gt_")]
    # Evaluate against motion capture as the seed did: without gt_ columns frame_errors falls
    # back to the mc_ bodies. The full recording gives the q and drift errors of the summary.
    rec = Recording.from_frames(meta, frames.drop(columns=truth_cols), source="<table1 mocap>")
    rec_gt = Recording.from_frames(meta, frames, source="<table1 truth>")
    gt_drift = rec_gt.gt_drift()
    sim_seconds = time.perf_counter() - start

    errors: dict[str, pd.DataFrame] = {}
    summary_rows = []
    for name in args.estimators:
        t0 = time.perf_counter()
        est = make_estimator(name).run(rec)
        seconds = time.perf_counter() - t0
        err = frame_errors(rec, est)
        errors[name] = err
        all_frames = summarize(err, rec)
        gt = summarize(frame_errors(rec_gt, est), rec_gt)
        summary_rows.append(
            {
                "estimator": name,
                "seconds": seconds,
                "all_tip_err_pct": all_frames["tip_err_pct"],
                "all_tip_err_pct_max": all_frames["tip_err_pct_max"],
                "q_err_deg": gt["q_err_deg"],
                "drift_err_deg": gt["drift_err_deg"],
            }
        )

    table = pose_table(sc, list(args.angles), errors, gt_drift, rec.t, args.window)
    summary = pd.DataFrame(summary_rows)
    n = sc.n_segments
    length = float(sum(sc.segment_lengths))
    # Tip error in % of the length: cm / (100 L) * 100 = cm / L.
    summary.insert(
        2,
        "holds_tip_err_pct",
        [table[f"{name}_seg{n}_err_cm"].mean() / length for name in args.estimators],
    )
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "table1.csv", index=False, float_format="%.6g")
    summary.to_csv(out / "summary.csv", index=False, float_format="%.6g")

    hours = sc.duration / 3600.0
    print(
        f"Table I sweep: {len(sc.poses)} poses x {args.hold:g} s hold, {len(rec)} frames "
        f"({hours:.2f} h) at {args.rate:g} Hz, drift {args.drift_rate:g} deg/min + "
        f"{args.jump_deg:g} deg jump on IMU {args.jump_imu}, noise {args.noise:g} deg; "
        f"errors vs motion capture, mean over the last {args.window:g} s of each hold"
    )
    print(_format_pose_table(table, args.estimators, n))
    print()
    print("Per estimator (tip error in % of the 0.75 m length; holds: mean over the table rows;")
    print("all: every frame after calibration; q and drift errors vs the simulator's truth):")
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"simulation {sim_seconds:.2f} s; total {time.perf_counter() - start:.1f} s")
    print(f"wrote {out / 'table1.csv'}, {out / 'summary.csv'}")
    return 0


def _format_pose_table(table: pd.DataFrame, estimators: list[str], n: int) -> str:
    """Table I layout: bending angle, then per estimator and segment ``dR`` and ``cm``."""
    cols = {"angle": table["angle_deg"].map(lambda v: f"{v:g}")}
    for i in range(1, n + 1):
        cols[f"drift{i}"] = table[f"imu{i}_drift_deg"].map(lambda v: f"{v:.1f}")
    for name in estimators:
        for i in range(1, n + 1):
            cols[f"{name} s{i} dR"] = table[f"{name}_seg{i}_dR"].map(lambda v: f"{v:.3f}")
            cols[f"{name} s{i} cm"] = table[f"{name}_seg{i}_err_cm"].map(lambda v: f"{v:.2f}")
    return pd.DataFrame(cols).to_string(index=False)


if __name__ == "__main__":
    raise SystemExit(main())
