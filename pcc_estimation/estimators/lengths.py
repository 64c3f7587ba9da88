"""Segment lengths from the tendon encoders (issue 8; conventions.md, "Tendons").

A foam segment shortens under tendon load, which fixed PCC lengths cannot see; the motors
measure every tendon. Under PCC ``l_j = L + B_j q`` (``B_j = -r_j [cos psi_j, sin psi_j]``),
so with ``q`` known (from the IMUs) each tendon says ``L = l_j - B_j q``, and with three or more
tendons both ``L`` and ``q`` follow by least squares.

Every estimator takes its segment lengths from here (:class:`TendonParams`, mixed into every
parameter dataclass): per frame ``L_i`` is the mean of ``l_j - B_j q_hat_i`` over the segment's
tendons (zeroed on the straight window, :class:`~pcc_estimation.calibration.TendonCalibration`),
with ``q_hat`` the estimator's own (IMU) estimate. The static estimators use that per frame;
the filters (graph, smoother, EKF) keep ``L_i`` as a per-segment random-walk state
(``length_walk``) updated with it (``tendon_sigma_mm`` per tendon). The IMU factors do not
depend on ``L``, so given ``q_hat`` this scalar filter is exactly the length part of their joint
model. The filters also take the tendons' own least-squares ``q`` as a weak, bias-tolerant
measurement (:func:`tendon_reading`, ``tendon_q_sigma_deg``, gated or robust): tendons stretch,
slip and bind, so they never outweigh the IMUs by default. Segments without tendons keep their
declared length; recordings without tendon columns behave exactly as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..calibration import TendonCalibration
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


@dataclass(frozen=True, eq=False)
class TendonReading:
    """What one frame's tendons say, per segment (NaN where a segment has none)."""

    q: Array  # (n, 2), rad: least-squares q (with L when >= 3 tendons, else the nominal L)
    q_var: Array  # (n,), rad^2 per component: tendon_q_sigma^2 plus the least-squares variance
    corrected: Array  # (m,), tendon lengths minus their straight-window offsets, m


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
    """What one frame's tendons say: lengths minus their zeros and (``with_q``) each
    instrumented segment's least-squares ``q``; None when tendons are not used."""
    if lengths is None or not params.use_tendons:
        return None
    corrected = np.asarray(lengths, dtype=float) - tc.offset
    n = len(L_nominal)
    q = np.full((n, 2), np.nan)
    q_var = np.full(n, np.nan)
    if with_q and params.tendon_q_sigma_deg > 0:  # only the filters use it
        sigma2 = (params.tendon_sigma_mm * 1e-3) ** 2
        base = math.radians(params.tendon_q_sigma_deg) ** 2
        for k, (i, idx) in enumerate(zip(tc.segments, tc.index, strict=True)):
            l_i = corrected[idx]
            if not np.all(np.isfinite(l_i)):
                continue
            if len(idx) >= 3:
                q[i] = (tc.solve[k] @ l_i)[1:]
            else:
                q[i] = tc.solve[k] @ (l_i - L_nominal[i])
            q_var[i] = base + float(tc.q_gain[k]) * sigma2
    return TendonReading(q, q_var, corrected)


def update_lengths(
    state: LengthState,
    t: float,
    reading: TendonReading,
    q_hat: Array,
    tc: TendonCalibration,
    params: TendonParams,
    filtered: bool,
) -> LengthState:
    """One frame's lengths: per segment ``mean(l_j - B_j q_hat)``, filtered or as measured.

    Scalar arithmetic per segment (the live path: a few microseconds, not numpy calls)."""
    L = state.L.copy()
    var = state.var.copy()
    dt = 0.0 if not math.isfinite(state.t) else max(t - state.t, 0.0)
    sigma2 = (params.tendon_sigma_mm * 1e-3) ** 2
    walk2 = params.length_walk**2 * dt
    for i, idx, (b0, b1) in zip(tc.segments, tc.index, tc.B_mean, strict=True):
        m = len(idx)
        total = float(reading.corrected[idx].sum())
        q0, q1 = float(q_hat[i, 0]), float(q_hat[i, 1])
        z = total / m - (b0 * q0 + b1 * q1)
        if not math.isfinite(z):
            continue
        r = sigma2 / m
        if not filtered:
            L[i], var[i] = z, r
            continue
        p = float(var[i]) + walk2
        k = p / (p + r)
        L[i] = L[i] + k * (z - L[i])
        var[i] = (1.0 - k) * p
    return LengthState(t, L, var)


def batch_lengths(
    tc: TendonCalibration, lengths: Array, q_hat: Array, nominal: Array, params: TendonParams
) -> Array:
    """Per-frame (unfiltered) lengths of many frames: (F, m) tendons, (F, n, 2) q -> (F, n)."""
    F = len(q_hat)
    out = np.broadcast_to(np.asarray(nominal, dtype=float), (F, len(nominal))).copy()
    if not params.use_tendons:
        return out
    corrected = np.asarray(lengths, dtype=float) - tc.offset
    for i, idx, B in zip(tc.segments, tc.index, tc.B, strict=True):
        z = np.mean(corrected[:, idx] - q_hat[:, i] @ B.T, axis=1)
        # A frame without a complete reading keeps the last length, as update_lengths does.
        out[:, i] = pd.Series(z).ffill().fillna(float(nominal[i])).to_numpy()
    return out
