"""The fixed-lag smoother's window solved in numpy: every factor linearised in one pass.

The smoother's model (:mod:`pcc_estimation.estimators.graph`: the frame orientation factor,
random walks of q (or constant velocity), the robust drift walk, the torsion process, the
tendons' weak prior on q) over the last ``lag`` seconds of frames, as a Gauss-Newton problem
whose normal equations are block tridiagonal: each frame's variables couple only to the frames
before and after it. gtsam's ``IncrementalFixedLagSmoother`` solves the same window with ISAM2:
one Python callback per frame factor it relinearises, and after each marginalisation a batch
step that relinearises all of them (measured at 100 Hz, 1 s lag: ~100 callbacks, 30-70 ms). Here
every update relinearises the whole window at once
(:func:`pcc_estimation.model.imu.frame_residuals` over all frames, plain numpy: no gtsam),
solves the banded system with LAPACK's banded Cholesky and marginalises the frames that leave
the window into a Gaussian prior on the oldest one kept (its Schur complement, at the same
linearisation), so the cost is the same in every update and linear in the window.
The smoother's offline mode (``batch=1``) takes the whole recording as one window
(:meth:`WindowSolver.of_frames`, :meth:`WindowSolver.solve`: Gauss-Newton with step halving on
gtsam's definition of the cost) and every frame's marginal covariance by the banded factor's
backward recursion (:meth:`WindowSolver.marginal_covariances`).

Variables of one frame, in this order (d per frame): ``q_1..q_n`` (2 each, rad), the drifts
``theta_1..theta_n`` (rad), with torsion the ``tau_1..tau_n`` (rad), with constant velocity
``v_1..v_n`` (2 each, rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve, cho_solve_banded, cholesky_banded
from scipy.linalg.lapack import dtrtri

from ..blas import single_blas_thread
from ..model.imu import frame_residuals

Array = NDArray[np.float64]

__all__ = ["WindowModel", "WindowState", "WindowSolver"]


@dataclass(frozen=True)
class WindowModel:
    """The constants of one smoother run (from the calibration and the parameters).

    Attributes
    ----------
    R_W_0 : ndarray, shape (3, 3)
        Base orientation.
    imu_s : ndarray, shape (n,)
        Arc fractions.
    R_mount : ndarray, shape (n, 3, 3)
        Board mountings.
    sigma : ndarray, shape (n,)
        IMU orientation noise per axis, rad.
    torsion : bool
        Torsion variables present.
    velocity : bool
        Constant-velocity motion (velocity variables present).
    q_walk : float
        Random walk of q, rad/sqrt(s).
    drift_walk : float
        Random walk of the drift, rad/sqrt(s).
    robust : str
        Loss of the drift walk: "cauchy", "huber" or "none".
    robust_k : float
        M-estimator scale, in sigmas of a drift step.
    velocity_walk : float
        Random walk of dq/dt, rad/s/sqrt(s) (constant velocity only).
    torsion_time : float
        Correlation time of the torsion, s.
    prior : ndarray, shape (d,)
        Standard deviations of the first frame's priors (mean 0), in the variable order.
    lag : float
        Window length, s.
    """

    R_W_0: Array
    imu_s: Array
    R_mount: Array
    sigma: Array
    torsion: bool
    velocity: bool
    q_walk: float
    drift_walk: float
    robust: str
    robust_k: float
    velocity_walk: float
    torsion_time: float
    prior: Array
    lag: float

    @property
    def n(self) -> int:
        """Segments (= IMUs)."""
        return len(self.imu_s)

    @property
    def d(self) -> int:
        """Variables per frame."""
        n = self.n
        return 3 * n + (n if self.torsion else 0) + (2 * n if self.velocity else 0)

    @property
    def v0(self) -> int:
        """Index of ``v_1`` in a frame's variables."""
        return 4 * self.n if self.torsion else 3 * self.n


