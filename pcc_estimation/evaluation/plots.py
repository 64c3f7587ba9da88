"""Every figure of an evaluation; matplotlib is imported here only, and lazily (on the first
figure), so reading and measuring runs never needs it.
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
EVALUATE_FIGURES = ("tip_error.png", "q.png", "drift.png")


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------
def _new_figure(figsize: tuple[float, float]) -> Figure:
    """A figure on an Agg canvas, independent of pyplot (no display, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    path = atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    fig.clear()
    return path


def _colors(count: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(k % 10) for k in range(count)]


def _mark_calibration(ax: Any, rec: Recording) -> None:
    ax.axvspan(
        float(np.nanmin(rec.t)),
        rec.meta.calibration.straight_until,
        color="0.9",
        zorder=0,
        label="_calibration",
    )


def plot_tip_error(
    errors_by_estimator: Mapping[str, pd.DataFrame],
    path: str | Path,
    title: str = "",
    log: bool = False,
) -> Path:
    """Tip error over time, one line per estimator.

    Parameters
    ----------
    errors_by_estimator : mapping of str to DataFrame
        Estimator label -> :func:`frame_errors` output (columns ``t``, s, and ``tip_err_pct``).
    path : str or Path
        PNG file to write (parent folders are created).
    title : str
    log : bool
        Logarithmic y axis.

    Returns
    -------
    Path
        ``path``.
    """
    fig = _new_figure((8.0, 4.0))
    ax = fig.add_subplot()
    for color, (label, errors) in zip(
        _colors(len(errors_by_estimator)), errors_by_estimator.items(), strict=True
    ):
        ax.plot(errors[schema.T], errors["tip_err_pct"], color=color, lw=1.0, label=label)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tip error [% of length]")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    if errors_by_estimator:
        ax.legend()
    return _save(fig, path)


def plot_drift(
    rec: Recording, estimates_by_estimator: Mapping[str, pd.DataFrame], path: str | Path
) -> Path:
    """Estimated drift of every IMU over time against the truth, one subplot per IMU, deg.

    Parameters
    ----------
    rec : Recording
        Truth ``gt_imu{i}_drift`` is drawn in black when present.
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates (``t``, ``imu{i}_drift`` in rad).
    path : str or Path
        PNG file to write.

    Returns
    -------
    Path
    """
    n = rec.n
    truth = rec.gt_drift()
    fig = _new_figure((8.0, 2.2 * n + 0.6))
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    colors = _colors(len(estimates_by_estimator))
    for i, ax in enumerate(axes, start=1):
        _mark_calibration(ax, rec)
        if truth is not None:
            ax.plot(rec.t, np.degrees(truth[:, i - 1]), color="k", lw=2.5, alpha=0.7, label="truth")
        for color, (label, est) in zip(colors, estimates_by_estimator.items(), strict=True):
            theta = est[schema.est_drift(i)].to_numpy(float)
            ax.plot(est[schema.T], np.degrees(theta), color=color, lw=1.0, label=label)
        ax.set_ylabel(f"IMU {i} drift [deg]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_q(
    rec: Recording, estimates_by_estimator: Mapping[str, pd.DataFrame], path: str | Path
) -> Path:
    """Estimated ``dx, dy`` of every segment over time against the truth, deg.

    One row of subplots per segment, ``dx`` left and ``dy`` right; truth ``gt_seg{i}_dx/dy`` in
    black when present.

    Parameters
    ----------
    rec : Recording
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates (``t``, ``seg{i}_dx, seg{i}_dy`` in rad).
    path : str or Path
        PNG file to write.

    Returns
    -------
    Path
    """
    n = rec.n
    truth = rec.gt_q()
    fig = _new_figure((10.0, 2.2 * n + 0.6))
    axes = fig.subplots(n, 2, sharex=True, squeeze=False)
    colors = _colors(len(estimates_by_estimator))
    for i in range(1, n + 1):
        for k, a in enumerate("xy"):
            ax = axes[i - 1, k]
            _mark_calibration(ax, rec)
            if truth is not None:
                ax.plot(
                    rec.t,
                    np.degrees(truth[:, i - 1, k]),
                    color="k",
                    lw=2.5,
                    alpha=0.7,
                    label="truth",
                )
            for color, (label, est) in zip(colors, estimates_by_estimator.items(), strict=True):
                v = est[schema.est_q(i)[k]].to_numpy(float)
                ax.plot(est[schema.T], np.degrees(v), color=color, lw=1.0, label=label)
            ax.set_ylabel(f"seg {i} d{a} [deg]")
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return _save(fig, path)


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
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=0.85)  # room for labels


def plot_shapes(
    rec: Recording,
    estimates_by_estimator: Mapping[str, pd.DataFrame],
    times: Sequence[float],
    path: str | Path,
) -> Path:
    """Reconstructed 3D backbones at chosen instants against the truth (like the seed's Fig. 8).

    One 3D subplot per instant (the frame nearest to it), equal aspect, in W (m). The truth is
    black: the backbone of ``gt_q`` or, with motion capture, the base and segment-tip bodies
    joined by dotted lines. Each estimator is a color; frames it could not estimate are left out.

    Parameters
    ----------
    rec : Recording
        With truth (see the module docstring).
    estimates_by_estimator : mapping of str to DataFrame
        Estimator label -> estimates of ``rec``.
    times : sequence of float
        Instants, s.
    path : str or Path
        PNG file to write.

    Returns
    -------
    Path
    """
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)

    truth = recording_truth(rec)
    cols = max(1, min(len(times), 4))
    rows = max(1, -(-len(times) // cols))
    fig = _new_figure((3.6 * cols, 3.8 * rows))
    colors = _colors(len(estimates_by_estimator))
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
    for k, time in enumerate(times):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        f = int(np.argmin(np.abs(valid_t - time)))
        drawn = []
        if truth.q is not None:
            pts = backbone_points(truth.q[f], truth_lengths[f], truth.R_W_0[f], truth.p_W_0[f])
            ax.plot(*pts.T, color="k", lw=3.5, alpha=0.8, label="truth")
            drawn.append(pts)
        else:
            pts = np.vstack([truth.p_W_0[f][None], truth.p_W_i[f]])
            pts = pts[np.isfinite(pts).all(axis=1)]
            ax.plot(*pts.T, color="k", ls=":", marker="o", ms=4, label="truth")
            drawn.append(pts)
        for color, (label, (ok, q, lengths)) in zip(colors, shapes.items(), strict=True):
            if not ok[f]:
                continue
            pts = backbone_points(q[f], lengths[f], truth.R_W_0[f], truth.p_W_0[f])
            ax.plot(*pts.T, color=color, lw=1.5, label=label)
            drawn.append(pts)
        _set_equal_3d(ax, np.vstack(drawn))
        ax.set_title(f"t = {rec.t[f]:.1f} s")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        if k == 0:
            ax.legend(loc="upper left", fontsize="small")
    return _save(fig, path)
