"""Seeded, reproducible simulator of a tendon-driven PCC robot with drifting IMUs.

:func:`simulate` turns a :class:`Scenario` into a ``pcc-recording/1``
(``shared/recording-format.md``): the meta (geometry, rate, calibration window) and a frame
table with the orientation every IMU reports, optionally raw sensor signals, tendon lengths,
motion capture, and the truth (``gt_seg{i}_dx``, ``gt_seg{i}_dy``, ``gt_imu{i}_drift``).
Everything follows
``shared/conventions.md``; the model is:

Motion
    ``q(t) = 0`` for ``t <= straight_until`` (exactly), then

    - ``"static"``: hold each of ``poses`` for ``hold`` s, cycling through the list, with a
      ``transition`` s min-jerk blend (``10u^3 - 15u^4 + 6u^5``) into each pose (the first one
      starts from straight at ``straight_until``). The default poses are a Table-I-like sweep:
      bending angle -30..30 deg in 7.5 deg steps, every segment bent by that angle in the x-z
      plane of its base frame (``dx = angle``, ``dy = 0``).
    - ``"random"``: the same schedule with i.i.d. poses, each segment uniform in the disk
      ``|q_i| <= max_bend_deg``.
    - ``"dynamic"``: per segment and axis a sum of sinusoids with random frequencies in
      ``[0.1, 1] * motion_bandwidth_hz``, random amplitudes and phases (std about half of
      ``max_bend_deg``), smoothly saturated per segment (``|q_i| < max_bend_deg``, via ``tanh``)
      and ramped in from straight with a min-jerk ramp over ``transition`` s.

IMU reports
    IMU i has a random heading reference ``H_i = Exp(h_i e_z)``, ``h_i`` uniform in [-pi, pi)
    (every sensor has its own magnetic north). It reports, in that reference,

        R_report_i = H_i^T Exp(theta_i(t) e_z) R_W_imu_i Exp(n)

    with ``R_W_imu_i = R_W_{i-1} R(q_i, s_i) R_mount_i`` and ``n`` an i.i.d. Gaussian rotation
    vector (std ``noise_deg`` per axis) applied on the right (sensor frame). The left alignment
    ``A_i = R_W_0 R_mount_i mean(R_report_i)^T`` over the calibration window recovers
    ``A_i R_report_i = Exp(theta_i e_z) R_W_imu_i`` up to the noise. Quaternions are written
    ``(w, x, y, z)``, with a random sign per frame if ``flip_quat_signs``.

Drift
    ``theta_i(t) = 0`` for ``t <= straight_until``; after it, a linear ramp of
    ``drift_rate_deg_per_min`` (random sign per IMU), plus a Gaussian random walk of
    ``drift_walk_deg_per_sqrt_min``, plus every jump (scripted ``jumps`` and ``random_jumps``)
    from its time on. ``gt_imu{i}_drift`` is ``theta_i(t)`` in rad, not wrapped.

Raw signals (``raw=True``), sensor frame, consistent with the true motion (no heading
reference and no drift: those are errors of the on-board fusion, not of the sensors)
    - gyro ``imu{i}_g*`` (rad/s): body rate from the central difference of the true
      ``R_W_imu_i`` (mean of the body-frame increments ``Log(R_k^T R_k+1) / dt`` before and after
      the frame; one-sided at the ends), plus a constant bias (std ``gyro_bias`` per axis) and
      white noise (std ``gyro_noise``).
    - accelerometer ``imu{i}_a*`` (m/s^2): specific force ``R_W_imu^T (a_W + 9.81 e_z)``, with
      ``a_W`` the second difference of the IMU position (on segment i at arc fraction ``s_i``), plus
      white noise (std ``accel_noise``).
    - magnetometer ``imu{i}_m*`` (uT): ``R_W_imu^T m_W`` with ``m_W`` a 50 uT field pointing to
      world +x (north) horizontally, inclined 60 deg downwards, plus white noise (std
      ``mag_noise``). For ``mag_dropout`` s before every drift jump (the magnetometer loss that
      causes it) the cells read exactly 0.0 (the columns stay numeric).

Tendons (``tendons=True``)
    Three tendons per segment at 0, 120 and 240 deg, radius ``tendon_radius``, lengths
    ``l_j = L(t) - r (dx cos psi_j + dy sin psi_j)`` plus white noise (std ``tendon_noise``) in
    columns ``tendon{j}_length`` (j = 1..3n, segment by segment), declared in the meta.

Axial compliance and tendon stretch (beyond PCC's fixed lengths)
    The tendon tension that holds a bend shortens the segment: ``L_i(t) = L_i (1 -
    shortening_per_rad |q_i|)`` (``gt_seg{i}_length``; positions, motion capture and
    accelerometers follow it). A loaded tendon stretches, so what its motor reels out reads
    shorter than its path: ``tendon_stretch_per_rad max(0, dx cos psi_j + dy sin psi_j)``
    less (m per rad of bending towards it).

Motion capture (``mocap=True``)
    ``mc_base`` at the origin with orientation ``R_W_0`` and ``mc_seg{i}`` at tip frame i
    (:func:`~pcc_estimation.kinematics.forward_kinematics`), with Gaussian noise of 0.2 mm per
    axis on positions and a 0.05 deg-per-axis rotation vector on the right of the orientations;
    quaternions canonical (``w >= 0``). A fraction ``mocap_occlusion`` of the frames, chosen
    independently per body, is blank (NaN).

Randomness comes from ``numpy.random.default_rng(seed)`` only, split with ``spawn`` into one
independent stream per component, so the same scenario and seed give identical output, and
switching e.g. ``raw`` or ``mocap`` on or off does not change the other columns. The heading
references, gyro biases, realised jumps and the scenario itself are stored in the meta under the
extra key ``"simulation"`` (estimators must not read it).

The whole simulation is vectorised over frames: ten minutes at 100 Hz take well under a second.
"""

from __future__ import annotations

import argparse
import json
import math
import numbers
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .argtypes import finite_float, int_at_least, nonneg_float, number, positive_float
from .errors import PccError
from .kinematics import (
    E_Z,
    drift_rotation,
    forward_kinematics,
    imu_orientations,
    log_so3,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    segment_translation,
    tendon_lengths,
)
from .model.imu import noise_rotations, reported_orientations
from .model.tendons import DEFAULT_TENDON_ANGLES_DEG
from .recording import (
    BendWindow,
    CalibrationSpec,
    Meta,
    Recording,
    RobotSpec,
    SegmentSpec,
    TendonSpec,
    imu_columns,
    write_recording,
)

__all__ = [
    "ScenarioError",
    "MOTIONS",
    "GRAVITY",
    "MAG_FIELD_UT",
    "MAG_INCLINATION_DEG",
    "DriftJump",
    "Scenario",
    "SCENARIOS",
    "table_one_poses",
    "simulate",
    "simulate_recording",
    "write_simulation",
    "add_scenario_arguments",
    "scenario_from_args",
]

Array = NDArray[np.float64]

MOTIONS = ("static", "dynamic", "random")


class ScenarioError(PccError, ValueError):
    """A scenario option out of its range, or options that contradict each other (one line)."""


