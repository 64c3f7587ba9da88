"""Accuracy metrics of an estimator run: reading estimates, the truth of a recording, per-frame
errors and their summaries (conventions.md, "Metrics").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import schema
from ..model.pcc import forward_kinematics
from ..model.so3 import quat_wxyz_to_matrix, wrap_angle
from ..recording import Recording, RecordingError
from ..schema import MIN_QUAT_NORM

Array = NDArray[np.float64]

# Estimates' t may have been written with fewer digits than the recording's (CSV round trip).
_T_ATOL = 1e-6  # s
_PERCENTILE = 95.0


# --------------------------------------------------------------------------------------------
# Reading estimates
# --------------------------------------------------------------------------------------------
def estimate_q(est: pd.DataFrame, n: int) -> Array:
    """Estimated configuration from ``seg{i}_dx, seg{i}_dy``.

    Parameters
    ----------
    est : pandas.DataFrame
        Estimates, one row per frame.
    n : int
        Number of segments.

    Returns
    -------
    ndarray, shape (frames, n, 2)
        ``q_hat``, rad; NaN in rows of bad frames.
    """
    cols = [c for i in range(1, n + 1) for c in schema.est_q(i)]
    return est[cols].to_numpy(float).reshape(len(est), n, 2)


def estimate_drift(est: pd.DataFrame, n: int) -> Array:
    """Estimated drift angles from ``imu{i}_drift``.

    Parameters
    ----------
    est : pandas.DataFrame
    n : int
        Number of IMUs (= segments).

    Returns
    -------
    ndarray, shape (frames, n)
        ``theta_hat_i``, rad, about the world z axis (conventions.md, "Drift").
    """
    return est[[schema.est_drift(i) for i in range(1, n + 1)]].to_numpy(float)


def estimate_lengths(est: pd.DataFrame, nominal: Sequence[float] | Array) -> Array:
    """Segment lengths for the estimated shape: ``seg{i}_length`` where present, else nominal.

    Parameters
    ----------
    est : pandas.DataFrame
    nominal : array_like, shape (n,)
        Nominal lengths (``rec.robot.lengths``), m.

    Returns
    -------
    ndarray, shape (frames, n)
        m. A column present with NaN cells gives NaN there (a bad row).
    """
    nominal = np.asarray(nominal, dtype=float)
    out = np.broadcast_to(nominal, (len(est), len(nominal))).copy()
    for i in range(1, len(nominal) + 1):
        col = schema.est_length(i)
        if col in est.columns:
            out[:, i - 1] = est[col].to_numpy(float)
    return out


def required_columns(n: int) -> list[str]:
    """Columns every estimates table of an ``n``-segment robot must have, in file order."""
    return schema.estimate_columns(n)


def check_estimates(est: pd.DataFrame, rec: Recording, source: str = "estimates") -> None:
    """Check that ``est`` is an estimates table of recording ``rec``.

    Parameters
    ----------
    est : pandas.DataFrame
    rec : Recording
    source : str
        Name used in messages (e.g. the CSV path).

    Raises
    ------
    RecordingError
        One line naming ``source`` and the first problem: a missing or non-numeric column, a
        column for more segments than the recording has, a different number of rows, or the first
        (1-based) row whose ``t`` differs from the recording's by more than 1 us (NaN equals NaN:
        both are bad frames).
    """
    n = rec.n
    missing = [c for c in required_columns(n) if c not in est.columns]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise RecordingError(f"{source}: missing column {missing[0]}{more}")
    extra = schema.est_q(n + 1)[0]
    if extra in est.columns:
        raise RecordingError(
            f"{source}: has column {extra} but recording {_rec_name(rec)} has {n} segments"
        )
    for c in required_columns(n) + [schema.est_length(i) for i in range(1, n + 1)]:
        if c in est.columns and not pd.api.types.is_numeric_dtype(est[c]):
            raise RecordingError(f"{source}: column {c} is not numeric")
    if len(est) != len(rec):
        raise RecordingError(
            f"{source}: {len(est)} rows but recording {_rec_name(rec)} has {len(rec)} frames"
        )
    t_est = est[schema.T].to_numpy(float)
    same = np.isclose(t_est, rec.t, rtol=0.0, atol=_T_ATOL) | (np.isnan(t_est) & np.isnan(rec.t))
    if not same.all():
        r = int(np.flatnonzero(~same)[0])
        raise RecordingError(
            f"{source}: row {r + 1}: t = {t_est[r]:.9g} but recording {_rec_name(rec)} has "
            f"t = {rec.t[r]:.9g}"
        )


def _rec_name(rec: Recording) -> str:
    return rec.meta.name or rec.source


# --------------------------------------------------------------------------------------------
# Truth
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Truth:
    """Truth of one recording (:func:`recording_truth`), NaN where unknown.

    Attributes
    ----------
    source : {"gt", "mocap"}
        Simulated truth (``gt_`` columns) or motion capture (``mc_`` rigid bodies).
    q : ndarray, shape (frames, n, 2), or None
        True configuration, rad (``gt`` only).
    drift : ndarray, shape (frames, n), or None
        True drift angles about the world z axis, rad, where ``gt_imu{i}_drift`` is present.
    p_W_i : ndarray, shape (frames, n, 3)
        Segment tips in W, m.
    R_W_i : ndarray, shape (frames, n, 3, 3)
        Segment tip frames in W.
    segments : tuple of int
        The 1-based segments with a truth pose.
    R_W_0 : ndarray, shape (frames, 3, 3)
        Base orientation in W that places the estimated shapes.
    p_W_0 : ndarray, shape (frames, 3)
        Base position in W, m, that places the estimated shapes.
    lengths : ndarray, shape (frames, n), or None
        True segment lengths, m (``gt`` only: ``gt_seg{i}_length`` where simulated, else the
        nominal lengths).
    """

    source: str
    q: Array | None
    drift: Array | None
    p_W_i: Array
    R_W_i: Array
    segments: tuple[int, ...]
    R_W_0: Array
    p_W_0: Array
    lengths: Array | None = None


def _quat_rows_to_matrix(quat_wxyz: Array) -> Array:
    """Rotation matrices (frames, 3, 3) from quaternions (frames, 4); NaN for bad rows."""
    norm = np.linalg.norm(quat_wxyz, axis=-1)
    ok = np.isfinite(norm) & (norm >= MIN_QUAT_NORM)
    out = np.full(quat_wxyz.shape[:-1] + (3, 3), np.nan)
    if ok.any():
        out[ok] = quat_wxyz_to_matrix(quat_wxyz[ok])
    return out


def recording_truth(rec: Recording) -> Truth:
    """The truth of ``rec``: ``gt_`` columns if present, else its ``mc_`` bodies (module
    docstring of :mod:`pcc_estimation.evaluation`).

    Raises
    ------
    RecordingError
        If the recording has neither, or its motion capture has no tip body.
    """
    n, frames = rec.n, len(rec)
    q = rec.gt_q()
    drift = rec.gt_drift()
    if q is not None:
        # Simulated extensible segments carry their true lengths (gt_seg{i}_length).
        gt_len = [schema.gt_length(i) for i in range(1, n + 1)]
        if rec.has(*gt_len):
            lengths = rec.frames[gt_len].to_numpy(float)
        else:
            lengths = np.broadcast_to(rec.robot.lengths, (frames, n))
        pose = forward_kinematics(q, lengths, rec.robot.R_W_0)
        return Truth(
            source="gt",
            q=q,
            drift=drift,
            p_W_i=pose.p_W_i[:, 1:],
            R_W_i=pose.R_W_i[:, 1:],
            segments=tuple(range(1, n + 1)),
            R_W_0=np.broadcast_to(rec.robot.R_W_0, (frames, 3, 3)),
            p_W_0=np.zeros((frames, 3)),
            lengths=lengths,
        )
    p_W_i = np.full((frames, n, 3), np.nan)
    R_W_i = np.full((frames, n, 3, 3), np.nan)
    segments = []
    for i in range(1, n + 1):
        mc = rec.mc_pose(f"seg{i}")
        if mc is None:
            continue
        pos, quat = mc
        R = _quat_rows_to_matrix(quat)
        seen = np.isfinite(pos).all(axis=1) & np.isfinite(R).all(axis=(1, 2))
        p_W_i[seen, i - 1] = pos[seen]
        R_W_i[seen, i - 1] = R[seen]
        segments.append(i)
    if not segments:
        raise RecordingError(
            f"recording {_rec_name(rec)} has no truth: no gt_ or mc_ columns "
            f"(gt_seg{{i}}_dx/dy or mc_seg{{i}}_x..qz)"
        )
    if segments[-1] != n:
        raise RecordingError(
            f"recording {_rec_name(rec)}: motion capture has no mc_seg{n} (tip) body, "
            "so there is no tip truth"
        )
    base = rec.mc_pose("base")
    if base is None:
        R_W_0 = np.broadcast_to(rec.robot.R_W_0, (frames, 3, 3))
        p_W_0 = np.zeros((frames, 3))
    else:
        p_W_0, R_W_0 = base[0], _quat_rows_to_matrix(base[1])
        seen = np.isfinite(p_W_0).all(axis=1) & np.isfinite(R_W_0).all(axis=(1, 2))
        p_W_0 = np.where(seen[:, None], p_W_0, np.nan)
        R_W_0 = np.where(seen[:, None, None], R_W_0, np.nan)
    return Truth("mocap", None, drift, p_W_i, R_W_i, tuple(segments), R_W_0, p_W_0)


def _estimate_ok(rec: Recording, est: pd.DataFrame, q: Array, lengths: Array) -> NDArray[np.bool_]:
    """Frames whose estimate is usable: valid input, finite ``q`` and lengths, ``valid != 0``."""
    ok = rec.valid & np.isfinite(q).all(axis=(1, 2)) & np.isfinite(lengths).all(axis=1)
    if "valid" in est.columns:
        ok &= est["valid"].to_numpy(float) != 0
    return ok


def _estimated_pose(
    rec: Recording, est: pd.DataFrame, truth: Truth
) -> tuple[NDArray[np.bool_], Array, Array]:
    """Usable-frame mask (frames,) and estimated segment tips ``p_W_i`` (frames, n, 3), ``R_W_i``
    (frames, n, 3, 3) placed at the truth's base pose; NaN where unusable."""
    n = rec.n
    q = estimate_q(est, n)
    lengths = estimate_lengths(est, rec.robot.lengths)
    ok = _estimate_ok(rec, est, q, lengths)
    ok &= np.isfinite(truth.R_W_0).all(axis=(1, 2)) & np.isfinite(truth.p_W_0).all(axis=1)
    # Evaluate every frame with harmless fillers, then blank the unusable ones: no NaN warnings.
    q = np.where(ok[:, None, None], q, 0.0)
    lengths = np.where(ok[:, None], lengths, rec.robot.lengths)
    R0 = np.where(ok[:, None, None], truth.R_W_0, np.eye(3))
    p0 = np.where(ok[:, None], truth.p_W_0, 0.0)
    pose = forward_kinematics(q, lengths, R0, p0)
    p = np.where(ok[:, None, None], pose.p_W_i[:, 1:], np.nan)
    R = np.where(ok[:, None, None, None], pose.R_W_i[:, 1:], np.nan)
    return ok, p, R


