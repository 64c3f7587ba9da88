"""Extensible segments: tip error with declared lengths against lengths from the tendons.

Issue 8's setting in simulation (preset ``extensible-arm``: 2 segments, 0.75 m, random held
poses up to 40 deg, 0.2 mm encoder noise, 1 deg/min drift and a 25 deg jump), swept over the
axial compliance (``--shortening``, fraction of a segment's length lost per rad of bending:
0.12 is 6-8 % under load) and the tendon stretch (``--stretch``, mm per rad). Every estimator
runs twice, with ``use_tendons=0`` (the declared lengths) and with the lengths from the tendons.

Outputs in ``--out``: ``lengths.csv`` (one row per recording, estimator and mode) and
``lengths.md`` (mean tip error, % of the length). ``--quick`` shortens the recordings.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from pcc_estimation import evaluation as ev
from pcc_estimation import schema
from pcc_estimation.estimators import ESTIMATORS, make_estimator
from pcc_estimation.simulate import SCENARIOS, DriftJump, simulate_recording


def run(
    shortening: list[float], stretch_mm: list[float], estimators: list[str], quick: bool
) -> pd.DataFrame:
    """Tip errors for every (shortening, stretch) recording, estimator and length mode."""
    base = SCENARIOS["extensible-arm"]
    if quick:
        base = replace(base, duration=30.0, jumps=(DriftJump(20.0, 2, 25.0),))
    rows = []
    for c in shortening:
        for st in stretch_mm:
            rec = simulate_recording(
                replace(base, shortening_per_rad=c, tendon_stretch_per_rad=st * 1e-3)
            )
            cols = [schema.gt_length(i) for i in range(1, rec.n + 1)]
            short = 0.0
            if rec.has(*cols):
                L = rec.frames[cols].to_numpy()
                short = float(np.median(100.0 * (1.0 - L / rec.robot.lengths)))
            for name in estimators:
                for use in (False, True):
                    df = make_estimator(name, use_tendons=use).run(rec)
                    s = ev.summarize(ev.frame_errors(rec, df), rec)
                    rows.append(
                        {
                            "shortening_per_rad": c,
                            "median_shortening_pct": short,
                            "stretch_mm_per_rad": st,
                            "estimator": name,
                            "lengths": "tendons" if use else "declared",
                            "tip_err_pct": s["tip_err_pct"],
                            "tip_err_pct_p95": s["tip_err_pct_p95"],
                        }
                    )
                    print(
                        f"shortening {c:.2f}/rad stretch {st:.1f} mm/rad {name:12s} "
                        f"{'tendons ' if use else 'declared'} {s['tip_err_pct']:.2f} %",
                        file=sys.stderr,
                        flush=True,
                    )
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame) -> str:
    """Mean tip error (%): one row per recording and length mode, one column per estimator."""
    wide = table.pivot_table(
        index=["shortening_per_rad", "median_shortening_pct", "stretch_mm_per_rad", "lengths"],
        columns="estimator",
        values="tip_err_pct",
        sort=False,
    ).reset_index()
    cols = list(wide.columns)
    lines = ["| " + " | ".join(str(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for _, r in wide.iterrows():
        cells = [f"{v:.2f}" if isinstance(v, float) else str(v) for v in r]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="experiments/results/lengths", help="output folder")
    ap.add_argument("--quick", action="store_true", help="30 s recordings (smoke test)")
    ap.add_argument("--shortening", type=float, nargs="+", default=[0.0, 0.06, 0.12, 0.18])
    ap.add_argument("--stretch", type=float, nargs="+", default=[0.5], help="mm per rad")
    ap.add_argument(
        "--estimators",
        nargs="+",
        default=["baseline", "closed-form", "ekf", "smoother"],
        choices=list(ESTIMATORS),
        metavar="NAME",
    )
    args = ap.parse_args(argv)
    table = run(args.shortening, args.stretch, args.estimators, args.quick)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "lengths.csv", index=False)
    text = markdown(table)
    (out / "lengths.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