GRAVITY = 9.81  # m/s^2, along -e_z in W
MAG_FIELD_UT = 50.0  # uT, magnitude of the earth field
MAG_INCLINATION_DEG = 60.0  # deg below the horizon, horizontal part towards world +x (north)
DEFAULT_TOTAL_LENGTH = 0.75  # m
MOCAP_POS_NOISE = 0.2e-3  # m per axis
MOCAP_ROT_NOISE_DEG = 0.05  # deg per axis
_N_SINES = 6  # sinusoids per (segment, axis) of the dynamic motion


# --------------------------------------------------------------------------------------------
# Scenario
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DriftJump:
    """An abrupt heading jump of one IMU (magnetometer loss, seed Fig. 4).

    Attributes
    ----------
    t : float
        Time of the jump, s; must be after the calibration window.
    imu : int
        1-based IMU index.
    angle_deg : float
        Added to that IMU's drift ``theta_i`` for every frame with ``t_frame >= t``, deg.
    """

    t: float
    imu: int
    angle_deg: float


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one simulated recording (see the module docstring for the model).

    Per-segment tuples have one entry per segment. Lists are accepted and stored as tuples.

    Attributes
    ----------
    name : str
        Recording name (meta ``name``).
    n_segments : int
        Number of segments and IMUs.
    lengths : tuple of float, optional
        Segment lengths, m; default ``0.75 m`` split equally.
    rate_hz : float
        Frame rate, Hz.
    duration : float
        Length of the recording including the calibration window, s. Frames are at
        ``t = k / rate_hz``, ``k = 0 .. round(duration * rate_hz)``.
    straight_until : float
        End of the straight, drift-free calibration window (``t <= straight_until``), s.
    motion : {"static", "dynamic", "random"}
        Held poses with smooth transitions, smooth band-limited random motion, or i.i.d.
        random held poses.
    poses : tuple of tuple of float, optional
        ``"static"`` poses, each flat ``(dx1, dy1, dx2, dy2, ...)``, rad; default the Table-I-like
        sweep, every segment bent by -30..30 deg in 7.5 deg steps in its x-z plane.
    hold : float
        Time each static/random pose is held, s.
    transition : float
        Min-jerk transition into each pose (and the dynamic ramp-in), s.
    max_bend_deg : float
        Largest bending angle ``|q_i|`` per segment of random and dynamic motion, deg.
    motion_bandwidth_hz : float
        Highest frequency of the dynamic motion, Hz.
    base_orientation_wxyz : tuple of 4 float
        ``R_W_0`` as a quaternion (normalised).
    imu_s : tuple of float, optional
        IMU arc fraction per segment, in (0, 1]; default 1.
    imu_mount_wxyz : tuple of 4-tuples, optional
        ``R_mount_i = R_Si_imu`` per IMU (normalised); default identity.
    drift_rate_deg_per_min : float
        Magnitude of every IMU's linear drift ramp, deg/min (random sign per IMU).
    drift_walk_deg_per_sqrt_min : float
        Random-walk intensity of the drift, deg/sqrt(min).
    jumps : tuple of DriftJump
        Scripted drift jumps.
    random_jumps : int
        Additional jumps at uniform random times after the calibration window, on random IMUs.
    jump_deg : float
        Magnitude of random jumps, deg (random sign).
    noise_deg : float
        Std per axis of the rotation-vector noise of the IMU reports, deg.
    flip_quat_signs : bool
        Give every reported IMU quaternion a random sign (readers must handle both hemispheres).
    raw : bool
        Also write raw gyro, accelerometer and magnetometer columns.
    gyro_noise : float
        Gyro white-noise std per axis, rad/s.
    gyro_bias : float
        Std per axis of the constant gyro bias of every IMU, rad/s.
    accel_noise : float
        Accelerometer white-noise std per axis, m/s^2.
    mag_noise : float
        Magnetometer white-noise std per axis, uT.
    mag_dropout : float
        Magnetometer loss (cells 0.0) during this many seconds before every jump, s.
    tendons : bool
        Write three tendon lengths per segment and declare them in the meta.
    tendon_radius : float
        Distance of the tendons from the backbone, m.
    tendon_noise : float
        Std of the tendon length noise, m.
    shortening_per_rad : float
        Axial compliance: fraction of each segment's length lost per rad of its bending.
    tendon_stretch_per_rad : float
        Stretch of a loaded tendon, m per rad of bending towards it (reads as shorter).
    mocap : bool
        Write motion-capture poses ``mc_base`` and ``mc_seg{i}``.
    mocap_occlusion : float
        Fraction of frames blanked (NaN) per mocap body, in [0, 1).
    board_twist_deg : tuple of float, optional
        Undeclared board twist ``psi_i`` of every IMU about the backbone, deg: the true mounting
        is ``Exp(psi_i e_z) R_mount_i`` while the meta declares ``R_mount_i``
        (conventions.md, "Board twist"). Default: uniform in ``+/- board_twist_max_deg``.
    board_twist_max_deg : float
        Bound of the random board twists when ``board_twist_deg`` is not given, deg.
    torsion_deg : float
        Bound of each segment's time-varying torsion ``tau_i(t)``, deg (smooth band-limited,
        zero until the main motion starts, ramped in).
    torsion_bandwidth_hz : float
        Highest frequency of the torsion, Hz.
    heading_disturbance_deg : float
        Bound of a heading disturbance ``h(t)`` common to every IMU (a magnetic disturbance that
        moves all fused headings together), deg; smooth, zero until the main motion starts.
    heading_bandwidth_hz : float
        Highest frequency of the heading disturbance, Hz.
    imu_skew : float
        Delay between reading one IMU and the next within a frame, s (a shared I2C bus):
        IMU i reports the robot at ``t + (i - 1) imu_skew``.
    calibration_bend_planes_deg : tuple of float
        One calibration bend window per entry after the straight window: every segment bends in
        the plane at this azimuth of its own base frame (``bend_amplitude_deg sin(2 pi u)``, one
        cycle over ``bend_duration``), declared in the meta's ``calibration.bends``.
    bend_duration : float
        Length of each calibration bend window, s.
    bend_amplitude_deg : float
        Largest bending angle of the calibration bends, deg.
    mocap_until : float, optional
        Declared as the meta's ``calibration.mocap_until`` (needs ``mocap``): up to this time
        calibration may use the ``mc_seg{i}`` bodies to solve the mountings.
    seed : int
        Seed of ``numpy.random.default_rng``.
    """

    name: str = "sim"
    n_segments: int = 2
    lengths: tuple[float, ...] | None = None
    rate_hz: float = 20.0
    duration: float = 60.0
    straight_until: float = 2.0
    motion: str = "static"
    poses: tuple[tuple[float, ...], ...] | None = None
    hold: float = 10.0
    transition: float = 2.0
    max_bend_deg: float = 40.0
    motion_bandwidth_hz: float = 0.2
    base_orientation_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    imu_s: tuple[float, ...] | None = None
    imu_mount_wxyz: tuple[tuple[float, float, float, float], ...] | None = None
    drift_rate_deg_per_min: float = 1.0
    drift_walk_deg_per_sqrt_min: float = 0.2
    jumps: tuple[DriftJump, ...] = ()
    random_jumps: int = 0
    jump_deg: float = 25.0
    noise_deg: float = 0.3
    flip_quat_signs: bool = True
    raw: bool = False
    gyro_noise: float = 0.005
    gyro_bias: float = 0.003
    accel_noise: float = 0.05
    mag_noise: float = 0.5
    mag_dropout: float = 1.0
    tendons: bool = True
    tendon_radius: float = 0.03
    tendon_noise: float = 0.0002
    shortening_per_rad: float = 0.0
    tendon_stretch_per_rad: float = 0.0
    mocap: bool = True
    mocap_occlusion: float = 0.0
    board_twist_deg: tuple[float, ...] | None = None
    board_twist_max_deg: float = 0.0
    torsion_deg: float = 0.0
    torsion_bandwidth_hz: float = 0.1
    heading_disturbance_deg: float = 0.0
    heading_bandwidth_hz: float = 0.05
    imu_skew: float = 0.0
    calibration_bend_planes_deg: tuple[float, ...] = ()
    bend_duration: float = 6.0
    bend_amplitude_deg: float = 30.0
    mocap_until: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        def check(keys: tuple[str, ...], low: str) -> None:
            # Every number of a scenario must be finite: an infinite rate or duration would
            # make a simulation that never ends, not an error.
            for key in keys:
                v = getattr(self, key)
                ok = not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v)
                if ok and low:
                    ok = v > 0 if low == ">" else v >= 0
                if not ok:
                    what = f" {low} 0" if low else ""
                    raise ScenarioError(f"{key} must be a finite number{what}, got {v!r}")

        def finite(key: str, values: Any) -> None:
            if not np.all(np.isfinite(np.asarray(values, dtype=float))):
                raise ScenarioError(f"{key} must be finite numbers, got {values!r}")

        n = self.n_segments
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ScenarioError(f"n_segments must be a positive integer, got {n!r}")
        put("n_segments", int(n))
        if self.lengths is not None:
            put("lengths", tuple(float(v) for v in self.lengths))
            finite("lengths", self.lengths)
            if len(self.lengths) != n or any(not v > 0 for v in self.lengths):
                raise ScenarioError(f"lengths must be {n} positive numbers (m), got {self.lengths}")
        check(
            (
                "rate_hz",
                "motion_bandwidth_hz",
                "max_bend_deg",
                "tendon_radius",
                "torsion_bandwidth_hz",
                "heading_bandwidth_hz",
                "bend_duration",
            ),
            ">",
        )
        check(("straight_until", "hold", "transition"), ">=")
        check(("duration",), "")
        if not self.duration > self.straight_until:
            raise ScenarioError(
                f"duration ({self.duration} s) must be longer than straight_until "
                f"({self.straight_until} s)"
            )
        if self.motion not in MOTIONS:
            raise ScenarioError(f"motion must be one of {MOTIONS}, got {self.motion!r}")
        if self.poses is not None:
            put("poses", tuple(tuple(float(v) for v in p) for p in self.poses))
            finite("poses", [v for p in self.poses for v in p])
            if not self.poses or any(len(p) != 2 * n for p in self.poses):
                raise ScenarioError(
                    f"poses must be a non-empty list of flat (dx1, dy1, ...) poses of "
                    f"{2 * n} numbers (rad) for {n} segments"
                )
        if not (self.hold >= 0 and self.transition >= 0 and self.hold + self.transition > 0):
            raise ScenarioError("hold and transition must be >= 0 s and not both zero")
        put("base_orientation_wxyz", _unit_quat(self.base_orientation_wxyz, "base_orientation"))
        if self.imu_s is not None:
            put("imu_s", tuple(float(v) for v in self.imu_s))
            if len(self.imu_s) != n or any(not 0 < v <= 1 for v in self.imu_s):
                raise ScenarioError(f"imu_s must be {n} numbers in (0, 1], got {self.imu_s}")
        if self.imu_mount_wxyz is not None:
            if len(self.imu_mount_wxyz) != n:
                raise ScenarioError(f"imu_mount_wxyz must have {n} quaternions")
            put(
                "imu_mount_wxyz",
                tuple(
                    _unit_quat(m, f"imu_mount_wxyz[{k}]") for k, m in enumerate(self.imu_mount_wxyz)
                ),
            )
        check(
            (
                "drift_rate_deg_per_min",
                "drift_walk_deg_per_sqrt_min",
                "jump_deg",
                "noise_deg",
                "gyro_noise",
                "gyro_bias",
                "accel_noise",
                "mag_noise",
                "mag_dropout",
                "tendon_noise",
                "shortening_per_rad",
                "tendon_stretch_per_rad",
                "board_twist_max_deg",
                "torsion_deg",
                "heading_disturbance_deg",
                "imu_skew",
                "bend_amplitude_deg",
            ),
            ">=",
        )
        jumps = []
        for j in self.jumps:
            j = j if isinstance(j, DriftJump) else DriftJump(*j)
            if not 1 <= j.imu <= n or int(j.imu) != j.imu:
                raise ScenarioError(f"jump {j}: imu must be an integer in 1..{n}")
            if not j.t > self.straight_until:
                raise ScenarioError(
                    f"jump {j}: t must be after the calibration window ({self.straight_until} s)"
                )
            finite(f"jump {j}", [j.t, j.angle_deg])
            jumps.append(DriftJump(float(j.t), int(j.imu), float(j.angle_deg)))
        put("jumps", tuple(jumps))
        if self.random_jumps < 0 or int(self.random_jumps) != self.random_jumps:
            raise ScenarioError(f"random_jumps must be an integer >= 0, got {self.random_jumps!r}")
        put("random_jumps", int(self.random_jumps))
        if self.board_twist_deg is not None:
            put("board_twist_deg", tuple(float(v) for v in self.board_twist_deg))
            if len(self.board_twist_deg) != n:
                raise ScenarioError(f"board_twist_deg must have {n} values (deg)")
            finite("board_twist_deg", self.board_twist_deg)
        put(
            "calibration_bend_planes_deg", tuple(float(v) for v in self.calibration_bend_planes_deg)
        )
        finite("calibration_bend_planes_deg", self.calibration_bend_planes_deg)
        if not self.duration > self.motion_start:
            raise ScenarioError(
                f"duration ({self.duration} s) must be longer than the calibration windows "
                f"({self.motion_start} s)"
            )
        if self.mocap_until is not None:
            put("mocap_until", float(self.mocap_until))
            finite("mocap_until", self.mocap_until)
            if not self.mocap:
                raise ScenarioError("mocap_until needs mocap=True (motion-capture columns)")
            if not self.mocap_until > self.straight_until:
                raise ScenarioError(
                    f"mocap_until ({self.mocap_until} s) must be after straight_until "
                    f"({self.straight_until} s)"
                )
        if not 0 <= self.mocap_occlusion < 1:
            raise ScenarioError(f"mocap_occlusion must be in [0, 1), got {self.mocap_occlusion!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ScenarioError(f"seed must be an integer, got {self.seed!r}")
        if self.seed < 0:
            raise ScenarioError(f"seed must be >= 0, got {self.seed}")

    @property
    def segment_lengths(self) -> Array:
        """Resolved segment lengths, shape (n,), m."""
        if self.lengths is None:
            return np.full(self.n_segments, DEFAULT_TOTAL_LENGTH / self.n_segments)
        return np.array(self.lengths, dtype=float)

    @property
    def motion_start(self) -> float:
        """End of the calibration windows (straight, then bends): the main motion starts here, s."""
        return self.straight_until + len(self.calibration_bend_planes_deg) * self.bend_duration

    @property
    def bend_windows(self) -> tuple[BendWindow, ...]:
        """The calibration bend windows ``(start, end, plane_deg)`` of the meta."""
        t0, d = self.straight_until, self.bend_duration
        return tuple(
            BendWindow(t0 + k * d, t0 + (k + 1) * d, p)
            for k, p in enumerate(self.calibration_bend_planes_deg)
        )

    @property
    def n_frames(self) -> int:
        """Number of frames, ``round(duration * rate_hz) + 1``."""
        return int(round(self.duration * self.rate_hz)) + 1


def _unit_quat(q: Any, what: str) -> tuple[float, float, float, float]:
    v = np.asarray(q, dtype=float)
    norm = float(np.linalg.norm(v)) if v.shape == (4,) else 0.0
    if not (norm > 1e-9 and np.isfinite(norm)):
        raise ScenarioError(f"{what} must be a nonzero finite quaternion (w, x, y, z), got {q!r}")
    return tuple(float(x) for x in v / norm)  # type: ignore[return-value]


def _z_quat(deg: float) -> tuple[float, float, float, float]:
    """Quaternion ``(w, x, y, z)`` of ``Exp(deg e_z)``."""
    h = math.radians(deg) / 2.0
    return (math.cos(h), 0.0, 0.0, math.sin(h))


def table_one_poses(n_segments: int, plane_deg: float = 0.0) -> tuple[tuple[float, ...], ...]:
    """Table-I-like sweep: every segment bent by -30..30 deg (7.5 deg steps) in one plane.

    Parameters
    ----------
    n_segments : int
    plane_deg : float
        Azimuth of the bending plane in every segment's base frame, deg (0: ``dx`` only).

    Returns
    -------
    tuple of tuple of float
        Nine flat poses ``(dx1, dy1, ..., dxn, dyn)``, rad.
    """
    c, s = math.cos(math.radians(plane_deg)), math.sin(math.radians(plane_deg))
    out = []
    for k in range(-4, 5):
        b = math.radians(7.5 * k)
        out.append(tuple(v for _ in range(n_segments) for v in (b * c, b * s)))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# Signals
# --------------------------------------------------------------------------------------------
def _min_jerk(u: Array) -> Array:
    """Min-jerk blend ``10u^3 - 15u^4 + 6u^5`` of ``u`` clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _held_poses(sc: Scenario, t: Array, poses: Array) -> Array:
    """Schedule of held poses (K, n, 2) with min-jerk transitions, shape (frames, n, 2)."""
    tau = t - sc.motion_start
    period = sc.hold + sc.transition
    k = np.floor(np.maximum(tau, 0.0) / period).astype(int)
    if sc.transition > 0:
        blend = _min_jerk((tau - k * period) / sc.transition)
    else:
        blend = np.ones_like(tau)
    n_poses = len(poses)
    cur = poses[k % n_poses]
    prev = np.where((k > 0)[:, None, None], poses[(k - 1) % n_poses], 0.0)
    q = prev + blend[:, None, None] * (cur - prev)
    q[tau <= 0] = 0.0
    return q


