"""The smoother's whole-recording graph as a banded least-squares problem, solved in numpy.

A batch graph over frames ``0..m-1`` couples each frame's variables only with its neighbours'
(IMU factors within a frame, walks and constant velocity between consecutive frames), so with
the variables ordered frame after frame its Gauss-Newton system is block tridiagonal: a banded
matrix of half-bandwidth ``2 D - 1`` for ``D`` variables per frame. This module evaluates the
same factors as the gtsam graph of :meth:`SmootherEstimator._solve_graph
<pcc_estimation.estimators.graph.SmootherEstimator>` (the frame factor through the vectorised
:func:`pcc_estimation.factors.frame_residuals`, every other factor as scalar residuals
linear in up to three variables, with gtsam's Huber and Cauchy losses and their reweighting),
solves each step with LAPACK's banded Cholesky and takes the marginal covariance of every frame
from the factor by the block form of Takahashi's recursion. Tested equal to the gtsam graph
(its Gauss-Newton and ``Marginals``) to rounding: no Python callback, no per-key lookup.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_solve_banded, cholesky_banded

__all__ = ["LOSS_GAUSS", "LOSS_HUBER", "LOSS_CAUCHY", "Terms", "FrameFactors", "BandedProblem"]

Array = NDArray[np.float64]

#: Loss of a group of residuals: plain least squares, Huber, Cauchy (gtsam's mEstimators).
LOSS_GAUSS, LOSS_HUBER, LOSS_CAUCHY = 0, 1, 2


@dataclass(frozen=True)
class Terms:
    """Scalar residuals ``r = sum_p c[:, p] x[idx[:, p]] - mu``, whitened ``z = r / sigma``.

    Attributes
    ----------
    idx : ndarray of int, shape (T, 3)
        Flat indices of the (up to three) variables of each residual (unused: coefficient 0
        and the first one's index).
    c : ndarray, shape (T, 3)
        Their coefficients.
    mu : ndarray, shape (T,)
        Means (the measurement), in the variables' units.
    sigma : ndarray, shape (T,)
        Standard deviations, same units.
    group : ndarray of int, shape (T,)
        The robust group of each residual (0..G-1): a group's loss acts on the norm of its
        whitened residuals (gtsam's robust noise model on a vector factor).
    loss : ndarray of int, shape (G,)
        ``LOSS_*`` of each group.
    k : ndarray, shape (G,)
        The M-estimator's threshold of each group, in sigmas (unused for ``LOSS_GAUSS``).
    """

    idx: NDArray[np.int_]
    c: Array
    mu: Array
    sigma: Array
    group: NDArray[np.int_]
    loss: NDArray[np.int_]
    k: Array

    def _whitened(self, x: Array) -> tuple[Array, Array]:
        """Whitened residuals (T,) and the squared norm of each group (G,)."""
        z = ((self.c * x[self.idx]).sum(axis=1) - self.mu) / self.sigma
        return z, np.bincount(self.group, z * z, minlength=len(self.loss))

    def error(self, x: Array) -> float:
        """Sum of the groups' losses (gtsam's factor errors)."""
        _, s2 = self._whitened(x)
        k, loss = self.k, self.loss
        nz = np.sqrt(s2)
        huber = np.where(nz <= k, 0.5 * s2, k * nz - 0.5 * k * k)
        cauchy = 0.5 * k * k * np.log1p(s2 / np.where(loss == LOSS_CAUCHY, k * k, 1.0))
        out = np.where(loss == LOSS_HUBER, huber, np.where(loss == LOSS_CAUCHY, cauchy, 0.5 * s2))
        return float(out.sum())

    def linearize(self, x: Array) -> tuple[Array, Array]:
        """Whitened, reweighted Jacobian entries (T, 3) and right-hand sides (T,): each row of
        ``A`` is ``c / sigma * sqrt(w)``, its ``b`` is ``-z sqrt(w)``, with gtsam's weight of
        the group's whitened norm."""
        z, s2 = self._whitened(x)
        k, loss = self.k, self.loss
        nz = np.sqrt(s2)
        w = np.ones_like(s2)
        huber = loss == LOSS_HUBER
        w[huber] = np.where(nz[huber] <= k[huber], 1.0, k[huber] / np.maximum(nz[huber], 1e-300))
        cauchy = loss == LOSS_CAUCHY
        w[cauchy] = k[cauchy] ** 2 / (k[cauchy] ** 2 + s2[cauchy])
        sw = np.sqrt(w)[self.group]
        return self.c / self.sigma[:, None] * sw[:, None], -z * sw


@dataclass(frozen=True)
class FrameFactors:
    """The IMU orientation factors, one per frame (:func:`~pcc_estimation.factors.frame_residuals`).

    Attributes
    ----------
    residual : callable
        ``residual(x (m, D), jacobians) -> (e (m, 3 n), J (m, 3 n, D) or None)``: the frames'
        residuals, rad, and their Jacobians in the frame's own variables.
    sigma : ndarray, shape (3 n,)
        Per residual row, rad.
    """

    residual: object
    sigma: Array


@dataclass(frozen=True)
class BandedProblem:
    """A batch graph of m frames of D variables each, in frame order.

    Attributes
    ----------
    m, D : int
        Frames and variables per frame.
    frames : FrameFactors
    terms : Terms
    """

    m: int
    D: int
    frames: FrameFactors
    terms: Terms

    @property
    def u(self) -> int:
        """Half-bandwidth of the system: a variable couples with the next frame's last."""
        return 2 * self.D - 1

    def error(self, x: Array) -> float:
        """The graph's error (gtsam's ``graph.error``) at ``x`` (m, D)."""
        e, _ = self.frames.residual(x, False)
        z = e / self.frames.sigma
        return 0.5 * float(np.einsum("ij,ij->", z, z)) + self.terms.error(x.reshape(-1))

    def normal_equations(self, x: Array) -> tuple[Array, Array]:
        """The Gauss-Newton system at ``x``: ``A^T A`` in LAPACK's upper banded storage
        (u + 1, m D) and ``A^T b`` (m D,)."""
        m, D, u = self.m, self.D, self.u
        N = m * D
        ab = np.zeros((u + 1, N))
        g = np.zeros(N)
        # the frame factors: a dense (D, D) block per frame
        e, J = self.frames.residual(x, True)
        Jw = J / self.frames.sigma[None, :, None]
        bw = -e / self.frames.sigma
        Hb = np.einsum("kra,krb->kab", Jw, Jw)
        a, b = np.triu_indices(D)
        cols = np.arange(m)[:, None] * D + b[None, :]
        ab[u + a - b, cols] += Hb[:, a, b]
        g += np.einsum("kra,kr->ka", Jw, bw).reshape(-1)
        # the scalar residuals: every pair of their variables, into the upper triangle, in one
        # bincount (a pair of two distinct entries appears twice in A^T A's full matrix: its
        # upper copy once; the same variable in both places of a pair is the diagonal, A_p A_q
        # once per ordered pair)
        A, r = self.terms.linearize(x.reshape(-1))
        idx = self.terms.idx
        g += np.bincount(idx.reshape(-1), (A * r[:, None]).reshape(-1), minlength=N)
        flats, vals = [], []
        for p in range(3):
            for q in range(p, 3):
                v = A[:, p] * A[:, q]
                used = v != 0.0
                lo = np.minimum(idx[used, p], idx[used, q])
                hi = np.maximum(idx[used, p], idx[used, q])
                flats.append((u + lo - hi) * N + hi)
                vals.append(np.where((p != q) & (lo == hi), 2.0, 1.0) * v[used])
        ab += np.bincount(
            np.concatenate(flats), np.concatenate(vals), minlength=(u + 1) * N
        ).reshape(u + 1, N)
        return ab, g

    def solve(self, x: Array) -> tuple[Array, Array]:
        """The Gauss-Newton step at ``x`` (m, D) and the banded Cholesky factor it used."""
        ab, g = self.normal_equations(x)
        U = cholesky_banded(ab, lower=False)
        return cho_solve_banded((U, False), g).reshape(self.m, self.D), U

    def gauss_newton(self, x: Array, max_iterations: int = 20, rel_tol: float = 1e-4) -> Array:
        """Gauss-Newton with step halving: the same steps and stopping rule as
        :func:`pcc_estimation.estimators.graph.gauss_newton` on the gtsam graph."""
        error = self.error(x)
        for _ in range(max_iterations):
            delta, _ = self.solve(x)
            step = 1.0
            while True:
                trial = x + (delta if step == 1.0 else step * delta)
                trial_error = self.error(trial)
                if trial_error <= error or step < 1e-3:
                    break
                step *= 0.5
            converged = error - trial_error <= rel_tol * max(error, 1e-300)
            x, error = trial, trial_error
            if converged:
                break
        return x

    def marginals(self, x: Array) -> Array:
        """Marginal covariance of each frame's variables at ``x``: (m, D, D).

        With ``A^T A = U^T U`` block upper bidiagonal (diagonal blocks ``U_k``, above them
        ``V_k``), ``Sigma = U^{-1} U^{-T}`` gives, from the last frame backwards,
        ``Sigma_kk = P_k + X_k Sigma_{k+1,k+1} X_k^T`` with ``X_k = U_k^{-1} V_k`` and
        ``P_k = U_k^{-1} U_k^{-T}``: only the diagonal blocks are ever formed.
        """
        m, D, u = self.m, self.D, self.u
        ab, _ = self.normal_equations(x)
        U = cholesky_banded(ab, lower=False)
        a, b = np.meshgrid(np.arange(D), np.arange(D), indexing="ij")
        base = np.arange(m)[:, None, None] * D
        upper = a <= b
        Ud = np.where(upper, U[np.where(upper, u + a - b, 0), base + b], 0.0)
        Uinv = np.linalg.inv(Ud)
        P = Uinv @ np.swapaxes(Uinv, 1, 2)
        S = np.empty((m, D, D))
        S[m - 1] = P[m - 1]
        if m > 1:
            V = U[u + a - b - D, base[:-1] + D + b]
            X = Uinv[:-1] @ V
            for k in range(m - 2, -1, -1):
                S[k] = P[k] + X[k] @ S[k + 1] @ X[k].T
        return S
