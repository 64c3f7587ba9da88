"""Board twist, torsion and heading disturbance: what each calibration and estimator copes with.

Issue 7's setting, in simulation (:mod:`pcc_estimation.simulate`, preset ``twisted-arm``): two
segments, 0.75 m, boards glued with up to +/-15 deg of twist about the backbone that
``meta.json`` does not declare, +/-3 deg of time-varying torsion per segment, a 6 deg heading
disturbance common to both IMUs, IMUs read 2 ms apart, 0.3 deg noise, 1 deg/min drift and a
20 deg jump, and two calibration bends in known planes (``calibration.bends``). Variants:

- ``twisted-arm``: the preset (twists 13 and -15 deg, random held 3-D poses);
- ``random-twist``: random twists within +/-15 deg, smooth random motion;
- ``tilted-45``: the base tilted 45 deg about x;
- ``horizontal``: the base horizontal (the hard case: drift about gravity and torsion about the
  backbone are then both rotations the bending cannot tell from a drift in one frame);
- with ``--mocap`` also each recording calibrated from motion capture (``mocap_until`` at the
  end of the bends).

Every recording is estimated by every drift-aware estimator after three calibrations: the
straight window only (the declared mountings), the bends, and (``--mocap``) motion capture. The
table gives the mean tip error in % of the length (``pcc evaluate``'s figure) and the largest
frame-to-frame drift change away from the true jump (deg); a second table the estimated twists
with their standard deviations against the truth.

Outputs in ``--out``: ``robustness.csv``, ``twists.csv`` and ``robustness.md``. ``--quick``
shortens every recording (smoke test); ``--estimators`` picks fewer.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from pcc_estimation import evaluation as ev
from pcc_estimation import schema
from pcc_estimation.calibration import calibrate
from pcc_estimation.estimators import make_estimator
from pcc_estimation.simulate import SCENARIOS, DriftJump, Scenario, simulate_recording

DRIFT_AWARE = ("closed-form", "reference", "graph", "smoother", "ekf")
_HORIZONTAL = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)
_TILTED = (math.cos(math.pi / 8), math.sin(math.pi / 8), 0.0, 0.0)


def recordings(quick: bool = False, mocap: bool = False) -> dict[str, Scenario]:
    """The variants, by name (``quick``: 40 s each, the jump at 30 s)."""
    base = SCENARIOS["twisted-arm"]
    if quick:
        base = replace(base, duration=40.0, jumps=(DriftJump(30.0, 2, 20.0),))
    if mocap:
        base = replace(base, mocap_until=base.motion_start)
    return {
        "twisted-arm": base,
        "random-twist": replace(
            base, board_twist_deg=None, board_twist_max_deg=15.0, motion="dynamic", seed=8
        ),
        "tilted-45": replace(base, base_orientation_wxyz=_TILTED, seed=9),
        "horizontal": replace(base, base_orientation_wxyz=_HORIZONTAL, seed=10),
    }


def max_drift_step_deg(rec, df: pd.DataFrame, jumps: tuple[DriftJump, ...]) -> float:
    """Largest frame-to-frame change of any drift estimate, deg, outside 1 s after a true jump."""
    cols = [schema.est_drift(i) for i in range(1, rec.n + 1)]
    steps = np.degrees(np.abs(np.diff(df[cols].to_numpy(float), axis=0)))
    near = np.zeros(len(steps), dtype=bool)
    for j in jumps:
        near |= (rec.t[1:] >= j.t) & (rec.t[1:] < j.t + 1.0)
    steps[near] = 0.0
    return float(np.nanmax(steps)) if steps.size else 0.0


def run(
    scenarios: dict[str, Scenario], estimators: tuple[str, ...], methods: tuple[str, ...]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Estimate every recording with every estimator after every calibration."""
    rows, twists = [], []
    for label, sc in scenarios.items():
        rec = simulate_recording(sc)
        truth = rec.frames[[schema.gt_twist(i) for i in range(1, rec.n + 1)]].to_numpy()[0]
        for method in methods:
            cal = calibrate(rec, method=method)
            if cal.mounting is not None:
                for i in range(rec.n):
                    twists.append(
                        {
                            "recording": label,
                            "method": method,
                            "imu": i + 1,
                            "true_deg": math.degrees(truth[i]),
                            "estimate_deg": math.degrees(cal.mounting.twist[i]),
                            "std_deg": math.degrees(cal.mounting.twist_std[i]),
                        }
                    )
            for name in estimators:
                t0 = time.perf_counter()
                df = make_estimator(name).run(rec, cal)
                s = ev.summarize(ev.frame_errors(rec, df), rec)
                rows.append(
                    {
                        "recording": label,
                        "calibration": method,
                        "estimator": name,
                        "tip_err_pct": s["tip_err_pct"],
                        "tip_err_pct_p95": s.get("tip_err_pct_p95", math.nan),
                        "max_drift_step_deg": max_drift_step_deg(rec, df, sc.jumps),
                        "seconds": time.perf_counter() - t0,
                    }
                )
                print(
                    f"{label:13s} {method:9s} {name:12s} {s['tip_err_pct']:6.2f} %",
                    file=sys.stderr,
                    flush=True,
                )
    return pd.DataFrame(rows), pd.DataFrame(twists)


def _md(df: pd.DataFrame, digits: int) -> list[str]:
    """A DataFrame (index reset) as Markdown table lines, floats with ``digits`` decimals."""
    df = df.reset_index()
    lines = ["| " + " | ".join(str(c) for c in df.columns) + " |", "|" + "---|" * df.shape[1]]
    for _, r in df.iterrows():
        cells = [f"{v:.{digits}f}" if isinstance(v, float) else str(v) for v in r]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def markdown(table: pd.DataFrame, twists: pd.DataFrame) -> str:
    """The two tables as Markdown: tip error by recording and calibration, twists."""
    wide = table.pivot_table(
        index=["recording", "calibration"], columns="estimator", values="tip_err_pct", sort=False
    )
    wide = wide[[c for c in DRIFT_AWARE if c in wide.columns]]
    step = table.groupby(["recording", "calibration"], sort=False)["max_drift_step_deg"].max()
    wide["max drift step (deg)"] = step
    lines = ["Mean tip error, % of the length:", "", *_md(wide, 2), ""]
    if len(twists):
        t = twists.assign(error_deg=twists.estimate_deg - twists.true_deg).set_index("recording")
        lines += ["Estimated board twists, deg:", "", *_md(t, 3), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="experiments/results/robustness", help="output folder")
    ap.add_argument("--quick", action="store_true", help="40 s recordings (smoke test)")
    ap.add_argument("--mocap", action="store_true", help="also calibrate from motion capture")
    ap.add_argument(
        "--estimators", nargs="+", default=list(DRIFT_AWARE), choices=DRIFT_AWARE, metavar="NAME"
    )
    ap.add_argument(
        "--recordings", nargs="+", default=None, metavar="NAME", help="subset of the variants"
    )
    args = ap.parse_args(argv)
    scenarios = recordings(args.quick, args.mocap)
    if args.recordings:
        unknown = set(args.recordings) - set(scenarios)
        if unknown:
            ap.error(f"unknown recordings {sorted(unknown)}; choose from {sorted(scenarios)}")
        scenarios = {k: v for k, v in scenarios.items() if k in args.recordings}
    methods = ("straight", "bends") + (("mocap",) if args.mocap else ())
    table, twists = run(scenarios, tuple(args.estimators), methods)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "robustness.csv", index=False)
    twists.to_csv(out / "twists.csv", index=False)
    text = markdown(table, twists)
    (out / "robustness.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
