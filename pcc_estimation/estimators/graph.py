"""Factor-graph estimators on GTSAM: ``graph`` (one small graph per frame) and ``smoother``.

Both solve all segments jointly (unlike the seed's base-to-tip sequence) with the factors of
``pcc_estimation.factors``: per frame one IMU orientation factor per IMU on ``q_1..q_i, theta_i``,
and between frames a random walk (or constant velocity) for every ``q_i`` and a robust random walk
for every drift ``theta_i``. Because the drift is carried from frame to frame, they keep working
where one frame cannot tell drift from bending (a horizontal base near straight) and where the
two closed-form roots meet.

Noise defaults follow from the recording: the per-frame random-walk sigmas are densities times
``sqrt(dt)`` with ``dt`` the actual frame interval, and the IMU orientation noise, unless given, is
measured from the calibration window's scatter (RMS angle / sqrt(3) per axis).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import schema
from ..calibration import Calibration
from ..errors import UsageError
from ..progress import Progress
from ..recording import Recording
from ._lazy import LazyModule
from .banded import LOSS_CAUCHY, LOSS_GAUSS, LOSS_HUBER, BandedProblem, FrameFactors, Terms
from .base import Estimate, Estimator, frames_of
from .lengths import TendonReading, update_lengths
from .noise import ImuModelParams, adapt_torsion_var
from .params import param
from .window import WindowModel, WindowSolver, WindowState

if TYPE_CHECKING:
    import gtsam

    from .. import factors as F
else:
    # gtsam (and the factors on it) load on first use: naming and describing this estimator,
    # as every --help does, costs nothing.
    gtsam = LazyModule("gtsam", globals(), "gtsam")
    F = LazyModule("pcc_estimation.factors", globals(), "F")

__all__ = [
    "GraphParams",
    "GraphEstimator",
    "SmootherParams",
    "SmootherEstimator",
    "ChunkTask",
    "ChunkResult",
    "chunk_plan",
    "solve_chunk",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GraphParams(ImuModelParams):
    """Noise model of the factor-graph estimators (:class:`ImuModelParams` and the below)."""

    # Loss of the drift walk: "cauchy" (redescending: a magnetometer-loss jump costs about the
    # same whatever its size, so the IMU factors move the drift across it at once), "huber" or
    # "none".
    robust: str = param("cauchy", choices=("cauchy", "huber", "none"))
    robust_k: float = param(1.0, "sigma", gt=0)  # M-estimator scale, in sigmas of the drift step
    # model of q
    motion: str = param("random-walk", choices=("random-walk", "constant-velocity"))
    # Constant velocity: random walk of dq/dt, rad/s/sqrt(s), and the small q noise left over.
    velocity_walk: float = param(2.0, "rad/s/sqrt(s)", gt=0)
    prior_velocity_sigma: float = param(0.05, "rad/s", gt=0)  # at calibration


@dataclass(frozen=True)
class SmootherParams(GraphParams):
    """:class:`GraphParams` plus the smoother's window."""

    lag: float = param(1.0, "s", gt=0)  # fixed-lag window
    # How the window is solved: "window", every factor relinearised in one numpy pass per update
    # and the banded system solved directly (estimators/window.py: the same cost every update);
    # "isam2", gtsam's IncrementalFixedLagSmoother (the relinearisation thresholds below).
    solver: str = param("window", choices=("window", "isam2"))
    batch: bool = param(False)  # offline: one graph over the whole recording, smoothed (run() only)
    # ISAM2 relinearisation threshold of q (and v), rad (0: relinearise on every move)
    relinearize_threshold: float = param(0.01, "rad", ge=0)
    drift_relinearize_threshold: float = param(3e-4, "rad", ge=0)  # ... of the drift angles
    # ISAM2 checks for relinearisation every this many updates
    relinearize_skip: int = param(1, ge=1)
    # Frames that share one smoother timestamp, so they leave the window together. With one
    # frame per timestamp gtsam's IncrementalFixedLagSmoother relinearises every factor of the
    # window at each update (measured: ~180 Python callbacks, 12 ms per update at 100 Hz, 1 s
    # lag); with two or more, two callbacks and 0.3 ms. The window then spans lag to lag plus
    # (marginalize_every - 1) frames.
    marginalize_every: int = param(2, ge=1)
    # Further ISAM2 steps in a frame whose drift estimate moved by more than iterate_above_deg
    # from the last frame (a jump), while the newest estimate still moves by over settle_tol.
    extra_iterations: int = param(5, ge=0)
    iterate_above_deg: float = param(0.5, "deg", ge=0)
    settle_tol: float = param(1e-5, "rad", ge=0)
    std: bool = param(True)  # compute marginal standard deviations (*_std columns)
    batch_max_iterations: int = param(20, ge=1)  # Gauss-Newton iterations of the batch mode
    # The batch mode on overlapping chunks (solved independently, in parallel where the caller
    # maps them onto workers): each chunk keeps about `chunk` s of its own frames and is solved
    # with `overlap` s more on each side, dropped. 0: one piece. A recording shorter than 1.5
    # chunks is one piece. The defaults are long against the model's time constants: a
    # boundary's influence decays over the torsion's correlation time (torsion_time, 1 s) and the
    # drift's smoothing length (orientation sigma / (drift walk sqrt(rate)): ~0.5 s where the
    # drift is observable, ~10 s at observability 0.05), so six of the longest: 60 s of overlap
    # leaves the kept frames within 0.011 of their std of the one-piece solve on 15 min of a
    # horizontal base, the hardest layout (30 s: 0.25; seed-dynamic 0.09, three segments 0.003;
    # a chunk costs (chunk + 2 overlap) / chunk of its share).
    chunk: float = param(300.0, "s", ge=0)
    overlap: float = param(60.0, "s", ge=0)
    # A chunk after the first does not start at calibration (straight, drift 0): its first frame
    # gets priors centred on the closed-form estimate of that frame, this wide (q and drift; the
    # torsion's is its stationary std), so the overlap's readings decide, not the prior.
    chunk_prior_deg: float = param(10.0, "deg", gt=0)


