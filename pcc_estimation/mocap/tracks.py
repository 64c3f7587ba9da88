"""Rigid-body tracks: held samples, relabelling flips, resampling onto other times.

Two faults of real motion capture that continuity finds:

Held samples
    Motion capture that is slower than the log it is recorded into repeats its last pose (a
    zero-order hold): rows that equal the previous row exactly, position and orientation. A real
    tracker's noise never repeats seven numbers, so a repeated row is not a still pose but a
    missing sample (:func:`held_samples`); :func:`clean_track` removes it, and resampling
    interpolates between the real samples around it.
Flips
    A rigid body whose marker set is nearly symmetric is sometimes solved in another labelling:
    its orientation jumps by about 90 or 180 deg from one sample to the next while its position
    stays put, and jumps back when the labelling returns (Vicon and Motive both do it). Such a
    labelling reports ``R_obs = R_true S`` with one fixed body-frame rotation ``S`` for as long
    as it lasts, so a jump ``J = R_prev^T R_next`` at its start is an estimate of ``S`` (up to one
    sample's motion), and every later jump is matched against the labellings seen so far
    (:func:`detect_flips`): a labelling is a small set of states, not an angle that drifts.
    The labelling the body spends most samples in is taken as the right one; samples in any
    other are flipped, and repaired by ``R_obs S^T`` (or marked invalid). What continuity cannot
    see: a body that is already flipped at its first sighting and never leaves that labelling,
    and a flip during an occlusion long enough for the body to move ``flip_shift``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

__all__ = [
    "FLIP_DEG",
    "FLIP_SHIFT_M",
    "FLIP_SYMMETRY_DEG",
    "FLIP_TOL_DEG",
    "FLIP_POLICIES",
    "RigidBody",
    "Flips",
    "TrackReport",
    "held_samples",
    "detect_flips",
    "clean_track",
    "resample_track",
]

Array = NDArray[np.float64]

#: A body turning more than this between consecutive sightings while it barely moves may have
#: flipped its labelling, deg (a soft arm does not turn 45 deg in one motion-capture sample).
FLIP_DEG = 45.0
#: ... "barely moves": less than this between the two sightings, m.
FLIP_SHIFT_M = 0.01
#: A jump into a labelling not seen before is a flip only when its angle is one of these, deg:
#: the symmetries of near-symmetric marker sets (squares and rectangles, mirrored pairs).
FLIP_SYMMETRY_DEG = (90.0, 180.0)
#: ... to within this, deg; also how close a jump must lead to a labelling already seen.
FLIP_TOL_DEG = 20.0
#: What :func:`clean_track` does with flipped samples.
FLIP_POLICIES = ("repair", "invalid", "keep")


@dataclass(frozen=True, eq=False)
class RigidBody:
    """One rigid body's track.

    Attributes
    ----------
    name : str
        The body's name in the export.
    t : ndarray, shape (samples,)
        Motion-capture time, s, strictly increasing.
    p : ndarray, shape (samples, 3)
        Position in W, m (NaN where occluded).
    quat_wxyz : ndarray, shape (samples, 4)
        Orientation in W, unit, scalar first (NaN where occluded).
    source : str
        The export it was read from (for messages).
    mean_marker_error : ndarray, shape (samples,), optional
        Motive's mean marker error of the solve, m (NaN where blank; None without the column).
    """

    name: str
    t: Array
    p: Array
    quat_wxyz: Array
    source: str = "<memory>"
    mean_marker_error: Array | None = None

    def select(self, keep: NDArray[np.bool_]) -> RigidBody:
        """The track with only the samples ``keep`` (shape (samples,))."""
        err = None if self.mean_marker_error is None else self.mean_marker_error[keep]
        return RigidBody(
            self.name, self.t[keep], self.p[keep], self.quat_wxyz[keep], self.source, err
        )


def _seen(p: Array, quat_wxyz: Array) -> NDArray[np.bool_]:
    return np.isfinite(p).all(axis=1) & np.isfinite(quat_wxyz).all(axis=1)


def held_samples(p: Array, quat_wxyz: Array) -> NDArray[np.bool_]:
    """Samples that repeat the previous sample exactly: a zero-order hold, not a measurement.

    Parameters
    ----------
    p : ndarray, shape (samples, 3)
        Positions, any unit; NaN where occluded.
    quat_wxyz : ndarray, shape (samples, 4)
        Orientations as recorded (not renormalised: a hold repeats the recorded numbers).

    Returns
    -------
    ndarray of bool, shape (samples,)
        True for the second and later samples of every run of identical seen samples.
    """
    pose = np.concatenate([np.asarray(p, float), np.asarray(quat_wxyz, float)], axis=1)
    out = np.zeros(len(pose), dtype=bool)
    if len(pose) > 1:
        seen = np.isfinite(pose).all(axis=1)
        out[1:] = seen[1:] & seen[:-1] & (pose[1:] == pose[:-1]).all(axis=1)
    return out


@dataclass(frozen=True, eq=False)
class Flips:
    """What :func:`detect_flips` found in one track.

    Attributes
    ----------
    flipped : ndarray of bool, shape (samples,)
        Samples in a labelling other than the reference one (never an occluded sample).
    quat_wxyz : ndarray, shape (samples, 4)
        Every seen sample turned into the reference labelling (``R_obs S^T``), unit, scalar
        first, ``w >= 0``; NaN where occluded.
    labellings : ndarray, shape (k, 3, 3)
        ``S`` of every labelling seen, relative to the reference (the first is the identity).
    count : int
        Stretches of flipped samples (a flip and its return are one).
    unexplained : int
        Jumps in place larger than ``flip_deg`` that match neither a known labelling nor a
        symmetry angle: left as they are (a fast real turn, or a bad solve).
    """

    flipped: NDArray[np.bool_]
    quat_wxyz: Array
    labellings: Array
    count: int
    unexplained: int


def _angle_deg(R: Rotation) -> NDArray[np.float64]:
    return np.degrees(np.atleast_1d(R.magnitude()))


def detect_flips(
    p: Array,
    quat_wxyz: Array,
    flip_deg: float = FLIP_DEG,
    flip_shift: float = FLIP_SHIFT_M,
    tol_deg: float = FLIP_TOL_DEG,
) -> Flips:
    """Relabelling flips of a rigid body, by continuity (module docstring).

    Parameters
    ----------
    p : ndarray, shape (samples, 3)
        Positions in W, m; NaN where occluded.
    quat_wxyz : ndarray, shape (samples, 4)
        Orientations in W, scalar first, any norm and sign; NaN where occluded.
    flip_deg : float
        A jump between consecutive sightings larger than this may be a flip, deg.
    flip_shift : float
        ... when the position moved less than this between them, m.
    tol_deg : float
        How close a jump's angle must be to one of :data:`FLIP_SYMMETRY_DEG`, and a jump's
        result to a labelling already seen, deg.

    Returns
    -------
    Flips
    """
    p = np.asarray(p, float)
    quat_wxyz = np.asarray(quat_wxyz, float)
    seen = np.flatnonzero(_seen(p, quat_wxyz))
    out_q = np.full((len(p), 4), np.nan)
    if len(seen) == 0:
        return Flips(np.zeros(len(p), dtype=bool), out_q, np.eye(3)[None], 0, 0)
    from scipy.spatial.transform import Rotation  # here: scipy.spatial takes 0.5 s to import

    rots = Rotation.from_quat(quat_wxyz[seen], scalar_first=True)
    state = np.zeros(len(seen), dtype=int)
    labels = [Rotation.identity()]
    unexplained = 0
    if len(seen) > 1:
        jumps = rots[:-1].inv() * rots[1:]  # body frame: R_next = R_prev J
        big = _angle_deg(jumps) > flip_deg
        still = np.linalg.norm(p[seen[1:]] - p[seen[:-1]], axis=1) < flip_shift
        cur = 0
        start = 0
        for j in np.flatnonzero(big & still):
            state[start : j + 1] = cur
            new = labels[cur] * jumps[j]
            gaps = [float(_angle_deg(s.inv() * new)[0]) for s in labels]
            k = int(np.argmin(gaps))
            angle = float(_angle_deg(jumps[j])[0])
            if gaps[k] < tol_deg:
                cur = k
            elif min(abs(angle - a) for a in FLIP_SYMMETRY_DEG) < tol_deg:
                labels.append(new)
                cur = len(labels) - 1
            else:
                unexplained += 1
            start = j + 1
        state[start:] = cur
        labels = _refine(labels, state, jumps)
    counts = np.bincount(state, minlength=len(labels))
    ref = int(np.argmax(counts))  # the first of the most used on a tie
    rel = [labels[ref].inv() * s for s in labels]
    S = Rotation.from_quat(np.stack([r.as_quat() for r in rel])[state])
    out_q[seen] = (rots * S.inv()).as_quat(canonical=True, scalar_first=True)
    flipped = np.zeros(len(p), dtype=bool)
    flipped[seen] = state != ref
    in_seen = flipped[seen]
    count = int(in_seen[0]) + int(np.sum(in_seen[1:] & ~in_seen[:-1]))
    return Flips(flipped, out_q, np.stack([r.as_matrix() for r in rel]), count, unexplained)


def _refine(labels: list[Rotation], state: NDArray[np.int_], jumps: Rotation) -> list[Rotation]:
    """Each labelling as the mean of every transition into and out of it (each transition's own
    motion averages out), the first labelling fixed; two passes settle chains of labellings."""
    from scipy.spatial.transform import Rotation  # here: scipy.spatial takes 0.5 s to import

    change = np.flatnonzero(state[1:] != state[:-1])
    for _ in range(2):
        new = list(labels)
        for k in range(1, len(labels)):
            est = []
            for j in change:
                a, b = state[j], state[j + 1]  # jumps[j] leads from sample j (a) to j + 1 (b)
                if b == k:
                    est.append(labels[a] * jumps[j])
                elif a == k:
                    est.append(labels[b] * jumps[j].inv())
            if est:
                new[k] = Rotation.concatenate(est).mean()
        labels = new
    return labels


@dataclass(frozen=True)
class TrackReport:
    """What :func:`clean_track` did to one track.

    Attributes
    ----------
    name : str
        The body's name.
    samples : int
        Samples of the track as read.
    held : int
        Samples removed as repeats of the previous one (:func:`held_samples`).
    flips : int
        Stretches of flipped samples (:func:`detect_flips`).
    flipped_samples : int
        Samples in them.
    unexplained : int
        In-place jumps that are no flip (:attr:`Flips.unexplained`).
    policy : str
        What was done with the flipped samples, one of :data:`FLIP_POLICIES`.
    """

    name: str
    samples: int
    held: int
    flips: int
    flipped_samples: int
    unexplained: int
    policy: str

    def line(self) -> str:
        """One line for the user."""
        done = {"repair": "repaired", "invalid": "marked invalid", "keep": "kept as they are"}
        text = (
            f"rigid body {self.name!r}: {self.flips} flip(s) {done[self.policy]} over "
            f"{self.flipped_samples} of {self.samples} samples, {self.held} held (repeated) "
            "sample(s) dropped"
        )
        if self.unexplained:
            text += f", {self.unexplained} jump(s) in place that are no flip left as they are"
        return text


def clean_track(
    body: RigidBody,
    flips: str = "repair",
    flip_deg: float = FLIP_DEG,
    flip_shift: float = FLIP_SHIFT_M,
) -> tuple[RigidBody, TrackReport]:
    """A track without its held samples and with its flips repaired (module docstring).

    Parameters
    ----------
    body : RigidBody
        As read.
    flips : {"repair", "invalid", "keep"}
        Flipped samples turned back into the reference labelling, set to NaN, or left.
    flip_deg, flip_shift : float
        :func:`detect_flips`' thresholds, deg and m.

    Returns
    -------
    RigidBody
        The held samples removed (missing: resampling interpolates between the samples around
        them), the flipped ones as ``flips`` says.
    TrackReport
    """
    if flips not in FLIP_POLICIES:
        raise ValueError(f"flips must be one of {FLIP_POLICIES}, got {flips!r}")
    held = held_samples(body.p, body.quat_wxyz)
    kept = body.select(~held)
    found = detect_flips(kept.p, kept.quat_wxyz, flip_deg, flip_shift)
    quat, p = kept.quat_wxyz, kept.p
    if flips == "repair":
        quat = found.quat_wxyz
    elif flips == "invalid":
        quat = np.where(found.flipped[:, None], np.nan, quat)
        p = np.where(found.flipped[:, None], np.nan, p)
    cleaned = RigidBody(body.name, kept.t, p, quat, body.source, kept.mean_marker_error)
    report = TrackReport(
        body.name,
        len(body.t),
        int(held.sum()),
        found.count,
        int(found.flipped.sum()),
        found.unexplained,
        flips,
    )
    return cleaned, report


def resample_track(
    t_src: Array,
    t: Array,
    *,
    p: Array | None = None,
    quat_wxyz: Array | None = None,
    max_gap: float | None = None,
) -> tuple[Array | None, Array | None]:
    """A sampled track at other times: positions linearly, orientations by slerp.

    Shared by the Motive CSV and ROS bag imports.

    Parameters
    ----------
    t_src : ndarray, shape (m,)
        Sample times, s, strictly increasing.
    t : ndarray, shape (k,)
        Times to evaluate at, s (same clock as ``t_src``).
    p : ndarray, shape (m, 3), optional
        Positions, m; a row with a non-finite entry is an invalid sample.
    quat_wxyz : ndarray, shape (m, 4), optional
        Orientations, scalar first (conventions.md, "Frames and rotations"), any norm and sign;
        a row with a non-finite entry is an invalid sample.
    max_gap : float, optional
        Longest interval between the two samples around a time that is interpolated, s
        (default: any).

    Returns
    -------
    p : ndarray, shape (k, 3), or None
        Positions at ``t``, m (None when ``p`` is None).
    quat_wxyz : ndarray, shape (k, 4), or None
        Unit orientations at ``t``, ``w >= 0`` (None when ``quat_wxyz`` is None).

    Both are NaN outside the track, between two samples more than ``max_gap`` apart, where the
    track has fewer than two valid samples, and next to an invalid sample: an occlusion or a
    skipped bad sample is never bridged (a time exactly at a valid sample keeps it).
    """
    t_src = np.asarray(t_src, dtype=float)
    t = np.asarray(t, dtype=float)
    ok = np.ones(len(t_src), dtype=bool)
    if quat_wxyz is not None:
        ok &= np.isfinite(quat_wxyz).all(axis=1)
    if p is not None:
        ok &= np.isfinite(p).all(axis=1)
    p_out = None if p is None else np.full((len(t), 3), np.nan)
    q_out = None if quat_wxyz is None else np.full((len(t), 4), np.nan)
    if ok.sum() < 2:
        return p_out, q_out
    tv = t_src[ok]
    inside = (t >= tv[0]) & (t <= tv[-1])
    # only between two valid samples that were neighbours in the original track (no bridging
    # over an occlusion)
    idx = np.searchsorted(t_src, t, side="right") - 1
    idx = np.clip(idx, 0, len(t_src) - 2)
    between = ok[idx] & ok[idx + 1]
    if max_gap is not None:
        between &= t_src[idx + 1] - t_src[idx] <= max_gap
    at_sample = ((t == t_src[idx]) & ok[idx]) | ((t == t_src[idx + 1]) & ok[idx + 1])
    use = inside & (between | at_sample)
    if p_out is not None:
        for a in range(3):
            p_out[use, a] = np.interp(t[use], tv, p[ok, a])
    if q_out is not None and use.any():
        from scipy.spatial.transform import Rotation, Slerp  # here: 0.5 s to import

        rots = Rotation.from_quat(quat_wxyz[ok], scalar_first=True)
        q_out[use] = Slerp(tv, rots)(t[use]).as_quat(canonical=True, scalar_first=True)
    return p_out, q_out
