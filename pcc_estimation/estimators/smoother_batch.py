"""The smoother's offline mode (``batch=1``): every frame smoothed with the past and the future.

The whole recording's graph of the smoother's factors, solved by Gauss-Newton: in one piece, or
on overlapping chunks of ``chunk`` s with ``overlap`` s on each side (:func:`chunk_plan`), each an
independent, picklable task (:class:`ChunkTask`, :func:`solve_chunk`) that ``map_chunks`` can run
anywhere (Dask workers: ``pcc reprocess --workers``, ``--scheduler``), the kept parts stitched.
With ``solver="window"`` (the default) every piece is one numpy window
(:class:`~pcc_estimation.estimators.window.WindowSolver`); with ``solver="isam2"`` gtsam's graph
(:meth:`BatchSmoothing._solve_graph`, :func:`gauss_newton`), the reference they are tested
against. :class:`BatchSmoothing` holds the smoother's batch methods (a mixin of
:class:`~pcc_estimation.estimators.graph.SmootherEstimator`, whose model it uses).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import schema
from ..calibration import Calibration
from ..progress import Progress
from ..recording import Recording
from ._lazy import LazyModule
from .base import frames_of
from .lengths import TendonReading, update_lengths
from .window import WindowSolver

if TYPE_CHECKING:
    import gtsam

    from .. import factors as F
    from .graph import SmootherParams
else:
    gtsam = LazyModule("gtsam", globals(), "gtsam")
    F = LazyModule("pcc_estimation.factors", globals(), "F")

__all__ = [
    "BatchSmoothing",
    "ChunkResult",
    "ChunkTask",
    "chunk_plan",
    "gauss_newton",
    "solve_chunk",
]

Array = NDArray[np.float64]


class BatchSmoothing:
    """The smoother's ``batch=1`` methods (mixed into ``SmootherEstimator``)."""

    def _run_batch(
        self,
        recording: Recording,
        cal: Calibration,
        progress: bool | Progress,
        map_chunks: ChunkMapper | None,
    ) -> pd.DataFrame:
        """``batch=True`` after the calibration: one piece or overlapping chunks (see
        :meth:`SmootherEstimator.run`)."""
        n = cal.n
        valid_rows = np.flatnonzero(np.asarray(recording.valid, dtype=bool))
        plan = chunk_plan(
            recording.t[valid_rows].astype(float),
            self.params.chunk,
            self.params.overlap,
            recording.meta.calibration.straight_until,
        )
        R_all = recording.R_imu()
        # Warm start: the closed form gives every frame's q and drift in one vectorised pass
        # (over the whole recording, so every chunk starts from the same numbers).
        from .static import ClosedFormEstimator

        cf = ClosedFormEstimator().run(recording, cal)
        q0 = cf[[c for i in range(1, n + 1) for c in schema.est_q(i)]].to_numpy(float)
        d0 = cf[[schema.est_drift(i) for i in range(1, n + 1)]].to_numpy(float)
        readings: list[TendonReading | None] = [
            self._tendon_reading(f) for f in frames_of(recording) if f.valid
        ]
        rows_v = valid_rows
        t = recording.t[rows_v].astype(float)
        R_W = cal.world_orientations(R_all[rows_v]).reshape(-1, n, 3, 3)
        # what the tendons say about q, stacked (NaN where a frame or segment has nothing): the
        # tasks stay plain arrays, a few bytes per frame, whatever runs them
        tendon_q = tendon_var = None
        if any(r is not None for r in readings):
            tendon_q = np.full((len(rows_v), n, 2), np.nan)
            tendon_var = np.full((len(rows_v), n), np.nan)
            for j, r in enumerate(readings):
                if r is not None:
                    tendon_q[j], tendon_var[j] = r.q, r.q_var
        tasks = [
            ChunkTask(
                self.params,
                cal,
                lo,
                t[lo:hi],
                R_W[lo:hi],
                None if tendon_q is None else tendon_q[lo:hi],
                None if tendon_var is None else tendon_var[lo:hi],
                q0[rows_v[lo:hi]],
                d0[rows_v[lo:hi]],
                lo == 0,
                (a - lo, b - lo),
            )
            for lo, hi, a, b in plan
        ]
        if map_chunks is None or len(tasks) < 2:
            results = []
            for task in tasks:
                results.append(solve_chunk(task))
                if isinstance(progress, Progress):
                    progress.update(task.keep[1] - task.keep[0])
        else:
            results = list(map_chunks(solve_chunk, tasks))
        return self._stitch(recording, rows_v, readings, results)

    def _stitch(
        self,
        recording: Recording,
        rows_v: NDArray[np.int_],
        readings: list[TendonReading | None],
        results: list[ChunkResult],
    ) -> pd.DataFrame:
        """The chunks' kept frames as the estimate table (one row per input frame, invalid
        frames NaN, the columns of :meth:`Estimate.row`); the state left as after the last
        valid frame. Column by column: the tip in one batch, only the tendons' length filter
        (:meth:`_finish`'s, with its state) frame by frame."""
        n = self.calibration.n
        V = len(rows_v)

        def cat(name: str, shape: tuple[int, ...]) -> Array:
            parts = [getattr(r, name) for r in results]
            return np.concatenate(parts) if parts else np.zeros((0, *shape))

        q, drift = cat("q", (n, 2)), cat("drift", (n,))
        q_std, d_std = cat("q_std", (n, 2)), cat("drift_std", (n,))
        tors = cat("torsion", (n,)) if self._torsion else None
        lengths = None
        if self._lengths is not None:
            cal = self.calibration
            lengths = np.empty((V, n))
            t_v = recording.t[rows_v]
            for j in range(V):
                if readings[j] is not None:
                    self._lengths = update_lengths(
                        self._lengths,
                        float(t_v[j]),
                        readings[j],
                        q[j],
                        cal.tendons,
                        self.params,
                        self.filters_lengths,
                    )
                lengths[j] = self._lengths.L
        tip = self.tip(q, lengths) if V else np.zeros((0, 3))
        F_all = len(recording)
        cols: dict[str, Array] = {schema.T: recording.t.astype(float)}

        def put(names: list[str], values: Array) -> None:
            for c, name in enumerate(names):
                col = np.full(F_all, np.nan)
                col[rows_v] = values[:, c]
                cols[name] = col

        put([c for i in range(n) for c in schema.est_q(i + 1)], q.reshape(V, 2 * n))
        put([schema.est_drift(i + 1) for i in range(n)], drift)
        put(list(schema.TIP), tip)
        put([c for i in range(n) for c in schema.est_q_std(i + 1)], q_std.reshape(V, 2 * n))
        put([schema.est_drift_std(i + 1) for i in range(n)], d_std)
        if lengths is not None:
            put([schema.est_length(i + 1) for i in range(n)], lengths)
        if tors is not None:
            put([schema.imu_diagnostic(i + 1, "torsion") for i in range(n)], tors)
        valid = np.zeros(F_all)
        valid[rows_v] = 1.0
        cols[schema.VALID] = valid
        if V:
            # as the one-piece run leaves it: the last frame's estimate
            self._state = replace(
                self._state,
                k=V - 1,
                t=float(recording.t[rows_v[-1]]),
                q=q[-1].copy(),
                drift=drift[-1].copy(),
                torsion=None if tors is None else tors[-1].copy(),
            )
        return pd.DataFrame(cols)

    def _solve(self, task: ChunkTask) -> ChunkResult:
        """One chunk's batch solve: with ``solver="window"`` the chunk as one numpy window
        (:meth:`.window.WindowSolver.solve`, the same passes as the whole recording's), else
        gtsam's graph (:meth:`_solve_graph`)."""
        solver = self._window
        if solver is None:
            return self._solve_graph(task)
        n = self.calibration.n
        p = self.params
        m = len(task.t)
        a, b = task.keep
        d = solver.model.d
        x0 = np.zeros((m, d))
        warm = np.all(np.isfinite(task.q0), axis=1) & np.all(np.isfinite(task.d0), axis=1)
        x0[warm, : 2 * n] = task.q0[warm]
        x0[warm, 2 * n : 3 * n] = task.d0[warm]
        tors_sigma = np.broadcast_to(
            np.asarray(self._torsion_sigma, float) if self._torsion else 1.0, (n,)
        )
        mean = sigma = None
        if not task.at_start:
            # a chunk after the first: wide priors on its warm start (chunk_prior_deg), the
            # torsion at its stationary std
            wide = math.radians(p.chunk_prior_deg)
            sigma = np.maximum(solver.model.prior, wide)
            if self._torsion:
                sigma[3 * n : 4 * n] = tors_sigma
            mean = x0[0].copy() if m and warm[0] else np.zeros(d)
        tq = ts = None
        if p.tendon_q_sigma_deg > 0 and task.tendon_q is not None:
            tq, ts = task.tendon_q, np.sqrt(task.tendon_q_var)
        if m == 0:
            return _window_chunk_result(n, np.zeros((0, d)), None, self._torsion)
        win = solver.of_frames(task.t, task.R_W_imu, x0, tq, ts, tors_sigma, mean, sigma)
        if p.robust != "huber":
            win, _ = WindowSolver(replace(solver.model, robust="huber")).solve(
                win, p.batch_max_iterations
            )
        win, cb = solver.solve(win, p.batch_max_iterations)
        cov = solver.marginal_covariances(cb, m)[a:b] if p.std else None
        return _window_chunk_result(n, win.x[a:b], cov, self._torsion)

    def _solve_graph(self, task: ChunkTask) -> ChunkResult:
        """One chunk's batch solve on gtsam (the reference of :meth:`_solve`): its frames'
        graph, a convex (Huber) pass, the configured loss, and the marginals of the kept
        frames."""
        n = self.calibration.n
        # The same graph twice but for the drift walk's loss: a convex (Huber) pass from the
        # noisy closed-form start converges in a few steps; the configured loss then refines it
        # (a redescending loss from a noisy start converges slowly, to a worse optimum).
        graph = gtsam.NonlinearFactorGraph()
        convex = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        m = len(task.t)
        # one cache per frame factor, shared by its copies in both graphs, filled ahead of each
        # linearisation and error by one vectorised pass over the chunk (prime below)
        caches: list[dict] = [{} for _ in range(m)]
        two_pass = self.params.robust != "huber"
        cv = self._const_velocity()
        # frame after frame: the chain's natural elimination order (banded, no fill-in beyond
        # a frame's neighbours), found once instead of by COLAMD at every solve
        ordering = gtsam.Ordering()
        for j in range(m):
            k = task.k0 + j
            dt = None if j == 0 else max(float(task.t[j] - task.t[j - 1]), 1e-6)
            warm = bool(np.all(np.isfinite(task.q0[j])) and np.all(np.isfinite(task.d0[j])))
            start = None
            if j == 0 and not task.at_start:
                start = (
                    task.q0[j].reshape(n, 2).copy() if warm else np.zeros((n, 2)),
                    task.d0[j].copy() if warm else np.zeros(n),
                )
            common = self._frame_factors(
                k,
                dt,
                task.R_W_imu[j],
                tendons=None
                if task.tendon_q is None
                else TendonReading(task.tendon_q[j], task.tendon_q_var[j], np.empty(0)),
                start=start,
                cache=caches[j],
                drift_walk=False,
            )
            graph.push_back(common)
            if dt is not None:
                graph.push_back(self._drift_walks(k, dt, self.params.robust))
            if two_pass:
                convex.push_back(common)
                if dt is not None:
                    convex.push_back(self._drift_walks(k, dt, "huber"))
            # the warm start (else the calibration's straight, drift-free state)
            for i in range(n):
                values.insert(
                    F.q_key(i, k), task.q0[j, 2 * i : 2 * i + 2].copy() if warm else np.zeros(2)
                )
            for i in range(n):
                values.insert(F.drift_key(i, k), float(task.d0[j, i]) if warm else 0.0)
            for i in range(n if self._torsion else 0):
                values.insert(F.torsion_key(i, k), 0.0)
            for i in range(n if cv else 0):
                values.insert(F.velocity_key(i, k), np.zeros(2))
            for key in self._frame_keys(k):
                ordering.push_back(key)
        cal = self.calibration
        prime = partial(
            F.prime_frame_caches,
            caches,
            k0=task.k0,
            R_measured=task.R_W_imu,
            R_W_0=cal.R_W_0,
            imu_s=cal.imu_s,
            R_mount=cal.R_mount,
            torsion=self._torsion,
        )
        if m == 0:
            prime = None
        iters = self.params.batch_max_iterations
        if two_pass:
            values = gauss_newton(convex, values, iters, prime=prime, ordering=ordering)
        result = gauss_newton(graph, values, iters, prime=prime, ordering=ordering)
        a, b = task.keep
        marg = None
        if self.params.std and m:
            prime(result, jacobians=True)
            marg = gtsam.Marginals(graph, result)
        q = np.empty((b - a, n, 2))
        drift = np.empty((b - a, n))
        q_std = np.full((b - a, n, 2), np.nan)
        d_std = np.full((b - a, n), np.nan)
        tors = np.empty((b - a, n)) if self._torsion else None
        for j in range(a, b):
            kk = task.k0 + j
            q[j - a], drift[j - a] = self._read(result, kk)
            if tors is not None:
                tors[j - a] = self._read_torsion(result, kk)
            if marg is not None:
                for i in range(n):
                    q_std[j - a, i] = np.sqrt(np.diag(marg.marginalCovariance(F.q_key(i, kk))))
                    d_std[j - a, i] = math.sqrt(marg.marginalCovariance(F.drift_key(i, kk))[0, 0])
        return ChunkResult(q, drift, q_std, d_std, tors)