@dataclass(frozen=True, eq=False)
class GraphState:
    """State of the factor-graph estimators between frames (gtsam objects are not mutated)."""

    k: int  # index of the last frame in the graph (-1: nothing yet)
    t: float  # its time, s
    values: gtsam.Values  # estimate of the last frame's variables
    prior: tuple[gtsam.NonlinearFactor, ...]  # marginal on them (graph only)
    q: Array  # (n, 2), rad
    drift: Array  # (n,), rad
    smoother: Any = None  # the gtsam fixed-lag smoother (smoother only)
    block_t: float = math.nan  # smoother timestamp of the current block of frames, s
    torsion: Array | None = None  # (n,), rad (None: no torsion variables)
    torsion_var: Array | None = None  # (n,) stationary torsion variance, rad^2 (adapted)
    torsion_ms: Array | None = None  # (n,) running mean of E[tau^2 | readings], rad^2


class _FactorGraphBase(Estimator):
    """Frame factors shared by ``graph`` and ``smoother``."""

    has_std = True
    filters_lengths = True
    Params: ClassVar[type] = GraphParams
    uses_tendon_q = True

    def _configure(self, calibration: Calibration) -> None:
        self._sigma = self.params.orientation_sigma(calibration)
        self._torsion = self.params.torsion_deg > 0
        self._torsion_sigma = self.params.torsion_sigma(calibration)
        p = self.params
        self._torsion_hi = p.torsion_sigma(calibration, max(p.torsion_max_deg, p.torsion_deg))
        self._adapt = self._torsion and p.torsion_adapt_time > 0

    def _initial_state(self, calibration: Calibration) -> GraphState:
        n = calibration.n
        var = self._torsion_sigma**2 if self._torsion else None
        return GraphState(
            -1,
            math.nan,
            gtsam.Values(),
            (),
            np.zeros((n, 2)),
            np.zeros(n),
            torsion=np.zeros(n) if self._torsion else None,
            torsion_var=var,
            torsion_ms=None if var is None else var.copy(),
        )

    def _adapted(
        self, state: GraphState, dt: float | None, tors: Array | None, cov: dict | None, k: int
    ) -> tuple[Array | None, Array | None]:
        """The adaptive torsion level after frame k (:func:`noise.adapt_torsion_var`):
        (stationary variance, running mean), each (n,), rad^2; unchanged where it is off. The
        torsion's own variance comes from the marginals where they are computed (else 0: the
        level then rises more slowly, never faster)."""
        if not self._adapt or dt is None or tors is None:
            return state.torsion_var, state.torsion_ms
        n = self.calibration.n
        var = np.zeros(n)
        if cov is not None:
            var = np.array([float(cov[F.torsion_key(i, k)][0, 0]) for i in range(n)])
        ms, level = adapt_torsion_var(
            state.torsion_ms,
            tors,
            var,
            dt,
            self.params.torsion_adapt_time,
            self._torsion_sigma,
            self._torsion_hi,
        )
        return level, ms

    def diagnostic_columns(self) -> list[str]:
        if not self._torsion:
            return []
        return [schema.imu_diagnostic(i, "torsion") for i in range(1, self.calibration.n + 1)]

    def _const_velocity(self) -> bool:
        # GraphParams declares the two motion models as the only choices (checked on creation).
        return self.params.motion == "constant-velocity"

    def _frame_factors(
        self,
        k: int,
        dt: float | None,
        R_W_imu: Array,
        robust: str | None = None,
        tendons: TendonReading | None = None,
        torsion_var: Array | None = None,
        start: tuple[Array, Array] | None = None,
        cache: dict | None = None,
        drift_walk: bool = True,
    ) -> gtsam.NonlinearFactorGraph:
        """IMU factors of frame k, and motion factors from k-1 (or priors when ``dt`` is None).

        ``robust`` overrides the drift walk's loss (the batch mode starts convex). ``tendons``
        adds the tendons' q of each instrumented segment as a weak prior on q_i with a Huber
        loss (bias-tolerant: tendons stretch, slip and bind). ``torsion_var`` (n,), rad^2, is
        the adapted torsion level (default: the fixed one). ``start`` (q (n, 2), drift (n,),
        rad), with ``dt`` None: frame k is not the calibration but the first of a chunk in
        the middle of a recording; its priors are centred there, ``chunk_prior_deg`` wide, and
        the torsion's is its stationary std. ``cache``: the frame factor's
        (:func:`pcc_estimation.factors.prime_frame_caches` fills it). ``drift_walk`` False
        leaves out the drift walk (:meth:`_drift_walks`: the batch mode's two graphs share the
        rest)."""
        cal = self.calibration
        p = self.params
        n = cal.n
        g = gtsam.NonlinearFactorGraph()
        if tendons is not None and p.tendon_q_sigma_deg > 0:
            for i in range(n):
                if np.all(np.isfinite(tendons.q[i])):
                    noise = gtsam.noiseModel.Robust.Create(
                        gtsam.noiseModel.mEstimator.Huber.Create(1.345),
                        gtsam.noiseModel.Isotropic.Sigma(2, math.sqrt(tendons.q_var[i])),
                    )
                    g.add(gtsam.PriorFactorVector(F.q_key(i, k), tendons.q[i].copy(), noise))
        g.add(
            F.frame_orientation_factor(
                k,
                R_W_imu,
                cal.R_W_0,
                cal.imu_s,
                cal.R_mount,
                self._sigma,
                self._torsion,
                cache=cache,
            )
        )
        if self._torsion:
            sigma0 = math.radians(p.prior_drift_sigma_deg)
            sigmas = self._torsion_sigma if torsion_var is None else np.sqrt(torsion_var)
            for i in range(n):
                s_i = float(sigmas[i])
                s0 = min(sigma0, s_i) if start is None else s_i
                for f in F.torsion_factors(i, k, dt, s_i, p.torsion_time, s0):
                    g.add(f)
        cv = self._const_velocity()
        if dt is None:
            q_sigma = math.radians(p.prior_q_sigma_deg)
            d_sigma = math.radians(p.prior_drift_sigma_deg)
            v_sigma = p.prior_velocity_sigma
            q_mean, d_mean = np.zeros((n, 2)), np.zeros(n)
            if start is not None:
                wide = math.radians(p.chunk_prior_deg)
                q_sigma, d_sigma = max(q_sigma, wide), max(d_sigma, wide)
                # the rate is unknown too: as wide, per second
                v_sigma = max(v_sigma, wide)
                q_mean, d_mean = start
            for f in F.prior_factors(n, k, q_mean, d_mean, q_sigma, d_sigma):
                g.add(f)
            if cv:
                for i in range(n):
                    g.add(
                        gtsam.PriorFactorVector(
                            F.velocity_key(i, k),
                            np.zeros(2),
                            gtsam.noiseModel.Isotropic.Sigma(2, v_sigma),
                        )
                    )
            return g
        sq = math.sqrt(max(dt, 1e-9))
        q_noise = gtsam.noiseModel.Isotropic.Sigma(2, p.q_walk * sq)
        for i in range(n):
            if cv:
                # q follows the velocity; what is left of q_walk covers unmodelled jerks.
                g.add(F.constant_velocity_factor(i, k, dt, q_noise))
                g.add(
                    gtsam.BetweenFactorVector(
                        F.velocity_key(i, k - 1),
                        F.velocity_key(i, k),
                        np.zeros(2),
                        gtsam.noiseModel.Isotropic.Sigma(2, p.velocity_walk * sq),
                    )
                )
            else:
                g.add(F.q_random_walk_factor(i, k, q_noise))
            if drift_walk:
                g.add(
                    F.drift_random_walk_factor(
                        i, k, math.radians(p.drift_walk_deg) * sq, robust or p.robust, p.robust_k
                    )
                )
        return g

    def _drift_walks(self, k: int, dt: float, robust: str) -> gtsam.NonlinearFactorGraph:
        """The drift walks from frame k-1 to k (``dt`` s) with the loss ``robust``."""
        p = self.params
        sigma = math.radians(p.drift_walk_deg) * math.sqrt(max(dt, 1e-9))
        g = gtsam.NonlinearFactorGraph()
        for i in range(self.calibration.n):
            g.add(F.drift_random_walk_factor(i, k, sigma, robust, p.robust_k))
        return g

    def _initial_values(self, state: GraphState, k: int) -> gtsam.Values:
        """Frame k's variables, warm-started from the last estimate."""
        v = gtsam.Values()
        cv = self._const_velocity()
        for i in range(self.calibration.n):
            v.insert(F.q_key(i, k), state.q[i].copy())
            v.insert(F.drift_key(i, k), float(state.drift[i]))
            if self._torsion:
                v.insert(F.torsion_key(i, k), float(state.torsion[i]))
            if cv:
                vel = (
                    state.values.atVector(F.velocity_key(i, state.k))
                    if state.k >= 0 and state.values.exists(F.velocity_key(i, state.k))
                    else np.zeros(2)
                )
                v.insert(F.velocity_key(i, k), vel)
        return v

    def _frame_keys(self, k: int) -> list[int]:
        n = self.calibration.n
        keys = [F.q_key(i, k) for i in range(n)] + [F.drift_key(i, k) for i in range(n)]
        if self._const_velocity():
            keys += [F.velocity_key(i, k) for i in range(n)]
        if self._torsion:
            keys += [F.torsion_key(i, k) for i in range(n)]
        return keys

    def _read(self, values: gtsam.Values, k: int) -> tuple[Array, Array]:
        n = self.calibration.n
        q = np.array([values.atVector(F.q_key(i, k)) for i in range(n)])
        drift = np.array([values.atDouble(F.drift_key(i, k)) for i in range(n)])
        return q, drift

    def _read_torsion(self, values: gtsam.Values, k: int) -> Array | None:
        if not self._torsion:
            return None
        return np.array([values.atDouble(F.torsion_key(i, k)) for i in range(self.calibration.n)])

    def _estimate(
        self,
        t: float,
        q: Array,
        drift: Array,
        cov: dict[int, Array] | None,
        k: int,
        torsion: Array | None = None,
    ) -> Estimate:
        n = self.calibration.n
        if cov is None:
            q_std = np.full((n, 2), np.nan)
            d_std = np.full(n, np.nan)
        else:
            q_std = np.array([np.sqrt(np.diag(cov[F.q_key(i, k)])) for i in range(n)])
            d_std = np.array([math.sqrt(cov[F.drift_key(i, k)][0, 0]) for i in range(n)])
        diag = {}
        if torsion is not None:
            diag = {schema.imu_diagnostic(i + 1, "torsion"): float(torsion[i]) for i in range(n)}
        # tip None: step() / _finish fill it in, with the tendon lengths where they are used
        return Estimate(t, q, drift, None, q_std=q_std, drift_std=d_std, diagnostics=diag)


