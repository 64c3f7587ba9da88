"""What one simulated recording is: :class:`Scenario`, its settings declared once each.

Every field of :class:`Scenario` is declared with :func:`setting`, beside the field: its default,
unit, type, description, valid range and command-line option. The range drives the checks of
``Scenario.__post_init__`` (a short tail checks what is not a plain range: lengths per segment,
jumps, quaternions), the option drives ``pcc simulate``'s argparse options
(:mod:`pcc_estimation.simulate.options`), and the descriptions are the class docstring's
``Attributes``; so a setting is written in one place. The tendon and length-sensing settings
are declared the same way in :class:`~pcc_estimation.simulate.length_settings.LengthSettings`,
Scenario's base.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..argtypes import int_at_least, number
from ..recording import BendWindow
from .length_settings import TENDON_ROUTINGS, LengthSettings
from .settings import (
    EFFECTS_GROUP,
    SCENARIO_GROUP,
    ScenarioError,
    SettingSpec,
    check_range,
    flag,
    setting,
    specs_of,
    write_attributes_doc,
)

__all__ = [
    "DEFAULT_TOTAL_LENGTH",
    "EFFECTS_GROUP",
    "MOTIONS",
    "SCENARIO_GROUP",
    "TENDON_ROUTINGS",
    "DriftJump",
    "Scenario",
    "ScenarioError",
    "SettingSpec",
    "flag",
    "setting",
    "setting_specs",
]

Array = NDArray[np.float64]

MOTIONS = ("static", "dynamic", "random")
DEFAULT_TOTAL_LENGTH = 0.75  # m


def setting_specs() -> dict[str, SettingSpec]:
    """Every :class:`Scenario` field's declaration, in field order.

    Returns
    -------
    dict of str to SettingSpec
    """
    return specs_of(Scenario)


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


_HELP_MOTION = (
    "static: held poses (Table-I sweep); dynamic: smooth random motion; "
    "random: i.i.d. random held poses"
)


@dataclass(frozen=True)
class Scenario(LengthSettings):
    # The docstring is written from the declarations (write_attributes_doc at the end); the
    # tendon and length-sensing fields are declared in LengthSettings (first in field order).
    name: str = setting(
        "sim",
        kind="str",
        doc="Recording name (meta ``name``).",
        cli=flag("--name", "recording name (default: the preset's)"),
    )
    n_segments: int = setting(2, kind="int", doc="Number of segments and IMUs.")
    lengths: tuple[float, ...] | None = setting(
        None,
        "m",
        kind="tuple of float, optional",
        doc="Segment lengths, m; default ``0.75 m`` split equally.",
    )
    rate_hz: float = setting(
        20.0,
        "Hz",
        kind="float",
        doc="Frame rate, Hz.",
        check=">",
        cli=flag("--rate", "frame rate, Hz", "HZ"),
    )
    duration: float = setting(
        60.0,
        "s",
        kind="float",
        check="finite",
        doc="Length of the recording including the calibration window, s. Frames are at\n"
        "``t = k / rate_hz``, ``k = 0 .. round(duration * rate_hz)``.",
        # The option refuses <= 0 at once; the field's own check is duration > straight_until.
        cli=flag(
            "--duration", "recording length including the calibration window, s", "S", type=">"
        ),
    )
    straight_until: float = setting(
        2.0,
        "s",
        kind="float",
        check=">=",
        doc="End of the straight, drift-free calibration window (``t <= straight_until``), s.",
        cli=flag("--straight-until", "end of the straight, drift-free calibration window, s", "S"),
    )
    motion: str = setting(
        "static",
        kind='{"static", "dynamic", "random"}',
        doc="Held poses with smooth transitions, smooth band-limited random motion, or i.i.d.\n"
        "random held poses.",
        cli=flag("--motion", _HELP_MOTION, choices=MOTIONS),
    )
    poses: tuple[tuple[float, ...], ...] | None = setting(
        None,
        "rad",
        kind="tuple of tuple of float, optional",
        doc='``"static"`` poses, each flat ``(dx1, dy1, dx2, dy2, ...)``, rad; default the '
        "Table-I-like\nsweep, every segment bent by -30..30 deg in 7.5 deg steps in its x-z "
        "plane.",
    )
    hold: float = setting(
        10.0,
        "s",
        kind="float",
        check=">=",
        doc="Time each static/random pose is held, s.",
        cli=flag("--hold", "time per held pose, s", "S"),
    )
    transition: float = setting(
        2.0,
        "s",
        kind="float",
        check=">=",
        doc="Min-jerk transition into each pose (and the dynamic ramp-in), s.",
        cli=flag("--transition", "smooth transition between poses (and dynamic ramp-in), s", "S"),
    )
    max_bend_deg: float = setting(
        40.0,
        "deg",
        kind="float",
        check=">",
        doc="Largest bending angle ``|q_i|`` per segment of random and dynamic motion, deg.",
        cli=flag(
            "--max-bend", "largest bending angle per segment of random/dynamic motion, deg", "DEG"
        ),
    )
    motion_bandwidth_hz: float = setting(
        0.2,
        "Hz",
        kind="float",
        check=">",
        doc="Highest frequency of the dynamic motion, Hz.",
        cli=flag("--bandwidth", "highest frequency of dynamic motion, Hz", "HZ"),
    )
    base_orientation_wxyz: tuple[float, float, float, float] = setting(
        (1.0, 0.0, 0.0, 0.0),
        kind="tuple of 4 float",
        doc="``R_W_0`` as a quaternion (normalised).",
        cli=flag(
            "--base-wxyz",
            "base orientation R_W_0 as a quaternion (w, x, y, z)",
            ("W", "X", "Y", "Z"),
            type="finite",
            nargs=4,
        ),
    )
    imu_s: tuple[float, ...] | None = setting(
        None,
        kind="tuple of float, optional",
        doc="IMU arc fraction per segment, in (0, 1]; default 1.",
    )
    imu_mount_wxyz: tuple[tuple[float, float, float, float], ...] | None = setting(
        None,
        kind="tuple of 4-tuples, optional",
        doc="``R_mount_i = R_Si_imu`` per IMU (normalised); default identity.",
    )
    drift_rate_deg_per_min: float = setting(
        1.0,
        "deg/min",
        kind="float",
        check=">=",
        doc="Magnitude of every IMU's linear drift ramp, deg/min (random sign per IMU).",
        cli=flag(
            "--drift-rate",
            "magnitude of each IMU's linear drift ramp, deg/min (random sign per IMU)",
            "DEG_PER_MIN",
        ),
    )
    drift_walk_deg_per_sqrt_min: float = setting(
        0.2,
        "deg/sqrt(min)",
        kind="float",
        check=">=",
        doc="Random-walk intensity of the drift, deg/sqrt(min).",
        cli=flag(
            "--drift-walk", "random-walk intensity of the drift, deg/sqrt(min)", "DEG_PER_SQRT_MIN"
        ),
    )
    jumps: tuple[DriftJump, ...] = setting(
        (), kind="tuple of DriftJump", doc="Scripted drift jumps."
    )
    random_jumps: int = setting(
        0,
        kind="int",
        doc="Additional jumps at uniform random times after the calibration window, on random "
        "IMUs.",
        cli=flag(
            "--random-jumps",
            "number of extra jumps at random times and IMUs after calibration",
            "N",
            type=int_at_least(0),
        ),
    )
    jump_deg: float = setting(
        25.0,
        "deg",
        kind="float",
        check=">=",
        doc="Magnitude of random jumps, deg (random sign).",
        cli=flag("--jump-deg", "magnitude of random jumps, deg (random sign)", "DEG"),
    )
    noise_deg: float = setting(
        0.3,
        "deg",
        kind="float",
        check=">=",
        doc="Std per axis of the rotation-vector noise of the IMU reports, deg.",
        cli=flag("--noise", "orientation noise of the IMU reports, deg std per axis", "DEG"),
    )
    flip_quat_signs: bool = setting(
        True,
        kind="bool",
        doc="Give every reported IMU quaternion a random sign (readers must handle both "
        "hemispheres).",
    )
    raw: bool = setting(
        False,
        kind="bool",
        doc="Also write raw gyro, accelerometer and magnetometer columns.",
        cli=flag(
            "--raw",
            "also write raw gyro (rad/s), accelerometer (m/s^2) and magnetometer (uT) columns",
            action="store_const",
            const=True,
        ),
    )
    gyro_noise: float = setting(
        0.005, kind="float", check=">=", doc="Gyro white-noise std per axis, rad/s."
    )
    gyro_bias: float = setting(
        0.003,
        kind="float",
        check=">=",
        doc="Std per axis of the constant gyro bias of every IMU, rad/s.",
    )
    accel_noise: float = setting(
        0.05, kind="float", check=">=", doc="Accelerometer white-noise std per axis, m/s^2."
    )
    mag_noise: float = setting(
        0.5, kind="float", check=">=", doc="Magnetometer white-noise std per axis, uT."
    )
    mag_dropout: float = setting(
        1.0,
        kind="float",
        check=">=",
        doc="Magnetometer loss (cells 0.0) during this many seconds before every jump, s.",
    )
    mocap: bool = setting(
        True,
        kind="bool",
        doc="Write motion-capture poses ``mc_base`` and ``mc_seg{i}``.",
        cli=flag(
            "--no-mocap",
            "do not write motion-capture columns",
            dest="mocap",
            action="store_const",
            const=False,
        ),
    )
    mocap_occlusion: float = setting(
        0.0,
        kind="float",
        doc="Fraction of frames blanked (NaN) per mocap body, in [0, 1).",
        cli=flag(
            "--occlusion",
            "fraction of motion-capture frames blanked per body, in [0, 1)",
            "FRACTION",
            type=number(ge=0, lt=1),
        ),
    )
    board_twist_deg: tuple[float, ...] | None = setting(
        None,
        "deg",
        kind="tuple of float, optional",
        doc="Undeclared board twist ``psi_i`` of every IMU about the backbone, deg: the true "
        "mounting\nis ``Exp(psi_i e_z) R_mount_i`` while the meta declares ``R_mount_i``\n"
        '(conventions.md, "Board twist"). Default: uniform in ``+/- board_twist_max_deg``.',
    )
    board_twist_max_deg: float = setting(
        0.0,
        "deg",
        kind="float",
        check=">=",
        doc="Bound of the random board twists when ``board_twist_deg`` is not given, deg.",
        cli=flag(
            "--twist-max",
            "random undeclared board twists, uniform in +/- DEG (unless --board-twist)",
            "DEG",
        ),
        group=EFFECTS_GROUP,
    )
    torsion_deg: float = setting(
        0.0,
        "deg",
        kind="float",
        check=">=",
        doc="Bound of each segment's time-varying torsion ``tau_i(t)``, deg (smooth "
        "band-limited,\nzero until the main motion starts, ramped in).",
        cli=flag("--torsion", "bound of each segment's smooth time-varying torsion, deg", "DEG"),
        group=EFFECTS_GROUP,
    )
    torsion_bandwidth_hz: float = setting(
        0.1, kind="float", check=">", doc="Highest frequency of the torsion, Hz."
    )
    heading_disturbance_deg: float = setting(
        0.0,
        "deg",
        kind="float",
        check=">=",
        doc="Bound of a heading disturbance ``h(t)`` common to every IMU (a magnetic "
        "disturbance that\nmoves all fused headings together), deg; smooth, zero until the "
        "main motion starts.",
        cli=flag(
            "--heading-disturbance",
            "bound of a smooth heading disturbance common to all IMUs, deg",
            "DEG",
        ),
        group=EFFECTS_GROUP,
    )
    heading_bandwidth_hz: float = setting(
        0.05, kind="float", check=">", doc="Highest frequency of the heading disturbance, Hz."
    )
    imu_skew: float = setting(
        0.0,
        "s",
        kind="float",
        check=">=",
        doc="Delay between reading one IMU and the next within a frame, s (a shared I2C bus):\n"
        "IMU i reports the robot at ``t + (i - 1) imu_skew``.",
        cli=flag("--imu-skew", "delay between reading one IMU and the next within a frame, s", "S"),
        group=EFFECTS_GROUP,
    )
    calibration_bend_planes_deg: tuple[float, ...] = setting(
        (),
        "deg",
        kind="tuple of float",
        doc="One calibration bend window per entry after the straight window: every segment "
        "bends in\nthe plane at this azimuth of its own base frame (``bend_amplitude_deg sin(2 "
        "pi u)``, one\ncycle over ``bend_duration``), declared in the meta's "
        "``calibration.bends``.",
        cli=flag(
            "--calibration-bends",
            "calibration bend windows after the straight one, one per bending-plane "
            "azimuth (e.g. 0 90), declared in the meta's calibration.bends",
            "DEG",
            type="finite",
            nargs="*",
        ),
        group=EFFECTS_GROUP,
    )
    bend_duration: float = setting(
        6.0,
        "s",
        kind="float",
        check=">",
        doc="Length of each calibration bend window, s.",
        cli=flag("--bend-duration", "length of each bend window, s", "S"),
        group=EFFECTS_GROUP,
    )
    bend_amplitude_deg: float = setting(
        30.0,
        "deg",
        kind="float",
        check=">=",
        doc="Largest bending angle of the calibration bends, deg.",
        cli=flag("--bend-amplitude", "largest bending angle of the calibration bends, deg", "DEG"),
        group=EFFECTS_GROUP,
    )
    mocap_until: float | None = setting(
        None,
        "s",
        kind="float, optional",
        doc="Declared as the meta's ``calibration.mocap_until`` (needs ``mocap``): up to this "
        "time\ncalibration may use the ``mc_seg{i}`` bodies to solve the mountings.",
        cli=flag(
            "--mocap-until",
            "declare calibration.mocap_until: motion capture may calibrate the mountings",
            "S",
            type=">=",
        ),
        group=EFFECTS_GROUP,
    )
    seed: int = setting(
        0,
        kind="int",
        doc="Seed of ``numpy.random.default_rng``.",
        cli=flag("--seed", "random seed (integer >= 0)", "SEED", type=int_at_least(0)),
    )

    def __post_init__(self) -> None:
        n = self.n_segments
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ScenarioError(f"n_segments must be a positive integer, got {n!r}")
        self._put("n_segments", int(n))
        if self.lengths is not None:
            self._put("lengths", tuple(float(v) for v in self.lengths))
            _finite("lengths", self.lengths)
            if len(self.lengths) != n or any(not v > 0 for v in self.lengths):
                raise ScenarioError(f"lengths must be {n} positive numbers (m), got {self.lengths}")
        for key, spec in setting_specs().items():
            if spec.check is not None:
                check_range(key, getattr(self, key), spec.check)
        if not self.duration > self.straight_until:
            raise ScenarioError(
                f"duration ({self.duration} s) must be longer than straight_until "
                f"({self.straight_until} s)"
            )
        if self.motion not in MOTIONS:
            raise ScenarioError(f"motion must be one of {MOTIONS}, got {self.motion!r}")
        self._check_geometry(n)
        self._check_jumps(n)
        self._check_calibration()
        self._check_lengths()
        if not 0 <= self.mocap_occlusion < 1:
            raise ScenarioError(f"mocap_occlusion must be in [0, 1), got {self.mocap_occlusion!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ScenarioError(f"seed must be an integer, got {self.seed!r}")
        if self.seed < 0:
            raise ScenarioError(f"seed must be >= 0, got {self.seed}")

    def _put(self, name: str, value: Any) -> None:
        # Normalised values (lists to tuples, unit quaternions) on a frozen dataclass.
        object.__setattr__(self, name, value)

    def _check_geometry(self, n: int) -> None:
        """Poses, schedule, base orientation, IMU arc fractions and mountings, board twists."""
        if self.poses is not None:
            self._put("poses", tuple(tuple(float(v) for v in p) for p in self.poses))
            _finite("poses", [v for p in self.poses for v in p])
            if not self.poses or any(len(p) != 2 * n for p in self.poses):
                raise ScenarioError(
                    f"poses must be a non-empty list of flat (dx1, dy1, ...) poses of "
                    f"{2 * n} numbers (rad) for {n} segments"
                )
        if not (self.hold >= 0 and self.transition >= 0 and self.hold + self.transition > 0):
            raise ScenarioError("hold and transition must be >= 0 s and not both zero")
        self._put(
            "base_orientation_wxyz", _unit_quat(self.base_orientation_wxyz, "base_orientation")
        )
        if self.imu_s is not None:
            self._put("imu_s", tuple(float(v) for v in self.imu_s))
            if len(self.imu_s) != n or any(not 0 < v <= 1 for v in self.imu_s):
                raise ScenarioError(f"imu_s must be {n} numbers in (0, 1], got {self.imu_s}")
        if self.imu_mount_wxyz is not None:
            if len(self.imu_mount_wxyz) != n:
                raise ScenarioError(f"imu_mount_wxyz must have {n} quaternions")
            mounts = tuple(
                _unit_quat(m, f"imu_mount_wxyz[{k}]") for k, m in enumerate(self.imu_mount_wxyz)
            )
            self._put("imu_mount_wxyz", mounts)

    def _check_jumps(self, n: int) -> None:
        """Scripted jumps (as DriftJump, on existing IMUs, after calibration), random jumps,
        board twists."""
        jumps = []
        for j in self.jumps:
            j = j if isinstance(j, DriftJump) else DriftJump(*j)
            if not 1 <= j.imu <= n or int(j.imu) != j.imu:
                raise ScenarioError(f"jump {j}: imu must be an integer in 1..{n}")
            if not j.t > self.straight_until:
                raise ScenarioError(
                    f"jump {j}: t must be after the calibration window ({self.straight_until} s)"
                )
            _finite(f"jump {j}", [j.t, j.angle_deg])
            jumps.append(DriftJump(float(j.t), int(j.imu), float(j.angle_deg)))
        self._put("jumps", tuple(jumps))
        if self.random_jumps < 0 or int(self.random_jumps) != self.random_jumps:
            raise ScenarioError(f"random_jumps must be an integer >= 0, got {self.random_jumps!r}")
        self._put("random_jumps", int(self.random_jumps))
        if self.board_twist_deg is not None:
            self._put("board_twist_deg", tuple(float(v) for v in self.board_twist_deg))
            if len(self.board_twist_deg) != n:
                raise ScenarioError(f"board_twist_deg must have {n} values (deg)")
            _finite("board_twist_deg", self.board_twist_deg)

    def _check_calibration(self) -> None:
        """Calibration bends within the recording, and the motion-capture calibration window."""
        planes = tuple(float(v) for v in self.calibration_bend_planes_deg)
        self._put("calibration_bend_planes_deg", planes)
        _finite("calibration_bend_planes_deg", self.calibration_bend_planes_deg)
        if not self.duration > self.motion_start:
            raise ScenarioError(
                f"duration ({self.duration} s) must be longer than the calibration windows "
                f"({self.motion_start} s)"
            )
        if self.mocap_until is not None:
            self._put("mocap_until", float(self.mocap_until))
            _finite("mocap_until", self.mocap_until)
            if not self.mocap:
                raise ScenarioError("mocap_until needs mocap=True (motion-capture columns)")
            if not self.mocap_until > self.straight_until:
                raise ScenarioError(
                    f"mocap_until ({self.mocap_until} s) must be after straight_until "
                    f"({self.straight_until} s)"
                )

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


def _finite(key: str, values: Any) -> None:
    if not np.all(np.isfinite(np.asarray(values, dtype=float))):
        raise ScenarioError(f"{key} must be finite numbers, got {values!r}")


def _unit_quat(q: Any, what: str) -> tuple[float, float, float, float]:
    v = np.asarray(q, dtype=float)
    norm = float(np.linalg.norm(v)) if v.shape == (4,) else 0.0
    if not (norm > 1e-9 and np.isfinite(norm)):
        raise ScenarioError(f"{what} must be a nonzero finite quaternion (w, x, y, z), got {q!r}")
    return tuple(float(x) for x in v / norm)  # type: ignore[return-value]


write_attributes_doc(
    Scenario,
    "Everything that defines one simulated recording (see the package docstring for the "
    "model).\n\n    Per-segment tuples have one entry per segment. Lists are accepted and stored "
    "as tuples.\n    The tendon and length settings (of the base, LengthSettings) come first.",
)