def _motion(sc: Scenario, t: Array, rng: np.random.Generator) -> Array:
    """Configuration ``q(t)``, shape (frames, n, 2), rad; exactly 0 for ``t <= straight_until``.

    The calibration bends (if any) fill ``straight_until < t <= motion_start``; the main motion
    starts from straight at ``motion_start``. The random draws do not depend on ``t``, so calls
    with different time grids describe the same motion (used for the IMU read skew).
    """
    n = sc.n_segments
    max_bend = math.radians(sc.max_bend_deg)
    if sc.motion == "static":
        poses = sc.poses if sc.poses is not None else table_one_poses(n)
        q = _held_poses(sc, t, np.array(poses, dtype=float).reshape(-1, n, 2))
    elif sc.motion == "random":
        count = int(math.ceil((sc.duration - sc.motion_start) / (sc.hold + sc.transition))) + 1
        radius = max_bend * np.sqrt(rng.random((count, n)))
        azimuth = rng.uniform(-math.pi, math.pi, (count, n))
        poses = np.stack([radius * np.cos(azimuth), radius * np.sin(azimuth)], axis=-1)
        q = _held_poses(sc, t, poses)
    else:
        # dynamic: sum of sinusoids, std ~ max_bend / 2 per component, smoothly saturated.
        shape = (n, 2, _N_SINES)
        freq = rng.uniform(0.1, 1.0, shape) * sc.motion_bandwidth_hz
        phase = rng.uniform(-math.pi, math.pi, shape)
        amp = rng.normal(0.0, 1.0, shape)
        amp /= np.sqrt((amp**2).sum(axis=-1, keepdims=True) / 2.0)  # unit std per component
        tau = t - sc.motion_start
        arg = 2.0 * math.pi * freq[None] * tau[:, None, None, None] + phase[None]
        x = 0.5 * max_bend * np.einsum("fnak,nak->fna", np.sin(arg), amp)
        ratio = np.linalg.norm(x, axis=-1, keepdims=True) / max_bend
        safe = np.maximum(ratio, 1e-12)
        gain = np.where(ratio < 1e-8, 1.0, np.tanh(safe) / safe)  # |gain x| < max_bend, smooth
        ramp = _min_jerk(tau / sc.transition) if sc.transition > 0 else (tau > 0).astype(float)
        q = ramp[:, None, None] * gain * x
        q[tau <= 0] = 0.0
    amp_bend = math.radians(sc.bend_amplitude_deg)
    for w in sc.bend_windows:
        inside = (t > w.start) & (t <= w.end)
        b = amp_bend * np.sin(2.0 * math.pi * (t[inside] - w.start) / (w.end - w.start))
        p = math.radians(w.plane_deg)
        q[inside] = (b[:, None] * np.array([math.cos(p), math.sin(p)]))[:, None, :]
    return q