# --------------------------------------------------------------------------------------------
class GraphEstimator(_FactorGraphBase):
    """One small factor graph per frame, solved with Levenberg-Marquardt.

    Each frame's graph holds that frame's IMU factors, the motion factors from the previous
    frame, and the previous frame's marginal (the linearised graph with the older variables
    eliminated, as a ``LinearContainerFactor``): a recursive, relinearising filter. Warm-started
    from the last estimate. Assumes PCC bending, drift about gravity, torsion at each IMU as a
    bounded mean-reverting variable (``torsion_deg``, ``torsion_time``: never booked as drift),
    Gaussian IMU noise (orientation_sigma_deg, from the calibration window by default) and the
    random-walk motion and robust drift walk of :class:`GraphParams`. Writes
    ``imu{i}_torsion`` (rad).
    """

    name = "graph"
    assumptions = (
        "PCC bending; drift about gravity following a robust (Cauchy by default) random walk; "
        "torsion as a bounded mean-reverting variable (torsion_deg, torsion_time); q a random "
        "walk; one graph per frame with the previous frame's marginal as prior (LM)."
    )
    Params = GraphParams

    def _step(
        self, state: GraphState, t: float, R_W_imu: Array, tendons: TendonReading | None = None
    ) -> tuple[GraphState, Estimate]:
        k = state.k + 1
        dt = None if state.k < 0 else max(t - state.t, 1e-6)
        graph = self._frame_factors(k, dt, R_W_imu, tendons=tendons, torsion_var=state.torsion_var)
        values = self._initial_values(state, k)
        if state.k >= 0:
            for f in state.prior:
                graph.add(f)
            values.insert(state.values)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(20)
        params.setRelativeErrorTol(1e-10)
        params.setAbsoluteErrorTol(1e-12)
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        # Marginalise the previous frame: eliminate its variables from the linearised graph;
        # what remains is a Gaussian on frame k, kept as the next frame's prior.
        linear = graph.linearize(result)
        new_keys = self._frame_keys(k)
        if state.k >= 0:
            old = gtsam.Ordering(self._frame_keys(state.k))
            _, remaining = linear.eliminatePartialMultifrontal(old)
        else:
            remaining = linear
        lin_point = _subset(result, new_keys)
        prior = tuple(
            gtsam.LinearContainerFactor(remaining.at(j), lin_point)
            for j in range(remaining.size())
            if remaining.at(j) is not None
        )
        cov = joint_covariances(gtsam.Marginals(remaining, lin_point), new_keys)
        q, drift = self._read(result, k)
        tors = self._read_torsion(result, k)
        level, ms = self._adapted(state, dt, tors, cov, k)
        new = GraphState(
            k, t, lin_point, prior, q, drift, torsion=tors, torsion_var=level, torsion_ms=ms
        )
        return new, self._estimate(t, q, drift, cov, k, tors)


