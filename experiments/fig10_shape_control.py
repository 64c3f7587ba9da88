"""The seed's Fig. 10 in simulation: closed-loop shape control of one segment.

Six bending targets, the same under a tip load, and the recovery after a push; closed loop on
the ``closed-form``, ``smoother`` and ``ekf`` estimates against open loop on ``f(l)``, with IMU
drift of 1 deg/min and a 20 deg jump. Writes ``fig10.csv`` (steady-state error and settling time
per run and target) and ``fig10.png`` (bending angle trajectories), and prints the table.

Usage::

    python experiments/fig10_shape_control.py [--out DIR] [--hold S] [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from pcc_estimation.estimators import make_estimator
from pcc_estimation.plant import PlantParams, run_closed_loop
from pcc_estimation.recording import RobotSpec, SegmentSpec

ROBOT = RobotSpec((SegmentSpec(0.375),))
TARGETS_DEG = (10.0, 20.0, 30.0, 37.0, 45.0, 55.0)
CONTROLLERS = ("open-loop", "closed-form", "smoother", "ekf")
SETTLE_DEG = 1.0  # a target is reached once the error stays below this, deg


def scenarios(hold: float) -> dict[str, PlantParams]:
    """Free, loaded (0.5 kg-like: 6 deg of extra bending), and pushed for 1 s early in the
    fourth hold (the recovery is judged at the end of that hold)."""
    base = dict(drift_rate_deg_per_min=1.0, jump_deg=20.0, jump_at=2.0 + hold * 1.5, seed=5)
    return {
        "free": PlantParams(**base),
        "load": PlantParams(**base, load_q=(math.radians(6.0), 0.0), load_from=2.0),
        "push": PlantParams(
            **base, push_q=(0.0, math.radians(15.0)), push_at=2.0 + hold * 3.25, push_duration=1.0
        ),
    }


def metrics(t: np.ndarray, err: np.ndarray, start: float, end: float) -> tuple[float, float]:
    """Steady-state error (median of the last 25 % of the hold) and settling time, s."""
    sel = (t >= start) & (t < end)
    tail = sel & (t >= end - 0.25 * (end - start))
    steady = float(np.median(err[tail]))
    above = np.flatnonzero(sel & (err > SETTLE_DEG))
    settle = (
        math.inf if steady > SETTLE_DEG else (float(t[above[-1]] - start) if len(above) else 0.0)
    )
    return steady, settle


def main(argv: list[str] | None = None) -> int:
    """Run every scenario and controller; write the CSV and the figure; print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("experiments/results/fig10"))
    p.add_argument("--hold", type=float, default=8.0, help="seconds per target")
    p.add_argument("--quick", action="store_true", help="three targets (smoke test)")
    args = p.parse_args(argv)
    targets_deg = TARGETS_DEG[::2] if args.quick else TARGETS_DEG
    targets = [
        (2.0 + k * args.hold, np.array([[math.radians(a), 0.0]])) for k, a in enumerate(targets_deg)
    ]
    duration = 2.0 + args.hold * len(targets_deg)
    rows, traces = [], {}
    for scen, plant in scenarios(args.hold).items():
        for ctl in CONTROLLERS:
            est = None if ctl == "open-loop" else make_estimator(ctl)
            res = run_closed_loop(ROBOT, targets, duration, est, plant=plant)
            err = res.bending_error_deg()[:, 0]
            traces[(scen, ctl)] = res
            for k, a in enumerate(targets_deg):
                start = 2.0 + k * args.hold
                steady, settle = metrics(res.t, err, start, start + args.hold)
                rows.append(
                    {
                        "scenario": scen,
                        "controller": ctl,
                        "target_deg": a,
                        "steady_err_deg": steady,
                        "settling_s": settle,
                    }
                )
    table = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "fig10.csv", index=False)
    summary = table.groupby(["scenario", "controller"], sort=False).agg(
        steady_err_deg=("steady_err_deg", "max"), settling_s=("settling_s", "max")
    )
    print(summary.to_string(float_format=lambda v: f"{v:.2f}"))
    _figure(traces, targets_deg, args.out / "fig10.png")
    print(f"\nwrote {args.out / 'fig10.csv'} and {args.out / 'fig10.png'}")
    return 0


def _figure(traces: dict, targets_deg, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7))
    FigureCanvasAgg(fig)
    scen_names = list(dict.fromkeys(s for s, _ in traces))
    axes = fig.subplots(len(scen_names), 1, sharex=True, squeeze=False)[:, 0]
    for ax, scen in zip(axes, scen_names, strict=True):
        for ctl in CONTROLLERS:
            res = traces[(scen, ctl)]
            ax.plot(res.t, np.degrees(np.linalg.norm(res.q_true[:, 0], axis=-1)), label=ctl)
        ax.plot(
            res.t,
            np.degrees(np.linalg.norm(res.q_target[:, 0], axis=-1)),
            "k--",
            lw=1,
            label="target",
        )
        ax.set_ylabel(f"{scen}: bending [deg]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper left", fontsize="small", ncol=5)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    sys.exit(main())