ChunkMapper = Callable[[Callable[[Any], Any], list[Any]], list[Any]]


@dataclass(frozen=True, eq=False)
class ChunkTask:
    """One chunk of the smoother's batch mode: plain arrays, picklable (a Dask task).

    Attributes
    ----------
    params : SmootherParams
    calibration : Calibration
    k0 : int
        Index of its first frame among the recording's valid frames (the variables' keys).
    t : ndarray, shape (m,)
        Its frames' times, s.
    R_W_imu : ndarray, shape (m, n, 3, 3)
        Calibrated drifting orientations, W.
    tendon_q : ndarray, shape (m, n, 2), or None
        The tendons' q of each frame and segment, rad (NaN where they say nothing; None
        without tendons).
    tendon_q_var : ndarray, shape (m, n), or None
        Its variance per component, rad^2.
    q0 : ndarray, shape (m, 2 n)
        Closed-form warm start of q, rad (NaN where it has none).
    d0 : ndarray, shape (m, n)
        ... of the drift, rad.
    at_start : bool
        Its first frame is the recording's first (the calibration priors); else the wide
        priors on the warm start (``chunk_prior_deg``).
    keep : tuple of int
        The frames it reports, ``[a, b)`` of its own.
    """

    params: SmootherParams
    calibration: Calibration
    k0: int
    t: Array
    R_W_imu: Array
    tendon_q: Array | None
    tendon_q_var: Array | None
    q0: Array
    d0: Array
    at_start: bool
    keep: tuple[int, int]