def joint_covariances(source: gtsam.Marginals | gtsam.ISAM2, keys: list[int]) -> dict[int, Array]:
    """Marginal covariance of each of one frame's variables, from their joint marginal.

    One ``jointMarginalCovariance`` over the frame's keys instead of ``marginalCovariance`` per
    key: each per-key call recomputes the Bayes tree's shortcut to the root, so with 4 n keys per
    frame that part grew with the square of the segments (measured with 8 segments, 32 keys:
    4-34 ms per smoother update, against a median of 0.4-0.7 ms for the joint one; both spike
    when a batch re-elimination has moved the newest frame away from the tree's root). The
    diagonal blocks are the same to rounding (1e-13 relative).

    Parameters
    ----------
    source : gtsam.Marginals or gtsam.ISAM2
        Where the marginals come from (``Marginals`` of a small graph; the smoother's ISAM2).
    keys : list of int
        The frame's variables.

    Returns
    -------
    dict
        key -> covariance block ((2, 2) for q and v, rad^2 and (rad/s)^2; (1, 1) for drift and
        torsion, rad^2).
    """
    joint = source.jointMarginalCovariance(keys)
    return {key: joint.at(key, key) for key in keys}


def _is_drift(key: int) -> bool:
    """A scalar variable (drift or torsion): stored as a double, not a vector."""
    return gtsam.Symbol(key).chr() in (ord("d"), ord("t"))


