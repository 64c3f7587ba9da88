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

Tendons, wire encoders and length sensors (``tendons=True``, ``length_sensors=True``)
    Per segment one tendon per angle of ``tendon_angles_deg`` (default 0, 120 and 240 deg) at
    radius ``tendon_radius``, then (``length_sensors``) one length sensor along the backbone
    (radius 0), in columns ``tendon{j}_length`` (j = 1..m, segment by segment), declared in the
    meta. With ``tendon_routing="base"`` (the default, as on the seed's robot, motors at the
    base) every one starts at the root of segment 1 (declared ``from_segment: 1`` from segment 2
    on) and its length sums over the segments it passes, ``l_j = sum_{k=a..i} (L_k(t) - r (dx_k
    cos psi_j + dy_k sin psi_j))``; with ``"segment"`` it spans its own segment only. A sensor
    reads ``m_j = g_j l_j + c_j`` plus white noise (std ``tendon_noise``), with a gain uniform in
    ``encoder_gain_range`` and an offset of std ``encoder_offset`` per reading, neither declared
    (``extra.simulation.encoders`` holds them; :func:`encoder_truth`).

Extension, axial compliance and tendon stretch (beyond PCC's fixed lengths)
    Pressure extends a segment by ``e_i(t)`` (``extension_range``: zero through the calibration
    windows, then per held pose or smoothly, independent of the bend) and the tendon tension
    that holds a bend shortens it: ``L_i(t) = L_i (1 + e_i(t) - shortening_per_rad |q_i|)``
    (``gt_seg{i}_length`` whenever it varies; positions, motion capture and accelerometers
    follow it). A loaded tendon stretches, so what its motor reels out reads shorter than its
    path: ``tendon_stretch_per_rad max(0, sum_k (dx_k cos psi_j + dy_k sin psi_j))`` less (m per
    rad of bending towards it over the segments it passes).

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

Modules: :mod:`.scenario` (:class:`Scenario`, each setting declared once), :mod:`.presets`
(``SCENARIOS``), :mod:`.motion` (poses, random and dynamic motion, bends, extension),
:mod:`.sensors` (drift, IMU reports, raw signals, motion capture), :mod:`.readings` (tendons,
encoders, length sensors), :mod:`.simulation` (:func:`simulate` and the writers) and
:mod:`.options` (the ``pcc simulate`` options, made from the declarations),
:mod:`.from_mocap` (IMU reports made from a motion-capture recording's rigid bodies, ``pcc simulate
--from-mocap``) and :mod:`.straight_window` (its straight window, given or found);
:mod:`.length_settings` declares the tendon and length settings of :class:`Scenario`.
"""

from __future__ import annotations

from ..model.tendons import DEFAULT_TENDON_ANGLES_DEG as TENDON_ANGLES_DEG
from .from_mocap import FromMocap, imus_from_mocap
from .motion import table_one_poses
from .options import (
    add_scenario_arguments,
    from_mocap_settings,
    resize_scenario,
    scenario_from_args,
)
from .presets import SCENARIOS
from .readings import encoder_truth
from .scenario import DEFAULT_TOTAL_LENGTH, MOTIONS, DriftJump, Scenario, ScenarioError
from .sensors import (
    GRAVITY,
    MAG_FIELD_UT,
    MAG_INCLINATION_DEG,
    MOCAP_POS_NOISE,
    MOCAP_ROT_NOISE_DEG,
)
from .simulation import simulate, simulate_recording, write_simulation
from .straight_window import StraightWindow, StraightWindowError

__all__ = [
    "resize_scenario",
    "ScenarioError",
    "MOTIONS",
    "GRAVITY",
    "MAG_FIELD_UT",
    "MAG_INCLINATION_DEG",
    "DEFAULT_TOTAL_LENGTH",
    "MOCAP_POS_NOISE",
    "MOCAP_ROT_NOISE_DEG",
    "TENDON_ANGLES_DEG",
    "DriftJump",
    "Scenario",
    "SCENARIOS",
    "table_one_poses",
    "encoder_truth",
    "simulate",
    "simulate_recording",
    "write_simulation",
    "add_scenario_arguments",
    "scenario_from_args",
    "from_mocap_settings",
    "FromMocap",
    "imus_from_mocap",
    "StraightWindow",
    "StraightWindowError",
]
