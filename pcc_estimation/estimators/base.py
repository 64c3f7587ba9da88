"""The one interface every estimator implements.

An estimator is calibrated with :meth:`Estimator.reset`, fed frames one at a time with
:meth:`Estimator.step` (live use), or given a whole recording with :meth:`Estimator.run`
(offline; estimators may override it with a vectorised batch that gives the same numbers).
Its state is a frozen dataclass in :attr:`Estimator.state`, replaced (never mutated) by each
step, so a caller can snapshot it and restore it with :meth:`Estimator.restore` (where
:attr:`Estimator.restorable`: the fixed-lag smoother's window is a gtsam object that advances in
place, so it cannot go back). What :meth:`Estimator.reset` derives from the calibration and the
parameters once (noise levels, gates, work arrays) lives on the estimator, set by
:meth:`Estimator._configure`; everything that changes from frame to frame lives in the state.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import schema
from ..calibration import Calibration, calibrate
from ..model.pcc import chain_tip_single, forward_kinematics
from ..model.so3 import quat_wxyz_to_matrix_single
from ..progress import Progress, track
from ..recording import Recording, quaternions_good_single
from .lengths import (
    LengthState,
    TendonReading,
    batch_lengths,
    initial_lengths,
    tendon_reading,
    update_lengths,
)

__all__ = ["Frame", "Estimate", "Estimator", "estimate_columns", "frames_of"]


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame of raw IMU reports.

    Attributes
    ----------
    t : float
        Time, s.
    quat_wxyz : ndarray, shape (n, 4)
        Orientation each IMU reports in its own reference (uncalibrated, any norm).
    valid : bool
        False for a frame the reader rejected; estimators then keep their state and return NaN
        (as they do for a zero, non-finite or absurd quaternion: ``quaternion_faults``).
    tendon_lengths : ndarray, shape (m,), optional
        Tendon lengths, m, in the meta's tendon order (``Recording.tendon_columns``); None
        where the robot has no tendons or they were not read.
    """

    t: float
    quat_wxyz: NDArray[np.float64]
    valid: bool = True
    tendon_lengths: NDArray[np.float64] | None = None


@dataclass(frozen=True, eq=False)
class Estimate:
    """What an estimator says about one frame.

    Attributes
    ----------
    t : float
        s.
    q : ndarray, shape (n, 2)
        ``(dx, dy)`` per segment, rad.
    drift : ndarray, shape (n,)
        Drift angle per IMU about gravity, rad (zeros for drift-blind estimators).
    tip : ndarray, shape (3,), or None
        Last segment tip in W, m. Always set in what :meth:`Estimator.step` returns; an
        estimator's ``_step`` leaves it None and ``step`` fills it in (with the tendon lengths
        where they are used).
    q_std, drift_std : ndarray or None
        Marginal standard deviations where the estimator has them, rad.
    lengths : ndarray, shape (n,), or None
        Estimated segment lengths, m, where the estimator has them.
    diagnostics : mapping of str to float
        Estimator-specific per-frame figures (observability, iterations, ...), by column name.
    valid : bool
        False when the frame was invalid (all values NaN).
    """

    t: float
    q: NDArray[np.float64]
    drift: NDArray[np.float64]
    tip: NDArray[np.float64] | None = None
    q_std: NDArray[np.float64] | None = None
    drift_std: NDArray[np.float64] | None = None
    lengths: NDArray[np.float64] | None = None
    diagnostics: Mapping[str, float] = field(default_factory=dict)
    valid: bool = True

    def row(self) -> dict[str, float]:
        """Flat estimate-format row (recording-format.md, "Estimates")."""
        n = len(self.q)
        out: dict[str, float] = {"t": self.t}
        for i in range(n):
            out.update(zip(schema.est_q(i + 1), self.q[i], strict=True))
        for i in range(n):
            out[schema.est_drift(i + 1)] = self.drift[i]
        out.update(zip(schema.TIP, self.tip, strict=True))
        if self.q_std is not None:
            for i in range(n):
                out.update(zip(schema.est_q_std(i + 1), self.q_std[i], strict=True))
        if self.drift_std is not None:
            for i in range(n):
                out[schema.est_drift_std(i + 1)] = self.drift_std[i]
        if self.lengths is not None:
            for i in range(n):
                out[schema.est_length(i + 1)] = self.lengths[i]
        out.update(self.diagnostics)
        out[schema.VALID] = float(self.valid)
        return out


def estimate_columns(n: int) -> list[str]:
    """The required estimate-format columns for n segments, in order."""
    return schema.estimate_columns(n)


def frames_of(recording: Recording) -> Iterator[Frame]:
    """The recording's frames in order, as :class:`Frame` objects."""
    tendons = recording.tendon_lengths()
    for k in range(len(recording)):
        yield Frame(
            float(recording.t[k]),
            recording.quat_wxyz[k],
            bool(recording.valid[k]),
            None if tendons is None else tendons[k],
        )


