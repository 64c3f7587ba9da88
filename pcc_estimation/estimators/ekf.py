"""Extended Kalman filter on filterpy: state ``[q_1..q_n, theta_1..theta_n, tau_1..tau_n]``.

``tau_i`` is the torsion PCC does not have: the material's twist about the backbone at IMU i
(real torsion of the segments below and its own), an Ornstein-Uhlenbeck process (stationary std
``torsion_deg``, correlation time ``torsion_time``): bounded and mean-reverting, where the drift
is a random walk. So a few degrees of torsion that come and go are not booked as drift, while
a heading error that persists is; where torsion and drift are different rotations (a segment
that is not along gravity) the geometry tells them apart at once. With ``torsion_adapt_time``
the stationary variance follows the torsion the filter sees (:func:`noise.adapt_torsion_var`).

Prediction is a random walk for q and drift (``Q`` from densities times ``dt``); the measurement is
every IMU's calibrated orientation, compared with the model through filterpy's ``residual`` hook as
``Log(R_hat(x)^T R_measured)`` on SO(3) (the factor graphs' residual, same Jacobians). filterpy's
update is the Joseph form. Each IMU's reading is gated on its innovation (chi-square, 3 dof). A
reading that fails the gate is skipped as an outlier, unless it persists (``jump_after`` frames in
a row) and reopening that IMU's drift variance explains it: then it is a drift jump (magnetometer
loss), taken with the reopened drift.

A fast pose step (a held pose that changes between two frames) moves every IMU above the segments
that bent, further than the random walk of ``q`` allows in one frame: each reading alone fails
its gate, and skipping them all would hold the old pose for a frame or more (50-95 % of the length
in tip error). A common step is a motion, not an outlier: when the gate refuses a reading in a
frame in which at least two IMUs moved beyond the motion model (their innovation beyond the
``step_probability`` quantile), the frame is tested as a motion step: the process noise of ``q``
inflated by ``step_sigma_deg`` for that frame, every reading fitted jointly, re-linearised
(iterated EKF). It is taken (``imu{i}_step``) if the fit passes the gate on all readings together
(chi-square, 3n dof). The drifts and torsions keep their priors in it, so one IMU's outlier or
drift jump, which a common bending cannot explain, still fails it and is handled as above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import block_diag

from .. import schema
from ..calibration import Calibration
from ..model.imu import imu_residual_single
from ..model.so3 import left_jacobian_inverse_single, rot_z_single
from .base import Estimate, Estimator
from .lengths import TendonReading
from .noise import ImuModelParams, adapt_torsion_var
from .params import param

if TYPE_CHECKING:
    from filterpy.kalman import ExtendedKalmanFilter

__all__ = ["EKFParams", "EKFEstimator"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class EKFParams(ImuModelParams):
    """Noise model of the EKF (:class:`ImuModelParams` and the below)."""

    # Innovations beyond this chi-square(3) quantile are gated (1 would be an infinite gate).
    gate_probability: float = param(0.9999, gt=0, lt=1)
    # Drift std when testing (and taking) a jump
    reset_drift_sigma_deg: float = param(45.0, "deg", gt=0)
    # Consecutive gated frames a drift jump must persist before it is taken
    jump_after: int = param(2, ge=1)
    # Motion step (module docstring): a reading whose innovation is beyond this chi-square(3)
    # quantile moved beyond the motion model; two such IMUs in a frame the gate refused are a
    # step candidate.
    step_probability: float = param(0.99, gt=0, lt=1)
    # Std added to each q component for the frame of a step (larger than any bend between
    # two frames), deg; 0: no step test (every refused reading skipped, as before issue 15)
    step_sigma_deg: float = param(90.0, "deg", ge=0)
    # Re-linearisations of the step's joint update (it stops when the state moves < 1e-9 rad)
    step_iterations: int = param(10, ge=1)


@dataclass(frozen=True, eq=False)
class EKFState:
    """Filter state between frames."""

    t: float  # s (NaN before the first frame)
    x: Array  # (4n,) [q flattened (2n), drift (n), torsion (n)], rad
    P: Array  # (4n, 4n)
    gated: Array  # (n,) consecutive frames each IMU's reading was gated out
    torsion_var: Array  # (n,) stationary variance of each torsion state, rad^2 (adapted)
    torsion_ms: Array  # (n,) running mean of E[tau^2 | readings], rad^2


def _nis(H: Array, P: Array, R: Array, e: Array) -> float:
    """Normalised innovation squared ``e^T (H P H^T + R)^-1 e``."""
    S = H @ P @ H.T + R
    return float(e @ np.linalg.solve(S, e))


class EKFEstimator(Estimator):
    """Extended Kalman filter over ``q`` and the drifts (filterpy ``ExtendedKalmanFilter``).

    Assumes PCC bending, drift about gravity as a random walk, ``q`` a random walk, torsion at
    each IMU as a bounded mean-reverting state (see the module docstring), Gaussian IMU noise.
    A reading whose innovation fails a chi-square gate is skipped as an outlier
    (``imu{i}_gated``), unless the failure persists and reopening that IMU's drift explains it:
    a drift jump, taken (``imu{i}_jump``), or several IMUs moved at once and a joint step of
    ``q`` explains them all: a motion step, taken (``imu{i}_step``). Writes ``*_std`` and the
    torsion estimate ``imu{i}_torsion`` (rad).
    """

    name = "ekf"
    assumptions = (
        "PCC bending; drift about gravity and q as random walks; torsion at each IMU as a "
        "bounded mean-reverting state (torsion_deg, torsion_time), never booked as drift; "
        "Joseph-form EKF (filterpy) with SO(3) residuals; chi-square gating, drift reopened "
        "after a jump; a step that moves two or more IMUs at once is fitted as a motion."
    )
    Params: ClassVar[type] = EKFParams
    has_std = True
    filters_lengths = True
    uses_tendon_q = True

    def diagnostic_columns(self) -> list[str]:
        n = self.calibration.n
        keys = ("gated", "jump", "step", "torsion")
        return [schema.imu_diagnostic(i, k) for k in keys for i in range(1, n + 1)]

    def _configure(self, calibration: Calibration) -> None:
        # Here, not at the top: filterpy pulls in scipy.stats (~1 s), which no other estimator
        # and no --help needs.
        from filterpy.kalman import ExtendedKalmanFilter
        from scipy.stats import chi2

        p = self.params
        n = calibration.n
        sig = p.orientation_sigma(calibration)
        self._R_blocks = [np.eye(3) * s * s for s in sig]
        self._gate = float(chi2.ppf(p.gate_probability, 3))
        self._gate2 = float(chi2.ppf(p.gate_probability, 2))
        self._gate_all = float(chi2.ppf(p.gate_probability, 3 * n))
        self._moved = float(chi2.ppf(p.step_probability, 3))
        self._R_all = block_diag(*self._R_blocks)
        self._kf = ExtendedKalmanFilter(dim_x=4 * n, dim_z=3)
        self._torsion_var = p.torsion_sigma(calibration) ** 2
        self._torsion_hi = p.torsion_sigma(calibration, max(p.torsion_max_deg, p.torsion_deg))
        self._adapt = p.torsion_deg > 0 and p.torsion_adapt_time > 0
        # The backbone tangent at each IMU, in its frame: the axis of its torsion.
        self._torsion_axis = np.swapaxes(calibration.R_mount, -1, -2)[:, :, 2]

    def _initial_state(self, calibration: Calibration) -> EKFState:
        p = self.params
        n = calibration.n
        tau0 = np.minimum(self._torsion_var, math.radians(p.prior_drift_sigma_deg) ** 2)
        P0 = np.diag(
            [math.radians(p.prior_q_sigma_deg) ** 2] * (2 * n)
            + [math.radians(p.prior_drift_sigma_deg) ** 2] * n
            + list(tau0)
        )
        var = self._torsion_var.copy()
        return EKFState(math.nan, np.zeros(4 * n), P0, np.zeros(n), var, var.copy())

    def _step(
        self, state: EKFState, t: float, R_W_imu: Array, tendons: TendonReading | None = None
    ) -> tuple[EKFState, Estimate]:
        p = self.params
        n = self.calibration.n
        kf = self._kf
        kf.x = state.x.reshape(-1, 1).copy()
        kf.P = state.P.copy()
        dt = max(t - state.t, 1e-6) if math.isfinite(state.t) else None
        if dt is not None:
            self._predict(kf, dt, state.torsion_var)
        x_prior, P_prior = kf.x[:, 0].copy(), kf.P.copy()
        gated = state.gated.copy()
        flags = np.zeros(n)
        jumps = np.zeros(n)
        steps = np.zeros(n)
        reopened: list[int] = []  # drifts whose reading failed the gate but a jump would explain
        for i in range(n):  # one IMU at a time: each is gated on its own innovation
            verdict = self._imu_update(kf, R_W_imu[i], i, gated)
            flags[i] = float(verdict in ("outlier", "reopened"))
            jumps[i] = float(verdict == "jump")
            if verdict == "reopened":
                reopened.append(2 * n + i)
        if flags.any() and n >= 2 and p.step_sigma_deg > 0:
            step = self._step_update(x_prior, P_prior, R_W_imu)
            if step is not None:
                kf.x, kf.P, steps = step[0].reshape(-1, 1), step[1], step[2]
                flags[:] = jumps[:] = gated[:] = 0.0
                reopened = []
        if tendons is not None and p.tendon_q_sigma_deg > 0:
            self._tendon_update(kf, tendons)
        x = kf.x[:, 0].copy()
        P = 0.5 * (kf.P + kf.P.T)
        tau_var, tau_ms = state.torsion_var, state.torsion_ms
        if self._adapt and dt is not None:
            t_idx = np.arange(3 * n, 4 * n)
            tau_ms, tau_var = adapt_torsion_var(
                tau_ms,
                x[t_idx],
                P[t_idx, t_idx],
                dt,
                p.torsion_adapt_time,
                np.sqrt(self._torsion_var),
                self._torsion_hi,
            )
        std = np.sqrt(np.clip(np.diag(P), 0.0, None))
        # While a possible jump waits for confirmation the drift is not known: say so.
        std[reopened] = math.radians(p.reset_drift_sigma_deg)
        diag = {schema.imu_diagnostic(i + 1, "gated"): flags[i] for i in range(n)}
        diag |= {schema.imu_diagnostic(i + 1, "jump"): jumps[i] for i in range(n)}
        diag |= {schema.imu_diagnostic(i + 1, "step"): steps[i] for i in range(n)}
        diag |= {schema.imu_diagnostic(i + 1, "torsion"): float(x[3 * n + i]) for i in range(n)}
        est = Estimate(
            t,
            x[: 2 * n].reshape(n, 2).copy(),
            x[2 * n : 3 * n].copy(),
            None,  # step() fills it in, with the tendon lengths where they are used
            q_std=std[: 2 * n].reshape(n, 2),
            drift_std=std[2 * n : 3 * n],
            diagnostics=diag,
        )
        return EKFState(t, x, P, gated, tau_var, tau_ms), est

    def _predict(self, kf: ExtendedKalmanFilter, dt: float, torsion_var: Array) -> None:
        """Random walks for q and drift, the torsion's mean-reverting process (stationary
        variance ``torsion_var``, shape (n,), rad^2), over ``dt`` s."""
        p = self.params
        n = self.calibration.n
        phi = math.exp(-dt / p.torsion_time)
        kf.F = np.diag([1.0] * (3 * n) + [phi] * n)
        kf.Q = np.diag(
            [p.q_walk**2 * dt] * (2 * n)
            + [math.radians(p.drift_walk_deg) ** 2 * dt] * n
            + list(torsion_var * (1.0 - phi * phi))
        )
        kf.predict()

    def _imu_update(self, kf: ExtendedKalmanFilter, R_meas: Array, i: int, gated: Array) -> str:
        """Update with IMU i's reading unless the chi-square gate refuses it; ``gated`` (n,)
        counts each IMU's consecutive refusals (updated in place: the caller's copy).

        Returns ``"ok"``, ``"jump"`` (a persistent failure that a reopened drift explains: the
        drift is reopened and the reading used), ``"reopened"`` (a jump would explain it, not yet
        confirmed: skipped) or ``"outlier"`` (skipped).
        """
        p = self.params
        n = self.calibration.n
        H, e = self._linearize(kf.x[:, 0], R_meas, i)
        verdict = "ok"
        if _nis(H, kf.P, self._R_blocks[i], e) > self._gate:
            # Is it a drift jump (magnetometer loss)? Reopen this IMU's drift and look again.
            P_jump = kf.P.copy()
            j = 2 * n + i
            P_jump[j, :] = 0.0
            P_jump[:, j] = 0.0
            P_jump[j, j] = math.radians(p.reset_drift_sigma_deg) ** 2
            # One IMU's reading alone always fits some (q_i, theta_i): only persistence tells a
            # jump from a glitch, so a jump is taken on its jump_after-th frame.
            explained = _nis(H, P_jump, self._R_blocks[i], e) <= self._gate
            if not (explained and gated[i] + 1 >= p.jump_after):
                gated[i] += 1
                return "reopened" if explained else "outlier"
            kf.P = P_jump
            verdict = "jump"
        gated[i] = 0
        # The residual hook does the comparison on SO(3); z and Hx are placeholders.
        y = e.reshape(3, 1)
        kf.update(
            np.zeros((3, 1)),
            HJacobian=lambda x: H,
            Hx=lambda x: np.zeros((3, 1)),
            R=self._R_blocks[i],
            residual=lambda z, hx: y,
        )
        return verdict

    def _step_update(
        self, x0: Array, P0: Array, R_W_imu: Array
    ) -> tuple[Array, Array, Array] | None:
        """The frame as a motion step (module docstring), from the predicted state.

        Parameters
        ----------
        x0 : ndarray, shape (4n,)
            Predicted state, rad.
        P0 : ndarray, shape (4n, 4n)
            Its covariance.
        R_W_imu : ndarray, shape (n, 3, 3)
            Calibrated IMU orientations in W.

        Returns
        -------
        (x, P, moved) or None
            The posterior (shapes (4n,), (4n, 4n)) and which IMUs moved beyond the motion model
            (shape (n,), 0/1), or None where fewer than two moved or the step does not explain
            the readings.
        """
        p = self.params
        n = self.calibration.n
        moved = np.zeros(n)
        for i in range(n):
            H, e = self._linearize(x0, R_W_imu[i], i)
            moved[i] = float(_nis(H, P0, self._R_blocks[i], e) > self._moved)
        if moved.sum() < 2:
            return None
        P = P0.copy()
        q = np.arange(2 * n)
        P[q, q] += math.radians(p.step_sigma_deg) ** 2
        # Iterated EKF: re-linearise at the estimate, the innovation taken back to the prior
        # (y = e(x) + H (x - x0)), until the estimate settles; a step of tens of degrees is far
        # outside one linearisation.
        x = x0.copy()
        for _ in range(p.step_iterations):
            parts = [self._linearize(x, R_W_imu[i], i) for i in range(n)]
            H = np.vstack([h for h, _ in parts])
            y = np.concatenate([e for _, e in parts]) + H @ (x - x0)
            S = H @ P @ H.T + self._R_all
            K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (S, P symmetric)
            x_new = x0 + K @ y
            settled = float(np.abs(x_new - x).max()) < 1e-9
            x = x_new
            if settled:
                break
        if float(y @ np.linalg.solve(S, y)) > self._gate_all:
            return None
        A = np.eye(4 * n) - K @ H  # Joseph form, as filterpy's update
        P_post = A @ P @ A.T + K @ self._R_all @ K.T
        return x, 0.5 * (P_post + P_post.T), moved

    def _tendon_update(self, kf: ExtendedKalmanFilter, tendons: TendonReading) -> None:
        """The tendons' least-squares q of each instrumented segment as a weak measurement of
        q_i, gated like the IMUs: a tendon that slipped or binds is skipped, never trusted over
        the IMUs. The measurement picks two states, so the update is written out on that block
        (``S = P_qq + R``, ``K = P[:, q] S^-1``, ``P -= K S K^T``). Where the IMUs pin ``q``
        (the tendons would carry < 1 % of its information) it is skipped: the common case."""
        n = self.calibration.n
        for i in range(n):
            z0, z1 = tendons.q[i]
            if not (math.isfinite(z0) and math.isfinite(z1)):
                continue
            P = kf.P
            r = float(tendons.q_var[i])
            p00, p11 = float(P[2 * i, 2 * i]), float(P[2 * i + 1, 2 * i + 1])
            if max(p00, p11) < 1e-2 * r:
                continue
            a, b = p00 + r, float(P[2 * i, 2 * i + 1])
            c, d = float(P[2 * i + 1, 2 * i]), p11 + r
            det = a * d - b * c
            S = np.array([[a, b], [c, d]])
            S_inv = np.array([[d, -b], [-c, a]]) / det
            y = np.array([z0 - kf.x[2 * i, 0], z1 - kf.x[2 * i + 1, 0]])
            if float(y @ S_inv @ y) > self._gate2:
                continue
            K = P[:, 2 * i : 2 * i + 2] @ S_inv
            kf.x = kf.x + (K @ y).reshape(-1, 1)
            P = P - K @ S @ K.T
            kf.P = 0.5 * (P + P.T)

    def _linearize(self, x: Array, R_meas: Array, i: int) -> tuple[Array, Array]:
        """Measurement Jacobian ``H`` (3, 4n) with ``e(x + d) ~ e - H d``, and the residual e.

        The torsion is a twist ``Exp(tau_i e_z)`` between ``R(s_i q_i)`` and the mounting, i.e.
        ``Exp(tau_i a_i)`` on the right of the model with ``a_i = R_mount_i^T e_z``; it enters
        the residual ``Log(R_hat^T R_meas)`` on its left: ``d e / d tau = -J_l^{-1}(e) a_i``.
        """
        cal = self.calibration
        n = cal.n
        qs = [x[2 * j : 2 * j + 2] for j in range(i + 1)]
        tau = float(x[3 * n + i])
        mount = cal.R_mount[i] if tau == 0.0 else rot_z_single(tau) @ cal.R_mount[i]
        e, blocks = imu_residual_single(
            R_meas, cal.R_W_0, float(cal.imu_s[i]), mount, qs, float(x[2 * n + i]), True
        )
        H = np.zeros((3, 4 * n))
        for j in range(i + 1):
            H[:, 2 * j : 2 * j + 2] = -blocks[j]
        H[:, 2 * n + i] = -blocks[i + 1][:, 0]
        H[:, 3 * n + i] = left_jacobian_inverse_single(e) @ self._torsion_axis[i]
        return H, e
