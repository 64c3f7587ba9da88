"""Seed Fig. 6 in simulation: q error across the joint space against an imposed heading drift.

One PCC segment with a vertical base (``R_W_0 = I``, so the gravity axis in the segment base
frame is ``g = e_z``), no noise. For every configuration ``q`` of a grid over the joint space and
every imposed drift ``theta`` the IMU's relative reading is exactly (conventions.md, "Per-segment
inverse kinematics")

    M = Exp(theta e_z) R(q),

and three estimators recover ``q`` from it:

- ``baseline``: seed eq. 7 (ref [10]), drift ignored (:func:`~pcc_estimation.estimators.static.
  baseline_q`);
- ``closed-form``: the exact one-step solution, root nearest 0 (the calibration value);
- ``reference``: seed Algorithm 1, scalar Gauss-Newton (:func:`~pcc_estimation.estimators.static.
  reference_solve`), run on every ``--reference-stride``-th grid point because it costs about
  0.4 ms per point.

The error is ``|q_hat - q|`` (rad). With this convention the baseline error is exactly
``sin(theta / 2) |q|`` (``q_hat = (I + Rot_z(theta)) q / 2``), so the printed slope of error
against ``|q|`` should equal ``sin(theta / 2)`` (0.383 at 45 deg; the seed reports about 0.6).

Outputs in ``--out``: ``fig6_mean_error.png``, ``fig6_heatmap.png`` and ``fig6.csv``. With
``--check`` (the default) the exit status is 1 unless both drift-aware estimators stay below
``--tol`` rad at every drift and the baseline error grows with the drift.

Run ``python experiments/fig6_drift_sweep.py --help`` for the options.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pcc_estimation.estimators.static import (
    ReferenceParams,
    baseline_q,
    closed_form_roots,
    reference_solve,
    remove_drift,
)
from pcc_estimation.kinematics import E_Z, drift_rotation, rotation_to_q, segment_rotation

Array = NDArray[np.float64]

ESTIMATORS = ("baseline", "closed-form", "reference")
DRIFT_AWARE = ("closed-form", "reference")
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "fig6"
DEFAULT_DRIFTS = tuple(float(d) for d in range(0, 50, 5))  # deg
# Errors of exactly 0 would vanish from a log axis: draw them at this floor instead.
_LOG_FLOOR = 1e-18


@dataclass(frozen=True)
class Grid:
    """Joint-space grid of one segment.

    Attributes
    ----------
    axis : ndarray, shape (n,)
        Sample values of ``dx`` and of ``dy``, rad.
    q : ndarray, shape (k, 2)
        The kept grid points ``(dx, dy)``, rad, row-major over (dy, dx).
    index : ndarray, shape (k,)
        Flat index of each kept point in the ``(n, n)`` image (row = dy, column = dx).
    """

    axis: Array
    q: Array
    index: NDArray[np.intp]

    def image(self, values: Array) -> Array:
        """Values on the kept points as an ``(n, n)`` image (row = dy), NaN elsewhere."""
        n = len(self.axis)
        out = np.full(n * n, np.nan)
        out[self.index] = values
        return out.reshape(n, n)


def joint_grid(samples: int = 100, q_max: float = 2.0, full_square: bool = False) -> Grid:
    """``samples x samples`` grid of ``(dx, dy)`` in ``[-q_max, q_max]^2``.

    Parameters
    ----------
    samples : int
        Samples per joint variable (the seed used 100).
    q_max : float
        Half-width of the square, rad.
    full_square : bool
        Keep the whole square (``|q|`` up to ``sqrt(2) q_max``) instead of the disk
        ``|q| <= q_max``.

    Returns
    -------
    Grid
    """
    axis = np.linspace(-q_max, q_max, samples)
    dx, dy = np.meshgrid(axis, axis, indexing="xy")  # row = dy, column = dx
    q = np.stack([dx.ravel(), dy.ravel()], axis=-1)
    keep = np.ones(len(q), bool) if full_square else np.hypot(q[:, 0], q[:, 1]) <= q_max
    return Grid(axis, q[keep], np.flatnonzero(keep))


def measured_rotations(q: Array, theta: float) -> Array:
    """Relative readings ``M = Exp(theta e_z) R(q)`` of a segment on a vertical base.

    Parameters
    ----------
    q : ndarray, shape (k, 2)
        rad.
    theta : float
        Imposed drift about gravity, rad.

    Returns
    -------
    ndarray, shape (k, 3, 3)
    """
    return drift_rotation(theta) @ segment_rotation(q)


def estimate_baseline(M: Array) -> Array:
    """Seed eq. 7 on a batch of readings (k, 3, 3); ``q_hat`` (k, 2), rad."""
    return baseline_q(M)


def estimate_closed_form(M: Array, g: Array) -> tuple[Array, Array]:
    """Closed form on a batch: the root nearest 0, then the Log-projection of ``N(theta)``.

    Parameters
    ----------
    M : ndarray, shape (k, 3, 3)
    g : ndarray, shape (k, 3)
        Unit gravity axes in the segment base frame.

    Returns
    -------
    q : ndarray, shape (k, 2)
        rad.
    theta : ndarray, shape (k,)
        Estimated drift, rad.
    """
    r1, r2, _ = closed_form_roots(M, g)
    # Nearest to 0 (the drift at calibration), measured on the circle.
    theta = np.where(np.abs(_wrap(r1)) <= np.abs(_wrap(r2)), r1, r2)
    q, _ = rotation_to_q(remove_drift(M, g, theta))
    return q, theta


def estimate_reference(
    M: Array, g: Array, params: ReferenceParams | None = None
) -> tuple[Array, Array, Array]:
    """Seed Algorithm 1 point by point (a scalar Gauss-Newton: no batch form).

    Parameters
    ----------
    M : ndarray, shape (k, 3, 3)
    g : ndarray, shape (3,)
        Unit gravity axis in the segment base frame, shared by all points.
    params : ReferenceParams, optional

    Returns
    -------
    q : ndarray, shape (k, 2)
        rad.
    theta : ndarray, shape (k,)
        rad.
    converged : ndarray of bool, shape (k,)
    """
    params = ReferenceParams() if params is None else params
    q = np.empty((len(M), 2))
    theta = np.empty(len(M))
    ok = np.empty(len(M), bool)
    for k in range(len(M)):
        q[k], theta[k], _, _, ok[k] = reference_solve(M[k], g, 1.0, params)
    return q, theta, ok


def _wrap(a: Array) -> Array:
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def error_slope(err: Array, bend: Array) -> tuple[float, float]:
    """Proportionality of the error to the bending angle ``|q|``.

    Returns
    -------
    ratio : float
        ``mean(err) / mean(|q|)``.
    lsq : float
        Least-squares slope through the origin, ``sum(err |q|) / sum(|q|^2)``.
    """
    return float(err.mean() / bend.mean()), float((err @ bend) / (bend @ bend))


def sweep(
    grid: Grid,
    drifts_deg: tuple[float, ...],
    reference_stride: int = 8,
    params: ReferenceParams | None = None,
) -> tuple[pd.DataFrame, dict[str, float], Array]:
    """Run every estimator at every drift.

    Parameters
    ----------
    grid : Grid
    drifts_deg : tuple of float
        Imposed drifts, deg.
    reference_stride : int
        The reference estimator runs on ``grid.q[::reference_stride]`` (1: every point; 0: not
        at all).
    params : ReferenceParams, optional

    Returns
    -------
    table : pandas.DataFrame
        One row per (drift, estimator): ``drift_deg``, ``estimator``, ``points``,
        ``mean_err_rad``, ``max_err_rad``, ``max_drift_err_rad`` (NaN for the baseline, which
        estimates none), ``slope_ratio``, ``slope_lsq`` (see :func:`error_slope`),
        ``slope_theory`` (``sin(theta / 2)``, the baseline's exact slope) and ``converged``
        (fraction of converged reference solves; 1 for the others).
    seconds : dict of str to float
        Wall time per estimator over the whole sweep, s.
    baseline_at_max : ndarray, shape (k,)
        Baseline error on every grid point at the largest drift, rad (for the heat map).
    """
    q = grid.q
    bend = np.hypot(q[:, 0], q[:, 1])
    g_batch = np.broadcast_to(E_Z, (len(q), 3))
    sub = slice(None, None, reference_stride) if reference_stride > 0 else slice(0, 0)
    seconds = dict.fromkeys(ESTIMATORS, 0.0)
    rows = []
    baseline_at_max = np.full(len(q), np.nan)
    for deg in drifts_deg:
        theta = math.radians(deg)
        M = measured_rotations(q, theta)
        results: dict[str, tuple[Array, Array | None, Array, float]] = {}

        t0 = time.perf_counter()
        q_b = estimate_baseline(M)
        seconds["baseline"] += time.perf_counter() - t0
        results["baseline"] = (np.linalg.norm(q_b - q, axis=-1), None, bend, 1.0)

        t0 = time.perf_counter()
        q_c, th_c = estimate_closed_form(M, g_batch)
        seconds["closed-form"] += time.perf_counter() - t0
        results["closed-form"] = (np.linalg.norm(q_c - q, axis=-1), th_c - theta, bend, 1.0)

        if len(q[sub]):
            t0 = time.perf_counter()
            q_r, th_r, ok = estimate_reference(M[sub], E_Z, params)
            seconds["reference"] += time.perf_counter() - t0
            err_r = np.linalg.norm(q_r - q[sub], axis=-1)
            results["reference"] = (err_r, th_r - theta, bend[sub], float(ok.mean()))

        if deg == max(drifts_deg):
            baseline_at_max = results["baseline"][0]
        for name, (err, derr, b, conv) in results.items():
            ratio, lsq = error_slope(err, b)
            rows.append(
                {
                    "drift_deg": deg,
                    "estimator": name,
                    "points": len(err),
                    "mean_err_rad": float(err.mean()),
                    "max_err_rad": float(err.max()),
                    "max_drift_err_rad": (
                        float(np.abs(_wrap(derr)).max()) if derr is not None else math.nan
                    ),
                    "slope_ratio": ratio,
                    "slope_lsq": lsq,
                    "slope_theory": math.sin(theta / 2.0),
                    "converged": conv,
                }
            )
    return pd.DataFrame(rows), seconds, baseline_at_max


def check(table: pd.DataFrame, tol: float) -> list[str]:
    """The acceptance criteria; returns the failures (empty when all hold).

    - Both drift-aware estimators: ``max |q_hat - q| < tol`` at every drift.
    - Baseline: mean error non-decreasing with the drift and above ``tol`` at every non-zero
      drift (drift shows up as shape error), and its slope against ``|q|`` positive.
    """
    failures = []
    for name in DRIFT_AWARE:
        sel = table[table.estimator == name]
        if sel.empty:
            failures.append(f"{name}: not run")
        for _, r in sel[~(sel.max_err_rad < tol)].iterrows():
            failures.append(
                f"{name}: max error {r.max_err_rad:.3g} rad >= {tol:g} at {r.drift_deg:g} deg"
            )
    base = table[table.estimator == "baseline"].sort_values("drift_deg")
    if (np.diff(base.mean_err_rad.to_numpy()) < 0).any():
        failures.append("baseline: mean error does not grow with the drift")
    for _, r in base[base.drift_deg > 0].iterrows():
        if not (r.mean_err_rad > tol and r.slope_lsq > 0):
            failures.append(f"baseline: no drift-induced error at {r.drift_deg:g} deg")
    return failures


# --------------------------------------------------------------------------------------------
# Figures (Figure API on an Agg canvas: nothing is shown, no pyplot state)
# --------------------------------------------------------------------------------------------
def _figure(size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_mean_error(table: pd.DataFrame, mean_bend: float, path: Path) -> Path:
    """Mean error against drift, linear (left) and log (right) y, one line per estimator."""
    fig = _figure((10.0, 4.0))
    ax_lin, ax_log = fig.subplots(1, 2)
    styles = {"baseline": ("C0", "o"), "closed-form": ("C2", "s"), "reference": ("C3", "^")}
    for name, sel in table.groupby("estimator", sort=False):
        color, marker = styles.get(str(name), ("k", "x"))
        label = f"{name} ({int(sel.points.iloc[0])} points)"
        x, y = sel.drift_deg.to_numpy(), sel.mean_err_rad.to_numpy()
        ax_lin.plot(x, y, color=color, marker=marker, label=label)
        ax_log.semilogy(x, np.maximum(y, _LOG_FLOOR), color=color, marker=marker, label=label)
    drifts = np.linspace(0.0, table.drift_deg.max(), 100)
    ax_lin.plot(
        drifts,
        np.sin(np.radians(drifts) / 2.0) * mean_bend,
        "k--",
        lw=1.0,
        label=r"$\sin(\theta/2)\,\mathrm{mean}|q|$",
    )
    for ax in (ax_lin, ax_log):
        ax.set_xlabel(r"imposed drift $\theta$ [deg]")
        ax.set_ylabel(r"mean $|\hat q - q|$ [rad]")
        ax.grid(True, alpha=0.3, which="both")
    ax_lin.set_title("mean error over the joint space")
    ax_log.set_title(f"log scale (0 drawn at {_LOG_FLOOR:g})")
    ax_lin.legend(fontsize="small")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def plot_heatmap(grid: Grid, err: Array, drift_deg: float, path: Path) -> Path:
    """Baseline error over the (dx, dy) grid at one drift (seed Fig. 6, bottom)."""
    fig = _figure((5.6, 4.6))
    ax = fig.add_subplot()
    a = grid.axis
    mesh = ax.pcolormesh(a, a, grid.image(err), shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=r"$|\hat q - q|$ [rad]")
    ax.set_aspect("equal")
    ax.set_xlabel(r"$\Delta_x$ [rad]")
    ax.set_ylabel(r"$\Delta_y$ [rad]")
    ax.set_title(f"baseline error, drift {drift_deg:g} deg")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


# --------------------------------------------------------------------------------------------
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options (see ``--help``)."""
    p = argparse.ArgumentParser(
        description="Seed Fig. 6: q error of baseline, closed-form and reference estimators "
        "over the joint space of one segment against an imposed drift (simulation, no noise).",
    )
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    p.add_argument("--samples", type=int, default=100, help="grid samples per joint variable")
    p.add_argument("--q-max", type=float, default=2.0, help="grid half-width, rad")
    p.add_argument(
        "--full-square",
        action="store_true",
        help="keep the whole square instead of the disk |q| <= q-max",
    )
    p.add_argument(
        "--drifts",
        type=float,
        nargs="+",
        default=list(DEFAULT_DRIFTS),
        metavar="DEG",
        help="imposed drifts, deg (default 0 5 ... 45)",
    )
    p.add_argument(
        "--reference-stride",
        type=int,
        default=8,
        metavar="K",
        help="run the reference estimator on every K-th grid point (1: all, ~30 s for the "
        "default grid; 0: skip it)",
    )
    p.add_argument(
        "--tol", type=float, default=1e-6, help="drift-aware error bound of --check, rad"
    )
    p.add_argument(
        "--check",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="exit 1 if the acceptance criteria fail (default on)",
    )
    args = p.parse_args(argv)
    if args.samples < 2:
        p.error("--samples must be at least 2")
    if args.reference_stride < 0:
        p.error("--reference-stride must be >= 0")
    return args


def _stride_text(stride: int) -> str:
    if stride == 0:
        return "no point (skipped)"
    return "every point" if stride == 1 else f"every {stride}th point"


def main(argv: list[str] | None = None) -> int:
    """Run the sweep, write the figures and the CSV, print the table.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0, or 1 if ``--check`` is on and a criterion fails.
    """
    args = parse_args(argv)
    start = time.perf_counter()
    drifts = tuple(sorted(set(args.drifts)))
    grid = joint_grid(args.samples, args.q_max, args.full_square)
    table, seconds, base_max = sweep(grid, drifts, args.reference_stride)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "fig6.csv", index=False, float_format="%.6g")
    bend = np.hypot(grid.q[:, 0], grid.q[:, 1])
    plot_mean_error(table, float(bend.mean()), out / "fig6_mean_error.png")
    plot_heatmap(grid, base_max, drifts[-1], out / "fig6_heatmap.png")

    region = "full square" if args.full_square else f"disk |q| <= {args.q_max:g} rad"
    print(
        f"Fig. 6 sweep: {args.samples}x{args.samples} grid, {region}: {len(grid.q)} points, "
        f"mean |q| = {bend.mean():.3f} rad; reference on {_stride_text(args.reference_stride)}"
    )
    wide = table.pivot(index="drift_deg", columns="estimator", values="max_err_rad")
    wide = wide[[c for c in ESTIMATORS if c in wide.columns]].add_prefix("max_err ")
    base = table[table.estimator == "baseline"].set_index("drift_deg")
    wide.insert(0, "baseline mean_err", base.mean_err_rad)
    wide["baseline slope"] = base.slope_lsq
    wide["sin(theta/2)"] = base.slope_theory
    print(wide.to_string(float_format=lambda v: f"{v:.3g}"))
    timing = ", ".join(f"{k} {v:.2f} s" for k, v in seconds.items())
    print(f"estimator time: {timing}; total {time.perf_counter() - start:.1f} s")
    print(f"wrote {out / 'fig6.csv'}, {out / 'fig6_mean_error.png'}, {out / 'fig6_heatmap.png'}")

    if args.check:
        failures = check(table, args.tol)
        for f in failures:
            print(f"CHECK FAILED: {f}", file=sys.stderr)
        if failures:
            return 1
        print(f"check passed: drift-aware error < {args.tol:g} rad at every drift")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