class Estimator(ABC):
    """Base class of all estimators.

    Subclasses set :attr:`name`, a parameter dataclass type :attr:`Params`, and implement
    :meth:`_initial_state` and :meth:`_step` (and :meth:`_configure` for constants). ``_step``
    gets world-frame drifting IMU orientations (the calibration already applied) and the
    current state, and returns the new state and the estimate; it must not mutate anything.
    """

    name: ClassVar[str] = ""
    #: One-paragraph statement of the model assumptions, shown in ``--help``.
    assumptions: ClassVar[str] = ""
    Params: ClassVar[type] = type(None)
    #: Whether segment lengths from the tendons are filtered over time (a random-walk state)
    #: or taken per frame (estimators/lengths.py).
    filters_lengths: ClassVar[bool] = False
    #: Whether the estimator takes the tendons' own q as a (weak) measurement.
    uses_tendon_q: ClassVar[bool] = False
    #: Whether :meth:`restore` can go back to an earlier state (False where the state holds an
    #: object that advances in place).
    restorable: ClassVar[bool] = True

    def __init__(self, params: Any = None) -> None:
        self.params = self.Params() if params is None else params
        self._calibration: Calibration | None = None
        self._state: Any = None
        self._lengths: LengthState | None = None

    # -- state ---------------------------------------------------------------------------
    @property
    def calibration(self) -> Calibration:
        """The calibration set by :meth:`reset`."""
        if self._calibration is None:
            raise RuntimeError(f"{self.name}: call reset(calibration) before step()")
        return self._calibration

    @property
    def state(self) -> Any:
        """Current state (a frozen dataclass); pass it to :meth:`restore` to go back to it."""
        return self._state

    @property
    def length_state(self) -> LengthState | None:
        """Segment-length estimates from the tendons (None when they are not used)."""
        return self._lengths

    def restore(self, state: Any, length_state: LengthState | None = None) -> None:
        """Continue from a state previously read from :attr:`state` (and
        :attr:`length_state`) after the same :meth:`reset`: the following steps then give what
        they gave after that state.

        Raises
        ------
        TypeError
            If the estimator is not :attr:`restorable`.
        """
        if not self.restorable:
            raise TypeError(
                f"{self.name}: its state cannot be restored (it holds an object that advances "
                "in place); reset and run again instead"
            )
        self._state = state
        if length_state is not None:
            self._lengths = length_state

    @property
    def uses_tendons(self) -> bool:
        """True when the calibration has tendons and the parameters use them."""
        return (
            self._calibration is not None
            and self._calibration.tendons is not None
            and bool(getattr(self.params, "use_tendons", False))
        )

    def reset(self, calibration: Calibration) -> None:
        """Start over with a calibration: the robot straight and drift zero."""
        self._calibration = calibration
        self._configure(calibration)
        self._state = self._initial_state(calibration)
        self._lengths = initial_lengths(calibration.lengths) if self.uses_tendons else None

    # -- estimation ----------------------------------------------------------------------
    def step(self, frame: Frame) -> Estimate:
        """Estimate one frame and advance the state."""
        cal = self.calibration
        if not frame.valid or not quaternions_good_single(frame.quat_wxyz):
            return self._invalid(frame.t)
        R_W_imu = cal.world_orientations(quat_wxyz_to_matrix_single(frame.quat_wxyz))
        reading = self._tendon_reading(frame)
        self._state, est = self._step(self._state, frame.t, R_W_imu, reading)
        return self._finish(est, reading)

    def _tendon_reading(self, frame: Frame) -> TendonReading | None:
        """What the frame's tendons say, or None when lengths do not come from tendons."""
        if self._lengths is None or frame.tendon_lengths is None:
            return None
        cal = self.calibration
        return tendon_reading(
            cal.tendons, frame.tendon_lengths, cal.lengths, self.params, self.uses_tendon_q
        )

    def _finish(self, est: Estimate, reading: TendonReading | None) -> Estimate:
        """The estimate with its segment lengths (advancing the length state with ``reading``)
        and the tip computed with them (or with the declared lengths, if ``_step`` left it)."""
        if self._lengths is not None:
            if reading is not None:
                cal = self.calibration
                self._lengths = update_lengths(
                    self._lengths,
                    est.t,
                    reading,
                    est.q,
                    cal.tendons,
                    self.params,
                    self.filters_lengths,
                )
            L = self._lengths.L.copy()
            return replace(est, lengths=L, tip=self.tip(est.q, L))
        if est.tip is None:
            return replace(est, tip=self.tip(est.q))
        return est

    def lengths_of_batch(self, recording: Recording, q: NDArray[np.float64]) -> Any:
        """Per-frame segment lengths (F, n) for a vectorised ``run`` of a static estimator, or
        None when tendons are not used (the same numbers as :meth:`step`, which keeps the last
        length where a frame reads none: the length state is advanced to the last frame's)."""
        tendons = recording.tendon_lengths()
        if not self.uses_tendons or tendons is None or self._lengths is None:
            return None
        cal = self.calibration
        L = batch_lengths(cal.tendons, tendons, q, cal.lengths, self.params, self._lengths.L)
        if len(L):
            # The static estimators read only L from the state (their lengths are per frame).
            self._lengths = replace(self._lengths, L=L[-1].copy())
        return L

    @property
    def resumable(self) -> bool:
        """True when consecutive ``run(piece, resume=True)`` equal one run (see :meth:`run`);
        False where a run needs the whole recording at once."""
        return True

    def run(
        self,
        recording: Recording,
        calibration: Calibration | None = None,
        progress: bool | Progress = False,
        *,
        resume: bool = False,
    ) -> pd.DataFrame:
        """Estimate every frame of a recording (resets first), one row per input frame.

        Parameters
        ----------
        recording : Recording
        calibration : Calibration, optional
            Default: :func:`calibrate` on the recording's straight window.
        progress : bool or Progress
            Report progress on stderr (:mod:`~pcc_estimation.progress`): True, under the
            estimator's name; a ``Progress``, into it (the caller's label, start and end lines).
        resume : bool
            Continue from the current state instead of resetting (``calibration`` is then that
            of the last :meth:`reset`, and must be None): ``recording`` is the next piece of
            one recording (its frames after those already run), and the pieces' rows, one
            after the other, are the rows of one run over the whole (where :attr:`resumable`).

        Returns
        -------
        pandas.DataFrame
            Estimate format (recording-format.md), same ``t`` as the input; invalid rows NaN.
        """
        self._begin(recording, calibration, resume)
        frames = frames_of(recording)
        if isinstance(progress, Progress):
            frames = progress.wrap(frames)
        elif progress:
            frames = track(frames, self.name, len(recording))
        return pd.DataFrame([self.step(f).row() for f in frames])

    def _begin(
        self, recording: Recording, calibration: Calibration | None, resume: bool
    ) -> Calibration:
        """Reset for :meth:`run` (or keep the state, ``resume``); the calibration in use."""
        if not resume:
            self.reset(calibrate(recording) if calibration is None else calibration)
        elif calibration is not None:
            raise ValueError(f"{self.name}: run(resume=True) keeps the last reset's calibration")
        elif not self.resumable:
            raise ValueError(f"{self.name}: this configuration cannot run a recording in pieces")
        return self.calibration

    def _configure(self, calibration: Calibration) -> None:
        """Set what is derived once from the calibration and the parameters (constants of the
        run: noise levels, gates, work objects). Called by :meth:`reset`; default: nothing."""
        return

    @abstractmethod
    def _initial_state(self, calibration: Calibration) -> Any:
        """State at calibration (straight, zero drift); writes nothing onto the estimator."""

    @abstractmethod
    def _step(
        self,
        state: Any,
        t: float,
        R_W_imu: NDArray[np.float64],
        tendons: TendonReading | None = None,
    ) -> tuple[Any, Estimate]:
        """One frame: ``R_W_imu`` (n, 3, 3) calibrated drifting orientations, and what the
        tendons say (None without; filters may use its ``q`` as a weak measurement)."""

    # -- helpers -------------------------------------------------------------------------
    def _invalid(self, t: float) -> Estimate:
        n = self.calibration.n
        nan = np.full((n, 2), np.nan)
        diag = {k: np.nan for k in self.diagnostic_columns()}
        return Estimate(
            t,
            nan,
            np.full(n, np.nan),
            np.full(3, np.nan),
            q_std=nan if self.has_std else None,
            drift_std=np.full(n, np.nan) if self.has_std else None,
            lengths=np.full(n, np.nan) if self._lengths is not None else None,
            diagnostics=diag,
            valid=False,
        )

    #: Whether estimates carry ``*_std`` columns.
    has_std: ClassVar[bool] = False

    def diagnostic_columns(self) -> list[str]:
        """Names of the per-frame diagnostic columns this estimator writes."""
        return []

    def tip(
        self, q: NDArray[np.float64], lengths: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """Tip position in W for configurations ``q`` (..., n, 2), m; segment lengths
        ``lengths`` (..., n), m, or the calibration's."""
        cal = self.calibration
        L = cal.lengths if lengths is None else lengths
        if np.ndim(q) == 2:  # one frame: the live path
            return chain_tip_single(q, L, cal.R_W_0)
        return forward_kinematics(q, L, cal.R_W_0).tip
