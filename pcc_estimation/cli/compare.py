"""``pcc compare``: every estimator on recordings, with a table and figures."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path
from typing import Any

import pandas as pd

from ..argtypes import int_at_least
from ..estimators import ESTIMATORS
from ..progress import Progress
from ..recording import Recording, RecordingError
from .common import (
    DEFAULT_SCENARIO,
    CliError,
    _builtin_recording,
    _check_output,
    _estimator,
    _load,
    _parse_kv,
    _route_params,
    add_common,
    add_force,
)

#: Columns of the summary that ``pcc compare`` prints (summary.csv has them all).
COMPARE_COLUMNS = [
    "recording",
    "estimator",
    "tip_err_pct",
    "tip_err_pct_p95",
    "tip_err_pct_max",
    "dR",
    "q_err_deg",
    "drift_err_deg",
    "frames_skipped",
    "us_per_frame",
]


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``compare`` and its options."""
    est_names = list(ESTIMATORS)
    c = sub.add_parser(
        "compare",
        help="every estimator on recordings, with a table and figures",
        description="Run every estimator on each recording (default: a built-in simulated "
        f"recording, scenario {DEFAULT_SCENARIO!r}), print accuracy and time per frame, and "
        "write estimates, summary.csv and figures.",
    )
    c.add_argument(
        "recordings",
        nargs="*",
        metavar="REC",
        help=f"recording folders (default: a built-in one, simulated scenario {DEFAULT_SCENARIO})",
    )
    c.add_argument(
        "--estimators",
        metavar="NAME,...",
        help=f"comma-separated subset of {', '.join(est_names)} (default: all)",
    )
    c.add_argument("--out", default="pcc-compare", metavar="DIR", help="output folder")
    c.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (repeatable), for every chosen estimator that has KEY (an "
        "error if none has it; see pcc reprocess --help)",
    )
    c.add_argument(
        "--workers",
        type=int_at_least(1),
        metavar="N",
        help="run the (recording, estimator) pairs on N local Dask workers (default: here, "
        "one after the other)",
    )
    c.add_argument("--scheduler", metavar="ADDRESS", help="... or on this Dask scheduler")
    add_common(c)
    add_force(c)
    c.set_defaults(func=run)
    return c


def run(args: argparse.Namespace) -> int:
    """Run the chosen estimators on every recording; write estimates, figures, summary.csv."""
    from .. import evaluation as ev
    from ..output import atomic_to_csv, recording_inputs
    from ..recording import write_recording

    names = args.estimators.split(",") if args.estimators else list(ESTIMATORS)
    for n in names:
        if n not in ESTIMATORS:
            raise CliError(f"unknown estimator {n!r} (choose from {', '.join(ESTIMATORS)})")
    params = _route_params(names, _parse_kv(args.param))
    labels = _unique_labels(args.recordings) if args.recordings else [DEFAULT_SCENARIO]
    out = _check_output(
        args,
        args.out,
        writes=[f"{label}.{n}.csv" for label in labels for n in names] + ["summary.csv"],
        inputs=[p for r in args.recordings for p in recording_inputs(r)],
    )
    out.mkdir(parents=True, exist_ok=True)
    if args.recordings:
        pairs = zip(labels, args.recordings, strict=True)
        recs = [(label, _load(path, args.skip_bad)) for label, path in pairs]
    else:
        rec = _builtin_recording()
        builtin = write_recording(out / DEFAULT_SCENARIO, rec.meta, rec.frames, force=args.force)
        print(f"built-in recording: simulated scenario {DEFAULT_SCENARIO!r}, written to {builtin}")
        recs = [(DEFAULT_SCENARIO, rec)]
    for label, rec in recs:  # bad parameters fail here, before any work is sent out
        for n in names:
            _estimator(n, params[n], rec)
        _tendon_notes(label, rec)
    if args.workers or args.scheduler:
        from ..sweep import run_tasks

        tasks = [(rec, n, params[n]) for _, rec in recs for n in names]
        done = Progress("pcc compare", len(tasks), "tasks", enabled=not args.quiet)
        runs = iter(run_tasks(_compare_task, tasks, args.scheduler, args.workers, progress=done))
    else:
        runs = (
            _compare_task(
                (rec, n, params[n]),
                Progress(f"pcc compare: {n} on {label}", len(rec), enabled=not args.quiet),
            )
            for label, rec in recs
            for n in names
        )
    rows = [row for label, rec in recs for row in _write_results(label, rec, names, runs, out)]
    table = ev.evaluation_table(rows)
    shown = [c for c in COMPARE_COLUMNS if c in table.columns]
    print(ev.format_table(table, columns=shown))
    atomic_to_csv(table, out / "summary.csv", index=False)
    print(f"estimates, summary.csv and figures in {out.resolve()}")
    return 0


