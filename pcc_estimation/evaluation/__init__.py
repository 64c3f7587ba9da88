"""Accuracy metrics, comparison tables and figures for estimator runs (seed section VI).

An estimator run is a DataFrame in the "Estimates" layout of ``shared/recording-format.md``: one row
per input frame with ``t``, ``seg{i}_dx, seg{i}_dy`` (rad), ``imu{i}_drift`` (rad) and
``tip_x, tip_y, tip_z`` (m), optionally ``seg{i}_length`` (m) and diagnostics. Rows of bad input
frames hold NaN.

Truth comes from the recording, in this order of preference (conventions.md, "Metrics"):

1. ``gt_seg{i}_dx, gt_seg{i}_dy`` (simulation): segment tips by forward kinematics with the nominal
   geometry (``rec.robot.lengths``, or ``gt_seg{i}_length`` where the simulation has them,
   ``rec.robot.R_W_0``, base at the origin of W); drift errors where ``gt_imu{i}_drift`` is
   present too.
2. Motion capture ``mc_seg{i}`` rigid bodies (segment tips, NaN where occluded). The estimated
   shape is then placed at the ``mc_base`` pose of the same frame when that body is present
   (conventions.md, "Calibration": with motion capture ``R_W_0`` comes from the base body), else
   at the nominal base pose. There is no truth of ``q`` or drift: those metrics are absent.

Estimated shapes are always recomputed from the estimated ``q`` (and ``seg{i}_length`` where
given) by :func:`~pcc_estimation.kinematics.forward_kinematics`, so every estimator is measured
with the same geometry; the ``tip_*`` columns are checked for presence only.

Typical use (what ``pcc compare`` does)::

    check_estimates(est, rec, source=str(csv_path))
    errors = frame_errors(rec, est)           # one row per frame
    summary = summarize(errors, rec)          # dict of scalars, after the calibration window
    table = evaluation_table([EvaluationRun("bend", "closed-form", rec, est, seconds=1.2)])
    print(format_table(table))

Figures use matplotlib's Agg canvas directly (no pyplot, no display, nothing left open), are
written as PNG and their path is returned.

The package: :mod:`.metrics` (reading estimates, truth, frame errors, summaries), :mod:`.tables`
(evaluation tables and their formatting), :mod:`.oracle` (the PCC oracle: the truth's own shape
through the PCC model, as estimates, the floor of every orientation-based estimator),
:mod:`.plots` (every figure, the only module that imports matplotlib). Every public name is
importable from ``pcc_estimation.evaluation``.
"""

from __future__ import annotations

from ..model.so3 import wrap_angle
from .metrics import (
    Truth,
    check_estimates,
    estimate_drift,
    estimate_lengths,
    estimate_q,
    frame_errors,
    recording_truth,
    required_columns,
    summarize,
)
from .oracle import (
    FLIP_DEG,
    FLIP_SHIFT_M,
    ORACLE_LENGTHS,
    ORACLE_SOURCES,
    MocapConfiguration,
    mocap_configuration,
    mocap_flips,
    pcc_oracle,
)
from .plots import EVALUATE_FIGURES as EVALUATE_FIGURES
from .plots import (
    drift_figure,
    estimator_style,
    figure_title,
    plot_drift,
    plot_q,
    plot_shapes,
    plot_tip_error,
    q_figure,
    recording_name,
    shape_instants,
    shapes_figure,
    tip_error_figure,
)
from .tables import EvaluationRun, evaluation_table, format_summary, format_table

__all__ = [
    "EvaluationRun",
    "estimate_q",
    "estimate_drift",
    "estimate_lengths",
    "required_columns",
    "check_estimates",
    "wrap_angle",
    "frame_errors",
    "recording_truth",
    "Truth",
    "summarize",
    "evaluation_table",
    "format_table",
    "format_summary",
    "plot_tip_error",
    "plot_drift",
    "plot_q",
    "plot_shapes",
    "tip_error_figure",
    "drift_figure",
    "q_figure",
    "shapes_figure",
    "shape_instants",
    "recording_name",
    "figure_title",
    "estimator_style",
    "FLIP_DEG",
    "FLIP_SHIFT_M",
    "ORACLE_LENGTHS",
    "ORACLE_SOURCES",
    "MocapConfiguration",
    "mocap_configuration",
    "mocap_flips",
    "pcc_oracle",
]