# --------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------
def frame_errors(rec: Recording, est: pd.DataFrame) -> pd.DataFrame:
    """Per-frame errors of an estimator run against the recording's truth (seed section VI).

    Parameters
    ----------
    rec : Recording
        With ``gt_seg{i}_dx/dy`` (preferred) or ``mc_seg{i}`` truth, see the module docstring.
    est : pandas.DataFrame
        Estimates of ``rec`` (checked with :func:`check_estimates`).

    Returns
    -------
    pandas.DataFrame, one row per frame
        - ``t``: s.
        - ``tip_err_m``: ``|p_W_n(q_hat) - p_W_n(truth)|``, m; ``tip_err_pct``: the same in % of
          ``rec.robot.total_length``.
        - ``seg{i}_pos_err_m``: the same for the tip of segment i, m.
        - ``seg{i}_dR``: seed's ``Delta R = Frob(R_hat^T R_true - R_hat(t0)^T R_true(t0))`` of the
          tip frame of segment i, with ``t0`` the first frame where both are known
          (dimensionless, in [0, 2 sqrt(2)]); invariant to a constant rotation of the truth body
          (marker placement).
        - ``seg{i}_q_err``: ``|q_hat_i - q_true_i|``, rad (``gt_`` truth only).
        - ``imu{i}_drift_err``: ``theta_hat_i - theta_true_i`` wrapped to (-pi, pi], rad, signed
          (only with ``gt_imu{i}_drift``).

        Segment columns appear only for segments with truth. Values are NaN in frames that cannot
        be evaluated: bad input (``rec.valid`` False), NaN estimates or ``valid == 0`` in the
        estimates, occluded motion capture.

    Raises
    ------
    RecordingError
        If the estimates do not match the recording, or the recording has no truth.
    """
    check_estimates(est, rec)
    truth = recording_truth(rec)
    n = rec.n
    ok, p_hat, R_hat = _estimated_pose(rec, est, truth)
    out: dict[str, Any] = {schema.T: rec.t}
    tip = np.linalg.norm(p_hat[:, -1] - truth.p_W_i[:, -1], axis=-1)
    out["tip_err_m"] = tip
    out["tip_err_pct"] = 100.0 * tip / rec.robot.total_length
    for i in truth.segments:
        out[f"seg{i}_pos_err_m"] = np.linalg.norm(p_hat[:, i - 1] - truth.p_W_i[:, i - 1], axis=-1)
    for i in truth.segments:
        # R_hat^T R_true - I written as R_hat^T (R_true - R_hat): the I cancels in Delta R, and
        # this form is exactly 0 for identical rotations and free of cancellation when close.
        Rh = R_hat[:, i - 1]
        A = np.swapaxes(Rh, -1, -2) @ (truth.R_W_i[:, i - 1] - Rh)  # (frames, 3, 3)
        known = np.isfinite(A).all(axis=(1, 2))
        dR = np.full(len(rec), np.nan)
        if known.any():
            A0 = A[np.flatnonzero(known)[0]]
            dR[known] = np.linalg.norm(A[known] - A0, axis=(1, 2))
        out[f"seg{i}_dR"] = dR
    if truth.q is not None:
        dq = estimate_q(est, n) - truth.q
        err = np.where(ok[:, None], np.linalg.norm(dq, axis=-1), np.nan)
        for i in range(1, n + 1):
            out[f"seg{i}_q_err"] = err[:, i - 1]
    if truth.drift is not None:
        d = np.where(ok[:, None], wrap_angle(estimate_drift(est, n) - truth.drift), np.nan)
        for i in range(1, n + 1):
            out[f"imu{i}_drift_err"] = d[:, i - 1]
    return pd.DataFrame(out)