@dataclass(frozen=True, eq=False)
class WindowState:
    """The window: per frame (K frames, oldest first) its data and estimate, and the prior left
    by the frames marginalised out. Arrays are read-only; each update makes new ones.

    Attributes
    ----------
    t : ndarray, shape (K,)
        s.
    dt : ndarray, shape (K,)
        Time since the frame before, s (NaN for the recording's first frame).
    R : ndarray, shape (K, n, 3, 3)
        Calibrated drifting readings.
    tendon_q : ndarray, shape (K, n, 2)
        The tendons' q, rad (NaN: none).
    tendon_sigma : ndarray, shape (K, n)
        Its standard deviation, rad.
    torsion_sigma : ndarray, shape (K, n)
        The torsion level the frame's factors use, rad.
    x : ndarray, shape (K, d)
        Estimate.
    prior_info, prior_grad, prior_x : ndarray, shapes (d, d), (d,), (d,)
        The prior on the oldest frame: cost ``g^T dx + dx^T A dx / 2`` with ``dx = x - prior_x``.
    cov : ndarray, shape (d, d), or None
        Marginal covariance of the newest frame (None when not computed).
    """

    t: Array
    dt: Array
    R: Array
    tendon_q: Array
    tendon_sigma: Array
    torsion_sigma: Array
    x: Array
    prior_info: Array
    prior_grad: Array
    prior_x: Array
    cov: Array | None = None

    def __post_init__(self) -> None:
        for name in ("t", "dt", "R", "tendon_q", "tendon_sigma", "torsion_sigma", "x"):
            getattr(self, name).flags.writeable = False


@dataclass(frozen=True)
class _Linearisation:
    """Normal-equation pieces at one point: per frame the unary factors' (K, d, d) and (K, d);
    per pair of consecutive frames (K-1 pairs) the binary factors' blocks on the older frame,
    between the two and on the newer frame (K-1, d, d) and gradients (K-1, d)."""

    Hu: Array
    gu: Array
    Hll: Array
    Hlr: Array
    Hrr: Array
    gl: Array
    gr: Array


def _robust_weight(r: Array, kind: str, k: float) -> Array:
    """IRLS weight of whitened residuals ``r`` (gtsam's mEstimator ``weight``)."""
    if kind == "cauchy":
        return 1.0 / (1.0 + (r / k) ** 2)
    if kind == "huber":
        a = np.abs(r)
        return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))
    return np.ones_like(r)


def _robust_cost(r: Array, kind: str, k: float) -> Array:
    """gtsam's mEstimator ``loss`` of whitened residuals ``r`` (0.5 r^2 without a robust
    loss)."""
    if kind == "cauchy":
        return 0.5 * k * k * np.log1p((r / k) ** 2)
    if kind == "huber":
        a = np.abs(r)
        return np.where(a <= k, 0.5 * r * r, k * a - 0.5 * k * k)
    return 0.5 * r * r