def _smooth_signal(
    sc: Scenario,
    t: Array,
    rng: np.random.Generator,
    shape: tuple[int, ...],
    bound: float,
    bandwidth_hz: float,
) -> Array:
    """Smooth band-limited random signal, shape (frames, *shape), ``|x| <= bound``.

    A sum of ``_N_SINES`` sinusoids (frequencies in ``[0.1, 1] * bandwidth_hz``) scaled by the sum
    of their amplitudes, so ``bound`` is a hard bound; zero until ``motion_start``, then ramped
    in over ``transition`` (min-jerk). The draws do not depend on ``t``.
    """
    full = shape + (_N_SINES,)
    freq = rng.uniform(0.1, 1.0, full) * bandwidth_hz
    phase = rng.uniform(-math.pi, math.pi, full)
    amp = rng.uniform(0.2, 1.0, full)
    amp /= amp.sum(axis=-1, keepdims=True)
    tau = t - sc.motion_start
    arg = 2.0 * math.pi * freq[None] * tau.reshape((-1,) + (1,) * len(full)) + phase[None]
    x = bound * np.einsum("f...k,...k->f...", np.sin(arg), amp)
    ramp = _min_jerk(tau / sc.transition) if sc.transition > 0 else (tau > 0).astype(float)
    return ramp.reshape((-1,) + (1,) * len(shape)) * x


