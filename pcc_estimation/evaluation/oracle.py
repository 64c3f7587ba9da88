"""The PCC oracle: the best an orientation-based PCC estimator could do on a recording.

Every estimator of the project turns IMU orientations into a PCC shape. On a real arm two things
cost accuracy: what the IMUs get wrong (noise, drift, mounting) and what PCC cannot represent
(a segment that is not one circular arc, lengths that change). The oracle removes the first: it
takes the orientations from the truth itself and keeps only the model, so its tip error is the
floor every estimator with the same lengths sits on (conventions.md, "Metrics").

Its output is in the estimate format (recording-format.md, "Estimates"), so
:func:`~pcc_estimation.evaluation.frame_errors` evaluates it like any estimator run:

Simulated truth (``gt_seg{i}_dx/dy``)
    ``q`` is the true ``q``; the lengths are the declared ones or the true ones
    (``gt_seg{i}_length``, where the simulation has them; elsewhere the simulated lengths are the
    declared ones).
Motion-capture truth (``mc_seg{i}``, optionally ``mc_base``)
    ``q_i`` is the rotation from body ``i - 1`` to body ``i`` projected onto PCC
    (:func:`~pcc_estimation.model.pcc.rotation_to_q`), after removing each body's constant marker
    offset: in the straight window (``t <= calibration.straight_until``) every tip frame equals
    the base frame ``R_W_0`` (the ``mc_base`` orientation of the same frame when that body is
    there, as the evaluation places shapes, else the meta's), so ``C_i = mean(R_W_0^T R_body_i)``
    and ``R_W_i = R_body_i C_i^T``. The lengths are the declared ones or measured per frame from
    the positions given that ``q`` (:func:`mocap_configuration`). Frames with an occluded body
    are NaN.

Rigid bodies of near-symmetric marker sets flip by 90 or 180 deg when the tracker swaps
labellings. The oracle marks such frames invalid (:func:`mocap_flips`, the continuity detection
of :func:`pcc_estimation.mocap.detect_flips`: an in-place jump of more than ``flip_deg`` into
a labelling, the one the body spends most frames in taken as the right one); a recording whose
flips were repaired on import (``pcc import-mocap``) has none left. The offsets of the markers'
*positions* from the tips are not removed (as in the evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import schema
from ..mocap import FLIP_DEG, FLIP_SHIFT_M, detect_flips
from ..model.pcc import forward_kinematics, rotation_to_q, segment_translation
from ..model.so3 import quat_wxyz_to_matrix
from ..recording import Recording, RecordingError

__all__ = [
    "FLIP_DEG",
    "FLIP_SHIFT_M",
    "ORACLE_LENGTHS",
    "ORACLE_SOURCES",
    "MocapConfiguration",
    "mocap_configuration",
    "mocap_flips",
    "pcc_oracle",
]

Array = NDArray[np.float64]

#: How the oracle's lengths are chosen (see :func:`pcc_oracle`).
ORACLE_LENGTHS = ("declared", "true", "measured")
#: Which truth the oracle is taken from.
ORACLE_SOURCES = ("auto", "gt", "mocap")


@dataclass(frozen=True, eq=False)
class MocapConfiguration:
    """A PCC shape per frame from motion capture (:func:`mocap_configuration`).

    Attributes
    ----------
    q : ndarray, shape (frames, n, 2)
        ``(dx, dy)`` per segment from the bodies' orientations, rad; NaN where a body is
        occluded or flipped.
    lengths : ndarray, shape (frames, n)
        Segment lengths measured from the positions given ``q``, m; NaN where ``q`` is.
    R_W_0 : ndarray, shape (frames, 3, 3)
        Base orientation of each frame (``mc_base`` or the meta's), NaN where unknown.
    p_W_0 : ndarray, shape (frames, 3)
        Base position in W (``mc_base`` or the origin), m.
    offsets : ndarray, shape (n, 3, 3)
        Marker offset ``C_i = R_Si_body`` of each segment body, fitted on the straight window.
    flipped : ndarray of bool, shape (frames, n + 1)
        Frames the continuity guard marked flipped, per body (``base``, ``seg1``..``segn``;
        the base column is False without an ``mc_base`` body).
    """

    q: Array
    lengths: Array
    R_W_0: Array
    p_W_0: Array
    offsets: Array
    flipped: NDArray[np.bool_]


def mocap_flips(
    position: Array,
    quat_wxyz: Array,
    flip_deg: float = FLIP_DEG,
    flip_shift: float = FLIP_SHIFT_M,
) -> NDArray[np.bool_]:
    """Frames in which a rigid body's orientation has flipped its labelling: the continuity
    detection of :func:`pcc_estimation.mocap.detect_flips` (its module docstring).

    Parameters
    ----------
    position : ndarray, shape (frames, 3)
        Body position in W, m; NaN where occluded.
    quat_wxyz : ndarray, shape (frames, 4)
        Unit body orientation in W, scalar first; NaN where occluded.
    flip_deg : float
        Jump between consecutive sightings that may be a flip, deg.
    flip_shift : float
        ... when the position moved less than this, m.

    Returns
    -------
    ndarray of bool, shape (frames,)
        True in flipped frames (never in occluded ones).
    """
    return detect_flips(position, quat_wxyz, flip_deg, flip_shift).flipped


def _rotations(quat_wxyz: Array, ok: NDArray[np.bool_]) -> Array:
    """Rotation matrices (frames, 3, 3) of the rows ``ok``, NaN elsewhere."""
    R = np.full((len(quat_wxyz), 3, 3), np.nan)
    if ok.any():
        R[ok] = quat_wxyz_to_matrix(quat_wxyz[ok])
    return R


def _mean_rotation(R: Array) -> Array:
    """Chordal L2 mean of rotations (k, 3, 3) (scipy's ``Rotation.mean``), (3, 3)."""
    from scipy.spatial.transform import Rotation  # here: scipy.spatial takes 0.5 s to import

    return Rotation.from_matrix(np.array(R, dtype=float)).mean().as_matrix()


def mocap_configuration(
    rec: Recording, flip_deg: float = FLIP_DEG, flip_shift: float = FLIP_SHIFT_M
) -> MocapConfiguration:
    """Every segment's ``q`` from the motion-capture orientations and its length from the
    positions (module docstring).

    ``q_i = rotation_to_q(R_W_{i-1}^T R_W_i)`` with ``R_W_i = R_body_i C_i^T`` (``R_W_0`` the
    base). Given ``q``, the chord of segment i in its base frame is ``L_i t(q_i, 1)`` (``t`` per
    metre of length, conventions.md); ``L_i`` is its least-squares fit to the measured chord
    ``p_i - p_{i-1}``, expressed in the base frame of the PCC chain of the ``q`` found (the frame
    the forward kinematics places it in, so the fit minimises the chord error as evaluated;
    without torsion it is the measured frame of body ``i - 1``).

    Parameters
    ----------
    rec : Recording
        With ``mc_seg1``..``mc_seg{n}`` (``mc_base`` optional).
    flip_deg, flip_shift : float
        The continuity guard's thresholds (:func:`mocap_flips`), deg and m.

    Returns
    -------
    MocapConfiguration

    Raises
    ------
    RecordingError
        Without an ``mc_seg{i}`` body, or without a straight-window frame in which every body is
        seen (the marker offsets need one).
    """
    n, F = rec.n, len(rec)
    names = ["base"] + [f"seg{i}" for i in range(1, n + 1)]
    poses = {b: rec.mc_pose(b) for b in names}
    missing = [b for b in names[1:] if poses[b] is None]
    if missing:
        raise RecordingError(
            f"recording {rec.meta.name or rec.source}: the PCC oracle from motion capture needs "
            f"every segment body; no columns mc_{missing[0]}_x..qz"
        )
    flipped = np.zeros((F, n + 1), dtype=bool)
    R_body = np.full((F, n + 1, 3, 3), np.nan)
    p_body = np.full((F, n + 1, 3), np.nan)
    for b, name in enumerate(names):
        pose = poses[name]
        if pose is None:  # no mc_base: the meta's base pose, as the evaluation uses
            R_body[:, 0] = rec.robot.R_W_0
            p_body[:, 0] = 0.0
            continue
        pos, quat = pose
        flipped[:, b] = mocap_flips(pos, quat, flip_deg, flip_shift)
        ok = np.isfinite(pos).all(axis=1) & np.isfinite(quat).all(axis=1) & ~flipped[:, b]
        R_body[:, b] = _rotations(quat, ok)
        p_body[ok, b] = pos[ok]
    seen = np.isfinite(R_body).all(axis=(2, 3)).all(axis=1) & np.isfinite(p_body).all(axis=(1, 2))
    window = seen & (rec.t <= rec.meta.calibration.straight_until)
    if not window.any():
        raise RecordingError(
            f"recording {rec.meta.name or rec.source}: no frame of the straight window "
            f"(t <= {rec.meta.calibration.straight_until:g} s) sees every motion-capture body; "
            "the PCC oracle needs one for the marker offsets"
        )
    R0 = R_body[:, 0]
    offsets = np.stack(
        [
            _mean_rotation(np.swapaxes(R0[window], -1, -2) @ R_body[window, i])
            for i in range(1, n + 1)
        ]
    )
    # Evaluate the seen frames only (no NaN warnings), the rest stays NaN.
    q = np.full((F, n, 2), np.nan)
    R_W = R_body[seen].copy()
    R_W[:, 1:] = R_W[:, 1:] @ np.swapaxes(offsets, -1, -2)
    rel = np.swapaxes(R_W[:, :-1], -1, -2) @ R_W[:, 1:]  # (K, n, 3, 3)
    q[seen], _ = rotation_to_q(rel)
    lengths = np.full((F, n), np.nan)
    chain = forward_kinematics(q[seen], np.ones(n), R_W[:, 0]).R_W_i[:, :-1]  # bases of 1..n
    chord = p_body[seen, 1:] - p_body[seen, :-1]  # (K, n, 3), W
    v = np.einsum("knba,knb->kna", chain, chord)  # in each segment's base frame
    unit = segment_translation(q[seen], 1.0)  # chord per metre of length
    lengths[seen] = np.einsum("kna,kna->kn", unit, v) / np.einsum("kna,kna->kn", unit, unit)
    return MocapConfiguration(q, lengths, R_body[:, 0], p_body[:, 0], offsets, flipped)


def _source(rec: Recording, source: str) -> str:
    if source not in ORACLE_SOURCES:
        raise ValueError(f"source must be one of {ORACLE_SOURCES}, got {source!r}")
    if source != "auto":
        return source
    return "gt" if rec.gt_q() is not None else "mocap"


def pcc_oracle(
    rec: Recording,
    lengths: str = "declared",
    source: str = "auto",
    flip_deg: float = FLIP_DEG,
    flip_shift: float = FLIP_SHIFT_M,
) -> pd.DataFrame:
    """Estimates of the PCC oracle of a recording (module docstring).

    Parameters
    ----------
    rec : Recording
    lengths : {"declared", "true", "measured"}
        ``"declared"``: the meta's fixed lengths. ``"true"``: the simulation's
        ``gt_seg{i}_length`` (the declared lengths where it has none: the simulator's lengths
        then are those), ``gt`` source only. ``"measured"``: from the motion-capture positions
        per frame, ``mocap`` source only.
    source : {"auto", "gt", "mocap"}
        The truth the oracle is taken from; ``"auto"``: simulation truth where the recording has
        ``gt_seg{i}_dx/dy`` (what the evaluation prefers), else motion capture.
    flip_deg, flip_shift : float
        Motion capture's continuity guard (:func:`mocap_flips`), deg and m.

    Returns
    -------
    pandas.DataFrame, one row per frame
        ``t``; ``seg{i}_dx, seg{i}_dy`` (rad); ``imu{i}_drift`` (rad: the true drift where the
        recording has ``gt_imu{i}_drift``, else NaN: the oracle reads no IMU); ``tip_x..z`` (m,
        in W, at the base pose the evaluation uses); ``seg{i}_length`` (m) unless ``lengths`` is
        ``"declared"``. Rows of bad input frames (``rec.valid`` False) and of frames without
        truth are NaN.

    Raises
    ------
    ValueError
        For an unknown ``lengths`` or ``source``, or a combination that does not exist.
    RecordingError
        If the recording lacks the truth asked for.
    """
    if lengths not in ORACLE_LENGTHS:
        raise ValueError(f"lengths must be one of {ORACLE_LENGTHS}, got {lengths!r}")
    src = _source(rec, source)
    n, F = rec.n, len(rec)
    declared = np.broadcast_to(rec.robot.lengths, (F, n))
    if src == "gt":
        if lengths == "measured":
            raise ValueError("lengths='measured' comes from motion capture (source='mocap')")
        q = rec.gt_q()
        if q is None:
            raise RecordingError(
                f"recording {rec.meta.name or rec.source}: no simulation truth "
                "(gt_seg{i}_dx/dy columns)"
            )
        gt_len = [schema.gt_length(i) for i in range(1, n + 1)]
        L = declared
        if lengths == "true" and rec.has(*gt_len):
            L = rec.frames[gt_len].to_numpy(float)
        R0 = np.broadcast_to(rec.robot.R_W_0, (F, 3, 3))
        p0 = np.zeros((F, 3))
    else:
        if lengths == "true":
            raise ValueError(
                "motion capture measures the lengths (lengths='measured'); 'true' needs the "
                "simulation's truth (source='gt')"
            )
        mc = mocap_configuration(rec, flip_deg, flip_shift)
        q, R0, p0 = mc.q, mc.R_W_0, mc.p_W_0
        L = mc.lengths if lengths == "measured" else declared
    ok = rec.valid & np.isfinite(q).all(axis=(1, 2)) & np.isfinite(L).all(axis=1)
    ok &= np.isfinite(R0).all(axis=(1, 2)) & np.isfinite(p0).all(axis=1)
    tip = np.full((F, 3), np.nan)
    if ok.any():
        tip[ok] = forward_kinematics(q[ok], L[ok], R0[ok], p0[ok]).tip
    q = np.where(ok[:, None, None], q, np.nan)
    drift = rec.gt_drift()
    drift = np.full((F, n), np.nan) if drift is None else np.where(ok[:, None], drift, np.nan)
    out: dict[str, Array] = {schema.T: rec.t}
    for i in range(1, n + 1):
        dx, dy = schema.est_q(i)
        out[dx], out[dy] = q[:, i - 1, 0], q[:, i - 1, 1]
    for i in range(1, n + 1):
        out[schema.est_drift(i)] = drift[:, i - 1]
    for k, c in enumerate(schema.TIP):
        out[c] = tip[:, k]
    if lengths != "declared":
        for i in range(1, n + 1):
            out[schema.est_length(i)] = np.where(ok, L[:, i - 1], np.nan)
    return pd.DataFrame(out)