@dataclass(frozen=True, eq=False)
class ChunkResult:
    """A chunk's kept frames: q (m, n, 2), drift (m, n), their stds (same shapes; NaN without
    ``std``), all rad; torsion (m, n), rad, or None."""

    q: Array
    drift: Array
    q_std: Array
    drift_std: Array
    torsion: Array | None


def solve_chunk(task: ChunkTask) -> ChunkResult:
    """Solve one chunk (module-level, so Dask workers can run it).

    Parameters
    ----------
    task : ChunkTask

    Returns
    -------
    ChunkResult
    """
    from .graph import SmootherEstimator

    est = SmootherEstimator(task.params)
    est.reset(task.calibration)
    return est._solve(task)


def chunk_plan(
    t: Array, chunk: float, overlap: float, straight_until: float = -math.inf
) -> list[tuple[int, int, int, int]]:
    """Split frames into overlapping chunks.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Times of the valid frames, s, increasing.
    chunk : float
        Length of each chunk's kept part, s (0: one piece). The span is cut into
        ``round(span / chunk)`` equal parts: fewer than 2, one piece.
    overlap : float
        Frames solved with a chunk on each side of its kept part, s.
    straight_until : float
        End of the calibration window, s: no cut falls inside it (the first chunk keeps the
        whole window, solved with the calibration priors).

    Returns
    -------
    list of tuple
        ``(lo, hi, a, b)`` per chunk: solve frames ``[lo, hi)``, keep ``[a, b)``; the kept parts
        tile ``[0, m)`` in order.
    """
    m = len(t)
    span = float(t[-1] - t[0]) if m else 0.0
    pieces = int(round(span / chunk)) if chunk > 0 else 1
    if pieces < 2:
        return [(0, m, 0, m)]
    edges = t[0] + span * np.arange(1, pieces) / pieces
    cuts = np.unique(np.searchsorted(t, edges[edges > straight_until]))
    bounds = [0, *(int(c) for c in cuts if 0 < c < m), m]
    plan = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=False):
        lo = 0 if a == 0 else int(np.searchsorted(t, t[a] - overlap, side="left"))
        hi = m if b == m else int(np.searchsorted(t, t[b - 1] + overlap, side="right"))
        plan.append((lo, hi, a, b))
    return plan