def _drift(
    sc: Scenario, t: Array, rng: np.random.Generator
) -> tuple[Array, tuple[DriftJump, ...], Array]:
    """Drift ``theta`` (frames, n) in rad, all jumps (scripted then random) and ramp signs."""
    n = sc.n_segments
    after = t > sc.straight_until
    signs = rng.choice([-1.0, 1.0], size=n)
    ramp = np.radians(sc.drift_rate_deg_per_min) / 60.0 * (t - sc.straight_until)
    theta = np.where(after[:, None], ramp[:, None] * signs[None, :], 0.0)
    dt = 1.0 / sc.rate_hz
    step = np.radians(sc.drift_walk_deg_per_sqrt_min) * math.sqrt(dt / 60.0)
    inc = rng.normal(0.0, 1.0, (len(t), n)) * step
    inc[~after] = 0.0
    theta = theta + np.cumsum(inc, axis=0)
    # Uniform in (straight_until, duration]: 1 - random() is in (0, 1].
    jt = sc.straight_until + (sc.duration - sc.straight_until) * (1.0 - rng.random(sc.random_jumps))
    jimu = rng.integers(1, n + 1, sc.random_jumps)
    jsign = rng.choice([-1.0, 1.0], size=sc.random_jumps)
    random_jumps = tuple(
        DriftJump(float(a), int(b), float(c * sc.jump_deg))
        for a, b, c in sorted(zip(jt, jimu, jsign, strict=True))
    )
    jumps = sc.jumps + random_jumps
    for j in jumps:
        theta[t >= j.t, j.imu - 1] += math.radians(j.angle_deg)
    return theta, jumps, signs


def _body_rates(R: Array, dt: float) -> Array:
    """Body angular rates from rotations (frames, ..., 3, 3) by central differences, rad/s."""
    inc = log_so3(np.swapaxes(R[:-1], -1, -2) @ R[1:]) / dt  # rate over [k, k+1], body frame
    omega = np.empty(R.shape[:-1])
    omega[0] = inc[0]
    omega[-1] = inc[-1]
    omega[1:-1] = 0.5 * (inc[:-1] + inc[1:])
    return omega


def _second_difference(p: Array, dt: float) -> Array:
    """Acceleration from positions (frames, ..., 3) by second differences (ends copied)."""
    a = np.zeros_like(p)
    if len(p) >= 3:
        a[1:-1] = (p[2:] - 2.0 * p[1:-1] + p[:-2]) / (dt * dt)
        a[0] = a[1]
        a[-1] = a[-2]
    return a


def _magnetic_field() -> Array:
    """Earth field in W, uT: horizontal part towards +x (north), inclined downwards."""
    inc = math.radians(MAG_INCLINATION_DEG)
    return MAG_FIELD_UT * np.array([math.cos(inc), 0.0, -math.sin(inc)])


def _jsonable(x: Any) -> Any:
    """Plain JSON types (tuples to lists), so the meta compares equal after a round trip."""
    return json.loads(json.dumps(x))


