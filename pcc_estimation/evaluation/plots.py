"""Every figure of an evaluation; matplotlib is imported here only, and lazily (on the first
figure), so reading and measuring runs never needs it.

Figures are meant to read at a glance when estimators agree to a fraction of a degree: the time
series are small multiples, one row per estimator (so identical traces never hide each other),
each against the truth drawn on top in black; the calibration windows of the recording are
shaded and named in the legend, which sits outside the data; the title names the recording and
the estimators. Each estimator keeps one color of the Okabe-Ito palette (safe for color-blind
readers), line style and marker in every figure. The builders (``*_figure``) return the
matplotlib Figure, the ``plot_*`` functions write it as PNG (title and legend labels also in the
PNG's ``Title`` and ``Description`` text fields).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from .. import schema
from ..model.pcc import backbone_points
from ..output import atomic_write
from ..recording import Recording
from .metrics import Array, _estimate_ok, estimate_lengths, estimate_q, recording_truth

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: The figures ``pcc evaluate --figures DIR`` writes into DIR.
EVALUATE_FIGURES = ("tip_error.png", "q.png", "drift.png", "shapes.png")

# Okabe & Ito's color-blind-safe palette without its black (the truth's color) and with its
# yellow last (faint on white).
_PALETTE = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442")
_LINESTYLES: tuple[Any, ...] = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 1)))
_MARKERS = ("o", "s", "^", "D", "v", "P", "X")
_TRUTH_STYLE: dict[str, Any] = {"color": "k", "lw": 0.7, "zorder": 5}
# The recording's calibration windows: (label, face color, alpha, hatch). Motion capture is
# hatched, not filled: its window overlaps the others.
_WINDOW_STYLES: dict[str, tuple[str, str, float, str | None]] = {
    "straight": ("calibration: straight and still", "0.82", 1.0, None),
    "bends": ("calibration: bends", "#56B4E9", 0.3, None),
    "mocap": ("calibration: motion capture", "none", 1.0, "///"),
}
_SAMPLES_PER_SEGMENT = 20  # backbone points per segment in shape figures


# --------------------------------------------------------------------------------------------
# Shared pieces
# --------------------------------------------------------------------------------------------
def _new_figure(figsize: tuple[float, float]) -> Figure:
    """A figure on an Agg canvas, independent of pyplot (no display, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    legend = fig.legends[0] if fig.legends else None
    labels = [t.get_text() for t in legend.get_texts()] if legend is not None else []
    metadata = {
        "Title": fig.get_suptitle().replace("\n", " "),
        "Description": "legend: " + "; ".join(labels),
    }
    path = atomic_write(
        path, lambda tmp: fig.savefig(tmp, dpi=120, format="png", metadata=metadata)
    )
    fig.clear()
    return path


def estimator_style(k: int) -> dict[str, Any]:
    """Color, line style and marker of the ``k``-th estimator of a figure (the same in all).

    Parameters
    ----------
    k : int
        Position of the estimator in the figure's mapping, from 0.

    Returns
    -------
    dict
        ``color``, ``ls`` and ``marker`` keyword arguments of matplotlib's ``plot``.
    """
    return {
        "color": _PALETTE[k % len(_PALETTE)],
        "ls": _LINESTYLES[k % len(_LINESTYLES)],
        "marker": _MARKERS[k % len(_MARKERS)],
    }


def recording_name(rec: Recording) -> str:
    """The name figures give ``rec``: ``meta.json``'s ``name``, else its folder's name.

    Parameters
    ----------
    rec : Recording

    Returns
    -------
    str
    """
    if rec.meta.name:
        return rec.meta.name
    source = Path(rec.source)
    return source.parent.name if source.suffix == ".csv" else source.name or "recording"


def figure_title(what: str, recording: str, estimators: Sequence[str]) -> str:
    """A figure's title: what it shows, on which recording, of which estimators.

    Parameters
    ----------
    what : str
        E.g. ``"tip error"``.
    recording : str
        Name of the recording (:func:`recording_name`), may be empty.
    estimators : sequence of str
        Estimator labels.

    Returns
    -------
    str
    """
    head = f"{recording}: {what}" if recording else what
    return f"{head} of {', '.join(estimators)}" if estimators else head


def _windows(rec: Recording) -> list[tuple[str, float, float]]:
    """The calibration windows of ``rec``: (kind, start, end) in s, kinds of _WINDOW_STYLES."""
    cal = rec.meta.calibration
    t0 = float(np.nanmin(rec.t))
    out = [("straight", t0, cal.straight_until)]
    out += [("bends", b.start, b.end) for b in cal.bends]
    if cal.mocap_until is not None:
        out.append(("mocap", t0, cal.mocap_until))
    return out


def _shade_windows(ax: Any, rec: Recording | None) -> None:
    if rec is None:
        return
    for kind, start, end in _windows(rec):
        _, face, alpha, hatch = _WINDOW_STYLES[kind]
        ax.axvspan(start, end, zorder=0, **_window_style(face, alpha, hatch))


def _window_handles(rec: Recording | None) -> list[Any]:
    """Legend entries of the windows :func:`_shade_windows` draws, one per kind."""
    from matplotlib.patches import Patch

    if rec is None:
        return []
    handles = []
    for kind in dict.fromkeys(k for k, _, _ in _windows(rec)):
        label, face, alpha, hatch = _WINDOW_STYLES[kind]
        handles.append(Patch(label=label, **_window_style(face, alpha, hatch)))
    return handles


def _window_style(face: str, alpha: float, hatch: str | None) -> dict[str, Any]:
    from matplotlib.colors import to_rgba

    # alpha in the face color only: a patch's own alpha would fade its hatch as well
    return {"facecolor": to_rgba(face, alpha), "hatch": hatch, "edgecolor": "0.55", "lw": 0.0}


def _line_handle(label: str, **style: Any) -> Any:
    from matplotlib.lines import Line2D

    return Line2D([], [], label=label, **style)


def _title_and_legend(fig: Figure, title: str, handles: list[Any]) -> None:
    """The title above the panels (wrapped to the figure's width), one legend for the whole
    figure below them (never on the data)."""
    import textwrap

    fig.suptitle(textwrap.fill(title, width=int(11 * fig.get_figwidth())))
    if handles:
        fig.legend(
            handles=handles,
            loc="outside lower center",
            ncols=min(len(handles), 7),
            fontsize="small",
            frameon=False,
        )


def _reference_handles(truth: bool, rec: Recording | None) -> list[Any]:
    """Legend entries of the small multiples: the truth and the windows (the estimators name
    their rows)."""
    return ([_line_handle("truth", **_TRUTH_STYLE)] if truth else []) + _window_handles(rec)


def _trace(ax: Any, t: Array, values: Array, k: int) -> None:
    """One estimator's time series in its color, under the truth and wider: where the two
    agree, the estimate shows as a colored edge around the black line."""
    ax.plot(t, values, color=estimator_style(k)["color"], lw=1.3, zorder=3)


def _small_multiples(fig: Figure, rows: int, cols: int) -> Array:
    """A (rows, cols) grid of axes sharing t, each column sharing its y axis."""
    axes = fig.subplots(rows, cols, sharex=True, sharey="col", squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return axes


def _row_label(ax: Any, label: str, k: int, unit: str) -> None:
    ax.set_ylabel(f"{label}\n{unit}", color=estimator_style(k)["color"], fontweight="bold")


# --------------------------------------------------------------------------------------------
# Time series
# --------------------------------------------------------------------------------------------
def tip_error_figure(
    errors_by_estimator: Mapping[str, pd.DataFrame],
    title: str = "",
    log: bool = False,
    rec: Recording | None = None,
) -> Figure:
    """The figure of :func:`plot_tip_error`.

    Parameters
    ----------
    errors_by_estimator : mapping of str to DataFrame
        Estimator label -> :func:`frame_errors` output (``t``, s, and ``tip_err_pct``).
    title : str
        Name of the recording in the title.
    log : bool
        Logarithmic y axis.
    rec : Recording, optional
        For the calibration windows and the name (see :func:`plot_tip_error`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    labels = list(errors_by_estimator)
    rows = max(len(labels), 1)
    fig = _new_figure((8.0, 1.35 * rows + 1.3))
    axes = _small_multiples(fig, rows, 1)[:, 0]
    since = rec.meta.calibration.straight_until if rec is not None else -np.inf
    for k, (label, errors) in enumerate(errors_by_estimator.items()):
        ax = axes[k]
        t = errors[schema.T].to_numpy(float)
        err = errors["tip_err_pct"].to_numpy(float)
        _shade_windows(ax, rec)
        _trace(ax, t, err, k)
        after = err[(t > since) & np.isfinite(err)]
        if len(after):  # above the panel: a corner of it would hide data
            ax.set_title(
                f"t > {since:g} s: mean {after.mean():.2f} %, max {after.max():.2f} %",
                loc="right",
                fontsize="small",
                pad=2.0,
            )
        _row_label(ax, label, k, "[% of length]")
    if log:
        axes[0].set_yscale("log")
    name = title or (recording_name(rec) if rec is not None else "")
    _title_and_legend(fig, figure_title("tip error", name, labels), _window_handles(rec))
    return fig


def plot_tip_error(
    errors_by_estimator: Mapping[str, pd.DataFrame],
    path: str | Path,
    title: str = "",
    log: bool = False,
    rec: Recording | None = None,
) -> Path:
    """Tip error over time, one panel per estimator (shared axes).

    Parameters
    ----------
    errors_by_estimator : mapping of str to DataFrame
        Estimator label -> :func:`frame_errors` output (columns ``t``, s, and ``tip_err_pct``).
    path : str or Path
        PNG file to write (parent folders are created).
    title : str
        Name of the recording in the title (default: ``rec``'s, see :func:`recording_name`).
    log : bool
        Logarithmic y axis.
    rec : Recording, optional
        The recording evaluated: its calibration windows are shaded, and each panel gives the
        mean and max error after the straight window (the frames ``pcc evaluate`` summarizes
        by default).

    Returns
    -------
    Path
        ``path``.
    """
    return _save(tip_error_figure(errors_by_estimator, title, log, rec), path)


def drift_figure(
    rec: Recording, estimates_by_estimator: Mapping[str, pd.DataFrame], title: str = ""
) -> Figure:
    """The figure of :func:`plot_drift`.

    Parameters
    ----------
    rec : Recording
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates of ``rec``. (``imu{i}_drift`` in rad).
    title : str
        Name of the recording in the title (default: :func:`recording_name`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    truth = rec.gt_drift()
    panels = [
        (
            schema.est_drift(i),
            None if truth is None else truth[:, i - 1],
            f"IMU {i} drift about gravity",
        )
        for i in range(1, rec.n + 1)
    ]
    return _angle_grid(rec, estimates_by_estimator, panels, 4.0, "drift", title)


def plot_drift(
    rec: Recording,
    estimates_by_estimator: Mapping[str, pd.DataFrame],
    path: str | Path,
    title: str = "",
) -> Path:
    """Estimated drift of every IMU over time against the truth, deg: one row of panels per
    estimator, one column per IMU.

    Parameters
    ----------
    rec : Recording
        Truth ``gt_imu{i}_drift`` is drawn in black when present.
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates (``t``, ``imu{i}_drift`` in rad).
    path : str or Path
        PNG file to write.
    title : str
        Name of the recording in the title (default: :func:`recording_name`).

    Returns
    -------
    Path
    """
    return _save(drift_figure(rec, estimates_by_estimator, title), path)


def q_figure(
    rec: Recording, estimates_by_estimator: Mapping[str, pd.DataFrame], title: str = ""
) -> Figure:
    """The figure of :func:`plot_q`.

    Parameters
    ----------
    rec : Recording
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates of ``rec``. (``seg{i}_dx, seg{i}_dy`` in rad).
    title : str
        Name of the recording in the title (default: :func:`recording_name`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    truth = rec.gt_q()
    panels = [
        (column, None if truth is None else truth[:, i - 1, c], f"segment {i} d{'xy'[c]}")
        for i in range(1, rec.n + 1)
        for c, column in enumerate(schema.est_q(i))
    ]
    return _angle_grid(rec, estimates_by_estimator, panels, 2.6, "bending q", title)


def _angle_grid(
    rec: Recording,
    estimates_by_estimator: Mapping[str, pd.DataFrame],
    panels: Sequence[tuple[str, Array | None, str]],
    panel_width: float,
    what: str,
    title: str,
) -> Figure:
    """Small multiples of angles over time, deg: a row per estimator, a column per panel
    ``(estimate column in rad, its truth (T,) in rad or None, column title)``, each estimator's
    trace under the truth, the calibration windows shaded; ``panel_width`` in inches."""
    labels = list(estimates_by_estimator)
    rows = max(len(labels), 1)
    fig = _new_figure((max(8.0, panel_width * len(panels)), 1.35 * rows + 1.3))
    axes = _small_multiples(fig, rows, len(panels))
    for k, (label, est) in enumerate(estimates_by_estimator.items()):
        for j, (column, truth, _) in enumerate(panels):
            ax = axes[k, j]
            _shade_windows(ax, rec)
            v = est[column].to_numpy(float)
            _trace(ax, est[schema.T].to_numpy(float), np.degrees(v), k)
            if truth is not None:
                ax.plot(rec.t, np.degrees(truth), **_TRUTH_STYLE)
        _row_label(axes[k, 0], label, k, "[deg]")
    for ax, (_, _, heading) in zip(axes[0], panels, strict=True):
        ax.set_title(heading, fontsize="medium")
    has_truth = any(truth is not None for _, truth, _ in panels)
    _title_and_legend(
        fig,
        figure_title(what, title or recording_name(rec), labels),
        _reference_handles(has_truth, rec),
    )
    return fig


def plot_q(
    rec: Recording,
    estimates_by_estimator: Mapping[str, pd.DataFrame],
    path: str | Path,
    title: str = "",
) -> Path:
    """Estimated ``dx, dy`` of every segment over time against the truth, deg.

    One row of panels per estimator, columns ``seg1 dx, seg1 dy, seg2 dx, ..``; truth
    ``gt_seg{i}_dx/dy`` in black when present.

    Parameters
    ----------
    rec : Recording
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates (``t``, ``seg{i}_dx, seg{i}_dy`` in rad).
    path : str or Path
        PNG file to write.
    title : str
        Name of the recording in the title (default: :func:`recording_name`).

    Returns
    -------
    Path
    """
    return _save(q_figure(rec, estimates_by_estimator, title), path)


# --------------------------------------------------------------------------------------------
# Shapes
# --------------------------------------------------------------------------------------------
def shape_instants(rec: Recording) -> list[float]:
    """Three instants after the straight calibration window, spread over the recording.

    Parameters
    ----------
    rec : Recording

    Returns
    -------
    list of float
        Times, s (the last frame's alone when nothing follows the window).
    """
    t_after = rec.t[rec.valid & (rec.t > rec.meta.calibration.straight_until)]
    if len(t_after) == 0:
        return [float(rec.t[-1])]
    return [float(np.quantile(t_after, f)) for f in (0.2, 0.55, 0.95)]


def _set_equal_3d(ax: Any, points: Array) -> None:
    points = points[np.isfinite(points).all(axis=1)]
    if not len(points):
        return
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = (lo + hi) / 2.0
    half = max(float((hi - lo).max()) / 2.0, 1e-3) * 1.05
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=0.8)  # room for the axis labels


def _tidy_3d(ax: Any) -> None:
    """Few ticks, small labels: 3D tick labels otherwise run into each other."""
    from matplotlib.ticker import MaxNLocator

    for axis, name in ((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z")):
        axis.set_major_locator(MaxNLocator(4))
        axis.set_label_text(f"{name} [m]", fontsize="small")
        axis.labelpad = 1.0
    ax.tick_params(labelsize="x-small", pad=0.0)


def shapes_figure(
    rec: Recording,
    estimates_by_estimator: Mapping[str, pd.DataFrame],
    times: Sequence[float],
    title: str = "",
) -> Figure:
    """The figure of :func:`plot_shapes`.

    Parameters
    ----------
    rec : Recording
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates of ``rec``.
    times : sequence of float
        Instants, s.
    title : str
        Name of the recording in the title (default: :func:`recording_name`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)

    truth = recording_truth(rec)
    labels = list(estimates_by_estimator)
    cols = max(1, min(len(times), 4))
    rows = max(1, -(-len(times) // cols))
    fig = _new_figure((max(3.4 * cols, 6.0), 3.3 * rows + 1.0))
    valid_t = np.where(np.isfinite(rec.t), rec.t, np.inf)
    base_ok = np.isfinite(truth.R_W_0).all(axis=(1, 2)) & np.isfinite(truth.p_W_0).all(axis=1)
    shapes = {}
    for label, est in estimates_by_estimator.items():
        q = estimate_q(est, rec.n)
        lengths = estimate_lengths(est, rec.robot.lengths)
        shapes[label] = (_estimate_ok(rec, est, q, lengths) & base_ok, q, lengths)
    gt_len = [schema.gt_length(i) for i in range(1, rec.n + 1)]
    truth_lengths = (
        rec.frames[gt_len].to_numpy(float)
        if rec.has(*gt_len)
        else np.broadcast_to(rec.robot.lengths, (len(rec), rec.n))
    )
    # Estimates that agree would hide each other: each is drawn narrower than the one before
    # it, so coinciding shapes show as nested strokes, and the truth goes on top of them all.
    widths = np.linspace(1.8 + 0.6 * (len(labels) - 1), 1.8, max(len(labels), 1))
    tips = slice(_SAMPLES_PER_SEGMENT, None, _SAMPLES_PER_SEGMENT)
    truth_style = {"color": "k", "lw": 1.0, "ls": "--", "zorder": 10}
    for j, time in enumerate(times):
        ax = fig.add_subplot(rows, cols, j + 1, projection="3d", computed_zorder=False)
        f = int(np.argmin(np.abs(valid_t - time)))
        drawn = []
        for k, (ok, q, lengths) in enumerate(shapes.values()):
            if not ok[f]:
                continue
            pts = backbone_points(
                q[f], lengths[f], truth.R_W_0[f], truth.p_W_0[f], _SAMPLES_PER_SEGMENT
            )
            ax.plot(*pts.T, lw=widths[k], ms=5, markevery=tips, **estimator_style(k))
            drawn.append(pts)
        if truth.q is not None:
            pts = backbone_points(
                truth.q[f], truth_lengths[f], truth.R_W_0[f], truth.p_W_0[f], _SAMPLES_PER_SEGMENT
            )
            ax.plot(*pts.T, marker="o", ms=3, mfc="k", markevery=tips, **truth_style)
        else:
            pts = np.vstack([truth.p_W_0[f][None], truth.p_W_i[f]])
            pts = pts[np.isfinite(pts).all(axis=1)]
            ax.plot(*pts.T, marker="o", ms=3, mfc="k", **truth_style)
        drawn.append(pts)
        _set_equal_3d(ax, np.vstack(drawn))
        _tidy_3d(ax)
        ax.set_title(f"t = {rec.t[f]:.1f} s", fontsize="medium", pad=0.0)
    truth_label = "truth" if truth.q is not None else "truth (motion capture)"
    handles = [_line_handle(truth_label, marker="o", ms=3, mfc="k", **truth_style)]
    handles += [
        _line_handle(label, lw=widths[k], ms=5, **estimator_style(k))
        for k, label in enumerate(labels)
    ]
    _title_and_legend(fig, figure_title("shapes", title or recording_name(rec), labels), handles)
    return fig


def plot_shapes(
    rec: Recording,
    estimates_by_estimator: Mapping[str, pd.DataFrame],
    times: Sequence[float],
    path: str | Path,
    title: str = "",
) -> Path:
    """Reconstructed 3D backbones at chosen instants against the truth (like the seed's Fig. 8).

    One 3D panel per instant (the frame nearest to it), equal aspect, in W (m). The truth is
    black and dashed, on top: the backbone of ``gt_q`` or, with motion capture, the base and
    segment-tip bodies joined. Each estimator has its color, line style and a marker at each
    segment tip, the first the widest; frames it could not estimate are left out.

    Parameters
    ----------
    rec : Recording
        With truth (see the module docstring).
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates of ``rec``.
    times : sequence of float
        Instants, s (:func:`shape_instants` chooses three).
    path : str or Path
        PNG file to write.
    title : str
        Name of the recording in the title (default: :func:`recording_name`).

    Returns
    -------
    Path
    """
    return _save(shapes_figure(rec, estimates_by_estimator, times, title), path)