class WindowSolver:
    """Updates of one window (:class:`WindowState`) for a :class:`WindowModel`."""

    # The tendons' q prior: Huber on the whitened residual's norm, as the gtsam smoother's.
    TENDON_HUBER_K = 1.345

    def __init__(self, model: WindowModel) -> None:
        # One BLAS thread for the process (unless the user chose a number through the
        # environment): a window's banded Cholesky is small work that OpenBLAS splits across
        # its threads, 20-35x slower on a loaded 2-core machine (pcc_estimation.blas); setting
        # it around each solve instead costs ~4 ms (OpenBLAS restarts its threads).
        single_blas_thread()
        self.model = model
        n, d = model.n, model.d
        self._axes = np.ascontiguousarray(model.R_mount[:, 2, :])  # a_i = R_mount_i^T e_z
        self._ra, self._ca = np.triu_indices(d)
        self._rl, self._cl = np.tril_indices(d)
        self._idx = np.arange(n)
        self._residuals = frame_residuals

    # -- state ---------------------------------------------------------------------------
    def initial(self) -> WindowState:
        """An empty window with the first frame's priors."""
        m = self.model
        n, d = m.n, m.d
        e = np.empty
        return WindowState(
            e(0),
            e(0),
            e((0, n, 3, 3)),
            e((0, n, 2)),
            e((0, n)),
            e((0, n)),
            e((0, d)),
            np.diag(1.0 / m.prior**2),
            np.zeros(d),
            np.zeros(d),
        )

    def add(
        self,
        state: WindowState,
        t: float,
        dt: float | None,
        R_W_imu: Array,
        x0: Array,
        tendon_q: Array | None,
        tendon_sigma: Array | None,
        torsion_sigma: Array,
    ) -> WindowState:
        """The window with frame ``t`` appended (estimate ``x0`` (d,), its start)."""
        n = self.model.n
        tq = np.full((n, 2), np.nan) if tendon_q is None else tendon_q
        ts = np.ones(n) if tendon_sigma is None else tendon_sigma
        return WindowState(
            np.append(state.t, t),
            np.append(state.dt, np.nan if dt is None else dt),
            np.concatenate([state.R, R_W_imu[None]]),
            np.concatenate([state.tendon_q, tq[None]]),
            np.concatenate([state.tendon_sigma, ts[None]]),
            np.concatenate([state.torsion_sigma, np.asarray(torsion_sigma, float)[None]]),
            np.concatenate([state.x, x0[None]]),
            state.prior_info,
            state.prior_grad,
            state.prior_x,
        )

    # -- one Gauss-Newton step -----------------------------------------------------------
    def linearise(self, s: WindowState, x: Array) -> _Linearisation:
        """The normal-equation pieces of every factor of the window at ``x`` (K, d)."""
        m = self.model
        n, d = m.n, m.d
        nk = len(x)
        idx = self._idx
        q = x[:, : 2 * n].reshape(nk, n, 2)
        theta = x[:, 2 * n : 3 * n]
        tau = x[:, 3 * n : 4 * n] if m.torsion else None
        e, jac = self._residuals(
            s.R, m.R_W_0, m.imu_s, m.R_mount, self._axes if m.torsion else None, q, theta, tau
        )
        blocks, jd, jt = jac
        # Whitened frame-factor Jacobian (K, n, 3, d): IMU i's rows on q_1..q_i, theta_i, tau_i.
        J = np.zeros((nk, n, 3, d))
        J[..., : 2 * n] = np.transpose(blocks, (0, 1, 3, 2, 4)).reshape(nk, n, 3, 2 * n)
        # (advanced indices apart from each other put their axis first: (n, K, 3))
        J[:, idx, :, 2 * n + idx] = np.swapaxes(jd, 0, 1)
        if jt is not None:
            J[:, idx, :, 3 * n + idx] = np.swapaxes(jt, 0, 1)
        w = 1.0 / m.sigma
        J *= w[None, :, None, None]
        r = e * w[None, :, None]
        J = J.reshape(nk, 3 * n, d)
        r = r.reshape(nk, 3 * n)
        Jt = np.swapaxes(J, 1, 2)
        Hu = Jt @ J
        gu = (Jt @ r[..., None])[..., 0]
        # The tendons' q: a Huber prior on each instrumented q_i.
        has = np.all(np.isfinite(s.tendon_q), axis=-1)
        if has.any():
            rt = (q - np.where(has[..., None], s.tendon_q, 0.0)) / s.tendon_sigma[..., None]
            wt = _robust_weight(np.linalg.norm(rt, axis=-1), "huber", self.TENDON_HUBER_K)
            wt = np.where(has, wt, 0.0) / s.tendon_sigma**2  # (K, n)
            for c in range(2):
                col = 2 * idx + c
                Hu[:, col, col] += wt
                gu[:, col] += wt * (q[..., c] - np.where(has, s.tendon_q[..., c], 0.0))
        dt = s.dt
        if m.torsion:
            # the pull of tau to zero, on every frame with a frame before it
            has_dt = np.isfinite(dt)
            pull_w = np.where(
                has_dt[:, None],
                dt[:, None] / (2.0 * m.torsion_time * s.torsion_sigma**2),
                0.0,
            )
            col = 3 * n + idx
            Hu[:, col, col] += pull_w
            gu[:, col] += pull_w * tau
        # Binary factors between frame p and p + 1 (dt and levels of frame p + 1).
        npair = nk - 1
        Hll = np.zeros((npair, d, d))
        Hlr = np.zeros((npair, d, d))
        Hrr = np.zeros((npair, d, d))
        gl = np.zeros((npair, d))
        gr = np.zeros((npair, d))
        if npair:
            dtp = dt[1:]
            sq2 = np.maximum(dtp, 1e-9)  # sigma^2 / walk^2
            W = np.zeros((npair, d))
            diff = x[1:] - x[:-1]
            W[:, : 2 * n] = (1.0 / (m.q_walk**2 * sq2))[:, None]
            sd = m.drift_walk * np.sqrt(sq2)
            rd = diff[:, 2 * n : 3 * n] / sd[:, None]
            W[:, 2 * n : 3 * n] = _robust_weight(rd, m.robust, m.robust_k) / sd[:, None] ** 2
            if m.torsion:
                step2 = 2.0 * dtp[:, None] * s.torsion_sigma[1:] ** 2 / m.torsion_time
                W[:, 3 * n : 4 * n] = 1.0 / step2
            if m.velocity:
                v0 = m.v0
                W[:, v0:] = (1.0 / (m.velocity_walk**2 * sq2))[:, None]
                # q^{p+1} - q^p - dt v^p: the q rows get the velocity term
                diff[:, : 2 * n] -= dtp[:, None] * x[:-1, v0:]
            ar = np.arange(d)
            Hll[:, ar, ar] = W
            Hrr[:, ar, ar] = W
            Hlr[:, ar, ar] = -W
            gl[:] = -W * diff
            gr[:] = W * diff
            if m.velocity:
                # cross terms of v^p in the constant-velocity residual (J = [-1, -dt, 1])
                qi = np.arange(2 * n)
                vi = m.v0 + qi
                wq = W[:, qi]
                dq = dtp[:, None]
                Hll[:, vi, vi] += wq * dq**2
                Hll[:, qi, vi] += wq * dq
                Hll[:, vi, qi] += wq * dq
                Hlr[:, vi, qi] -= wq * dq
                gl[:, vi] -= wq * dq * diff[:, qi]
        return _Linearisation(Hu, gu, Hll, Hlr, Hrr, gl, gr)

    def _system(self, s: WindowState, x: Array, lin: _Linearisation) -> tuple[Array, Array]:
        """Banded upper form (d + 1, K d) of the normal matrix and the gradient (K d,)."""
        d = self.model.d
        nk = len(x)
        D = lin.Hu.copy()
        g = lin.gu.copy()
        D[:-1] += lin.Hll
        D[1:] += lin.Hrr
        g[:-1] += lin.gl
        g[1:] += lin.gr
        D[0] += s.prior_info
        g[0] += s.prior_grad + s.prior_info @ (x[0] - s.prior_x)
        ab = np.zeros((d + 1, nk * d))
        base = (d * np.arange(nk))[:, None]
        ab[(d - (self._ca - self._ra))[None, :], base + self._ca[None, :]] = D[
            :, self._ra, self._ca
        ]
        if nk > 1:
            # pair p's block between frames p and p + 1: entry (a, b) sits d + b - a above the
            # diagonal; the model couples v^p to q^{p+1} and each variable to itself only, so
            # b <= a throughout and the band is d wide.
            ab[(self._rl - self._cl)[None, :], base[1:] + self._cl[None, :]] = lin.Hlr[
                :, self._rl, self._cl
            ]
        return ab, g.reshape(-1)

    def step(self, s: WindowState) -> tuple[Array, Array, _Linearisation, Array]:
        """One Gauss-Newton step from the window's estimate: (new x (K, d), the banded
        Cholesky factor, the linearisation, the linearisation point)."""
        x = s.x
        lin = self.linearise(s, x)
        ab, g = self._system(s, x, lin)
        cb = cholesky_banded(ab, lower=False, check_finite=False)
        dx = cho_solve_banded((cb, False), -g, check_finite=False)
        return x + dx.reshape(x.shape), cb, lin, x

    def newest_covariance(self, cb: Array) -> Array:
        """Marginal covariance (d, d) of the newest frame from the factor ``U`` (``H = U^T U``):
        ``U^{-1}``'s last block row is ``[0 .. U_ll^{-1}]``, so the block is
        ``U_ll^{-1} U_ll^{-T}``."""
        d = self.model.d
        N = cb.shape[1]
        U = np.zeros((d, d))
        U[self._ra, self._ca] = cb[d + self._ra - self._ca, N - d + self._ca]
        # LAPACK's trtri directly: scipy's solve_triangular took 8 ms on this 8x8 once gtsam
        # was loaded in the process (13 us without), trtri 1 us either way.
        Ui, info = dtrtri(U, lower=0)
        if info != 0:
            raise np.linalg.LinAlgError(f"smoother window: singular factor (trtri info {info})")
        return Ui @ Ui.T

    def update(
        self,
        s: WindowState,
        drift_before: Array,
        extra_iterations: int,
        iterate_above: float,
        settle_tol: float,
        std: bool,
    ) -> WindowState:
        """Solve the window just added to (one Gauss-Newton step; more after a drift jump, as
        the ISAM2 smoother does), then marginalise the frames older than the lag.

        ``drift_before`` (n,): the drift estimate of the frame before, rad; a jump beyond
        ``iterate_above`` rad starts up to ``extra_iterations`` more steps, until the newest
        frame moves by less than ``settle_tol`` rad."""
        n = self.model.n
        x, cb, lin, x_lin = self.step(s)
        drift_slice = slice(2 * n, 3 * n)
        jumped = np.abs(x[-1, drift_slice] - drift_before).max() > iterate_above
        for _ in range(extra_iterations if jumped else 0):
            s = _with_x(s, x)
            x_new, cb, lin, x_lin = self.step(s)
            moved = np.abs(x_new[-1, : 3 * n] - x[-1, : 3 * n]).max()
            x = x_new
            if moved < settle_tol:
                break
        cov = self.newest_covariance(cb) if std else None
        return self._marginalise(s, x, lin, x_lin, cov)

    # -- a whole recording as one window (the smoother's batch mode) ------------------------
    def of_frames(
        self,
        t: Array,
        R_W_imu: Array,
        x0: Array,
        tendon_q: Array | None,
        tendon_sigma: Array | None,
        torsion_sigma: Array,
        prior_mean: Array | None = None,
        prior_sigma: Array | None = None,
    ) -> WindowState:
        """A window of K frames at once, the first with the first frame's priors (or the
        Gaussian ``prior_mean``, ``prior_sigma``, each (d,): a chunk of a recording).

        Parameters
        ----------
        t : ndarray, shape (K,)
            s.
        R_W_imu : ndarray, shape (K, n, 3, 3)
            Calibrated drifting readings.
        x0 : ndarray, shape (K, d)
            Start values.
        tendon_q, tendon_sigma : ndarray, shapes (K, n, 2) and (K, n), or None
            The tendons' q (NaN where none) and its std, rad.
        torsion_sigma : ndarray, shape (n,)
            The torsion level, rad.
        prior_mean, prior_sigma : ndarray, shape (d,), optional
            The first frame's prior instead of the model's (mean zero, ``model.prior``).
        """
        n = self.model.n
        nk = len(t)
        dt = np.empty(nk)
        dt[0] = np.nan
        dt[1:] = np.maximum(np.diff(t), 1e-6)
        start = self.initial()
        if prior_sigma is not None:
            mean = np.zeros(self.model.d) if prior_mean is None else np.asarray(prior_mean)
            start = _with_prior(start, np.diag(1.0 / np.asarray(prior_sigma) ** 2), mean)
        return WindowState(
            np.asarray(t, float).copy(),
            dt,
            np.ascontiguousarray(R_W_imu, dtype=float),
            np.full((nk, n, 2), np.nan) if tendon_q is None else np.asarray(tendon_q, float),
            np.ones((nk, n)) if tendon_sigma is None else np.asarray(tendon_sigma, float),
            np.broadcast_to(np.asarray(torsion_sigma, float), (nk, n)).copy(),
            np.asarray(x0, float).copy(),
            start.prior_info,
            start.prior_grad,
            start.prior_x,
        )

    def cost(self, s: WindowState, x: Array) -> float:
        """The window's negative log-likelihood at ``x`` (K, d), up to a constant: the sum of
        the factors' errors as gtsam defines them (robust losses included)."""
        m = self.model
        n = m.n
        nk = len(x)
        q = x[:, : 2 * n].reshape(nk, n, 2)
        tau = x[:, 3 * n : 4 * n] if m.torsion else None
        e, _ = self._residuals(
            s.R,
            m.R_W_0,
            m.imu_s,
            m.R_mount,
            self._axes if m.torsion else None,
            q,
            x[:, 2 * n : 3 * n],
            tau,
            False,
        )
        total = 0.5 * float(np.sum((e / m.sigma[None, :, None]) ** 2))
        has = np.all(np.isfinite(s.tendon_q), axis=-1)
        if has.any():
            rt = (q - np.where(has[..., None], s.tendon_q, 0.0)) / s.tendon_sigma[..., None]
            rho = _robust_cost(np.linalg.norm(rt, axis=-1), "huber", self.TENDON_HUBER_K)
            total += float(np.sum(np.where(has, rho, 0.0)))
        dx0 = x[0] - s.prior_x
        total += float(s.prior_grad @ dx0 + 0.5 * dx0 @ s.prior_info @ dx0)
        if m.torsion:
            has_dt = np.isfinite(s.dt)
            pull2 = 2.0 * m.torsion_time * s.torsion_sigma**2 / np.where(has_dt, s.dt, 1.0)[:, None]
            total += 0.5 * float(np.sum(np.where(has_dt[:, None], tau**2 / pull2, 0.0)))
        if nk > 1:
            dtp = np.maximum(s.dt[1:], 1e-9)
            diff = x[1:] - x[:-1]
            dq = diff[:, : 2 * n]
            if m.velocity:
                dq = dq - s.dt[1:, None] * x[:-1, m.v0 :]
                dv = diff[:, m.v0 :]
                total += 0.5 * float(np.sum(dv**2 / (m.velocity_walk**2 * dtp[:, None])))
            total += 0.5 * float(np.sum(dq**2 / (m.q_walk**2 * dtp[:, None])))
            rd = diff[:, 2 * n : 3 * n] / (m.drift_walk * np.sqrt(dtp))[:, None]
            total += float(np.sum(_robust_cost(rd, m.robust, m.robust_k)))
            if m.torsion:
                step2 = 2.0 * s.dt[1:, None] * s.torsion_sigma[1:] ** 2 / m.torsion_time
                total += 0.5 * float(np.sum(diff[:, 3 * n : 4 * n] ** 2 / step2))
        return total

    def solve(
        self, s: WindowState, max_iterations: int = 20, rel_tol: float = 1e-4
    ) -> tuple[WindowState, Array]:
        """Gauss-Newton with step halving over the whole window (as
        :func:`pcc_estimation.estimators.smoother_batch.gauss_newton` on gtsam's factors): the
        window at the optimum and the banded Cholesky factor there (for
        :meth:`marginal_covariances`)."""
        error = self.cost(s, s.x)
        for _ in range(max_iterations):
            x_new, cb, _, _ = self.step(s)
            dx = x_new - s.x
            step = 1.0
            while True:
                trial = s.x + step * dx
                trial_error = self.cost(s, trial)
                if trial_error <= error or step < 1e-3:
                    break
                step *= 0.5
            converged = error - trial_error <= rel_tol * max(abs(error), 1e-300)
            s, error = _with_x(s, trial), trial_error
            if converged:
                break
        lin = self.linearise(s, s.x)
        ab, _ = self._system(s, s.x, lin)
        return s, cholesky_banded(ab, lower=False, check_finite=False)

    def marginal_covariances(self, cb: Array, nk: int) -> Array:
        """Every frame's marginal covariance (K, d, d) from the banded Cholesky factor ``U`` of
        the window (``H = U^T U``, U block upper bidiagonal with blocks ``U_k`` on and ``V_k``
        right of the diagonal): ``Z_k = U_k^{-1} U_k^{-T} + A_k Z_{k+1} A_k^T``,
        ``A_k = U_k^{-1} V_k``, from the newest frame back (the diagonal blocks of ``H^{-1}``
        without forming it)."""
        d = self.model.d
        base = (d * np.arange(nk))[:, None]
        Ud = np.zeros((nk, d, d))
        Ud[:, self._ra, self._ca] = cb[(d + self._ra - self._ca)[None, :], base + self._ca[None, :]]
        Ui = np.linalg.inv(Ud)
        P = Ui @ np.swapaxes(Ui, 1, 2)
        Z = np.empty((nk, d, d))
        Z[-1] = P[-1]
        if nk > 1:
            V = np.zeros((nk - 1, d, d))
            # block (k, k + 1): entry (a, b), b <= a, at band row a - b
            V[:, self._rl, self._cl] = cb[
                (self._rl - self._cl)[None, :], base[1:] + self._cl[None, :]
            ]
            A = Ui[:-1] @ V
            At = np.swapaxes(A, 1, 2)
            for k in range(nk - 2, -1, -1):
                Z[k] = P[k] + A[k] @ Z[k + 1] @ At[k]
        return Z

    def _marginalise(
        self, s: WindowState, x: Array, lin: _Linearisation, x_lin: Array, cov: Array | None
    ) -> WindowState:
        """Drop the frames older than the lag; what they said about the oldest frame kept
        becomes its prior (Schur complement at the linearisation point ``x_lin``)."""
        t_new = s.t[-1]
        drop = 0
        A, g, xb = s.prior_info, s.prior_grad, s.prior_x
        nk = len(x)
        while drop < nk - 1 and s.t[drop] < t_new - self.model.lag:
            p = drop
            H00 = A + lin.Hu[p] + lin.Hll[p]
            g0 = g + A @ (x_lin[p] - xb) + lin.gu[p] + lin.gl[p]
            H01 = lin.Hlr[p]
            c, low = _cho(H00)
            S = _cho_solve(c, low, H01)  # H00^{-1} H01
            A = lin.Hrr[p] - H01.T @ S
            A = 0.5 * (A + A.T)
            g = lin.gr[p] - S.T @ g0
            xb = x_lin[p + 1]
            drop += 1
        if drop:
            return replace(
                s,
                t=s.t[drop:],
                dt=s.dt[drop:],
                R=s.R[drop:],
                tendon_q=s.tendon_q[drop:],
                tendon_sigma=s.tendon_sigma[drop:],
                torsion_sigma=s.torsion_sigma[drop:],
                x=x[drop:],
                prior_info=A,
                prior_grad=g,
                prior_x=xb.copy(),
                cov=cov,
            )
        return _with_x(s, x, cov)


def _with_prior(s: WindowState, info: Array, mean: Array) -> WindowState:
    mean = np.asarray(mean, float).copy()
    return replace(s, prior_info=info, prior_grad=np.zeros_like(mean), prior_x=mean)


def _with_x(s: WindowState, x: Array, cov: Array | None = None) -> WindowState:
    return replace(s, x=x, cov=cov)


def _cho(H: Array) -> tuple[Array, bool]:
    return cho_factor(H, lower=False, check_finite=False)


def _cho_solve(c: Array, low: bool, b: Array) -> Array:
    return cho_solve((c, low), b, check_finite=False)