# --------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------
def simulate(scenario: Scenario) -> tuple[Meta, pd.DataFrame]:
    """Simulate one recording.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    meta : Meta
        Geometry (lengths, IMU arc fractions and mountings, base orientation, tendons), rate,
        calibration window ``straight_until``; ``meta.extra["simulation"]`` holds the scenario,
        the heading references ``heading_rad`` (n,), the gyro biases ``gyro_bias_rad_s`` (n, 3),
        the ramp signs, all jumps and the magnetic field (uT, W).
    frames : pandas.DataFrame
        One row per frame, columns in this order: ``t`` (s); ``imu{i}_qw..qz`` (reported,
        uncalibrated); if ``raw``, per IMU ``imu{i}_gx..gz`` (rad/s), ``imu{i}_ax..az`` (m/s^2),
        ``imu{i}_mx..mz`` (uT), sensor frame; if ``tendons``, ``tendon{j}_length`` (m); if
        ``mocap``, ``mc_base_*`` then ``mc_seg{i}_*`` (``x, y, z`` in m, ``qw..qz``, in W);
        truth ``gt_seg{i}_dx``, ``gt_seg{i}_dy`` (rad) for every segment, then ``gt_imu{i}_drift``
        (rad) for every IMU.
    """
    sc = scenario
    n = sc.n_segments
    N = sc.n_frames
    dt = 1.0 / sc.rate_hz
    t = np.arange(N) / sc.rate_hz
    lengths = sc.segment_lengths
    imu_s = np.ones(n) if sc.imu_s is None else np.array(sc.imu_s, dtype=float)
    mounts_wxyz = sc.imu_mount_wxyz or tuple((1.0, 0.0, 0.0, 0.0) for _ in range(n))
    R_mount = quat_wxyz_to_matrix(np.array(mounts_wxyz, dtype=float))
    R_W_0 = quat_wxyz_to_matrix(sc.base_orientation_wxyz)

    (
        rng_motion,
        rng_heading,
        rng_drift,
        rng_noise,
        rng_sign,
        rng_raw,
        rng_tendon,
        rng_mocap,
        rng_twist,
        rng_torsion,
        rng_disturbance,
    ) = np.random.default_rng(sc.seed).spawn(11)  # new streams go last: old ones stay put

    # IMU k (0-based) is read at t + k * imu_skew; one call keeps the motion's draws shared.
    t_read = t[:, None] + sc.imu_skew * np.arange(n)[None, :]  # (N, n)
    t_all = np.concatenate([t, t_read[:, 1:].T.ravel()])
    q_all = _motion(sc, t_all, rng_motion)
    q = q_all[:N]  # (N, n, 2), the truth at the frame time
    q_read = [q] + [q_all[N * k : N * (k + 1)] for k in range(1, n)]
    theta, jumps, ramp_signs = _drift(sc, t, rng_drift)  # (N, n)
    heading = rng_heading.uniform(-math.pi, math.pi, n)
    if sc.board_twist_deg is not None:
        twist = np.radians(np.array(sc.board_twist_deg, dtype=float))
    else:
        twist = np.radians(rng_twist.uniform(-sc.board_twist_max_deg, sc.board_twist_max_deg, n))
    torsion_all = _smooth_signal(
        sc, t_all, rng_torsion, (n,), math.radians(sc.torsion_deg), sc.torsion_bandwidth_hz
    )
    torsion = torsion_all[:N]  # (N, n) per segment, rad
    disturbance = _smooth_signal(
        sc,
        t,
        rng_disturbance,
        (),
        math.radians(sc.heading_disturbance_deg),
        sc.heading_bandwidth_hz,
    )  # (N,), common to every IMU
    theta = theta + disturbance[:, None]

    # True IMU orientations: PCC backbone, then the material's twist about the tangent at the
    # IMU (torsion accumulated from the base, plus the undeclared board twist), then the
    # declared mounting. The backbone itself stays exactly PCC with q, so gt q is the shape.
    R_W_imu = np.empty((N, n, 3, 3))
    for k in range(n):
        tors = torsion_all[:N] if k == 0 else torsion_all[N * k : N * (k + 1)]
        material = tors[:, :k].sum(axis=1) + imu_s[k] * tors[:, k]  # (N,)
        R_pcc = imu_orientations(q_read[k], R_W_0, imu_s)[:, k]
        R_W_imu[:, k] = R_pcc @ (drift_rotation(material + twist[k]) @ R_mount[k])

    noise = noise_rotations(rng_noise, (N, n), sc.noise_deg) if sc.noise_deg > 0 else None
    R_rep = reported_orientations(R_W_imu, theta, heading, noise)
    quat = matrix_to_quat_wxyz(R_rep)
    if sc.flip_quat_signs:
        quat *= rng_sign.choice([-1.0, 1.0], size=(N, n))[..., None]

    names: list[str] = ["t"]
    blocks: list[Array] = [t[:, None]]
    for i in range(n):
        names += imu_columns(i + 1)
        blocks.append(quat[:, i])

    # Axial compliance: the tension that holds a bend shortens the segment.
    L_t = lengths[None, :] * (1.0 - sc.shortening_per_rad * np.linalg.norm(q, axis=-1))
    seg_len = L_t if sc.shortening_per_rad > 0 else lengths
    pose = forward_kinematics(q, seg_len, R_W_0)
    gyro_bias = np.zeros((n, 3))
    if sc.raw:
        # Sensor noise streams: bias, gyro, accel, mag (drawn in this order).
        gyro_bias = rng_raw.normal(0.0, sc.gyro_bias, (n, 3))
        gyro = _body_rates(R_W_imu, dt) + gyro_bias + rng_raw.normal(0.0, sc.gyro_noise, (N, n, 3))
        p_imu = pose.p_W_i[:, :-1] + np.einsum(
            "fnab,fnb->fna", pose.R_W_i[:, :-1], segment_translation(q, seg_len, imu_s)
        )
        f_W = _second_difference(p_imu, dt) + GRAVITY * E_Z
        R_T = np.swapaxes(R_W_imu, -1, -2)
        accel = np.einsum("fnab,fnb->fna", R_T, f_W)
        accel += rng_raw.normal(0.0, sc.accel_noise, (N, n, 3))
        mag = np.einsum("fnab,b->fna", R_T, _magnetic_field())
        mag += rng_raw.normal(0.0, sc.mag_noise, (N, n, 3))
        for j in jumps:
            lost = (t >= j.t - sc.mag_dropout) & (t < j.t)
            mag[lost, j.imu - 1] = 0.0
        for i in range(n):
            for prefix, data in (("g", gyro), ("a", accel), ("m", mag)):
                names += [f"imu{i + 1}_{prefix}{a}" for a in "xyz"]
                blocks.append(data[:, i])

    tendon_specs: list[tuple[TendonSpec, ...]] = [() for _ in range(n)]
    if sc.tendons:
        angles = np.radians(DEFAULT_TENDON_ANGLES_DEG)
        for i in range(n):
            lens = tendon_lengths(q[:, i], L_t[:, i], sc.tendon_radius, angles)
            towards = q[:, i] @ np.stack([np.cos(angles), np.sin(angles)])  # (N, 3), rad
            lens = lens - sc.tendon_stretch_per_rad * np.maximum(towards, 0.0)
            lens = lens + rng_tendon.normal(0.0, sc.tendon_noise, lens.shape)
            cols = [f"tendon{3 * i + j + 1}_length" for j in range(len(angles))]
            tendon_specs[i] = tuple(
                TendonSpec(c, a, sc.tendon_radius)
                for c, a in zip(cols, DEFAULT_TENDON_ANGLES_DEG, strict=True)
            )
            names += cols
            blocks.append(lens)

    if sc.mocap:
        # A rigid body on segment tip b turns with the material there (accumulated torsion).
        cum = np.concatenate([np.zeros((N, 1)), np.cumsum(torsion, axis=1)], axis=1)
        R_body = pose.R_W_i if sc.torsion_deg == 0 else pose.R_W_i @ drift_rotation(cum)
        R_mc = R_body @ noise_rotations(rng_mocap, (N, n + 1), MOCAP_ROT_NOISE_DEG)
        p_mc = pose.p_W_i + rng_mocap.normal(0.0, MOCAP_POS_NOISE, (N, n + 1, 3))
        mc = np.concatenate([p_mc, matrix_to_quat_wxyz(R_mc)], axis=-1)  # (N, n + 1, 7)
        if sc.mocap_occlusion > 0:
            mc[rng_mocap.random((N, n + 1)) < sc.mocap_occlusion] = np.nan
        for b in range(n + 1):
            body = "base" if b == 0 else f"seg{b}"
            names += [f"mc_{body}_{a}" for a in ("x", "y", "z", "qw", "qx", "qy", "qz")]
            blocks.append(mc[:, b])

    for i in range(n):
        names += [f"gt_seg{i + 1}_dx", f"gt_seg{i + 1}_dy"]
        blocks.append(q[:, i])
    names += [f"gt_imu{i + 1}_drift" for i in range(n)]
    blocks.append(theta)
    if sc.board_twist_deg is not None or sc.board_twist_max_deg > 0:
        names += [f"gt_imu{i + 1}_twist" for i in range(n)]
        blocks.append(np.broadcast_to(twist, (N, n)))
    if sc.torsion_deg > 0:
        names += [f"gt_seg{i + 1}_torsion" for i in range(n)]
        blocks.append(torsion)
    if sc.shortening_per_rad > 0:
        names += [f"gt_seg{i + 1}_length" for i in range(n)]
        blocks.append(L_t)
    if sc.heading_disturbance_deg > 0:
        names.append("gt_heading_disturbance")
        blocks.append(disturbance[:, None])

    frames = pd.DataFrame(np.concatenate(blocks, axis=1), columns=names)

    segments = tuple(
        SegmentSpec(float(lengths[i]), float(imu_s[i]), mounts_wxyz[i], tendon_specs[i])
        for i in range(n)
    )
    sim_info = {
        "generator": "pcc_estimation.simulate",
        "scenario": asdict(sc),
        "heading_rad": heading.tolist(),
        "gyro_bias_rad_s": gyro_bias.tolist(),
        "drift_ramp_signs": ramp_signs.tolist(),
        "jumps": [asdict(j) for j in jumps],
        "board_twist_rad": twist.tolist(),
        "magnetic_field_W_uT": _magnetic_field().tolist(),
        "mag_dropout_value": 0.0,
    }
    meta = Meta(
        rate_hz=float(sc.rate_hz),
        robot=RobotSpec(segments, sc.base_orientation_wxyz),
        calibration=CalibrationSpec(
            straight_until=float(sc.straight_until),
            bends=sc.bend_windows,
            mocap_until=sc.mocap_until,
        ),
        name=sc.name,
        extra={"simulation": _jsonable(sim_info)},
    )
    return meta, frames


def simulate_recording(scenario: Scenario) -> Recording:
    """Simulate and validate: ``Recording.from_frames(meta, frames, source="<simulated name>")``.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    Recording
    """
    meta, frames = simulate(scenario)
    return Recording.from_frames(meta, frames, source=f"<simulated {scenario.name}>")


def write_simulation(scenario: Scenario, out_dir: str | Path, *, force: bool = False) -> Path:
    """Simulate and write the recording folder (``meta.json`` and ``frames.csv``).

    Parameters
    ----------
    scenario : Scenario
    out_dir : str or Path
        Recording folder, created if needed; an existing non-empty one is refused unless
        ``force`` (:func:`~pcc_estimation.recording.write_recording`).
    force : bool
        Replace the files of an existing recording there.

    Returns
    -------
    Path
        The folder.
    """
    meta, frames = simulate(scenario)
    Recording.from_frames(meta, frames, source=f"<simulated {scenario.name}>")  # validate first
    return write_recording(out_dir, meta, frames, force=force)


# --------------------------------------------------------------------------------------------
# Presets
# --------------------------------------------------------------------------------------------
def _horizontal_poses() -> tuple[tuple[float, ...], ...]:
    # The sweep in the horizontal plane (dx: rotation about gravity, drift unobservable for
    # segment 1), then in the vertical plane (dy).
    return table_one_poses(2, 0.0) + table_one_poses(2, 90.0)


