"""Shape control in tendon space (seed section VII, eq. 11), and a simulated closed loop.

``l_dot = alpha J^+ (q_target - q_hat)`` with ``q = f(l)`` the least-squares inverse of the
tendon map ``l_j = L - r (dx cos psi_j + dy sin psi_j)`` (conventions.md, "Tendons"), so
``J = df/dl`` is constant and ``J^+`` maps a configuration error to tendon rates. ``q_hat`` is
``f(l)`` in open loop, or a live estimator's estimate in closed loop. Rates and lengths are
limited.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .model.tendons import DEFAULT_TENDON_ANGLES_DEG, tendon_matrix, tendon_matrix_of
from .recording import RobotSpec

__all__ = ["TendonMap", "ControllerParams", "control_step", "target_at"]

Array = NDArray[np.float64]
#: Radius of the three tendons assumed where a segment declares none, m.
DEFAULT_TENDON_RADIUS = 0.03


@dataclass(frozen=True, eq=False)
class TendonMap:
    """Tendons of every segment: ``l = L + B q`` per segment, stacked.

    Attributes
    ----------
    lengths : ndarray, shape (n,)
        Backbone lengths, m.
    B : tuple of ndarray, each (m_i, 2)
        Per segment, m/rad (:func:`~pcc_estimation.model.tendons.tendon_matrix`).
    """

    lengths: Array
    B: tuple[Array, ...]

    @classmethod
    def from_robot(cls, robot: RobotSpec, radius: float = DEFAULT_TENDON_RADIUS) -> TendonMap:
        """From ``meta.json``'s tendons, or three at 0/120/240 deg and ``radius`` m where a
        segment declares none."""
        Bs = []
        for seg in robot.segments:
            if seg.tendons:
                Bs.append(tendon_matrix_of(seg.tendons))
            else:
                Bs.append(tendon_matrix(radius, np.radians(DEFAULT_TENDON_ANGLES_DEG)))
        return cls(robot.lengths, tuple(Bs))

    @property
    def m(self) -> int:
        """Total number of tendons."""
        return sum(len(b) for b in self.B)

    def tendon_lengths(self, q: Array) -> Array:
        """Tendon lengths (m,), m, for a configuration (n, 2), rad."""
        q = np.asarray(q, dtype=float)
        return np.concatenate(
            [L + b @ qi for L, b, qi in zip(self.lengths, self.B, q, strict=True)]
        )

    def q_of(self, tendon_lengths: Array) -> Array:
        """``f(l)``: configuration (n, 2) from tendon lengths (m,), least squares, L known."""
        lengths = np.asarray(tendon_lengths, dtype=float)
        out, k = [], 0
        for L, b in zip(self.lengths, self.B, strict=True):
            out.append(np.linalg.pinv(b) @ (lengths[k : k + len(b)] - L))
            k += len(b)
        return np.array(out)

    def jacobian(self) -> Array:
        """``J = df/dl``, (2n, m), block diagonal (constant: the map is linear)."""
        J = np.zeros((2 * len(self.B), self.m))
        k = 0
        for i, b in enumerate(self.B):
            J[2 * i : 2 * i + 2, k : k + len(b)] = np.linalg.pinv(b)
            k += len(b)
        return J


@dataclass(frozen=True)
class ControllerParams:
    """Gains and limits of seed eq. 11."""

    alpha: float = 2.0  # gain, 1/s (the seed's 2)
    max_rate: float = 0.05  # tendon speed limit, m/s
    # soft limits, m: one for every tendon, or one per tendon (commands saturate there)
    min_length: float | Array | None = None
    max_length: float | Array | None = None


def control_step(
    tendons: TendonMap,
    q_target: Array,
    q_hat: Array,
    lengths: Array,
    dt: float,
    params: ControllerParams | None = None,
) -> Array:
    """One control period: the commanded tendon lengths after ``dt``.

    Parameters
    ----------
    tendons : TendonMap
    q_target, q_hat : ndarray, shape (n, 2)
        Set point and current estimate (``tendons.q_of(l)`` in open loop), rad.
    lengths : ndarray, shape (m,)
        Currently commanded tendon lengths, m.
    dt : float
        s.

    Returns
    -------
    ndarray, shape (m,)
        New commanded lengths, m (rate- and length-limited).
    """
    p = params or ControllerParams()
    err = (np.asarray(q_target, float) - np.asarray(q_hat, float)).reshape(-1)
    l_dot = p.alpha * np.linalg.pinv(tendons.jacobian()) @ err
    l_dot = np.clip(l_dot, -p.max_rate, p.max_rate)
    out = np.asarray(lengths, dtype=float) + l_dot * dt
    lo = -math.inf if p.min_length is None else p.min_length
    hi = math.inf if p.max_length is None else p.max_length
    return np.clip(out, lo, hi)


def target_at(targets: list[tuple[float, Array]], t: float, n: int) -> Array:
    """The set point in force at t: the last of ``(t_start, q (n, 2))`` that has started, or
    straight (zeros) before the first."""
    q = np.zeros((n, 2))
    for t0, qt in targets:
        if t >= t0:
            q = np.asarray(qt, dtype=float)
    return q
