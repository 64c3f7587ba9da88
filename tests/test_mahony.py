"""Mahony filter on the simulator's raw signals, including a magnetometer loss."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pcc_estimation import kinematics as k
from pcc_estimation.mahony import mahony
from pcc_estimation.simulate import SCENARIOS, DriftJump, simulate_recording


def _angle_deg(Ra, Rb):
    return np.degrees(np.linalg.norm(k.log_so3(np.swapaxes(Ra, -1, -2) @ Rb), axis=-1))


def test_tracks_truth_and_drifts_about_gravity_without_magnetometer():
    sc = replace(
        SCENARIOS["seed-dynamic"],
        duration=60.0,
        rate_hz=100.0,
        raw=True,
        jumps=(DriftJump(40.0, 1, 25.0),),
        gyro_bias=0.01,
        seed=9,
    )
    sc = replace(sc, mag_dropout=10.0)  # magnetometer lost 30..40 s on IMU 1
    rec = simulate_recording(sc)
    f = rec.frames
    truth = k.imu_orientations(rec.gt_q(), rec.robot.R_W_0, rec.robot.imu_s, rec.robot.R_mount)
    for i in (1, 2):
        gyro, acc, mag = (f[[f"imu{i}_{s}{a}" for a in "xyz"]].to_numpy() for s in "gam")
        R = mahony(rec.t, gyro, acc, mag)
        err = _angle_deg(truth[:, i - 1], R)
        settled = (rec.t > 5) & (rec.t < 29)
        assert np.median(err[settled]) < 2.0
        if i == 1:
            lost = (rec.t > 35) & (rec.t < 40)
            # without the field only the heading wanders: tilt stays right
            up_true = truth[lost, 0, 2, :]
            up_est = R[lost, 2, :]
            tilt = np.degrees(np.arccos(np.clip((up_true * up_est).sum(axis=1), -1, 1)))
            assert np.median(tilt) < 2.0
            assert np.median(err[lost]) > np.median(err[settled])
            back = rec.t > 50
            assert np.median(err[back]) < 2.0  # the field returns and pulls the heading back