SCENARIOS: dict[str, Scenario] = {
    # Seed static experiment, shortened: nine Table-I poses, 18 s each, ~1 deg/min drift ramps
    # and one 25 deg jump on IMU 2. 3641 frames.
    "seed-static": Scenario(
        name="seed-static",
        duration=182.0,
        hold=18.0,
        transition=2.0,
        jumps=(DriftJump(t=65.0, imu=2, angle_deg=25.0),),
        seed=1,
    ),
    # Seed dynamic excitation: smooth random motion, same drift and noise, raw signals. 2401 frames.
    "seed-dynamic": Scenario(
        name="seed-dynamic",
        duration=120.0,
        motion="dynamic",
        max_bend_deg=35.0,
        jumps=(DriftJump(t=50.0, imu=2, angle_deg=25.0),),
        raw=True,
        seed=2,
    ),
    # Three unequal segments, i.i.d. random 3D poses, one random jump. 2401 frames.
    "three-segment": Scenario(
        name="three-segment",
        n_segments=3,
        lengths=(0.3, 0.25, 0.2),
        duration=120.0,
        motion="random",
        hold=8.0,
        max_bend_deg=35.0,
        random_jumps=1,
        seed=3,
    ),
    # Base rotated 90 deg about x: the robot points along -y, horizontally. 3601 frames.
    "horizontal-base": Scenario(
        name="horizontal-base",
        duration=180.0,
        base_orientation_wxyz=(math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0),
        poses=_horizontal_poses(),
        hold=8.0,
        seed=4,
    ),
    # IMUs at mid-segment, boards twisted about the backbone by 14 and -11 deg. 2401 frames.
    "mid-segment-imus": Scenario(
        name="mid-segment-imus",
        duration=120.0,
        hold=11.0,
        imu_s=(0.5, 0.5),
        imu_mount_wxyz=(_z_quat(14.0), _z_quat(-11.0)),
        seed=5,
    ),
    # A real lab's arm (issue 7): boards glued with 13 and -15 deg of undeclared twist, +/-3 deg
    # torsion per segment, a 6 deg heading disturbance common to both IMUs, IMUs read 2 ms
    # apart, random 3D poses, 1 deg/min drift and a 20 deg jump; two calibration bends (x-z,
    # then y-z plane, 6 s each) declared in the meta. 3001 frames.
    "twisted-arm": Scenario(
        name="twisted-arm",
        duration=150.0,
        motion="random",
        hold=8.0,
        max_bend_deg=35.0,
        board_twist_deg=(13.0, -15.0),
        torsion_deg=3.0,
        heading_disturbance_deg=6.0,
        imu_skew=0.002,
        calibration_bend_planes_deg=(0.0, 90.0),
        jumps=(DriftJump(t=90.0, imu=2, angle_deg=20.0),),
        seed=7,
    ),
    # Foam segments that shorten under tendon load (issue 8): 0.12 of the length per rad of
    # bending (6-8 % at 30-40 deg), tendons stretching 0.5 mm per rad, 0.2 mm encoder noise,
    # random held poses up to 40 deg, 1 deg/min drift and a 25 deg jump. 2401 frames.
    "extensible-arm": Scenario(
        name="extensible-arm",
        duration=120.0,
        motion="random",
        hold=8.0,
        max_bend_deg=40.0,
        shortening_per_rad=0.12,
        tendon_stretch_per_rad=0.0005,
        jumps=(DriftJump(t=60.0, imu=2, angle_deg=25.0),),
        seed=12,
    ),
}


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------
_DEFAULT_PRESET = "seed-static"


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``pcc simulate`` options: a preset, then overrides of its fields.

    Every override defaults to None, so only options the user gives change the preset.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    g = parser.add_argument_group("scenario")
    g.add_argument(
        "--scenario",
        metavar="NAME",
        choices=sorted(SCENARIOS),
        default=None,
        help=f"preset used as the base, one of {', '.join(sorted(SCENARIOS))} "
        f"(default {_DEFAULT_PRESET}); the options below override it",
    )
    g.add_argument("--name", default=None, help="recording name (default: the preset's)")
    g.add_argument(
        "--segments",
        type=int_at_least(1),
        metavar="N",
        default=None,
        help="number of segments and IMUs; per-segment preset values that no longer fit are "
        "reset to their defaults and preset jumps on missing IMUs are dropped",
    )
    g.add_argument(
        "--length",
        type=positive_float("m"),
        metavar="M",
        default=None,
        help="total length, m, split equally",
    )
    g.add_argument(
        "--rate", type=positive_float("Hz"), metavar="HZ", default=None, help="frame rate, Hz"
    )
    g.add_argument(
        "--duration",
        type=positive_float("s"),
        metavar="S",
        default=None,
        help="recording length including the calibration window, s",
    )
    g.add_argument(
        "--straight-until",
        type=nonneg_float("s"),
        metavar="S",
        default=None,
        help="end of the straight, drift-free calibration window, s",
    )
    g.add_argument(
        "--motion",
        choices=MOTIONS,
        default=None,
        help="static: held poses (Table-I sweep); dynamic: smooth random motion; "
        "random: i.i.d. random held poses",
    )
    g.add_argument(
        "--hold", type=nonneg_float("s"), metavar="S", default=None, help="time per held pose, s"
    )
    g.add_argument(
        "--transition",
        type=nonneg_float("s"),
        metavar="S",
        default=None,
        help="smooth transition between poses (and dynamic ramp-in), s",
    )
    g.add_argument(
        "--max-bend",
        type=positive_float("deg"),
        metavar="DEG",
        default=None,
        help="largest bending angle per segment of random/dynamic motion, deg",
    )
    g.add_argument(
        "--bandwidth",
        type=positive_float("Hz"),
        metavar="HZ",
        default=None,
        help="highest frequency of dynamic motion, Hz",
    )
    g.add_argument(
        "--base-wxyz",
        type=finite_float(),
        nargs=4,
        metavar=("W", "X", "Y", "Z"),
        default=None,
        help="base orientation R_W_0 as a quaternion (w, x, y, z)",
    )
    g.add_argument(
        "--imu-s",
        type=number(gt=0, le=1),
        nargs="+",
        metavar="S",
        default=None,
        help="IMU arc fraction in (0, 1]: one value for all segments or one per segment",
    )
    g.add_argument(
        "--drift-rate",
        type=nonneg_float("deg/min"),
        metavar="DEG_PER_MIN",
        default=None,
        help="magnitude of each IMU's linear drift ramp, deg/min (random sign per IMU)",
    )
    g.add_argument(
        "--drift-walk",
        type=nonneg_float("deg/sqrt(min)"),
        metavar="DEG_PER_SQRT_MIN",
        default=None,
        help="random-walk intensity of the drift, deg/sqrt(min)",
    )
    g.add_argument(
        "--jump",
        type=finite_float(),
        nargs=3,
        action="append",
        metavar=("T", "IMU", "DEG"),
        default=None,
        help="drift jump of DEG deg on IMU (1-based) at T s; repeatable; replaces the preset's "
        "scripted jumps",
    )
    g.add_argument(
        "--no-jumps",
        action="store_true",
        default=None,
        help="drop the preset's scripted jumps",
    )
    g.add_argument(
        "--random-jumps",
        type=int_at_least(0),
        metavar="N",
        default=None,
        help="number of extra jumps at random times and IMUs after calibration",
    )
    g.add_argument(
        "--jump-deg",
        type=nonneg_float("deg"),
        metavar="DEG",
        default=None,
        help="magnitude of random jumps, deg (random sign)",
    )
    g.add_argument(
        "--noise",
        type=nonneg_float("deg"),
        metavar="DEG",
        default=None,
        help="orientation noise of the IMU reports, deg std per axis",
    )
    g.add_argument(
        "--raw",
        action="store_const",
        const=True,
        default=None,
        help="also write raw gyro (rad/s), accelerometer (m/s^2) and magnetometer (uT) columns",
    )
    g.add_argument(
        "--no-mocap",
        dest="mocap",
        action="store_const",
        const=False,
        default=None,
        help="do not write motion-capture columns",
    )
    g.add_argument(
        "--occlusion",
        type=number(ge=0, lt=1),
        metavar="FRACTION",
        default=None,
        help="fraction of motion-capture frames blanked per body, in [0, 1)",
    )
    g.add_argument(
        "--no-tendons",
        dest="tendons",
        action="store_const",
        const=False,
        default=None,
        help="do not write tendon length columns",
    )
    r = parser.add_argument_group("real-world effects (beyond PCC)")
    r.add_argument(
        "--board-twist",
        type=finite_float("deg"),
        nargs="+",
        metavar="DEG",
        default=None,
        help="undeclared board twist of each IMU about the backbone, deg (one value per IMU)",
    )
    r.add_argument(
        "--twist-max",
        type=nonneg_float("deg"),
        metavar="DEG",
        default=None,
        help="random undeclared board twists, uniform in +/- DEG (unless --board-twist)",
    )
    r.add_argument(
        "--torsion",
        type=nonneg_float("deg"),
        metavar="DEG",
        default=None,
        help="bound of each segment's smooth time-varying torsion, deg",
    )
    r.add_argument(
        "--heading-disturbance",
        type=nonneg_float("deg"),
        metavar="DEG",
        default=None,
        help="bound of a smooth heading disturbance common to all IMUs, deg",
    )
    r.add_argument(
        "--imu-skew",
        type=nonneg_float("s"),
        metavar="S",
        default=None,
        help="delay between reading one IMU and the next within a frame, s",
    )
    r.add_argument(
        "--calibration-bends",
        type=finite_float("deg"),
        nargs="*",
        metavar="PLANE_DEG",
        default=None,
        help="calibration bend windows after the straight one, one per bending-plane azimuth "
        "(e.g. 0 90), declared in the meta's calibration.bends",
    )
    r.add_argument(
        "--bend-duration",
        type=positive_float("s"),
        metavar="S",
        default=None,
        help="length of each bend window",
    )
    r.add_argument(
        "--bend-amplitude",
        type=nonneg_float("deg"),
        metavar="DEG",
        default=None,
        help="largest bending angle of the calibration bends, deg",
    )
    r.add_argument(
        "--shortening",
        type=nonneg_float("1/rad"),
        metavar="FRACTION_PER_RAD",
        default=None,
        help="axial compliance: fraction of a segment's length lost per rad of its bending",
    )
    r.add_argument(
        "--tendon-stretch",
        type=nonneg_float("m/rad"),
        metavar="M_PER_RAD",
        default=None,
        help="stretch of a loaded tendon, m per rad of bending towards it",
    )
    r.add_argument(
        "--mocap-until",
        type=nonneg_float("s"),
        metavar="S",
        default=None,
        help="declare calibration.mocap_until: motion capture may calibrate the mountings",
    )
    g.add_argument("--seed", type=int_at_least(0), default=None, help="random seed (integer >= 0)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Build the scenario of parsed ``pcc simulate`` options (see :func:`add_scenario_arguments`).

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    Scenario
        The preset (``--scenario``, default ``seed-static``) with the given options replaced.

    Raises
    ------
    ScenarioError
        For inconsistent options (e.g. a jump on an IMU that does not exist).
    """
    base = SCENARIOS[getattr(args, "scenario", None) or _DEFAULT_PRESET]

    def get(name: str) -> Any:
        return getattr(args, name, None)

    changes: dict[str, Any] = {}
    simple = {
        "name": "name",
        "rate": "rate_hz",
        "duration": "duration",
        "straight_until": "straight_until",
        "motion": "motion",
        "hold": "hold",
        "transition": "transition",
        "max_bend": "max_bend_deg",
        "bandwidth": "motion_bandwidth_hz",
        "drift_rate": "drift_rate_deg_per_min",
        "drift_walk": "drift_walk_deg_per_sqrt_min",
        "random_jumps": "random_jumps",
        "jump_deg": "jump_deg",
        "noise": "noise_deg",
        "raw": "raw",
        "mocap": "mocap",
        "occlusion": "mocap_occlusion",
        "tendons": "tendons",
        "seed": "seed",
        "twist_max": "board_twist_max_deg",
        "torsion": "torsion_deg",
        "heading_disturbance": "heading_disturbance_deg",
        "imu_skew": "imu_skew",
        "bend_duration": "bend_duration",
        "bend_amplitude": "bend_amplitude_deg",
        "mocap_until": "mocap_until",
        "shortening": "shortening_per_rad",
        "tendon_stretch": "tendon_stretch_per_rad",
    }
    for arg, key in simple.items():
        if get(arg) is not None:
            changes[key] = get(arg)
    n = base.n_segments if get("segments") is None else get("segments")
    if n != base.n_segments:
        changes["n_segments"] = n
        if base.lengths is not None:
            changes["lengths"] = (sum(base.lengths) / n,) * n
        for key in ("imu_s", "imu_mount_wxyz", "poses"):
            value = getattr(base, key)
            if value is not None and (
                len(value) != n if key != "poses" else len(value[0]) != 2 * n
            ):
                changes[key] = None
        changes["jumps"] = tuple(j for j in base.jumps if j.imu <= n)
    if get("length") is not None:
        changes["lengths"] = (get("length") / n,) * n
    if get("base_wxyz") is not None:
        changes["base_orientation_wxyz"] = tuple(get("base_wxyz"))
    if get("imu_s") is not None:
        s = tuple(get("imu_s"))
        if len(s) == 1:
            s = s * n
        if len(s) != n:
            raise ScenarioError(f"--imu-s needs 1 or {n} values, got {len(s)}")
        changes["imu_s"] = s
    if get("board_twist") is not None:
        if len(get("board_twist")) != n:
            raise ScenarioError(f"--board-twist needs {n} values (one per IMU)")
        changes["board_twist_deg"] = tuple(get("board_twist"))
    elif n != base.n_segments and base.board_twist_deg is not None:
        changes["board_twist_deg"] = None
    if get("calibration_bends") is not None:
        changes["calibration_bend_planes_deg"] = tuple(get("calibration_bends"))
    if get("no_jumps"):
        changes["jumps"] = ()
    if get("jump") is not None:
        jumps = []
        for t, imu, deg in get("jump"):
            if imu != int(imu):
                raise ScenarioError(f"--jump {t:g} {imu:g} {deg:g}: IMU must be an integer index")
            jumps.append(DriftJump(t=float(t), imu=int(imu), angle_deg=float(deg)))
        changes["jumps"] = tuple(jumps)
    return replace(base, **changes)