# --------------------------------------------------------------------------------------------
class SmootherEstimator(_FactorGraphBase):
    """Fixed-lag smoother (gtsam ``IncrementalFixedLagSmoother``, lag 1 s by default).

    Live: each frame adds its IMU and motion factors; the estimate of the newest frame is
    reported with its marginal standard deviations (``*_std``). Offline with ``batch=True``
    (``run`` only): every frame smoothed with the past and the future, the whole recording's
    graph solved by Gauss-Newton, on overlapping chunks of ``chunk`` s with ``overlap`` s on
    each side (independent tasks: ``run(..., map_chunks=)`` runs them anywhere, e.g. on Dask),
    each as a banded least-squares problem in numpy (:mod:`.banded`; equal to the gtsam graph
    of :meth:`_solve_graph` to rounding). Same model as :class:`GraphEstimator` (torsion
    variables included).
    """

    name = "smoother"
    assumptions = (
        "PCC bending; drift about gravity following a robust (Cauchy by default) random walk; "
        "torsion as a bounded mean-reverting variable (torsion_deg, torsion_time); q a random "
        "walk (or constant velocity); fixed-lag smoothing over `lag` s (ISAM2), or the whole "
        "recording with batch=1."
    )
    Params = SmootherParams
    # The fixed-lag window is gtsam's IncrementalFixedLagSmoother, updated in place.
    restorable = False

    def _initial_state(self, calibration: Calibration) -> GraphState:
        base = super()._initial_state(calibration)
        if self._window is not None:
            return replace(base, smoother=self._window.initial())
        isam = gtsam.ISAM2Params()
        # Per variable type: the drift's Cauchy weight depends on its linearisation point, so it
        # is relinearised on small moves; q factors are close to linear over 0.01 rad.
        thresholds = gtsam.ISAM2ThresholdMap()
        thresholds.insert(("q", np.full(2, self.params.relinearize_threshold)))
        thresholds.insert(("v", np.full(2, self.params.relinearize_threshold)))
        thresholds.insert(("d", np.full(1, self.params.drift_relinearize_threshold)))
        thresholds.insert(("t", np.full(1, self.params.drift_relinearize_threshold)))
        isam.setRelinearizeThreshold(thresholds)
        isam.relinearizeSkip = self.params.relinearize_skip
        smoother = gtsam.IncrementalFixedLagSmoother(self.params.lag, isam)
        return replace(base, smoother=smoother)

    @property
    def resumable(self) -> bool:
        """False with ``batch=True``: the one smoothed solve needs the whole recording."""
        return not self.params.batch

    def _step(
        self, state: GraphState, t: float, R_W_imu: Array, tendons: TendonReading | None = None
    ) -> tuple[GraphState, Estimate]:
        if self.params.batch:
            raise UsageError("smoother with batch=1 works offline only: use run() (pcc reprocess)")
        if self._window is not None:
            return self._step_window(state, t, R_W_imu, tendons)
        k = state.k + 1
        dt = None if state.k < 0 else max(t - state.t, 1e-6)
        graph = self._frame_factors(k, dt, R_W_imu, tendons=tendons, torsion_var=state.torsion_var)
        values = self._initial_values(state, k)
        block_t = t if k % max(self.params.marginalize_every, 1) == 0 else state.block_t
        stamps = {key: block_t for key in self._frame_keys(k)}
        smoother = state.smoother
        smoother.update(graph, values, stamps)
        est = smoother.calculateEstimate()
        q, drift = self._read(est, k)
        # ISAM2 takes one Gauss-Newton step per update: after a drift jump, where the robust
        # walk makes the problem strongly non-linear, iterate until the newest frame settles.
        jumped = np.abs(drift - state.drift).max() > math.radians(self.params.iterate_above_deg)
        for _ in range(self.params.extra_iterations if jumped else 0):
            q_prev, d_prev = q, drift
            smoother.update()
            est = smoother.calculateEstimate()
            q, drift = self._read(est, k)
            if max(np.abs(q - q_prev).max(), np.abs(drift - d_prev).max()) < self.params.settle_tol:
                break
        cov = None
        if self.params.std:
            cov = joint_covariances(smoother.getISAM2(), self._frame_keys(k))
        tors = self._read_torsion(est, k)
        level, ms = self._adapted(state, dt, tors, cov, k)
        new = GraphState(
            k,
            t,
            _subset(est, self._frame_keys(k)),
            (),
            q,
            drift,
            smoother,
            block_t,
            tors,
            level,
            ms,
        )
        return new, self._estimate(t, q, drift, cov, k, tors)

    def _configure(self, calibration: Calibration) -> None:
        super()._configure(calibration)
        p = self.params
        self._window: WindowSolver | None = None
        if p.solver != "window":
            return
        n = calibration.n
        cv = self._const_velocity()
        sig_q = math.radians(p.prior_q_sigma_deg)
        sig_d = math.radians(p.prior_drift_sigma_deg)
        prior = [np.full(2 * n, sig_q), np.full(n, sig_d)]
        if self._torsion:
            prior.append(np.minimum(sig_d, np.asarray(self._torsion_sigma, float)))
        if cv:
            prior.append(np.full(2 * n, p.prior_velocity_sigma))
        model = WindowModel(
            R_W_0=np.asarray(calibration.R_W_0, float),
            imu_s=np.asarray(calibration.imu_s, float).reshape(n),
            R_mount=np.ascontiguousarray(np.asarray(calibration.R_mount, float).reshape(n, 3, 3)),
            sigma=np.broadcast_to(np.asarray(self._sigma, float), (n,)).copy(),
            torsion=self._torsion,
            velocity=cv,
            q_walk=p.q_walk,
            drift_walk=math.radians(p.drift_walk_deg),
            robust=p.robust,
            robust_k=p.robust_k,
            velocity_walk=p.velocity_walk,
            torsion_time=p.torsion_time,
            prior=np.concatenate(prior),
            lag=p.lag,
        )
        self._window = WindowSolver(model)

    def _step_window(
        self, state: GraphState, t: float, R_W_imu: Array, tendons: TendonReading | None
    ) -> tuple[GraphState, Estimate]:
        """One frame with the window solved in numpy (:mod:`.window`)."""
        solver = self._window
        assert solver is not None
        p = self.params
        n = self.calibration.n
        k = state.k + 1
        dt = None if state.k < 0 else max(t - state.t, 1e-6)
        win: WindowState = state.smoother
        if len(win.x):
            x0 = win.x[-1].copy()
        else:
            x0 = np.zeros(solver.model.d)
        tq = ts = None
        if tendons is not None and p.tendon_q_sigma_deg > 0:
            tq = np.asarray(tendons.q, float)
            ts = np.sqrt(np.asarray(tendons.q_var, float))
        if self._torsion:
            tors_sigma = (
                np.asarray(self._torsion_sigma, float) * np.ones(n)
                if state.torsion_var is None
                else np.sqrt(state.torsion_var)
            )
        else:
            tors_sigma = np.ones(n)
        win = solver.add(win, t, dt, R_W_imu, x0, tq, ts, tors_sigma)
        win = solver.update(
            win,
            state.drift,
            p.extra_iterations if state.k >= 0 else 0,
            math.radians(p.iterate_above_deg),
            p.settle_tol,
            p.std,
        )
        x = win.x[-1]
        q = x[: 2 * n].reshape(n, 2).copy()
        drift = x[2 * n : 3 * n].copy()
        tors = x[3 * n : 4 * n].copy() if self._torsion else None
        cov = None
        if win.cov is not None:
            cov = self._window_cov(win.cov, k)
        level, ms = self._adapted(state, dt, tors, cov, k)
        new = GraphState(k, t, state.values, (), q, drift, win, math.nan, tors, level, ms)
        return new, self._estimate(t, q, drift, cov, k, tors)

    def _window_cov(self, cov: Array, k: int) -> dict[int, Array]:
        """The newest frame's covariance (d, d) as the per-key blocks the estimate reads."""
        n = self.calibration.n
        out: dict[int, Array] = {}
        for i in range(n):
            out[F.q_key(i, k)] = cov[2 * i : 2 * i + 2, 2 * i : 2 * i + 2]
            j = 2 * n + i
            out[F.drift_key(i, k)] = cov[j : j + 1, j : j + 1]
            if self._torsion:
                j = 3 * n + i
                out[F.torsion_key(i, k)] = cov[j : j + 1, j : j + 1]
        return out

    def run(
        self,
        recording: Recording,
        calibration: Calibration | None = None,
        progress: bool | Progress = False,
        *,
        resume: bool = False,
        map_chunks: ChunkMapper | None = None,
    ) -> pd.DataFrame:
        """Fixed-lag: frame by frame as live (``resume``: as :meth:`Estimator.run`).
        ``batch=True``: one smoothed solve, on overlapping chunks where the recording is long
        enough (``chunk``, ``overlap``).

        Parameters
        ----------
        recording, calibration, progress, resume
            As :meth:`Estimator.run`.
        map_chunks : callable, optional
            ``map_chunks(fn, tasks) -> [fn(task) for task in tasks]`` (in task order), e.g. on
            Dask workers (:func:`pcc_estimation.sweep.run_tasks`); the tasks are picklable and
            ``fn`` is module-level. Default: here, one after the other. The result is the same
            either way.
        """
        if not self.params.batch:
            return super().run(recording, calibration, progress, resume=resume)
        cal = self._begin(recording, calibration, resume)
        n = cal.n
        valid_rows = np.flatnonzero(np.asarray(recording.valid, dtype=bool))
        plan = chunk_plan(
            recording.t[valid_rows].astype(float),
            self.params.chunk,
            self.params.overlap,
            recording.meta.calibration.straight_until,
        )
        if len(plan) == 1 and self._window is not None:
            # one piece: the whole recording as the numpy window's batch
            return self._run_batch_window(recording, cal)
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
        """One chunk's batch solve as a banded problem in numpy (:mod:`.banded`): the same
        factors, passes and steps as the gtsam graph of :meth:`_solve_graph` (tested equal to
        rounding), without a Python callback per factor."""
        n = self.calibration.n
        p = self.params
        m = len(task.t)
        a, b = task.keep
        lay = _Layout(n, self._const_velocity(), self._torsion)
        if m == 0:
            return _chunk_result(lay, np.zeros((0, lay.D)), None, self._torsion)
        x = np.zeros((m, lay.D))
        warm = np.all(np.isfinite(task.q0), axis=1) & np.all(np.isfinite(task.d0), axis=1)
        x[np.ix_(warm, lay.q)] = task.q0[warm]
        x[np.ix_(warm, lay.d)] = task.d0[warm]
        two_pass = p.robust != "huber"
        if two_pass:
            x = self._banded(task, lay, "huber").gauss_newton(x, p.batch_max_iterations)
        problem = self._banded(task, lay, p.robust)
        x = problem.gauss_newton(x, p.batch_max_iterations)
        cov = problem.marginals(x)[a:b] if p.std else None
        return _chunk_result(lay, x[a:b], cov, self._torsion)

    def _banded(self, task: ChunkTask, lay: _Layout, robust: str) -> BandedProblem:
        """The chunk's graph (the factors of :meth:`_frame_factors`, frame after frame) as a
        :class:`~.banded.BandedProblem`, with the drift walk's loss ``robust``."""
        cal = self.calibration
        p = self.params
        n, D = lay.n, lay.D
        m = len(task.t)
        terms = _TermList()
        # first frame: the calibration's priors, or a chunk's wide ones on its warm start
        q_sigma = math.radians(p.prior_q_sigma_deg)
        d_sigma = math.radians(p.prior_drift_sigma_deg)
        v_sigma = p.prior_velocity_sigma
        q_mean, d_mean = np.zeros(2 * n), np.zeros(n)
        sigma0 = math.radians(p.prior_drift_sigma_deg)
        t_sigma = self._torsion_sigma if self._torsion else None
        if not task.at_start:
            wide = math.radians(p.chunk_prior_deg)
            q_sigma, d_sigma, v_sigma = max(q_sigma, wide), max(d_sigma, wide), max(v_sigma, wide)
            if np.all(np.isfinite(task.q0[0])) and np.all(np.isfinite(task.d0[0])):
                q_mean, d_mean = task.q0[0].copy(), task.d0[0].copy()
        terms.unary(lay.q, q_mean, q_sigma)
        terms.unary(lay.d, d_mean, d_sigma)
        if lay.cv:
            terms.unary(lay.v, np.zeros(2 * n), v_sigma)
        if self._torsion:
            s0 = np.minimum(sigma0, t_sigma) if task.at_start else t_sigma
            terms.unary(lay.t, np.zeros(n), s0)
        # tendon priors: q_i ~ the tendons' q, Huber(1.345) on the pair
        if p.tendon_q_sigma_deg > 0 and task.tendon_q is not None:
            tq, tv = task.tendon_q, task.tendon_q_var
            jj, ii = np.nonzero(np.all(np.isfinite(tq), axis=2))
            if len(jj):
                terms.add(
                    [jj[:, None] * D + lay.q.reshape(n, 2)[ii]],
                    [1.0],
                    tq[jj, ii],
                    np.repeat(np.sqrt(tv.reshape(m, n)[jj, ii]), 2),
                    loss=LOSS_HUBER,
                    k=1.345,
                    group_size=2,
                )
        if m > 1:
            dt = np.maximum(np.diff(task.t.astype(float)), 1e-6)
            sq = np.sqrt(np.maximum(dt, 1e-9))
            prev = np.arange(m - 1)[:, None] * D
            cur = prev + D
            q_sig = np.repeat(p.q_walk * sq, 2 * n)
            if lay.cv:
                # q^k - q^{k-1} - dt v^{k-1}, and the velocity's walk
                terms.add(
                    [prev + lay.q, prev + lay.v, cur + lay.q],
                    [-1.0, -np.repeat(dt, 2 * n), 1.0],
                    0.0,
                    q_sig,
                )
                terms.add(
                    [prev + lay.v, cur + lay.v],
                    [-1.0, 1.0],
                    0.0,
                    np.repeat(p.velocity_walk * sq, 2 * n),
                )
            else:
                terms.add([prev + lay.q, cur + lay.q], [-1.0, 1.0], 0.0, q_sig)
            loss = {"huber": LOSS_HUBER, "cauchy": LOSS_CAUCHY, "none": LOSS_GAUSS}[robust]
            terms.add(
                [prev + lay.d, cur + lay.d],
                [-1.0, 1.0],
                0.0,
                np.repeat(math.radians(p.drift_walk_deg) * sq, n),
                loss=loss,
                k=p.robust_k,
            )
            if self._torsion:
                T = p.torsion_time
                pull = t_sigma[None, :] * np.sqrt(2.0 * T / dt)[:, None]
                step = t_sigma[None, :] * np.sqrt(2.0 * dt / T)[:, None]
                terms.add([cur + lay.t], [1.0], 0.0, pull.reshape(-1))
                terms.add([prev + lay.t, cur + lay.t], [-1.0, 1.0], 0.0, step.reshape(-1))
        mount = np.ascontiguousarray(np.asarray(cal.R_mount, dtype=float).reshape(n, 3, 3))
        axes = np.ascontiguousarray(mount[:, 2, :]) if self._torsion else None
        R_meas, R_W_0, imu_s = task.R_W_imu, cal.R_W_0, np.asarray(cal.imu_s, dtype=float)

        def residual(x: Array, jacobians: bool) -> tuple[Array, Array | None]:
            tau = x[:, lay.t] if self._torsion else None
            q = x[:, lay.q].reshape(-1, n, 2)
            e, jac = F.frame_residuals(
                R_meas, R_W_0, imu_s, mount, axes, q, x[:, lay.d], tau, jacobians
            )
            e = e.reshape(len(x), 3 * n)
            if not jacobians:
                return e, None
            blocks, jd, jt = jac
            J = np.zeros((len(x), 3 * n, D))
            # rows (IMU i, axis), columns (segment j, component): d e_i / d q_j
            J[:, :, lay.q] = np.transpose(blocks, (0, 1, 3, 2, 4)).reshape(len(x), 3 * n, 2 * n)
            for i in range(n):
                J[:, 3 * i : 3 * i + 3, lay.d[i]] = jd[:, i]
                if self._torsion:
                    J[:, 3 * i : 3 * i + 3, lay.t[i]] = jt[:, i]
            return e, J

        frames = FrameFactors(residual, np.repeat(np.asarray(self._sigma, dtype=float), 3))
        return BandedProblem(m, D, frames, terms.build())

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

    def _run_batch_window(self, recording: Recording, cal: Calibration) -> pd.DataFrame:
        """``batch=True`` with the numpy window (:mod:`.window`): the whole recording as one
        window, Gauss-Newton from the closed form (a convex Huber pass first, as the gtsam
        batch), every frame's marginal covariance by the banded factor's backward recursion."""
        from .static import ClosedFormEstimator

        solver = self._window
        assert solver is not None
        p = self.params
        n = cal.n
        valid = np.asarray(recording.valid, dtype=bool)
        rows_valid = np.flatnonzero(valid)
        t = np.asarray(recording.t, float)[rows_valid]
        R = cal.world_orientations(recording.R_imu()[rows_valid])
        # the tendons' q and its std, frame by frame as step() reads them
        frames = list(frames_of(recording))
        readings = [self._tendon_reading(frames[r]) for r in rows_valid]
        tq = ts = None
        if p.tendon_q_sigma_deg > 0 and any(rd is not None for rd in readings):
            nan = np.full((n, 2), np.nan)
            tq = np.array([nan if rd is None else rd.q for rd in readings], dtype=float)
            ts = np.array(
                [np.ones(n) if rd is None else np.sqrt(rd.q_var) for rd in readings], dtype=float
            )
        # Warm start: the closed form gives every frame's q and drift in one vectorised pass.
        cf = ClosedFormEstimator().run(recording, cal)
        q0 = cf[[c for i in range(1, n + 1) for c in schema.est_q(i)]].to_numpy(float)[rows_valid]
        d0 = cf[[schema.est_drift(i) for i in range(1, n + 1)]].to_numpy(float)[rows_valid]
        x0 = np.zeros((len(t), solver.model.d))
        good = np.isfinite(q0).all(axis=1) & np.isfinite(d0).all(axis=1)
        x0[good, : 2 * n] = q0[good]
        x0[good, 2 * n : 3 * n] = d0[good]
        tors_sigma = np.asarray(self._torsion_sigma, float) * np.ones(n) if self._torsion else 1.0
        win = solver.of_frames(t, R, x0, tq, ts, np.broadcast_to(tors_sigma, (n,)))
        if p.robust != "huber":
            convex = WindowSolver(replace(solver.model, robust="huber"))
            win, _ = convex.solve(win, p.batch_max_iterations)
        win, cb = solver.solve(win, p.batch_max_iterations)
        covs = solver.marginal_covariances(cb, len(t)) if p.std else None
        x = win.x
        q = x[:, : 2 * n].reshape(-1, n, 2)
        # the same length filter as step(), frame by frame (it is sequential); the rest at once
        L = None
        if self._lengths is not None:
            L = np.empty((len(t), n))
            for j, reading in enumerate(readings):
                if reading is not None:
                    self._lengths = update_lengths(
                        self._lengths,
                        float(t[j]),
                        reading,
                        q[j],
                        cal.tendons,
                        p,
                        self.filters_lengths,
                    )
                L[j] = self._lengths.L
        tip = self.tip(q, L)
        rows = len(valid)

        def full(values: Array) -> Array:
            out = np.full((rows,) + values.shape[1:], np.nan)
            out[rows_valid] = values
            return out

        cols: dict[str, Array] = {"t": np.asarray(recording.t, float)}
        for i in range(n):
            cols.update(zip(schema.est_q(i + 1), full(q[:, i]).T, strict=True))
        for i in range(n):
            cols[schema.est_drift(i + 1)] = full(x[:, 2 * n + i])
        cols.update(zip(schema.TIP, full(tip).T, strict=True))
        std = None if covs is None else np.sqrt(np.diagonal(covs, axis1=1, axis2=2))
        for i in range(n):
            q_std = np.full((len(t), 2), np.nan) if std is None else std[:, 2 * i : 2 * i + 2]
            cols.update(zip(schema.est_q_std(i + 1), full(q_std).T, strict=True))
        for i in range(n):
            d_std = np.full(len(t), np.nan) if std is None else std[:, 2 * n + i]
            cols[schema.est_drift_std(i + 1)] = full(d_std)
        if L is not None:
            for i in range(n):
                cols[schema.est_length(i + 1)] = full(L[:, i])
        if self._torsion:
            for i in range(n):
                cols[schema.imu_diagnostic(i + 1, "torsion")] = full(x[:, 3 * n + i])
        cols[schema.VALID] = valid.astype(float)
        if len(t):
            self._state = replace(
                self._state,
                k=len(t) - 1,
                t=float(t[-1]),
                q=q[-1].copy(),
                drift=x[-1, 2 * n : 3 * n].copy(),
                torsion=x[-1, 3 * n : 4 * n].copy() if self._torsion else None,
            )
        return pd.DataFrame(cols)


