"""What the recording viewer shows, as arrays: the scene of one recording and its estimates.

Everything here is numpy, batched over frames (no viewer is imported): each estimate's backbone
polyline through :func:`~pcc_estimation.model.pcc.backbone_points`, placed at the truth's base
pose as the metrics place it, the truth's shape (simulated) or its rigid bodies (motion capture),
the IMUs' measured orientations in W at their positions on the truth or the first estimate, and
the time series (q, drift, tip error). :mod:`.rerun_log` sends it to rerun.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..calibration import Calibration
from ..evaluation import (
    Truth,
    check_estimates,
    estimate_drift,
    estimate_lengths,
    estimate_q,
    frame_errors,
    recording_truth,
)
from ..model.pcc import backbone_points, forward_kinematics, segment_translation
from ..recording import Recording, RecordingError

__all__ = [
    "SAMPLES_PER_SEGMENT",
    "LiveEstimate",
    "Scene",
    "Track",
    "build_scene",
    "imu_positions",
    "shapes",
]

Array = NDArray[np.float64]

#: Backbone points per segment of a drawn shape (its tip included; the base is added once).
SAMPLES_PER_SEGMENT = 16


class LiveEstimate(Protocol):
    """What the live view reads of an estimate (:class:`~pcc_estimation.estimators.Estimate`)."""

    t: float
    q: NDArray[np.float64]
    drift: NDArray[np.float64]
    lengths: NDArray[np.float64] | None


@dataclass(frozen=True, eq=False)
class Track:
    """One estimate of the recording, frame by frame.

    Attributes
    ----------
    name : str
        How the viewer labels it (the estimate file's stem).
    ok : ndarray of bool, shape (frames,)
        Frames with a usable estimate (valid input, finite ``q`` and lengths, ``valid != 0``).
    q : ndarray, shape (frames, n, 2)
        Estimated configuration, rad.
    drift : ndarray, shape (frames, n)
        Estimated drift about the world z axis, rad.
    shape : ndarray, shape (frames, n * SAMPLES_PER_SEGMENT + 1, 3)
        Backbone polyline in W, m, base to tip; NaN where not ``ok``.
    tip_err_pct : ndarray, shape (frames,), or None
        Tip error against the truth in % of the total length (``frame_errors``); None without
        truth.
    """

    name: str
    ok: NDArray[np.bool_]
    q: Array
    drift: Array
    shape: Array
    tip_err_pct: Array | None

    @property
    def tip(self) -> Array:
        """Estimated tip in W, shape (frames, 3), m (the polyline's last point)."""
        return self.shape[:, -1]


@dataclass(frozen=True, eq=False)
class Scene:
    """A recording with its estimates, ready to draw.

    Attributes
    ----------
    name : str
        The recording's name (meta.json, else its folder).
    lengths : ndarray, shape (n,)
        Nominal segment lengths, m.
    t : ndarray, shape (frames,)
        The frames' stamps, s (NaN in rows skipped as bad).
    truth : Truth or None
        The recording's truth (simulated or motion capture), None where it has none.
    truth_shape : ndarray, shape (frames, n * SAMPLES_PER_SEGMENT + 1, 3), or None
        The true backbone in W, m (simulated truth only).
    truth_bodies : ndarray, shape (frames, k, 3), or None
        Motion-capture base (where captured) and segment-tip positions in W, m, NaN where
        occluded (motion-capture truth only).
    imu_p : ndarray, shape (frames, n, 3), or None
        IMU positions in W, m: on the true shape when simulated, else on the first estimate's.
    imu_R : ndarray, shape (frames, n, 3, 3), or None
        Measured IMU orientations in W, ``A_i R~_i`` (the calibration's alignment of the
        reports; the drift is still in them); NaN in bad rows. None without a calibration.
    tracks : tuple of Track
        The estimates, in the order given.
    notes : tuple of str
        What could not be shown and why (no truth, no calibration).
    """

    name: str
    lengths: Array
    t: Array
    truth: Truth | None
    truth_shape: Array | None
    truth_bodies: Array | None
    imu_p: Array | None
    imu_R: Array | None
    tracks: tuple[Track, ...]
    notes: tuple[str, ...] = ()

    @property
    def frames(self) -> int:
        """Number of frames of the recording."""
        return len(self.t)


def shapes(q: Array, lengths: Array, R_W_0: Array, p_W_0: Array, ok: NDArray[np.bool_]) -> Array:
    """Backbone polylines of a batch of configurations, NaN where not ``ok``.

    Parameters
    ----------
    q : ndarray, shape (frames, n, 2)
        rad.
    lengths : ndarray, shape (frames, n)
        m.
    R_W_0 : ndarray, shape (frames, 3, 3)
        Base orientation in W.
    p_W_0 : ndarray, shape (frames, 3)
        Base position in W, m.
    ok : ndarray of bool, shape (frames,)
        Frames to compute; the others are NaN (and computed on harmless fillers, so no NaN
        warnings).

    Returns
    -------
    ndarray, shape (frames, n * SAMPLES_PER_SEGMENT + 1, 3)
        Points in W, m, base to tip.
    """
    q, lengths, R0, p0 = _filled(q, lengths, R_W_0, p_W_0, ok)
    pts = backbone_points(q, lengths, R0, p0, samples_per_segment=SAMPLES_PER_SEGMENT)
    return np.where(ok[:, None, None], pts, np.nan)


def imu_positions(
    q: Array,
    lengths: Array,
    R_W_0: Array,
    p_W_0: Array,
    imu_s: Array,
    ok: NDArray[np.bool_],
) -> Array:
    """Positions of the IMUs on a batch of shapes: ``p_W_{i-1} + R_W_{i-1} t(q_i, L_i, s_i)``.

    Parameters
    ----------
    q, lengths, R_W_0, p_W_0, ok
        As for :func:`shapes`.
    imu_s : ndarray, shape (n,)
        Arc fraction of each IMU on its segment.

    Returns
    -------
    ndarray, shape (frames, n, 3)
        m, in W; NaN where not ``ok``.
    """
    q, lengths, R0, p0 = _filled(q, lengths, R_W_0, p_W_0, ok)
    pose = forward_kinematics(q, lengths, R0, p0)
    local = segment_translation(q, lengths, np.asarray(imu_s, dtype=float))  # (frames, n, 3)
    p = pose.p_W_i[:, :-1] + np.einsum("fiab,fib->fia", pose.R_W_i[:, :-1], local)
    return np.where(ok[:, None, None], p, np.nan)


def _filled(
    q: Array, lengths: Array, R_W_0: Array, p_W_0: Array, ok: NDArray[np.bool_]
) -> tuple[Array, Array, Array, Array]:
    """The inputs with harmless values (straight, unit length, identity base) where not ok."""
    q = np.where(ok[:, None, None], q, 0.0)
    lengths = np.where(ok[:, None], lengths, 1.0)
    R0 = np.where(ok[:, None, None], R_W_0, np.eye(3))
    p0 = np.where(ok[:, None], p_W_0, 0.0)
    return q, lengths, R0, p0


def _track(rec: Recording, name: str, est: pd.DataFrame, truth: Truth | None) -> Track:
    n = rec.n
    q = estimate_q(est, n)
    lengths = estimate_lengths(est, rec.robot.lengths)
    ok = rec.valid & np.isfinite(q).all(axis=(1, 2)) & np.isfinite(lengths).all(axis=1)
    if "valid" in est.columns:
        ok &= est["valid"].to_numpy(float) != 0
    R0, p0 = _base(rec, truth)
    ok &= np.isfinite(R0).all(axis=(1, 2)) & np.isfinite(p0).all(axis=1)
    tip_err = None
    if truth is not None:
        tip_err = frame_errors(rec, est)["tip_err_pct"].to_numpy(float)
    drift = np.where(ok[:, None], estimate_drift(est, n), np.nan)
    q = np.where(ok[:, None, None], q, np.nan)
    return Track(name, ok, q, drift, shapes(q, lengths, R0, p0, ok), tip_err)


def _base(rec: Recording, truth: Truth | None) -> tuple[Array, Array]:
    """Where the estimated shapes stand: the truth's base pose (as the metrics place them), else
    the nominal base at the origin."""
    if truth is not None:
        return truth.R_W_0, truth.p_W_0
    frames = len(rec)
    return np.broadcast_to(rec.robot.R_W_0, (frames, 3, 3)), np.zeros((frames, 3))


def build_scene(
    rec: Recording,
    estimates: Mapping[str, pd.DataFrame],
    calibration: Calibration | None = None,
) -> Scene:
    """The scene of ``rec`` and its estimates.

    Parameters
    ----------
    rec : Recording
    estimates : mapping of str to pandas.DataFrame
        Estimates of ``rec`` (the estimate format) by the name to show; each is checked with
        :func:`~pcc_estimation.evaluation.check_estimates` under that name.
    calibration : Calibration, optional
        Aligns the IMU reports into W for the IMU frames (none drawn without it).

    Returns
    -------
    Scene

    Raises
    ------
    RecordingError
        An estimate that does not belong to the recording (naming it and the first mismatch).
    """
    for name, est in estimates.items():
        check_estimates(est, rec, source=name)
    notes: list[str] = []
    try:
        truth: Truth | None = recording_truth(rec)
    except RecordingError as e:
        truth = None
        notes.append(f"{e}: estimates shown without truth or tip error")
    tracks = tuple(_track(rec, name, est, truth) for name, est in estimates.items())
    truth_shape = truth_bodies = None
    if truth is not None and truth.source == "gt":
        ok = rec.valid & np.isfinite(truth.q).all(axis=(1, 2))
        truth_shape = shapes(truth.q, truth.lengths, truth.R_W_0, truth.p_W_0, ok)
    elif truth is not None:
        base = truth.p_W_0[:, None] if rec.mc_pose("base") is not None else None
        parts = [truth.p_W_i[:, [i - 1 for i in truth.segments]]]
        truth_bodies = np.concatenate(parts if base is None else [base, *parts], axis=1)
    imu_p = imu_R = None
    if calibration is not None:
        imu_R = calibration.world_orientations(rec.R_imu())
        if truth_shape is not None:
            ok = np.isfinite(truth_shape).all(axis=(1, 2))
            imu_p = imu_positions(
                truth.q, truth.lengths, truth.R_W_0, truth.p_W_0, rec.robot.imu_s, ok
            )
        elif tracks:
            first = estimates[tracks[0].name]
            lengths = estimate_lengths(first, rec.robot.lengths)
            R0, p0 = _base(rec, truth)
            imu_p = imu_positions(tracks[0].q, lengths, R0, p0, rec.robot.imu_s, tracks[0].ok)
        else:
            imu_R = None
            notes.append("no truth shape and no estimate: IMU frames not shown")
    else:
        notes.append("no calibration: IMU frames not shown")
    name = rec.meta.name or rec.source
    return Scene(
        name,
        rec.robot.lengths,
        rec.t,
        truth,
        truth_shape,
        truth_bodies,
        imu_p,
        imu_R,
        tracks,
        tuple(notes),
    )
