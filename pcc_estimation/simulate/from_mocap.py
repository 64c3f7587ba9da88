"""IMU reports synthesised from a motion-capture recording's rigid bodies (``pcc simulate
--from-mocap``): the estimators then run on real shapes, physics beyond PCC included.

Many public soft-arm datasets have motion capture of the base and of every segment tip but no
IMUs. :func:`imus_from_mocap` turns such a recording
(:func:`~pcc_estimation.recording.read_mocap_recording`) into a normal one:

Tip frames
    Rigid body ``i`` has a constant marker-frame offset ``R_off_i`` (its frame is not the tip
    frame). In the straight window every tip frame equals the declared base ``R_W_0``, so
    ``R_off_i = mean(R_W_0^T R_mc_i)`` over the window and ``R_W_i = R_mc_i R_off_i^T``
    (``mc_base`` likewise, against the declared base). Frames in which a body has flipped its
    labelling are repaired (:func:`repaired_flips`); occluded frames have no tip frame.
IMU orientations
    IMU ``i`` at arc fraction ``s_i`` of segment ``i`` (the meta's ``imu_s``, default 1: the
    tip): ``R_W_imu_i = R_W_{i-1} Exp(s_i Log(R_W_{i-1}^T R_W_i)) Exp(psi_i e_z) R_mount_i``,
    i.e. the real tip frame at ``s_i = 1`` (torsion and all: what is not PCC stays in), the PCC
    arc's frame at ``s_i`` otherwise (``R_W_0`` the declared base). ``R_mount_i`` is the
    declared mounting, ``psi_i`` an undeclared board twist (``board_twist_deg`` or
    ``board_twist_max_deg``, default none).
IMU reports
    The simulator's own sensor models (:mod:`~pcc_estimation.simulate.sensors`): a random
    heading reference per IMU, drift ramps, random walk and jumps after the straight window, an
    optional heading disturbance common to all, orientation noise, random quaternion signs, and
    optionally raw gyro, accelerometer and magnetometer signals (from the measured motion, so
    the motion capture's own noise is in them, differentiated; the accelerometer sits at the
    tip body's position, or on the PCC arc at ``s_i`` with the segment's length from its
    chord). Seeded; the streams are the simulator's (:func:`random_streams`).
Output
    ``t`` (the recording's own, from the straight window's first frame), ``imu{i}_q*``, the raw
    columns, then every input column but IMU and ``gt_`` ones (tendon and wire readings
    untouched), with each ``mc_`` body's orientation as its tip frame (offset removed, the
    cells of flipped frames blank, their positions kept); truth ``gt_imu{i}_drift`` (and the
    twists and disturbance where simulated): the shape's truth is the motion capture. IMU cells
    are blank in frames without the tip frames they need (read with ``skip_bad``). The meta:
    the straight window, the segment lengths from the chords in it, ``extra.simulation`` what
    was synthesised (``from_mocap``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import schema
from ..mocap import detect_flips
from ..model.pcc import rotation_to_q, segment_translation
from ..model.so3 import exp_so3, log_so3, matrix_to_quat_wxyz, quat_wxyz_to_matrix, rot_z
from ..recording import Meta, MocapRecording, RobotSpec, SegmentSpec
from .motion import smooth_signal
from .scenario import DriftJump, Scenario, ScenarioError
from .sensors import Columns, drift, imu_reports, magnetic_field, raw_columns
from .simulation import board_twists, random_streams
from .straight_window import (
    StraightWindow,
    StraightWindowError,
    find_straight_window,
    given_straight_window,
)

__all__ = [
    "FLIP_SHIFT_M",
    "FROM_MOCAP_SETTINGS",
    "MIN_OFFSET_FRAMES",
    "FromMocap",
    "repaired_flips",
    "imus_from_mocap",
]

Array = NDArray[np.float64]

#: The :class:`~pcc_estimation.simulate.scenario.Scenario` fields that apply to IMUs made from
#: motion capture (sensor models and seed); the geometry, motion, rate and duration are the
#: recording's.
FROM_MOCAP_SETTINGS = (
    "name",
    "imu_s",
    "imu_mount_wxyz",
    "drift_rate_deg_per_min",
    "drift_walk_deg_per_sqrt_min",
    "jumps",
    "random_jumps",
    "jump_deg",
    "noise_deg",
    "flip_quat_signs",
    "raw",
    "gyro_noise",
    "gyro_bias",
    "accel_noise",
    "mag_noise",
    "mag_dropout",
    "board_twist_deg",
    "board_twist_max_deg",
    "heading_disturbance_deg",
    "heading_bandwidth_hz",
    "seed",
)
#: Largest move of a body between two sightings in which its turn by more than the guard's
#: 45 deg counts as a flip of its labelling, m (a soft arm's tip does not move 5 cm in one
#: motion-capture frame; the guard's default is 1 cm).
FLIP_SHIFT_M = 0.05
#: A marker offset is a mean over at least this many straight-window frames with the body seen.
MIN_OFFSET_FRAMES = 10


@dataclass(frozen=True, eq=False)
class FromMocap:
    """A recording made from motion capture (:func:`imus_from_mocap`).

    Attributes
    ----------
    meta : Meta
    frames : pandas.DataFrame
        Columns as in the module docstring.
    window : StraightWindow
        The straight window, in the input's frame indices.
    trimmed : int
        Input frames dropped before the window (0 unless it was found later).
    flipped : dict of str to int
        Flipped frames per body (``base``, ``seg1``, ...), after trimming.
    occluded : dict of str to int
        Frames without the body, after trimming.
    blank_imus : ndarray of int, shape (n,)
        Frames without a report, per IMU.
    offsets_deg : dict of str to float
        Angle of every body's marker offset, deg.
    """

    meta: Meta
    frames: pd.DataFrame
    window: StraightWindow
    trimmed: int
    flipped: dict[str, int]
    occluded: dict[str, int]
    blank_imus: NDArray[np.int_]
    offsets_deg: dict[str, float]


def repaired_flips(position: Array, quat_wxyz: Array) -> tuple[Array, NDArray[np.bool_]]:
    """A rigid body's orientations with its labelling flips undone, and the frames that were
    flipped.

    The one place the synthesis asks: the continuity detection of
    :func:`~pcc_estimation.mocap.detect_flips` (every sample turned into the labelling the body
    spends most samples in), with the position allowed to move :data:`FLIP_SHIFT_M` between
    sightings. Its default 1 cm misses a flip while the arm moves faster than 0.2 m/s at 20 Hz;
    a flip missed here is a reading turned by 90 or 180 deg. The marker offset is taken after
    the repair, so the reference labelling need not be the one of the straight window.

    Parameters
    ----------
    position : ndarray, shape (frames, 3)
        m, in W; NaN where occluded.
    quat_wxyz : ndarray, shape (frames, 4)
        Unit, in W; NaN where occluded.

    Returns
    -------
    quat_wxyz : ndarray, shape (frames, 4)
        Repaired, unit; NaN where occluded.
    flipped : ndarray of bool, shape (frames,)
    """
    flips = detect_flips(position, quat_wxyz, flip_shift=FLIP_SHIFT_M)
    return flips.quat_wxyz, flips.flipped


def _bodies(rec: MocapRecording) -> list[str]:
    return ["base"] + [f"seg{i}" for i in range(1, rec.n + 1)]


def _poses(rec: MocapRecording) -> tuple[Array, Array, NDArray[np.bool_], NDArray[np.bool_]]:
    """Positions (F, n + 1, 3) (base: origin without ``mc_base``), quaternions (F, n + 1, 4),
    flipped (F, n + 1) and seen (F, n + 1) of every body."""
    F, n = len(rec), rec.n
    pos = np.full((F, n + 1, 3), np.nan)
    quat = np.full((F, n + 1, 4), np.nan)
    flipped = np.zeros((F, n + 1), dtype=bool)
    seen = np.zeros((F, n + 1), dtype=bool)
    for b, name in enumerate(_bodies(rec)):
        pose = rec.mc_pose(name)
        if pose is None:  # only the base may be absent (checked by the reader)
            pos[:, 0] = 0.0
            continue
        pos[:, b] = pose[0]
        seen[:, b] = np.isfinite(pose[0]).all(axis=1) & np.isfinite(pose[1]).all(axis=1)
        quat[:, b], flipped[:, b] = repaired_flips(*pose)
    return pos, quat, flipped, seen


def _straight_window(
    rec: MocapRecording, pos: Array, straight_until: float | None
) -> StraightWindow:
    """Given, declared or found (:mod:`~pcc_estimation.simulate.straight_window`)."""
    R_W_0 = rec.robot.R_W_0
    if straight_until is not None:
        return given_straight_window(rec.t, pos, R_W_0, straight_until, "given", rec.source)
    if rec.straight_until is not None:
        return given_straight_window(
            rec.t, pos, R_W_0, rec.straight_until, "declared", rec.meta_source
        )
    return find_straight_window(rec.t, pos, R_W_0, rec.source)


def _offsets(
    rec: MocapRecording, R_mc: Array, ok: NDArray[np.bool_], window: NDArray[np.bool_]
) -> Array:
    """Marker offsets ``R_off_b = mean(R_W_0^T R_mc_b)`` over the window, (n + 1, 3, 3)
    (identity for an absent ``mc_base``)."""
    R0T = rec.robot.R_W_0.T
    out = np.broadcast_to(np.eye(3), (rec.n + 1, 3, 3)).copy()
    for b, name in enumerate(_bodies(rec)):
        use = window & ok[:, b]
        if b == 0 and rec.mc_pose("base") is None:
            continue
        if use.sum() < MIN_OFFSET_FRAMES:
            raise StraightWindowError(
                f"{rec.source}: body {name}: {int(use.sum())} frames of the straight window "
                f"see it unflipped, need {MIN_OFFSET_FRAMES} for its marker offset"
            )
        from scipy.spatial.transform import Rotation  # here: scipy.spatial takes 0.5 s

        out[b] = Rotation.from_matrix(R0T @ R_mc[use, b]).mean().as_matrix()
    return out


def _scenario(
    rec: MocapRecording, settings: Scenario, t0: float, until: float, duration: float
) -> Scenario:
    """The simulator's scenario of the synthesis: the sensor settings given, the recording's
    size, rate and window, in time since the first frame kept (``t0``, s)."""
    for j in settings.jumps:
        if not j.t > until:
            raise ScenarioError(
                f"jump at {j.t:g} s on IMU {j.imu}: must be after the straight window "
                f"(t <= {until:g} s)"
            )
    kept = {k: getattr(settings, k) for k in FROM_MOCAP_SETTINGS}
    kept["jumps"] = tuple(DriftJump(j.t - t0, j.imu, j.angle_deg) for j in settings.jumps)
    if kept["imu_s"] is None:
        kept["imu_s"] = tuple(float(s) for s in rec.robot.imu_s)
    if kept["imu_mount_wxyz"] is None:
        kept["imu_mount_wxyz"] = tuple(s.imu_mount_wxyz for s in rec.robot.segments)
    return replace(
        Scenario(),
        n_segments=rec.n,
        rate_hz=rec.rate_hz,
        duration=duration,
        straight_until=until - t0,
        base_orientation_wxyz=rec.robot.base_orientation_wxyz,
        mocap=False,
        tendons=False,
        length_sensors=False,
        **kept,
    )


def _imu_frames(
    R_W_i: Array, p: Array, R_W_0: Array, imu_s: Array, want_positions: bool
) -> tuple[Array, Array | None]:
    """Frames at the IMUs' arc fractions, (F, n, 3, 3), and their positions (F, n, 3), m, or
    None unless ``want_positions``; NaN where a tip frame is missing.

    ``R_W_i`` (F, n + 1, 3, 3) holds the base and tip frames, ``p`` (F, n + 1, 3) their
    positions."""
    F, n = R_W_i.shape[0], R_W_i.shape[1] - 1
    R_W_i = R_W_i.copy()
    R_W_i[:, 0] = R_W_0  # the declared base: the estimators' R_W_0
    R_at = np.full((F, n, 3, 3), np.nan)
    p_at = np.full((F, n, 3), np.nan) if want_positions else None
    for i in range(n):
        R_a, R_b = R_W_i[:, i], R_W_i[:, i + 1]
        s = float(imu_s[i])
        ok = np.isfinite(R_b).all(axis=(1, 2))
        if s == 1.0:  # the measured tip frame itself: the body below is not needed
            R_at[ok, i] = R_b[ok]
            if p_at is not None:
                p_at[ok, i] = p[ok, i + 1]
            continue
        ok &= np.isfinite(R_a).all(axis=(1, 2))
        rel = np.swapaxes(R_a[ok], -1, -2) @ R_b[ok]
        # Exp(s Log(rel)) is the PCC arc's frame at s when rel has no torsion.
        R_at[ok, i] = R_a[ok] @ exp_so3(s * log_so3(rel))
        if p_at is None:
            continue
        q, _ = rotation_to_q(rel)
        chord = p[ok, i + 1] - p[ok, i]
        length = np.linalg.norm(chord, axis=-1) / np.linalg.norm(
            segment_translation(q, 1.0), axis=-1
        )
        p_at[ok, i] = p[ok, i] + np.einsum("kab,kb->ka", R_a[ok], segment_translation(q, length, s))
    return R_at, p_at


def _jsonable(x: Any) -> Any:
    return json.loads(json.dumps(x))


def imus_from_mocap(
    rec: MocapRecording,
    settings: Scenario | None = None,
    *,
    straight_until: float | None = None,
) -> FromMocap:
    """Synthesise IMU reports from a motion-capture recording (module docstring).

    Parameters
    ----------
    rec : MocapRecording
        With ``mc_seg1..mc_seg{n}`` (``mc_base`` optional; ``R_W_0`` is the declared base).
    settings : Scenario, optional
        The sensor settings (:data:`FROM_MOCAP_SETTINGS`; jump times in the recording's ``t``);
        default ``Scenario()``'s. ``name`` ``"sim"`` (the default) keeps the input's name.
    straight_until : float, optional
        End of the straight window, s (the recording's ``t``); default the meta's, else found
        (:func:`~pcc_estimation.simulate.straight_window.find_straight_window`).

    Returns
    -------
    FromMocap

    Raises
    ------
    StraightWindowError
        No straight window (one line suggesting ``--straight-until``), or one in which a body is
        seen too rarely for its marker offset.
    ScenarioError
        Settings that do not fit the recording (a jump inside the window, board twists for
        another number of IMUs).
    """
    settings = Scenario(n_segments=rec.n, straight_until=0.0) if settings is None else settings
    n = rec.n
    pos, quat, flipped, seen = _poses(rec)
    win = _straight_window(rec, pos, straight_until)
    keep = slice(win.first, None)
    t = rec.t[keep]
    pos, quat, flipped, seen = pos[keep], quat[keep], flipped[keep], seen[keep]
    F = len(t)
    if not t[-1] > win.until:
        raise StraightWindowError(
            f"{rec.source}: nothing after the straight window (t <= {win.until:g} s)"
        )
    ok = seen
    R_mc = np.full((F, n + 1, 3, 3), np.nan)
    R_mc[ok] = quat_wxyz_to_matrix(quat[ok])
    offsets = _offsets(rec, R_mc, ok, t <= win.until)
    R_W_i = R_mc @ np.swapaxes(offsets, -1, -2)[None]
    sc = _scenario(rec, settings, float(t[0]), win.until, float(t[-1] - t[0]))
    tau = t - t[0]
    rngs = random_streams(sc.seed)
    heading = rngs["heading"].uniform(-math.pi, math.pi, n)
    theta, jumps, signs = drift(sc, tau, rngs["drift"])
    disturbance = smooth_signal(
        sc,
        tau,
        rngs["disturbance"],
        (),
        math.radians(sc.heading_disturbance_deg),
        sc.heading_bandwidth_hz,
    )
    theta = theta + disturbance[:, None]
    twist = board_twists(sc, rngs["twist"])
    R_mount = quat_wxyz_to_matrix(np.array(sc.imu_mount_wxyz, dtype=float))
    imu_s = np.array(sc.imu_s, dtype=float)
    R_at, p_at = _imu_frames(R_W_i, pos, rec.robot.R_W_0, imu_s, sc.raw)
    R_W_imu = R_at @ (rot_z(twist) @ R_mount)[None]
    have = np.isfinite(R_W_imu).all(axis=(2, 3))  # (F, n)
    # The sensor models take whole arrays: fill the frames without a tip frame, blank them after.
    filled = np.where(have[..., None, None], R_W_imu, np.eye(3))
    names, blocks = imu_reports(sc, filled, theta, heading, rngs["noise"], rngs["sign"])
    blocks = [np.where(have[:, i, None], b, np.nan) for i, b in enumerate(blocks)]
    parts: list[Columns] = [([schema.T], [t[:, None]]), (names, blocks)]
    gyro_bias = np.zeros((n, 3))
    if sc.raw:
        assert p_at is not None  # asked for with sc.raw
        with np.errstate(invalid="ignore"):
            raw, gyro_bias = raw_columns(sc, tau, R_W_imu, p_at, jumps, rngs["raw"])
        parts.append(raw)
    parts.append(_carried(rec, keep, R_W_i, ok))
    parts.append(_truth(n, theta, twist, disturbance, sc))
    frames = pd.DataFrame(
        np.concatenate([b for part in parts for b in part[1]], axis=1),
        columns=[c for part in parts for c in part[0]],
    )
    frames = _restore_text(rec, keep, frames)
    bodies = _bodies(rec)
    present = [b for b, name in enumerate(bodies) if b > 0 or rec.mc_pose(name) is not None]
    offsets_deg = {
        bodies[b]: float(np.degrees(np.linalg.norm(log_so3(offsets[b])))) for b in present
    }
    info = {
        "generator": "pcc_estimation.simulate.from_mocap",
        "from_mocap": {
            "source": rec.source,
            "seed": sc.seed,
            "settings": {k: asdict(sc)[k] for k in FROM_MOCAP_SETTINGS},
            "straight_window": {
                "how": win.how,
                "from": win.start,
                "until": win.until,
                "max_chord_angle_deg": win.max_angle_deg,
                "max_speed_m_s": win.max_speed,
                "trimmed_frames": win.first,
            },
            "declared_lengths": rec.robot.lengths.tolist(),
            "marker_offsets_wxyz": {
                bodies[b]: matrix_to_quat_wxyz(offsets[b]).tolist() for b in present
            },
            "flipped_frames": {bodies[b]: int(flipped[:, b].sum()) for b in present},
            "blank_imu_frames": (~have).sum(axis=0).tolist(),
            "heading_rad": heading.tolist(),
            "drift_ramp_signs": signs.tolist(),
            "jumps": [asdict(DriftJump(j.t + float(t[0]), j.imu, j.angle_deg)) for j in jumps],
            "board_twist_rad": twist.tolist(),
            "gyro_bias_rad_s": gyro_bias.tolist(),
            "magnetic_field_W_uT": magnetic_field().tolist(),
        },
    }
    extra = dict(rec.extra)
    if "simulation" in extra:  # the input's own simulation, whose IMUs these replace
        info["from_mocap"]["source_simulation"] = extra["simulation"]
    extra["simulation"] = _jsonable(info)
    segments = tuple(
        SegmentSpec(float(win.lengths[i]), float(imu_s[i]), sc.imu_mount_wxyz[i], seg.tendons)
        for i, seg in enumerate(rec.robot.segments)
    )
    meta = replace(
        rec.meta(win.until, RobotSpec(segments, rec.robot.base_orientation_wxyz)),
        name=rec.name if settings.name == "sim" else settings.name,
        extra=extra,
    )
    return FromMocap(
        meta=meta,
        frames=frames,
        window=win,
        trimmed=win.first,
        flipped={bodies[b]: int(flipped[:, b].sum()) for b in present},
        occluded={bodies[b]: int((~seen[:, b]).sum()) for b in present},
        blank_imus=(~have).sum(axis=0),
        offsets_deg=offsets_deg,
    )


def _dropped(column: str) -> bool:
    """IMU columns (replaced) and simulation truth (of the IMUs replaced)."""
    return column.startswith("gt_") or (
        column.startswith("imu") and column.split("_", 1)[0][3:].isdigit()
    )


def _carried(rec: MocapRecording, keep: slice, R_W_i: Array, ok: NDArray[np.bool_]) -> Columns:
    """Every input column but ``t``, IMU and truth columns, in order; numeric ones as numbers,
    the ``mc_`` bodies' orientations as tip frames (flips repaired; blank where occluded)."""
    frames = rec.frames.iloc[keep]
    tip_quat: dict[str, Array] = {}
    for b, name in enumerate(_bodies(rec)):
        q = np.full((len(frames), 4), np.nan)
        q[ok[:, b]] = matrix_to_quat_wxyz(R_W_i[ok[:, b], b])
        for k, c in enumerate(schema.mc_quat(name)):
            tip_quat[c] = q[:, k]
    names: list[str] = []
    blocks: list[Array] = []
    for c in frames.columns:
        if c == schema.T or _dropped(c):
            continue
        names.append(c)
        if c in tip_quat:
            blocks.append(tip_quat[c][:, None])
        else:
            col = pd.to_numeric(frames[c], errors="coerce").to_numpy(float)
            blocks.append(col[:, None])
    return names, blocks


def _restore_text(rec: MocapRecording, keep: slice, frames: pd.DataFrame) -> pd.DataFrame:
    """Columns the project does not read are carried untouched, text included."""
    src = rec.frames.iloc[keep].reset_index(drop=True)
    for c in frames.columns:
        if c in src.columns and not pd.api.types.is_numeric_dtype(src[c]):
            frames[c] = src[c].to_numpy()
    return frames


def _truth(n: int, theta: Array, twist: Array, disturbance: Array, sc: Scenario) -> Columns:
    """``gt_imu{i}_drift`` (rad), and the twists and the heading disturbance where simulated."""
    names = [schema.gt_drift(i + 1) for i in range(n)]
    blocks = [theta]
    if sc.board_twist_deg is not None or sc.board_twist_max_deg > 0:
        names += [schema.gt_twist(i + 1) for i in range(n)]
        blocks.append(np.broadcast_to(twist, (len(theta), n)))
    if sc.heading_disturbance_deg > 0:
        names.append(schema.gt_heading_disturbance())
        blocks.append(disturbance[:, None])
    return names, blocks
