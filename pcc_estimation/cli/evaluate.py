"""``pcc evaluate``: compare an estimate CSV with the recording's truth."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from ..argtypes import finite_float
from .common import _check_output, _load, _read_estimates, add_common, add_force


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``evaluate`` and its options."""
    e = sub.add_parser(
        "evaluate",
        help="compare estimates with the truth",
        description="Tip error (m, % of length), Delta R, q and drift error of an estimate CSV "
        "against the recording's gt_ columns (or motion capture).",
    )
    e.add_argument("recording", metavar="REC", help="recording folder (with gt_ or mc_ columns)")
    e.add_argument(
        "estimates",
        metavar="FILE",
        help="estimate CSV (of pcc reprocess, pcc compare or pcc live --record)",
    )
    e.add_argument(
        "--since",
        type=finite_float("s"),
        metavar="S",
        help="evaluate frames with t > S, s (default: after the straight calibration window)",
    )
    e.add_argument("--figures", metavar="DIR", help="also write figures (PNG) into DIR")
    add_common(e, skipped="their frames are not evaluated", progress=False)
    add_force(e)
    e.set_defaults(func=run)
    return e


def run(args: argparse.Namespace) -> int:
    """Print the error summary (and write the figures)."""
    from .. import evaluation as ev
    from ..output import recording_inputs

    if args.figures:
        _check_output(
            args,
            args.figures,
            writes=ev.EVALUATE_FIGURES,
            inputs=[*recording_inputs(args.recording), args.estimates],
        )
    rec = _load(args.recording, args.skip_bad)
    est = _read_estimates(args.estimates, rec)
    errors = ev.frame_errors(rec, est)
    summary = ev.summarize(errors, rec, since=args.since)
    print(ev.format_summary(summary, title=f"{args.estimates} against {rec.source}"))
    if args.figures:
        fig_dir = Path(args.figures)
        fig_dir.mkdir(parents=True, exist_ok=True)
        name = estimator_label(args.estimates)
        tip, q, drift, shapes = (fig_dir / f for f in ev.EVALUATE_FIGURES)
        paths = [
            ev.plot_tip_error({name: errors}, tip, rec=rec),
            ev.plot_q(rec, {name: est}, q),
            ev.plot_drift(rec, {name: est}, drift),
            ev.plot_shapes(rec, {name: est}, ev.shape_instants(rec), shapes),
        ]
        print("figures: " + ", ".join(str(p) for p in paths))
    return 0


def estimator_label(path: str | Path) -> str:
    """The name figures give the estimates in ``path``: the estimator's, where the file name
    holds one (``pcc compare`` writes ``REC.ESTIMATOR.csv``; ``graph.csv``, ``run1-ekf.csv``),
    else the file's name (estimate CSVs do not record their estimator).

    Parameters
    ----------
    path : str or Path
        Estimate CSV.

    Returns
    -------
    str
    """
    from ..estimators import ESTIMATORS

    stem = Path(path).stem
    # longest names first: "closed-form" must not be read as another name inside it
    for name in sorted(ESTIMATORS, key=len, reverse=True):
        if re.search(rf"(?:^|[._-]){re.escape(name)}(?:$|[._-])", stem):
            return name
    return Path(path).name
