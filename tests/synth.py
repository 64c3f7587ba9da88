"""A tiny independent synthesiser for estimator tests (no simulator involved).

Builds a recording from given ``q(t)`` and drift ``theta(t)``, straight from the conventions:
``R_report_i = H_i^T Exp(theta_i e_z) R_W_imu_i(q)`` with a random heading reference ``H_i``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pcc_estimation import kinematics as k
from pcc_estimation.recording import CalibrationSpec, Meta, Recording, RobotSpec, SegmentSpec


def make_recording(
    q: np.ndarray,
    drift: np.ndarray,
    *,
    lengths: np.ndarray | None = None,
    R_W_0: np.ndarray | None = None,
    imu_s: np.ndarray | None = None,
    mount_wxyz: np.ndarray | None = None,
    rate_hz: float = 20.0,
    calib_frames: int = 10,
    noise_rad: float = 0.0,
    seed: int = 0,
) -> Recording:
    """Recording: ``calib_frames`` straight drift-free frames, then ``q`` and ``drift``.

    q : (F, n, 2) rad; drift : (F, n) rad (both for the frames after the calibration window).
    """
    rng = np.random.default_rng(seed)
    F, n = q.shape[:2]
    q = np.concatenate([np.zeros((calib_frames, n, 2)), q])
    drift = np.concatenate([np.zeros((calib_frames, n)), drift])
    lengths = np.full(n, 0.75 / n) if lengths is None else np.asarray(lengths)
    R_W_0 = np.eye(3) if R_W_0 is None else np.asarray(R_W_0)
    imu_s = np.ones(n) if imu_s is None else np.asarray(imu_s)
    mount_wxyz = np.tile([1.0, 0, 0, 0], (n, 1)) if mount_wxyz is None else np.asarray(mount_wxyz)
    mount = k.quat_wxyz_to_matrix(mount_wxyz)
    R_imu = k.imu_orientations(q, R_W_0, imu_s, mount)
    H = k.drift_rotation(rng.uniform(-np.pi, np.pi, n))
    noise = k.exp_so3(rng.normal(scale=noise_rad, size=R_imu.shape[:-1]))
    R_rep = np.swapaxes(H, -1, -2) @ k.drift_rotation(drift) @ noise @ R_imu
    quat = k.matrix_to_quat_wxyz(R_rep)
    quat *= rng.choice([-1.0, 1.0], size=quat.shape[:-1])[..., None]  # either hemisphere
    t = np.arange(len(q)) / rate_hz
    cols: dict[str, np.ndarray] = {"t": t}
    for i in range(n):
        for j, c in enumerate("wxyz"):
            cols[f"imu{i + 1}_q{c}"] = quat[:, i, j]
    for i in range(n):
        cols[f"gt_seg{i + 1}_dx"] = q[:, i, 0]
        cols[f"gt_seg{i + 1}_dy"] = q[:, i, 1]
        cols[f"gt_imu{i + 1}_drift"] = drift[:, i]
    segs = tuple(
        SegmentSpec(
            float(lengths[i]), float(imu_s[i]), tuple(mount_wxyz[i] / np.linalg.norm(mount_wxyz[i]))
        )
        for i in range(n)
    )
    base = tuple(k.matrix_to_quat_wxyz(R_W_0))
    meta = Meta(
        rate_hz=rate_hz,
        robot=RobotSpec(segs, base),
        calibration=CalibrationSpec(straight_until=float(t[calib_frames - 1])),
        name="synth",
    )
    return Recording.from_frames(meta, pd.DataFrame(cols))
