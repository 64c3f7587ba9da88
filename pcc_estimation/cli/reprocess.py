"""``pcc reprocess``: run one estimator over a recording."""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from functools import partial
from typing import Any

import pandas as pd

from ..argtypes import int_at_least
from ..estimators import ESTIMATORS
from ..progress import Progress
from ..recording import Recording
from .common import (
    CliError,
    _check_output,
    _describe_mounting,
    _estimator,
    _estimator_help,
    _load,
    _parameters_help,
    _parse_kv,
    _report_tendon_notes,
    _report_twist_mismatch,
    add_calibration_method,
    add_common,
    add_force,
)


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``reprocess`` and its options."""
    r = sub.add_parser(
        "reprocess",
        help="run an estimator over a recording",
        description="Run one estimator over a recording and write the estimate CSV "
        "(one row per input frame, same t).",
        epilog=_estimator_help() + "\n\n" + _parameters_help(),
    )
    r.add_argument("recording", metavar="REC", help="recording folder")
    r.add_argument(
        "--estimator",
        required=True,
        choices=list(ESTIMATORS),
        help="the estimator (assumptions and parameters below)",
    )
    r.add_argument("--out", required=True, metavar="FILE", help="estimate CSV to write")
    r.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (repeatable), e.g. max_iter=50",
    )
    r.add_argument(
        "--mocap-base", action="store_true", help="take R_W_0 from mc_base in the straight window"
    )
    r.add_argument(
        "--workers",
        type=int_at_least(1),
        metavar="N",
        help="smoother with batch=1: solve its chunks (chunk=, overlap=) on N local Dask worker "
        "processes (needs the dask extra). Default: here, one after the other, which on 2 "
        "cores is the faster up to hours of data (a local cluster takes 5-7 s to start)",
    )
    r.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="... or on this Dask scheduler, e.g. tcp://host:8786 (needs the dask extra)",
    )
    add_calibration_method(r)
    add_common(r)
    add_force(r)
    r.set_defaults(func=run)
    return r


def run(args: argparse.Namespace) -> int:
    """Calibrate, run the estimator and write its estimate CSV."""
    from ..calibration import calibrate
    from ..output import atomic_to_csv, recording_inputs

    out = _check_output(args, args.out, kind="file", inputs=recording_inputs(args.recording))
    rec = _load(args.recording, args.skip_bad)
    est = _estimator(args.estimator, _parse_kv(args.param), rec)
    cal = calibrate(rec, use_mocap_base=args.mocap_base, method=args.calibration)
    if cal.mounting is not None:
        for line in _describe_mounting(cal):
            print(line)
    _report_tendon_notes(cal)
    _report_twist_mismatch(rec, cal)
    extra = _chunk_mapper(args, est)
    label = f"pcc reprocess: {args.estimator} on {args.recording}"
    with Progress(label, len(rec), enabled=not args.quiet) as progress:
        t0 = time.perf_counter()
        df = est.run(rec, cal, progress=progress, **extra)
        dt = time.perf_counter() - t0
    atomic_to_csv(df, out, index=False)
    _report_diagnostics(df, rec)
    print(
        f"wrote {out}: {args.estimator} on {len(rec)} frames in {dt:.3f} s "
        f"({1e6 * dt / max(len(rec), 1):.1f} us/frame)"
    )
    return 0


def _chunk_mapper(args: argparse.Namespace, est: Any) -> dict[str, Any]:
    """``run``'s ``map_chunks`` for the smoother's chunked batch mode (Dask workers: local
    processes, or ``--scheduler``), as keyword arguments; none to solve the chunks here (the
    default, and ``--workers 1``) or for any other estimator."""
    chunked = getattr(est.params, "batch", False) and hasattr(est.params, "chunk")
    if not chunked:
        if args.workers or args.scheduler:
            raise CliError(
                "--workers/--scheduler: only the smoother's batch mode (--param batch=1) "
                "runs in parallel"
            )
        return {}
    if not args.scheduler and (args.workers or 1) == 1:
        return {}
    if importlib.util.find_spec("distributed") is None:
        option = "--scheduler" if args.scheduler else "--workers"
        raise CliError(f"{option}: Dask is not installed: pip install 'pcc-estimation[dask]'")
    from ..sweep import run_tasks

    return {"map_chunks": partial(run_tasks, scheduler=args.scheduler, workers=args.workers)}


def _report_diagnostics(df: pd.DataFrame, rec: Recording) -> None:
    """One line per kind of warning the estimator left in its diagnostic columns."""
    msgs = []
    conv = [c for c in df.columns if c.endswith("_converged")]
    if conv:
        bad = int((df[conv] == 0).to_numpy().sum())
        if bad:
            msgs.append(f"{bad} segment solve(s) hit the iteration cap (see seg*_converged)")
    held = [c for c in df.columns if c.endswith("_held")]
    if held:
        n_held = int((df[held] == 1).to_numpy().sum())
        if n_held:
            msgs.append(
                f"drift unobservable and held in {n_held} IMU-frame(s) (see imu*_observability)"
            )
    amb = [c for c in df.columns if c.endswith("_ambiguous")]
    if amb:
        n_amb = int((df[amb] == 1).to_numpy().sum())
        if n_amb:
            msgs.append(f"two drift roots close together in {n_amb} IMU-frame(s) (imu*_root_gap)")
    for m in msgs:
        print(f"pcc: note: {m}", file=sys.stderr)
