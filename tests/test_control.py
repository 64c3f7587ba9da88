"""Tendon-space shape control (seed eq. 11) on the simulated plant."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.control import (
    DEFAULT_TENDON_RADIUS,
    ControllerParams,
    TendonMap,
    control_step,
)
from pcc_estimation.estimators import make_estimator
from pcc_estimation.model.tendons import routed_tendon_lengths
from pcc_estimation.plant import PlantParams, run_closed_loop
from pcc_estimation.recording import CalibrationSpec, Meta, RobotSpec, SegmentSpec, TendonSpec

ROBOT = RobotSpec((SegmentSpec(0.375),))  # one segment, IMU at the tip (seed section VII)


def test_tendon_map_inverse_and_jacobian(rng):
    robot = RobotSpec((SegmentSpec(0.3), SegmentSpec(0.25)))
    tm = TendonMap.from_robot(robot)
    q = rng.normal(scale=0.4, size=(2, 2))
    np.testing.assert_allclose(tm.q_of(tm.tendon_lengths(q)), q, atol=1e-12)
    J = tm.jacobian()
    dl = rng.normal(scale=1e-3, size=tm.m)
    l0 = tm.tendon_lengths(q)
    np.testing.assert_allclose((tm.q_of(l0 + dl) - tm.q_of(l0)).ravel(), J @ dl, atol=1e-12)


def _tendons(first: int, from_segment: int | None, radius: float = 0.03):
    """Three tendons at 0/120/240 deg, columns ``tendon{first}_length`` on."""
    return tuple(
        TendonSpec(f"tendon{first + j}_length", a, radius, from_segment=from_segment)
        for j, a in enumerate((0.0, 120.0, 240.0))
    )


#: Two segments, motors at the base: segment 2's tendons run through segment 1 too.
ROUTED = RobotSpec(
    (SegmentSpec(0.2, tendons=_tendons(1, None)), SegmentSpec(0.175, tendons=_tendons(4, 1)))
)


def _routing_ignored(robot: RobotSpec) -> RobotSpec:
    """The same tendons, each taken to span only its own segment (one block per segment)."""
    return replace(
        robot,
        segments=tuple(
            replace(s, tendons=tuple(replace(t, from_segment=None) for t in s.tendons))
            for s in robot.segments
        ),
    )


def test_routed_tendon_map_couples_the_segments(rng):
    tm = TendonMap.from_robot(ROUTED)
    assert tm.B.shape == (6, 4)
    # segment 2's tendons bend with segment 1 as much as with segment 2; segment 1's do not
    np.testing.assert_allclose(tm.B[3:, :2], tm.B[3:, 2:])
    np.testing.assert_array_equal(tm.B[:3, 2:], 0.0)
    np.testing.assert_allclose(tm.straight_lengths(), [0.2] * 3 + [0.375] * 3)
    q = rng.normal(scale=0.4, size=(2, 2))
    lengths = tm.tendon_lengths(q)
    # a routed tendon is the sum of what it would be in each segment it passes
    per_segment = TendonMap.from_robot(_routing_ignored(ROUTED))
    seg1_part = per_segment.tendon_lengths(np.stack([q[0], q[0]]))[:3]
    np.testing.assert_allclose(lengths[3:], seg1_part + per_segment.tendon_lengths(q)[3:])
    np.testing.assert_allclose(tm.q_of(lengths), q, atol=1e-12)
    J = tm.jacobian()
    np.testing.assert_allclose(J, np.linalg.pinv(tm.B))
    dl = rng.normal(scale=1e-3, size=tm.m)
    np.testing.assert_allclose(
        (tm.q_of(lengths + dl) - tm.q_of(lengths)).ravel(), J @ dl, atol=1e-12
    )


def test_segment_declaring_no_tendons_gets_the_default_three():
    robot = RobotSpec((SegmentSpec(0.2), SegmentSpec(0.175, tendons=_tendons(4, 1, 0.02))))
    tm = TendonMap.from_robot(robot)
    assert tm.layout.spans == ((0, 0),) * 3 + ((0, 1),) * 3
    np.testing.assert_allclose(tm.layout.radius, [DEFAULT_TENDON_RADIUS] * 3 + [0.02] * 3)
    np.testing.assert_allclose(np.degrees(tm.layout.angles[:3]), [0.0, 120.0, 240.0])
    q = np.radians([[20.0, -5.0], [10.0, 30.0]])
    np.testing.assert_allclose(tm.q_of(tm.tendon_lengths(q)), q, atol=1e-12)


ROUTED_HOLD = 6.0


def _routed_run(targets_deg, tendon_model: TendonMap, estimator=None):
    """The routed plant under eq. 11 with the controller believing ``tendon_model``: one target
    (seg1 dx, seg2 dx, deg) every ROUTED_HOLD s after the straight window, a fixed number of
    steps; per target, the steady |error| of each segment (median of its last 2 s, deg)."""
    targets = [
        (2.0 + k * ROUTED_HOLD, np.radians([[a, 0.0], [b, 0.0]]))
        for k, (a, b) in enumerate(targets_deg)
    ]
    duration = 2.0 + ROUTED_HOLD * len(targets)
    res = run_closed_loop(
        ROUTED, targets, duration, estimator, plant=PlantParams(seed=3), tendon_model=tendon_model
    )
    err = res.bending_error_deg()
    steady = []
    for t0, _ in targets:
        sel = (res.t > t0 + ROUTED_HOLD - 2.0) & (res.t <= t0 + ROUTED_HOLD)
        steady.append(np.median(err[sel], axis=0))
    return res, np.array(steady)


def test_routed_arm_needs_the_coupled_map():
    """Open loop on f(l): segment 2 alone, then segment 1 alone. Routing ignored, commanding
    segment 2 alone comes out right (segment 1's tendons stay straight, and segment 2's change
    as they would through segment 2 only), but commanding segment 1 leaves segment 2's tendons
    at their straight length, which now bends segment 2 back by as much (measured: 30.0 deg
    off; the coupled map 0.002 deg)."""
    _, coupled = _routed_run([(0.0, 30.0), (30.0, 0.0)], TendonMap.from_robot(ROUTED))
    _, blocks = _routed_run(
        [(0.0, 30.0), (30.0, 0.0)], TendonMap.from_robot(_routing_ignored(ROUTED))
    )
    assert np.all(coupled < 0.05)
    assert np.all(blocks[0] < 0.05)  # segment 2 alone: the same
    assert blocks[1][0] < 0.05 and 29.0 < blocks[1][1] < 31.0


def test_closing_the_loop_hides_the_ignored_routing_only_at_steady_state():
    """On the smoother's estimates both maps reach segment 1's target, but with the routing
    ignored segment 2 swings away on the way (measured: 16.7 deg at most, coupled 0.4)."""
    peaks = {}
    for label, robot in (("coupled", ROUTED), ("blocks", _routing_ignored(ROUTED))):
        est = make_estimator("smoother")
        res, steady = _routed_run([(30.0, 0.0)], TendonMap.from_robot(robot), est)
        assert np.all(steady < 1.0), label
        peaks[label] = np.degrees(np.linalg.norm(res.q_true[:, 1], axis=-1)).max()
    assert peaks["coupled"] < 2.0 and peaks["blocks"] > 10.0


def test_control_step_limits():
    tm = TendonMap.from_robot(ROBOT)
    lengths = tm.tendon_lengths(np.zeros((1, 2)))
    p = ControllerParams(max_rate=0.01, min_length=0.37, max_length=0.38)
    new = control_step(tm, np.array([[2.0, 0.0]]), np.zeros((1, 2)), lengths, 1.0, p)
    assert np.all(np.abs(new - lengths) <= 0.01 + 1e-12)
    assert np.all((new >= 0.37) & (new <= 0.38))


TARGETS_DEG = [10.0, 20.0, 30.0, 37.0, 45.0, 55.0]
HOLD = 8.0


def _targets():
    return [(2.0 + k * HOLD, np.array([[math.radians(a), 0.0]])) for k, a in enumerate(TARGETS_DEG)]


def _held_error(res) -> float:
    """Worst |bending error| over the last 3 s of every hold, deg."""
    err = np.abs(res.bending_error_deg()[:, 0])
    worst = 0.0
    for k in range(len(TARGETS_DEG)):
        end = 2.0 + (k + 1) * HOLD
        sel = (res.t > end - 3.0) & (res.t <= end)
        worst = max(worst, float(np.median(err[sel])))
    return worst


@pytest.fixture(scope="module")
def runs():
    plant = PlantParams(
        drift_rate_deg_per_min=1.0,
        jump_deg=20.0,
        jump_at=10.0,
        load_q=(math.radians(6.0), 0.0),
        load_from=2.0,
        seed=3,
    )
    duration = 2.0 + HOLD * len(TARGETS_DEG)
    out = {}
    for label, est in (
        ("open-loop", None),
        ("smoother", make_estimator("smoother")),
        ("baseline", make_estimator("baseline")),
    ):
        out[label] = run_closed_loop(ROBOT, _targets(), duration, est, plant=plant)
    return out


def test_closed_loop_on_smoother_holds_targets(runs):
    assert _held_error(runs["smoother"]) < 1.0


def test_open_loop_does_not_reject_the_load(runs):
    assert _held_error(runs["open-loop"]) > 3.0


def test_closed_loop_on_baseline_suffers_the_drift(runs):
    assert _held_error(runs["baseline"]) > 1.0


def _steady(out: str) -> float:
    return float(out.split("steady error ")[1].split()[0])


@pytest.mark.parametrize(("estimator", "closes"), [("smoother", True), ("open-loop", False)])
def test_pcc_control_through_the_drivers(tmp_path, capsys, estimator, closes):
    """Real time: emulated IMU board and Dynamixel bus on ptys, the real drivers, a load.

    At 10 Hz, not the default 20: the loop closes in real time, and on a loaded machine the
    smoother at 20 Hz (and its catch-up of the calibration window just when the target starts)
    can fall behind by up to a second, which delays the feedback enough to make the loop ring
    (measured: steady error 0.7-16 deg with two CPU hogs on two cores, 0.2-0.4 deg at 10 Hz)."""
    from pcc_estimation.cli import main
    from pcc_estimation.recording import read_recording

    rec_dir = tmp_path / "ctl"
    argv = [
        "control",
        "--sim",
        "--target",
        "30",
        "0",
        "--hold",
        "4",
        "--rate",
        "10",
        "--load",
        "6",
        "--estimator",
        estimator,
        "--record",
        str(rec_dir),
    ]
    assert main(argv) == 0
    steady = _steady(capsys.readouterr().out)
    assert (steady < 1.0) if closes else (steady > 3.0)
    rec = read_recording(rec_dir)
    assert rec.has("tendon1_length", "tendon3_length", "target_seg1_dx")
    assert rec.has("gt_seg1_dx", "gt_imu1_drift") and not (rec_dir / "truth.csv").exists()
    # the plant's truth is in frames.csv: pcc evaluate reads it
    assert main(["evaluate", str(rec_dir), str(rec_dir / "estimates.csv")]) == 0
    tip = float(capsys.readouterr().out.split("tip_err_pct ")[1].split()[0])
    assert 0.0 < tip < 1.0


def test_pcc_control_in_process_records_everything(tmp_path, capsys):
    from pcc_estimation.cli import main
    from pcc_estimation.recording import read_recording

    rec_dir = tmp_path / "ctl"
    argv = [
        "control",
        "--sim",
        "--in-process",
        "--target",
        "30",
        "0",
        "--hold",
        "5",
        "--load",
        "6",
        "--record",
        str(rec_dir),
    ]
    assert main(argv) == 0
    assert _steady(capsys.readouterr().out) < 1.0
    rec = read_recording(rec_dir)
    assert rec.has("tendon3_length", "target_seg1_dx", "gt_seg1_dx", "gt_imu1_drift")
    assert main(["control", "--target", "30", "0", "--record", str(tmp_path / "x")]) == 2


def test_pcc_control_duration_is_the_run_time(tmp_path, capsys):
    """--duration as in pcc live: the whole run, the targets it leaves no time for not driven."""
    from pcc_estimation.cli import main

    rec_dir = tmp_path / "ctl"
    argv = ["control", "--sim", "--in-process", "--target", "30", "0", "20", "0", "40", "0"]
    argv += ["--hold", "4", "--estimator", "closed-form", "--record", str(rec_dir)]
    assert main([*argv, "--duration", "7.5"]) == 0
    cap = capsys.readouterr()
    assert "ends before target 3 starts (t = 10 s): 1 target(s) not driven" in cap.err
    lines = [line for line in cap.out.splitlines() if line.startswith("target ")]
    assert len(lines) == 2 and "steady error none (cut short by --duration)" in lines[1]
    assert _steady(lines[0]) < 1.0
    t = pd.read_csv(rec_dir / "frames.csv")["t"]
    assert t.iloc[-1] == pytest.approx(7.5)
    assert main([*argv, "--duration", "1.5", "--force"]) == 2
    assert "ends within the straight calibration window" in capsys.readouterr().err


def _routed_meta(tmp_path) -> str:
    """ROUTED as a meta.json for ``pcc control --meta``."""
    path = tmp_path / "routed.json"
    meta = Meta(20.0, ROUTED, CalibrationSpec(straight_until=2.0), name="routed")
    path.write_text(json.dumps(meta.to_dict()))
    return str(path)


def test_pcc_control_in_process_on_a_routed_meta(tmp_path, capsys):
    """Segment 1 alone on the routed arm (what ignoring the routing gets wrong); the recording
    keeps the routing, so reprocessing it reads the tendons as routed."""
    from pcc_estimation.cli import main
    from pcc_estimation.recording import read_recording

    rec_dir = tmp_path / "ctl"
    argv = ["control", "--sim", "--in-process", "--meta", _routed_meta(tmp_path)]
    argv += ["--target", "30", "0", "0", "0", "--hold", "5", "--record", str(rec_dir)]
    assert main(argv) == 0
    assert _steady(capsys.readouterr().out) < 1.0
    rec = read_recording(rec_dir)
    assert rec.meta.robot.tendon_spans == ((0, 0),) * 3 + ((0, 1),) * 3
    q2 = np.hypot(rec.frames["gt_seg2_dx"], rec.frames["gt_seg2_dy"])
    assert np.degrees(q2.max()) < 2.0  # segment 2 is not pushed on the way
    # settled, the arm's q is what the routed tendons make it, up to the plant's lag behind the
    # commands' jitter on noisy estimates (measured 2.5e-5 m; 2e-4 m is 0.4 deg at r = 0.03 m)
    last = rec.frames.iloc[-1]
    q = np.array([[last[f"gt_seg{i}_dx"], last[f"gt_seg{i}_dy"]] for i in (1, 2)])
    tendons = ROUTED.tendons
    expected = routed_tendon_lengths(
        q,
        ROUTED.lengths,
        ROUTED.tendon_spans,
        [t.radius for t in tendons],
        np.radians([t.angle_deg for t in tendons]),
    )
    np.testing.assert_allclose(last[[t.column for t in tendons]], expected, atol=2e-4)
    assert main([*argv, "--force", "--segments", "2"]) == 2
    assert "drop --segments/--length" in capsys.readouterr().err


def test_pcc_control_meta_columns_must_be_the_motors(tmp_path, capsys):
    from pcc_estimation.cli import main

    seg2 = replace(ROUTED.segments[1], tendons=_tendons(7, 1))
    robot = replace(ROUTED, segments=(ROUTED.segments[0], seg2))
    path = tmp_path / "meta.json"
    path.write_text(json.dumps(Meta(20.0, robot, CalibrationSpec(2.0)).to_dict()))
    argv = ["control", "--sim", "--meta", str(path), "--target", "30", "0", "0", "0"]
    assert main([*argv, "--record", str(tmp_path / "x")]) == 2
    assert "segment 2 declares tendon 'tendon7_length' where" in capsys.readouterr().err


def test_pcc_control_through_the_drivers_on_a_routed_meta(tmp_path, capsys):
    """Real time through the emulated motors, as test_pcc_control_through_the_drivers, open
    loop (what is checked is the motors' straight lengths and soft limits, not an estimator).
    60 deg in both segments takes segment 2's tendons 120 deg of travel at their radius: beyond
    a single segment's soft limit (90 deg), within the routed span's (2 x 90)."""
    from pcc_estimation.cli import main
    from pcc_estimation.recording import read_recording

    rec_dir = tmp_path / "ctl"
    argv = ["control", "--sim", "--meta", _routed_meta(tmp_path), "--estimator", "open-loop"]
    argv += ["--target", "60", "0", "60", "0", "--hold", "4", "--rate", "10"]
    assert main([*argv, "--record", str(rec_dir)]) == 0
    assert _steady(capsys.readouterr().out) < 0.5
    assert read_recording(rec_dir).has("gt_seg2_dx", "target_seg2_dx")