def _mean(x: Array) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def _percentile(x: Array, p: float) -> float:
    x = x[np.isfinite(x)]
    return float(np.percentile(x, p)) if x.size else float("nan")


def _max(x: Array) -> float:
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else float("nan")


def summarize(errors: pd.DataFrame, rec: Recording, since: float | None = None) -> dict[str, float]:
    """Scalar metrics of one run over the evaluation window (Table I of the seed, and more).

    Parameters
    ----------
    errors : pandas.DataFrame
        Output of :func:`frame_errors` for ``rec``.
    rec : Recording
    since : float, optional
        Evaluate frames with ``t > since``, s. Default: after the straight calibration window,
        ``rec.meta.calibration.straight_until``. Frames with unknown time (bad rows) count as
        skipped.

    Returns
    -------
    dict of str to float, in this order (a key is absent when its truth is):
        - ``tip_err_m``, ``tip_err_m_p95``: mean and 95th percentile of the tip error, m.
        - ``tip_err_pct``, ``tip_err_pct_p95``, ``tip_err_pct_max``: the same in % of the total
          length, and its maximum.
        - ``seg{i}_pos_err_m``: mean position error of each segment tip, m.
        - ``seg{i}_dR``, ``dR``: mean ``Delta R`` per segment and over all segments.
        - ``seg{i}_q_err_deg``, ``q_err_deg``: mean ``|q_hat - q|`` per segment and overall, deg.
        - ``imu{i}_drift_err_deg``, ``drift_err_deg``: mean ``|drift error|`` per IMU and
          overall, deg.
        - ``frames_evaluated``: frames in the window with a tip error; ``frames_skipped``: frames
          in the window without one (bad input, NaN estimate, occluded truth).

        Means over no frame are NaN.
    """
    since = rec.meta.calibration.straight_until if since is None else float(since)
    t = errors[schema.T].to_numpy(float)
    window = ~(t <= since)
    tip = errors["tip_err_m"].to_numpy(float)
    used = window & np.isfinite(tip)
    cols = errors.columns

    def values(names: list[str]) -> Array:
        return errors.loc[used, names].to_numpy(float).ravel()

    out: dict[str, float] = {}
    pct = errors["tip_err_pct"].to_numpy(float)[used]
    out["tip_err_m"] = _mean(tip[used])
    out["tip_err_m_p95"] = _percentile(tip[used], _PERCENTILE)
    out["tip_err_pct"] = _mean(pct)
    out["tip_err_pct_p95"] = _percentile(pct, _PERCENTILE)
    out["tip_err_pct_max"] = _max(pct)
    for i in range(1, rec.n + 1):
        if f"seg{i}_pos_err_m" in cols:
            out[f"seg{i}_pos_err_m"] = _mean(values([f"seg{i}_pos_err_m"]))
    # (frame column, summary key, overall key, scale, mean of absolute values); the scales are
    # Python floats, so every value stays one (it prints as a number, not np.float64(...))
    groups = [
        ("seg{i}_dR", "seg{i}_dR", "dR", 1.0, False),
        ("seg{i}_q_err", "seg{i}_q_err_deg", "q_err_deg", math.degrees(1.0), False),
        ("imu{i}_drift_err", "imu{i}_drift_err_deg", "drift_err_deg", math.degrees(1.0), True),
    ]
    for col_fmt, key_fmt, overall, scale, absolute in groups:
        present = []
        for i in range(1, rec.n + 1):
            c = col_fmt.format(i=i)
            if c in cols:
                v = values([c])
                out[key_fmt.format(i=i)] = scale * _mean(np.abs(v) if absolute else v)
                present.append(c)
        if present:
            v = values(present)
            out[overall] = scale * _mean(np.abs(v) if absolute else v)
    out["frames_evaluated"] = int(used.sum())
    out["frames_skipped"] = int((window & ~used).sum())
    return out
