"""Every estimator on a suite of simulated recordings: accuracy and cost, table and figures.

The suite covers the seed's experiments and the hard cases: long static holds with slow drift
and a jump (Table I, Fig. 9), dynamic motion, 3 and 4 segments, a horizontal base, IMUs
mid-segment and twisted on their boards (declared in meta.json), and higher noise. Each
(recording, estimator) pair is one Dask task (local processes by default, ``--scheduler`` for a
cluster); simulations are seeded, so the table is the same wherever it runs.

Usage::

    python experiments/compare_estimators.py [--quick] [--out DIR] [--scheduler ADDRESS]

Writes ``DIR/results.csv`` and ``results.md`` (the table), every recording and estimate (so
``pcc evaluate DIR/<recording> DIR/<recording>.<estimator>.csv`` gives the same numbers), and
figures of the seed-like recording: tip error over time, drift estimates against truth, and
reconstructed shapes at three instants (like the seed's Fig. 8).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd

from pcc_estimation import evaluation as ev
from pcc_estimation.estimators import ESTIMATORS, make_estimator
from pcc_estimation.progress import Progress
from pcc_estimation.recording import write_recording
from pcc_estimation.simulate import SCENARIOS, DriftJump, Scenario, simulate_recording
from pcc_estimation.sweep import run_tasks

HORIZONTAL = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)
FIGURE_RECORDING = "static-holds"


def suite(quick: bool = False) -> dict[str, Scenario]:
    """The recordings, by name (``quick``: a fraction of the length, for smoke tests)."""
    f = 0.15 if quick else 1.0
    base = SCENARIOS["seed-static"]
    return {
        # Table I / Fig. 9: nine static poses, 1 deg/min ramps, a 25 deg jump early on
        "static-holds": replace(
            base,
            name="static-holds",
            duration=270 * f,
            hold=28 * f,
            jumps=(DriftJump(20 * f, 2, 25.0),),
            seed=101,
        ),
        "dynamic": replace(
            SCENARIOS["seed-dynamic"], name="dynamic", duration=120 * f, raw=False, seed=102
        ),
        "three-segment": replace(
            SCENARIOS["three-segment"],
            name="three-segment",
            motion="dynamic",
            duration=120 * f,
            jumps=(DriftJump(60 * f, 3, 25.0),),
            seed=103,
        ),
        "four-segment": replace(
            base,
            name="four-segment",
            n_segments=4,
            lengths=(0.25, 0.2, 0.2, 0.15),
            motion="random",
            hold=8.0,
            duration=120 * f,
            random_jumps=1,
            seed=104,
        ),
        "horizontal-base": replace(
            base,
            name="horizontal-base",
            motion="random",
            base_orientation_wxyz=HORIZONTAL,
            hold=6.0,
            duration=120 * f,
            jumps=(DriftJump(60 * f, 2, 25.0),),
            seed=105,
        ),
        "mid-segment-imus": replace(
            SCENARIOS["mid-segment-imus"],
            name="mid-segment-imus",
            duration=120 * f,
            jumps=(DriftJump(60 * f, 1, -25.0),),
            seed=106,
        ),
        "high-noise": replace(
            base,
            name="high-noise",
            noise_deg=0.5,
            duration=180 * f,
            hold=18 * f,
            jumps=(DriftJump(60 * f, 2, 25.0),),
            seed=107,
        ),
    }


def run_one(task: tuple[str, Scenario, str]) -> dict:
    """One (recording, estimator) pair: simulate, estimate, evaluate (a Dask task)."""
    label, scenario, name = task
    rec = simulate_recording(scenario)
    est = make_estimator(name)
    t0 = time.perf_counter()
    df = est.run(rec)
    seconds = time.perf_counter() - t0
    summary = ev.summarize(ev.frame_errors(rec, df), rec)
    return {
        "recording": label,
        "estimator": name,
        "summary": summary,
        "seconds": seconds,
        "frames": len(rec),
        "estimates": df,
    }


TABLE_COLUMNS = {
    "tip_err_pct": "mean tip error (% L)",
    "tip_err_pct_p95": "p95 tip error (% L)",
    "dR": "Delta R",
    "drift_err_deg": "drift error (deg)",
    "us_per_frame": "us/frame",
}


def results_table(results: list[dict]) -> pd.DataFrame:
    """One row per (recording, estimator) with the summary metrics and time per frame."""
    rows = []
    for r in results:
        row = {"recording": r["recording"], "estimator": r["estimator"], **r["summary"]}
        row["us_per_frame"] = 1e6 * r["seconds"] / r["frames"]
        rows.append(row)
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame) -> str:
    """The table in Markdown, the columns of :data:`TABLE_COLUMNS`."""
    cols = ["recording", "estimator", *TABLE_COLUMNS]
    head = "| recording | estimator | " + " | ".join(TABLE_COLUMNS.values()) + " |"
    lines = [head, "|" + "---|" * len(cols)]
    for _, r in table[cols].iterrows():
        vals = [f"{r[c]:.3f}" if c == "dR" else f"{r[c]:.2f}" for c in TABLE_COLUMNS]
        if r["us_per_frame"] >= 100:
            vals[-1] = f"{r['us_per_frame']:.0f}"
        lines.append(f"| {r['recording']} | {r['estimator']} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the suite, write the table, estimates and figures; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("experiments/results/compare"))
    p.add_argument("--quick", action="store_true", help="short recordings (smoke test)")
    p.add_argument("--estimators", default=",".join(ESTIMATORS), help="comma-separated")
    p.add_argument("--recordings", help="comma-separated subset of the suite")
    p.add_argument("--scheduler", help="Dask scheduler address (default: local processes)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--serial", action="store_true", help="no Dask: run in this process")
    args = p.parse_args(argv)
    scenarios = suite(args.quick)
    if args.recordings:
        scenarios = {k: scenarios[k] for k in args.recordings.split(",")}
    names = args.estimators.split(",")
    tasks = [(label, sc, name) for label, sc in scenarios.items() for name in names]
    t0 = time.perf_counter()
    done = Progress("compare_estimators", len(tasks), "tasks")
    results = run_tasks(run_one, tasks, args.scheduler, args.workers, args.serial, progress=done)
    wall = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    for label, sc in scenarios.items():
        rec = simulate_recording(sc)
        write_recording(args.out / label, rec.meta, rec.frames, force=True)  # a re-run
        ests = {r["estimator"]: r["estimates"] for r in results if r["recording"] == label}
        for name, df in ests.items():
            df.to_csv(args.out / f"{label}.{name}.csv", index=False)
        if label == FIGURE_RECORDING or len(scenarios) == 1:
            errs = {name: ev.frame_errors(rec, df) for name, df in ests.items()}
            ev.plot_tip_error(errs, args.out / f"{label}.tip_error.png", title=label, rec=rec)
            ev.plot_drift(rec, ests, args.out / f"{label}.drift.png", title=label)
            after = rec.t[rec.t > rec.meta.calibration.straight_until]
            instants = [float(after[int(len(after) * x)]) for x in (0.15, 0.5, 0.95)]
            ev.plot_shapes(rec, ests, instants, args.out / f"{label}.shapes.png", title=label)
    table = results_table(results)
    table.to_csv(args.out / "results.csv", index=False)
    text = markdown(table)
    (args.out / "results.md").write_text(text + "\n")
    print(text)
    print(f"\n{len(tasks)} runs in {wall:.1f} s; results, estimates and figures in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