#: ``map_chunks(fn, tasks) -> list`` of :meth:`SmootherEstimator.run`.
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


def _subset(values: gtsam.Values, keys: list[int]) -> gtsam.Values:
    out = gtsam.Values()
    for key in keys:
        if _is_drift(key):
            out.insert(key, values.atDouble(key))
        else:
            out.insert(key, values.atVector(key))
    return out


@dataclass(frozen=True)
class _Layout:
    """Where a frame's variables sit in its row of the banded problem (``_frame_keys``'s
    order): q_1..q_n (x, y each), the drifts, the velocities (constant velocity), the
    torsions."""

    n: int
    cv: bool
    torsion: bool

    @property
    def D(self) -> int:
        return 3 * self.n + (2 * self.n if self.cv else 0) + (self.n if self.torsion else 0)

    @property
    def q(self) -> NDArray[np.int_]:
        return np.arange(2 * self.n)

    @property
    def d(self) -> NDArray[np.int_]:
        return 2 * self.n + np.arange(self.n)

    @property
    def v(self) -> NDArray[np.int_]:
        return 3 * self.n + np.arange(2 * self.n)

    @property
    def t(self) -> NDArray[np.int_]:
        return 3 * self.n + (2 * self.n if self.cv else 0) + np.arange(self.n)


