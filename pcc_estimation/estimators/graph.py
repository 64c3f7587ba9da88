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
from dataclasses import dataclass, replace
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
from .base import Estimate, Estimator
from .lengths import TendonReading
from .noise import ImuModelParams, adapt_torsion_var
from .params import param
from .smoother_batch import (
    BatchSmoothing,
    ChunkMapper,
    ChunkResult,
    ChunkTask,
    chunk_plan,
    solve_chunk,
)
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
    # solver=isam2 only: ISAM2's relinearisation threshold of q (and v), rad (0: relinearise on
    # every move)
    relinearize_threshold: float = param(0.01, "rad", ge=0)
    drift_relinearize_threshold: float = param(3e-4, "rad", ge=0)  # ... of the drift angles
    # solver=isam2 only: ISAM2 checks for relinearisation every this many updates
    relinearize_skip: int = param(1, ge=1)
    # solver=isam2 only: frames that share one smoother timestamp, so they leave the window
    # together (the numpy window marginalises each frame as it passes the lag). With one
    # frame per timestamp gtsam's IncrementalFixedLagSmoother relinearises every factor of the
    # window at each update (measured: ~180 Python callbacks, 12 ms per update at 100 Hz, 1 s
    # lag); with two or more, two callbacks and 0.3 ms. The window then spans lag to lag plus
    # (marginalize_every - 1) frames.
    marginalize_every: int = param(2, ge=1)
    # Further Gauss-Newton steps (ISAM2 updates) in a frame whose drift estimate moved by more
    # than iterate_above_deg from the last frame (a jump), while the newest estimate still moves
    # by over settle_tol.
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
    values: gtsam.Values | None  # estimate of the last frame's variables (None: numpy window)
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

    #: Whether the state carries gtsam ``Values`` (the smoother's numpy window does not, and so
    #: never loads gtsam).
    _gtsam_state = True

    def _initial_state(self, calibration: Calibration) -> GraphState:
        n = calibration.n
        var = self._torsion_sigma**2 if self._torsion else None
        return GraphState(
            -1,
            math.nan,
            gtsam.Values() if self._gtsam_state else None,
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
        var = None
        if cov is not None and self._adapt:
            var = np.array(
                [float(cov[F.torsion_key(i, k)][0, 0]) for i in range(self.calibration.n)]
            )
        return self._adapted_var(state, dt, tors, var)

    def _adapted_var(
        self, state: GraphState, dt: float | None, tors: Array | None, var: Array | None
    ) -> tuple[Array | None, Array | None]:
        """:meth:`_adapted` with the torsion's marginal variance ``var`` (n,), rad^2, given
        (None: 0)."""
        if not self._adapt or dt is None or tors is None:
            return state.torsion_var, state.torsion_ms
        n = self.calibration.n
        ms, level = adapt_torsion_var(
            state.torsion_ms,
            tors,
            np.zeros(n) if var is None else var,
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
        q_std = d_std = None
        if cov is not None:
            q_std = np.array([np.sqrt(np.diag(cov[F.q_key(i, k)])) for i in range(n)])
            d_std = np.array([math.sqrt(cov[F.drift_key(i, k)][0, 0]) for i in range(n)])
        return self._estimate_std(t, q, drift, q_std, d_std, torsion)

    def _estimate_std(
        self,
        t: float,
        q: Array,
        drift: Array,
        q_std: Array | None,
        d_std: Array | None,
        torsion: Array | None = None,
    ) -> Estimate:
        """The estimate with its standard deviations ((n, 2) and (n,), rad; None: NaN)."""
        n = self.calibration.n
        if q_std is None or d_std is None:
            q_std = np.full((n, 2), np.nan)
            d_std = np.full(n, np.nan)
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
class SmootherEstimator(BatchSmoothing, _FactorGraphBase):
    """Fixed-lag smoother, lag 1 s by default.

    Live: each frame adds its IMU and motion factors to the window of the last ``lag`` s; the
    estimate of the newest frame is reported with its marginal standard deviations
    (``*_std``). The window is solved in numpy (:mod:`.window`, ``solver="window"``: every
    factor relinearised in one vectorised pass per update, the banded system solved directly,
    leaving frames marginalised into a prior) or by gtsam's ``IncrementalFixedLagSmoother``
    (``solver="isam2"``) on the same factors. Offline with ``batch=True`` (``run`` only): every
    frame smoothed with the past and the future, the whole recording's graph solved by
    Gauss-Newton, in one piece or on overlapping chunks of ``chunk`` s with ``overlap`` s on
    each side (:mod:`.smoother_batch`; independent tasks: ``run(..., map_chunks=)`` runs them
    anywhere, e.g. on Dask). Same model as :class:`GraphEstimator` (torsion variables
    included).
    """

    name = "smoother"
    assumptions = (
        "PCC bending; drift about gravity following a robust (Cauchy by default) random walk; "
        "torsion as a bounded mean-reverting variable (torsion_deg, torsion_time); q a random "
        "walk (or constant velocity); fixed-lag smoothing over `lag` s (the window solved in "
        "numpy, or ISAM2 with solver=isam2), or the whole recording with batch=1."
    )
    Params = SmootherParams
    # The ISAM2 window is gtsam's IncrementalFixedLagSmoother, updated in place (the numpy
    # window's state is frozen, but one answer for the class keeps restore() simple).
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
        self._gtsam_state = p.solver != "window"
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
        q_std = d_std = t_var = None
        if win.cov is not None:
            # the frame's blocks without gtsam's keys: the numpy window never loads gtsam
            var = np.diagonal(win.cov)
            q_std = np.sqrt(var[: 2 * n]).reshape(n, 2)
            d_std = np.sqrt(var[2 * n : 3 * n])
            t_var = var[3 * n : 4 * n] if self._torsion else None
        level, ms = self._adapted_var(state, dt, tors, t_var)
        new = GraphState(k, t, state.values, (), q, drift, win, math.nan, tors, level, ms)
        return new, self._estimate_std(t, q, drift, q_std, d_std, tors)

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
        return self._run_batch(recording, cal, progress, map_chunks)


def _subset(values: gtsam.Values, keys: list[int]) -> gtsam.Values:
    out = gtsam.Values()
    for key in keys:
        if _is_drift(key):
            out.insert(key, values.atDouble(key))
        else:
            out.insert(key, values.atVector(key))
    return out