def _write_results(label: str, rec: Recording, names: list[str], runs, out: Path) -> list[dict]:
    """The estimates of ``names`` on ``rec`` (the next ones of ``runs``) written to ``out`` with
    their figures; their rows of the evaluation table."""
    from .. import evaluation as ev
    from ..output import atomic_to_csv

    rows = []
    ests: dict[str, pd.DataFrame] = {}
    errs: dict[str, pd.DataFrame] = {}
    for name in names:
        df, seconds = next(runs)
        ests[name] = df
        atomic_to_csv(df, out / f"{label}.{name}.csv", index=False)
        try:
            errs[name] = ev.frame_errors(rec, df)
        except RecordingError:  # no truth in this recording: no error figures
            errs = {}
        rows.append(
            {"recording": label, "estimator": name, "rec": rec, "est": df, "seconds": seconds}
        )
    if errs:
        ev.plot_tip_error(errs, out / f"{label}.tip_error.png", title=label, rec=rec)
        ev.plot_drift(rec, ests, out / f"{label}.drift.png", title=label)
        ev.plot_q(rec, ests, out / f"{label}.q.png", title=label)
        times = ev.shape_instants(rec)
        ev.plot_shapes(rec, ests, times, out / f"{label}.shapes.png", title=label)
    return rows


def _unique_labels(paths: list[str]) -> list[str]:
    """Output labels of the recordings of ``pcc compare``: each folder's name, lengthened by its
    parents' names (``a-rec``, ``b-rec``) where names repeat, numbered where paths repeat."""
    parts = [Path(p).resolve().parts[1:] or ("root",) for p in paths]
    depth = [1] * len(paths)
    while True:
        labels = ["-".join(pp[-d:]) for pp, d in zip(parts, depth, strict=True)]
        # lengthen a label only where another path has it (the same path given twice cannot be
        # told apart by its parents: it is numbered below)
        grow = [
            i
            for i, (lb, pp) in enumerate(zip(labels, parts, strict=True))
            if depth[i] < len(pp)
            and any(o == lb and q != pp for o, q in zip(labels, parts, strict=True))
        ]
        if not grow:
            break
        for i in grow:
            depth[i] += 1
    seen: dict[str, int] = {}
    out = []
    for lb in labels:
        seen[lb] = seen.get(lb, 0) + 1
        out.append(lb if seen[lb] == 1 else f"{lb}-{seen[lb]}")
    return out


def _tendon_notes(label: str, rec: Recording) -> None:
    """What the recording's tendons cannot measure, once per recording, on stderr."""
    from ..calibration import calibrate_tendons

    readings = rec.tendon_lengths()
    if readings is None:
        return
    tc = calibrate_tendons(rec.robot, readings[rec.calibration_mask])
    for note in () if tc is None else tc.notes:
        print(f"pcc: note: {label}: {note}", file=sys.stderr)


def _compare_task(
    task: tuple[Recording, str, dict[str, Any]], progress: Progress | None = None
) -> tuple[pd.DataFrame, float]:
    """One estimator on one recording: its estimates and run time, s (also a Dask task, which
    reports no progress of its own)."""
    from ..calibration import calibrate

    rec, name, params = task
    est = _estimator(name, params, rec)
    cal = calibrate(rec)
    with progress or contextlib.nullcontext():
        t0 = time.perf_counter()
        df = est.run(rec, cal, progress=progress or False)
        seconds = time.perf_counter() - t0
    return df, seconds
