"""Comparison tables of estimator runs and their text formatting."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import pandas as pd

from ..recording import Recording
from .metrics import frame_errors, summarize


@dataclass(frozen=True)
class EvaluationRun:
    """One estimator run on one recording, a row of :func:`evaluation_table`.

    Attributes
    ----------
    recording : str
        Label of the recording (e.g. its folder name).
    estimator : str
        Label of the estimator (e.g. ``"closed-form"``).
    rec : Recording
    est : pandas.DataFrame
        The run's estimates.
    seconds : float, optional
        Wall-clock time of the run over all ``len(rec)`` frames, s; gives ``us_per_frame``.
    since : float, optional
        Evaluation window start, see :func:`summarize`.
    errors : pandas.DataFrame, optional
        Precomputed :func:`frame_errors` (e.g. also used for a figure); computed if omitted.
    """

    recording: str
    estimator: str
    rec: Recording
    est: pd.DataFrame
    seconds: float | None = None
    since: float | None = None
    errors: pd.DataFrame | None = None


def evaluation_table(runs: Iterable[EvaluationRun | Mapping[str, Any]]) -> pd.DataFrame:
    """Comparison table, one row per (recording, estimator) run, for ``pcc compare``.

    Parameters
    ----------
    runs : iterable of EvaluationRun or mapping
        Each an :class:`EvaluationRun` or a mapping with the same keys (``recording``,
        ``estimator``, ``rec``, ``est`` and optionally ``seconds``, ``since``, ``errors``).

    Returns
    -------
    pandas.DataFrame
        Columns ``recording``, ``estimator``, the keys of :func:`summarize` (union over the runs
        in order of first appearance; NaN where a run's truth lacks a metric, e.g. ``q_err_deg``
        on a motion-capture recording) and ``us_per_frame`` (run time per input frame, us) if any
        run has ``seconds``. Frame counts are integers.
    """
    rows = []
    for run in runs:
        if not isinstance(run, EvaluationRun):
            run = EvaluationRun(**dict(run))
        errors = frame_errors(run.rec, run.est) if run.errors is None else run.errors
        row: dict[str, Any] = {"recording": run.recording, "estimator": run.estimator}
        row.update(summarize(errors, run.rec, since=run.since))
        if run.seconds is not None:
            row["us_per_frame"] = 1e6 * float(run.seconds) / len(run.rec)
        rows.append(row)
    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(k for k in row if k != "us_per_frame"))
    if any("us_per_frame" in row for row in rows):
        columns["us_per_frame"] = None
    table = pd.DataFrame(rows, columns=list(columns))
    for c in ("frames_evaluated", "frames_skipped"):
        if c in table.columns:
            table[c] = table[c].astype("Int64")
    return table


def _float_format(column: str) -> str:
    if column.endswith("_m") or column.endswith("_m_p95"):
        return "{:.4f}"  # 0.1 mm
    if "dR" in column:
        return "{:.3f}"
    if column == "us_per_frame":
        return "{:.1f}"
    return "{:.2f}"  # %, deg


def format_table(
    df: pd.DataFrame, columns: Sequence[str] | None = None, line_width: int | None = None
) -> str:
    """Fixed-width text rendering of a table such as :func:`evaluation_table`'s.

    Parameters
    ----------
    df : pandas.DataFrame
    columns : sequence of str, optional
        Subset and order of columns (default all).
    line_width : int, optional
        Wrap columns into blocks of at most this many characters (default: one block).

    Returns
    -------
    str
        Lengths in m with 4 decimals, ``Delta R`` with 3, %, deg with 2, ``us_per_frame`` with 1,
        integers as such, ``-`` for missing values; no index.
    """
    if columns is not None:
        df = df[list(columns)]

    def formatter(fmt: str):
        return lambda x: "-" if pd.isna(x) else fmt.format(x)

    formatters = {}
    for c in df.columns:
        dtype = df[c].dtype
        if pd.api.types.is_float_dtype(dtype):
            formatters[c] = formatter(_float_format(str(c)))
        elif pd.api.types.is_integer_dtype(dtype):
            formatters[c] = formatter("{:d}")
    return df.to_string(index=False, formatters=formatters, na_rep="-", line_width=line_width)


def format_summary(summary: Mapping[str, float], title: str = "") -> str:
    """One ``metric  value`` line per entry of :func:`summarize`'s result, formatted as in
    :func:`format_table`."""
    width = max(len(k) for k in summary) if summary else 0
    lines = [title] if title else []
    for k, v in summary.items():
        if pd.isna(v):
            text = "-"
        elif k.startswith("frames_"):
            text = f"{int(v):d}"
        else:
            text = _float_format(k).format(v)
        lines.append(f"{k:<{width}}  {text}")
    return "\n".join(lines)
