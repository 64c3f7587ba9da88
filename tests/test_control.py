"""Tendon-space shape control (seed eq. 11) on the simulated plant."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.control import ControllerParams, TendonMap, control_step
from pcc_estimation.estimators import make_estimator
from pcc_estimation.plant import PlantParams, run_closed_loop
from pcc_estimation.recording import RobotSpec, SegmentSpec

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
    assert rec.has("tendon1_length", "tendon3_length")
    truth = pd.read_csv(rec_dir / "truth.csv")
    assert {"gt_seg1_dx", "gt_imu1_drift", "target_seg1_dx"} <= set(truth.columns)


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