def gauss_newton(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    max_iterations: int = 20,
    rel_tol: float = 1e-4,
    prime: Callable[..., None] | None = None,
    ordering: gtsam.Ordering | None = None,
) -> gtsam.Values:
    """Gauss-Newton with step halving, driven from Python.

    gtsam's own optimizers hand their internal ``Values`` to every Python ``CustomFactor``
    callback, and the binding copies it each time (measured: ~0.1 us per variable per callback,
    so a whole-recording graph spends minutes copying). Linearising from Python passes our own
    ``Values`` by reference instead; the linear solves stay in gtsam. ``prime(values,
    jacobians=bool)``, where given, is called before each linearisation (True) and error (False)
    at ``values`` (the smoother fills its factors' caches there). ``ordering``: the
    elimination order of the linear solves (default: gtsam's COLAMD at each).
    """
    if prime is not None:
        prime(values, jacobians=False)
    error = graph.error(values)
    for _ in range(max_iterations):
        if prime is not None:
            prime(values, jacobians=True)
        linear = graph.linearize(values)
        delta = linear.optimize() if ordering is None else linear.optimize(ordering)
        step = 1.0
        while True:
            trial = values.retract(delta if step == 1.0 else _scaled(delta, step))
            if prime is not None:
                prime(trial, jacobians=False)
            trial_error = graph.error(trial)
            if trial_error <= error or step < 1e-3:
                break
            step *= 0.5
        converged = error - trial_error <= rel_tol * max(error, 1e-300)
        values, error = trial, trial_error
        if converged:
            break
    return values


def _scaled(delta: gtsam.VectorValues, factor: float) -> gtsam.VectorValues:
    # (VectorValues has no keys() in the Python binding: the loop this was would raise)
    return delta.scale(factor)


def _window_chunk_result(n: int, x: Array, cov: Array | None, torsion: bool) -> ChunkResult:
    """A chunk's kept frames from the window's solution ``x`` (m, d) (its variable order:
    :mod:`.window`) and their covariance blocks (m, d, d)."""
    m = len(x)
    q = x[:, : 2 * n].reshape(m, n, 2).copy()
    drift = x[:, 2 * n : 3 * n].copy()
    if cov is None:
        q_std = np.full((m, n, 2), np.nan)
        d_std = np.full((m, n), np.nan)
    else:
        diag = np.diagonal(cov, axis1=1, axis2=2)
        q_std = np.sqrt(diag[:, : 2 * n]).reshape(m, n, 2)
        d_std = np.sqrt(diag[:, 2 * n : 3 * n])
    tors = x[:, 3 * n : 4 * n].copy() if torsion else None
    return ChunkResult(q, drift, q_std, d_std, tors)
