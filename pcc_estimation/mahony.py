"""Mahony complementary filter on SO(3) (seed ref [16]): raw IMU signals to orientations.

Explicit complementary filter with bias estimation (Mahony, Hamel, Pflimlin 2008, eqs. 32-33):
the gyro is integrated, and the measured directions of gravity (accelerometer) and of the
horizontal magnetic field (magnetometer) pull the estimate back. Without a magnetometer reading
(zeros or non-finite: a magnetometer loss) only gravity corrects, so the heading drifts about the
vertical with the residual gyro bias; when the field returns the heading is pulled back, quickly
for a large ``k_mag``. Those are the drift and the jumps the drift-aware estimators remove.

The output is ``R_W_imu`` in the filter's own world: z up (gravity), x towards magnetic north.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .model.so3 import E_Z, exp_so3, project_to_so3

__all__ = ["MahonyParams", "MahonyFilter", "mahony"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MahonyParams:
    """Gains of the filter."""

    k_acc: float = 2.0  # proportional gain on the gravity direction, 1/s
    k_mag: float = 1.0  # proportional gain on the heading (magnetometer), 1/s
    k_i: float = 0.05  # integral gain (gyro bias), 1/s^2
    min_field_ut: float = 5.0  # magnetometer readings weaker than this are a loss, uT
    accel_tolerance: float = 0.2  # skip the gravity correction beyond 9.81 * (1 +/- this), rel.


def _initial(acc: Array, mag: Array) -> Array:
    """Orientation from one accelerometer and magnetometer reading (TRIAD: z up, x north)."""
    z = acc / np.linalg.norm(acc)  # the accelerometer at rest measures +g up, in the body frame
    east = np.cross(z, mag) if np.linalg.norm(mag) > 0 else np.cross(z, [1.0, 0.0, 0.0])
    y = east / np.linalg.norm(east)
    x = np.cross(y, z)
    return np.column_stack([x, y, z]).T  # rows: world axes in the body frame -> R_W_imu


class MahonyFilter:
    """The filter's state for one IMU, updated frame by frame (the live path).

    Parameters
    ----------
    params : MahonyParams, optional
    R0 : ndarray, shape (3, 3), optional
        Initial orientation (default: from the first accelerometer and magnetometer reading).
    """

    def __init__(self, params: MahonyParams | None = None, R0: Array | None = None) -> None:
        self.params = params or MahonyParams()
        self.R = None if R0 is None else np.asarray(R0, dtype=float)
        self.bias = np.zeros(3)
        self._k = 0

    def update(self, dt: float, gyro: Array, accel: Array, mag: Array) -> Array:
        """One frame: rad/s, m/s^2, uT in the sensor frame; returns ``R_W_imu`` (3, 3)."""
        p = self.params
        gyro, a, m = (np.asarray(v, dtype=float) for v in (gyro, accel, mag))
        if self.R is None:
            self.R = _initial(a, np.nan_to_num(m))
        R = self.R
        omega_mes = np.zeros(3)
        na = np.linalg.norm(a)
        if np.isfinite(na) and abs(na - 9.81) < p.accel_tolerance * 9.81:
            # measured vs estimated "up" in the body frame
            omega_mes += p.k_acc * np.cross(a / na, R.T @ E_Z)
        nm = np.linalg.norm(m) if np.all(np.isfinite(m)) else 0.0
        if nm > p.min_field_ut:
            # Heading only (the field's inclination must not tilt the estimate): the measured
            # field in the estimated world should point north (+x); turn about the vertical by
            # minus its azimuth.
            m_w = R @ (m / nm)
            if np.hypot(m_w[0], m_w[1]) > 1e-6:
                yaw_err = np.arctan2(-m_w[1], m_w[0])
                omega_mes += p.k_mag * yaw_err * (R.T @ E_Z)
        self.bias -= p.k_i * omega_mes * dt
        R = R @ exp_so3((gyro - self.bias + omega_mes) * dt)
        self._k += 1
        if self._k % 100 == 0:
            R = project_to_so3(R)
        self.R = R
        return R


def mahony(
    t: Array,
    gyro: Array,
    accel: Array,
    mag: Array,
    params: MahonyParams | None = None,
    R0: Array | None = None,
) -> Array:
    """Run the filter over one IMU's raw signals (a :class:`MahonyFilter`, frame by frame).

    Parameters
    ----------
    t : ndarray, shape (frames,)
        s.
    gyro : ndarray, shape (frames, 3)
        Body rates in the sensor frame, rad/s.
    accel : ndarray, shape (frames, 3)
        Specific force in the sensor frame, m/s^2.
    mag : ndarray, shape (frames, 3)
        Magnetic field in the sensor frame, uT (zeros or NaN where lost).
    params : MahonyParams, optional
    R0 : ndarray, shape (3, 3), optional

    Returns
    -------
    ndarray, shape (frames, 3, 3)
        ``R_W_imu`` per frame.
    """
    t = np.asarray(t, dtype=float)
    f = MahonyFilter(params, R0)
    out = np.empty((len(t), 3, 3))
    for k in range(len(t)):
        out[k] = f.update(t[k] - t[k - 1] if k else 0.0, gyro[k], accel[k], mag[k])
    return out
