"""Segment lengths from tendons, wire encoders and length sensors (issues 8 and 14;
conventions.md, "Tendons", "Routed tendons and length sensors").

A foam segment shortens under tendon load and a pneumatic one extends under pressure, which fixed
PCC lengths cannot see; the motors (or wire encoders) measure every tendon. A tendon from the
root of segment ``a`` to the tip of segment ``i`` has length ``l_j = sum_{k=a..i} (L_k + B_j
q_k)`` (``B_j = -r_j [cos psi_j, sin psi_j]``), so with ``q`` known (from the IMUs) the tendons
of one span say ``sum_{k=a..i} L_k = mean_j(l_j) - b q_span`` (:class:`~pcc_estimation.
calibration.TendonGroup`); over every span that is a small linear problem ``H L = y`` per frame
(zeros and gains from :class:`~pcc_estimation.calibration.TendonCalibration`).

Every estimator takes its segment lengths from here (:class:`TendonParams`, mixed into every
parameter dataclass), with ``q_hat`` its own (IMU) estimate. The static estimators solve
``H L = y`` per frame (weighted least squares, minimum norm in what the spans cannot separate);
the filters (graph, smoother, EKF) keep ``L`` as a random-walk state (``length_walk``) updated
with ``y`` (``tendon_sigma_mm`` per tendon) by a Kalman filter: per segment and scalar where
every tendon spans only its own segment, jointly over the segments where tendons are routed.
The IMU factors do not depend on ``L``, so given ``q_hat`` this filter is exactly the length
part of their joint model. The filters also take the tendons' own least-squares ``q`` (through
the coupled map) as a weak, bias-tolerant measurement (:func:`tendon_reading`,
``tendon_q_sigma_deg``, gated or robust): tendons stretch, slip and bind, so they never outweigh
the IMUs by default. Segments no tendon passes keep their declared length; recordings without
tendon columns behave exactly as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..calibration import TendonCalibration, TendonGroup
from .params import param, validate_fields

__all__ = [
    "TendonParams",
    "LengthState",
    "TendonReading",
    "batch_lengths",
    "initial_lengths",
    "tendon_reading",
    "update_lengths",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TendonParams:
    """How an estimator uses tendon lengths (fields shared by every estimator's parameters).

    Every parameter class derives from this one, so its ``__post_init__`` checks every field
    of every estimator's parameters against its declaration (:func:`~.params.param`).
    """

    use_tendons: bool = param(True)  # False: declared lengths, tendons ignored
    # Std of one tendon length against the PCC model, mm: encoder noise plus what stretch and
    # friction leave over. Positive: it is the only variance of a first reading.
    tendon_sigma_mm: float = param(0.5, "mm", gt=0)
    # Filters: random walk of a segment length, m/sqrt(s). Lengths change as fast as the bending
    # that loads them (6-8 % of 0.375 m within a 2 s move), so this is loose: the filter follows
    # the tendons within a frame and smooths only what is faster than that. 0: constant lengths.
    length_walk: float = param(0.01, "m/sqrt(s)", ge=0)
    # Filters: std of the tendons' least-squares q as a measurement of q, deg (0: not used).
    tendon_q_sigma_deg: float = param(5.0, "deg", ge=0)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True, eq=False)
class LengthState:
    """Length estimates between frames."""

    t: float  # s (NaN before the first frame)
    L: Array  # (n,), m
    var: Array  # (n,), m^2
    cov: Array | None = None  # (n, n), m^2: the joint covariance where tendons are routed


@dataclass(frozen=True, eq=False)
class TendonReading:
    """What one frame's tendons say (NaN where they say nothing)."""

    q: Array  # (n, 2), rad: the tendons' own least-squares q (NaN where not determined)
    q_var: Array  # (n,), rad^2 per component: tendon_q_sigma^2 plus the least-squares variance
    corrected: Array  # (m,), tendon lengths from the readings (zeros and gains applied), m


def initial_lengths(nominal: Array) -> LengthState:
    """At calibration: the declared lengths, exactly (the straight window defines them)."""
    return LengthState(math.nan, np.asarray(nominal, dtype=float).copy(), np.zeros(len(nominal)))


def tendon_reading(
    tc: TendonCalibration,
    lengths: Array,
    L_nominal: Array,
    params: TendonParams,
    with_q: bool = True,
) -> TendonReading | None:
    """What one frame's tendons say: their lengths (zeros and gains applied) and (``with_q``)
    the least-squares ``q`` of every segment they determine; None when tendons are not used."""
    if lengths is None or not params.use_tendons:
        return None
    corrected = tc.corrected(lengths)
    n = len(L_nominal)
    q = np.full((n, 2), np.nan)
    q_var = np.full(n, np.nan)
    if with_q and params.tendon_q_sigma_deg > 0:  # only the filters use it
        valid = np.isfinite(corrected)
        solver = tc.q_solver(valid)
        if len(solver.segments):
            x = solver.solve @ (np.where(valid, corrected, 0.0) - solver.rhs_offset)
            q[solver.segments] = x[solver.rows]
            sigma2 = (params.tendon_sigma_mm * 1e-3) ** 2
            base = math.radians(params.tendon_q_sigma_deg) ** 2
            q_var[solver.segments] = base + solver.q_gain * sigma2
    return TendonReading(q, q_var, corrected)


def _span_sum(g: TendonGroup, corrected: Array, q_hat: Array) -> tuple[float, int]:
    """``mean_j(l_j) - b (sum of q over the span)`` over the group's tendons that read: the
    group's measurement of its lengths' sum, m (each tendon alone gives it exactly, given
    ``q``), and how many tendons it averages (0: NaN). Scalar arithmetic: the live path."""
    a, i = g.span
    q0 = q1 = 0.0
    for k in range(a, i + 1):
        q0 += float(q_hat[k, 0])
        q1 += float(q_hat[k, 1])
    total, count, b0, b1 = 0.0, 0, 0.0, 0.0
    for j, row in zip(g.index, g.rows, strict=True):
        x = float(corrected[j])
        if math.isfinite(x):
            total += x
            count += 1
            b0 += row[0]
            b1 += row[1]
    if count == 0:
        return math.nan, 0
    return (total - (b0 * q0 + b1 * q1)) / count, count


def update_lengths(
    state: LengthState,
    t: float,
    reading: TendonReading,
    q_hat: Array,
    tc: TendonCalibration,
    params: TendonParams,
    filtered: bool,
) -> LengthState:
    """One frame's lengths from the tendons given ``q_hat`` (n, 2), filtered or as measured.

    Where every tendon spans its own segment only, per segment and in scalar arithmetic (the
    live path: a few microseconds, not numpy calls); jointly (:func:`update_lengths_coupled`)
    where tendons are routed."""
    if tc.routed:
        return update_lengths_coupled(state, t, reading, q_hat, tc, params, filtered)
    L = state.L.copy()
    var = state.var.copy()
    dt = 0.0 if not math.isfinite(state.t) else max(t - state.t, 0.0)
    sigma2 = (params.tendon_sigma_mm * 1e-3) ** 2
    walk2 = params.length_walk**2 * dt
    for g in tc.groups:
        i = g.span[0]
        z, count = _span_sum(g, reading.corrected, q_hat)
        if not math.isfinite(z):
            continue
        r = sigma2 / count
        if not filtered:
            L[i], var[i] = z, r
            continue
        p = float(var[i]) + walk2
        k = p / (p + r)
        L[i] = L[i] + k * (z - L[i])
        var[i] = (1.0 - k) * p
    return LengthState(t, L, var)


def update_lengths_coupled(
    state: LengthState,
    t: float,
    reading: TendonReading,
    q_hat: Array,
    tc: TendonCalibration,
    params: TendonParams,
    filtered: bool,
) -> LengthState:
    """:func:`update_lengths` for any layout: every span's sum ``y = H L`` at once (weighted
    least squares, minimum norm; or a Kalman update of the joint length state)."""
    sums = [_span_sum(g, reading.corrected, q_hat) for g in tc.groups]
    y = np.array([z for z, _ in sums])
    valid = np.isfinite(y)
    counts = np.array([max(c, 1) for _, c in sums], dtype=float)
    r = ((params.tendon_sigma_mm * 1e-3) ** 2) / counts
    cov = np.diag(state.var) if state.cov is None else state.cov
    if not valid.all():
        if not valid.any():
            return LengthState(t, state.L.copy(), state.var.copy(), cov)
        y, r = y[valid], r[valid]
    H = tc.H[valid]
    if not filtered:
        S, seen = tc.length_solver(valid)
        L = state.L.copy()
        est = tc.nominal + S[:, valid] @ (y - H @ tc.nominal)
        L[seen] = est[seen]
        P = (S[:, valid] * r[None, :]) @ S[:, valid].T
        var = state.var.copy()
        var[seen] = P.diagonal()[seen]
        return LengthState(t, L, var, P)
    dt = 0.0 if not math.isfinite(state.t) else max(t - state.t, 0.0)
    P = cov + (params.length_walk**2 * dt) * tc.walk_mask
    PHt = P @ H.T
    K = np.linalg.solve(H @ PHt + np.diag(r), PHt.T).T  # P H^T S^-1 (P and S symmetric)
    L = state.L + K @ (y - H @ state.L)
    I_KH = np.eye(len(state.L)) - K @ H
    P = I_KH @ P @ I_KH.T + (K * r[None, :]) @ K.T  # Joseph form: stays symmetric
    return LengthState(t, L, P.diagonal().copy(), P)


def batch_lengths(
    tc: TendonCalibration,
    lengths: Array,
    q_hat: Array,
    nominal: Array,
    params: TendonParams,
    last: Array | None = None,
) -> Array:
    """Per-frame (unfiltered) lengths of many frames: (F, m) tendons, (F, n, 2) q -> (F, n),
    the numbers :func:`update_lengths` gives frame by frame from ``last`` (n,), m, the lengths
    before the first of these frames (default ``nominal``, the declared lengths: a run's
    start)."""
    F = len(q_hat)
    nominal = np.asarray(nominal, dtype=float)
    out = np.broadcast_to(nominal, (F, len(nominal))).copy()
    if not params.use_tendons:
        return out
    corrected = tc.corrected(lengths)
    Y = np.empty((F, len(tc.groups)))
    for g_i, g in enumerate(tc.groups):
        a, i = g.span
        q_span = q_hat[:, a : i + 1].sum(axis=1)  # (F, 2)
        # each tendon that reads gives the span's sum (as _span_sum): their mean
        per = corrected[:, g.index] - q_span @ np.array(g.rows).T  # (F, m_g)
        read = np.isfinite(per)
        count = read.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            Y[:, g_i] = np.where(count > 0, np.where(read, per, 0.0).sum(axis=1) / count, np.nan)
    if not tc.routed:
        for g_i, g in enumerate(tc.groups):
            out[:, g.span[0]] = Y[:, g_i]
        seen = np.zeros_like(out, dtype=bool)
        for g_i, g in enumerate(tc.groups):
            seen[:, g.span[0]] = np.isfinite(Y[:, g_i])
    else:
        valid = np.isfinite(Y)
        seen = np.zeros_like(out, dtype=bool)
        if valid.shape[1] < 63:
            # Each frame's pattern of readings as one integer (the first group the highest bit:
            # the order of np.unique(valid, axis=0)): 0.005 s to group 180,000 frames, not 0.28.
            bits = 1 << np.arange(valid.shape[1] - 1, -1, -1, dtype=np.int64)
            codes, inverse = np.unique(valid.astype(np.int64) @ bits, return_inverse=True)
            patterns = (codes[:, None] & bits) != 0
        else:
            patterns, inverse = np.unique(valid, axis=0, return_inverse=True)
            inverse = inverse.reshape(-1)
        for p_i, pattern in enumerate(patterns):
            if not pattern.any():
                continue
            rows = np.flatnonzero(inverse == p_i)
            S, covered = tc.length_solver(pattern)
            y0 = np.where(pattern, Y[rows], 0.0)
            out[rows] = nominal + (y0 - tc.H @ nominal) @ S.T
            seen[rows] = covered
    # A frame without a complete reading keeps the last length, as update_lengths does.
    frame = pd.DataFrame(np.where(seen, out, np.nan))
    return frame.ffill().fillna(pd.Series(nominal if last is None else last)).to_numpy()