class _TermList:
    """Collects :class:`~.banded.Terms` factor by factor (vectorised over frames)."""

    def __init__(self) -> None:
        self._parts: list[tuple] = []
        self._groups = 0

    def add(
        self,
        idx: list,
        c: list,
        mu: Any,
        sigma: Any,
        loss: int = LOSS_GAUSS,
        k: float = 1.0,
        group_size: int = 1,
    ) -> None:
        """Residuals ``sum_p c_p x[idx_p] - mu``, each index array the same shape (flattened
        alike; coefficients and ``mu``, ``sigma`` broadcast to it). ``group_size``: that many
        consecutive residuals share one robust loss (a vector factor's), else one each."""
        idx_a = [np.asarray(i).reshape(-1) for i in idx]
        T = len(idx_a[0])
        I3 = np.zeros((T, 3), dtype=int)
        C3 = np.zeros((T, 3))
        for p, (i, cp) in enumerate(zip(idx_a, c, strict=True)):
            I3[:, p] = i
            C3[:, p] = np.broadcast_to(np.asarray(cp, dtype=float).reshape(-1), (T,))
        # unused places repeat the first variable (coefficient 0): every pair stays in the band
        I3[:, len(idx_a) :] = I3[:, :1]
        mu_a = np.broadcast_to(np.asarray(mu, dtype=float).reshape(-1), (T,))
        sig_a = np.broadcast_to(np.asarray(sigma, dtype=float).reshape(-1), (T,))
        G = T // group_size
        group = self._groups + np.arange(T) // group_size
        self._groups += G
        self._parts.append((I3, C3, mu_a, sig_a, group, np.full(G, loss), np.full(G, float(k))))

    def unary(self, idx: Any, mu: Any, sigma: Any, **kw: Any) -> None:
        """Priors ``x[idx] ~ N(mu, sigma^2)`` (with ``loss`` etc. as :meth:`add`)."""
        self.add([idx], [1.0], mu, sigma, **kw)

    def build(self) -> Terms:
        parts = list(zip(*self._parts, strict=True))
        return Terms(*(np.concatenate(x) for x in parts))


def _chunk_result(lay: _Layout, x: Array, cov: Array | None, torsion: bool) -> ChunkResult:
    """A chunk's kept frames from the banded solution ``x`` (m, D) and covariance blocks."""
    m, n = len(x), lay.n
    q = x[:, lay.q].reshape(m, n, 2).copy()
    drift = x[:, lay.d].copy()
    if cov is None:
        q_std = np.full((m, n, 2), np.nan)
        d_std = np.full((m, n), np.nan)
    else:
        diag = np.diagonal(cov, axis1=1, axis2=2)
        q_std = np.sqrt(diag[:, lay.q]).reshape(m, n, 2)
        d_std = np.sqrt(diag[:, lay.d])
    tors = x[:, lay.t].copy() if torsion else None
    return ChunkResult(q, drift, q_std, d_std, tors)
