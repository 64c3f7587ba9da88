"""Board twists from ordinary motion: self-calibration (conventions.md, "Board twist").

With the mounting ``Exp(psi e_z) R_mount_i`` on trial, the relative reading of IMU i is
(``R_prev`` the estimated frame of segment i's base, ``b`` the base axis in it)

    M_i(psi) = Exp(-e b) Exp(theta_i g) R(s_i q_i) Exp(e e_z),    e = psi_true - psi

so a wrong twist shows twice: as a drift offset about the base axis (for a vertical base, about
gravity: the drift absorbs it) and as a torsion ``e`` about the IMU's backbone tangent, which a
drift about gravity can cancel only in part. Write ``o = g . R(s q) e_z`` (1 straight under a
vertical base, 0 where the backbone lies across gravity): the twist of the reading left after a
trial drift ``theta'`` is, to first order, ``e (1 - o) + (theta - theta') o``. Within one pose
a drift explains it all (``theta' = theta + e (1/o - 1)``); across poses with different ``o``
the same slow drift cannot, so ``e`` is observable where the drift changes slowly compared with
the motion. That is the estimate here: per IMU the constant twist that, together with a drift
that is linear within each window of ``window_s`` seconds, leaves the least twist in the
readings (Huber loss, so torsion, a magnetometer-loss jump inside a window and other outliers
weigh little), base to tip, each IMU's chain below built from the estimates already made.

What is observable (the gauge). For segment 1 the base axis is the backbone tangent at
straight, so a wrong twist of IMU 1 only rotates the estimated bending direction
(``Exp(-e e_z) R(q) Exp(e e_z) = R(rot(-e) q)``) and changes nothing else when the base is
vertical; with a tilted base it tilts the drift axis, seen only through the drift itself. A
twist common to every IMU likewise turns the whole estimated shape about the base axis. So the
IMUs determine the twists of IMU 2..n relative to IMU 1 (each pair's difference where the
pair's segments bend and the drift changes slowly), and IMU 1's twist needs a reference: here
it is held at its declared value (the gauge), and every other twist is relative to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.imu import remove_drift
from ..model.pcc import rotation_to_q, segment_rotation
from ..model.so3 import rot_z, wrap_angle
from ..recording import Recording, RecordingError
from .mounting import _block_jackknife_std, _effective_count
from .mounting_types import MountingEstimate
from .tendons import calibrate_tendons
from .window import Calibration, calibrate_window, orientation_sigma

Array = NDArray[np.float64]

__all__ = [
    "GAUGE_FIRST",
    "GAUGE_TENDONS",
    "MISMATCH_MIN_DEG",
    "MISMATCH_SIGMAS",
    "TwistMismatch",
    "estimate_twist_from_motion",
    "twist_mismatch",
]

#: The gauge of the self-calibration, as the output states it.
GAUGE_FIRST = (
    "imu1's twist held at its declared value, the others relative to it (a twist common to "
    "every IMU is not observable from the IMUs)"
)

#: ... and where the tendons read some segment's bend: its bending direction in the base frame.
GAUGE_TENDONS = (
    "the twist common to every IMU from the tendons (the bending direction they read of the "
    "segment nearest the base they determine), the others relative to it"
)

#: The mismatch check flags IMU i when its apparent twist relative to IMU i-1 exceeds this, deg,
#: ... and this many of its standard deviations. 5 deg stays clear of the 1-3 deg a slightly
#: twisted segment (torsion) or a residual calibration error leave, and costs at most ~1.5 % of
#: the length in tip error (14 / -11 deg cost 3-4 %, conventions.md).
MISMATCH_MIN_DEG = 5.0
MISMATCH_SIGMAS = 4.0

# Drift windows, s: long enough to hold several poses (so o varies), short enough that a drift of
# ~1 deg/min is linear in each and a jump spoils one window only.
DEFAULT_WINDOW_S = 2.5
# Longer recordings are thinned to about this many frames: ample for one angle per IMU.
MAX_FRAMES = 20000
# ... and the mismatch check, which every `pcc reprocess` runs, to this many.
CHECK_MAX_FRAMES = 5000
# Gauss-Newton iterations of the windows' drifts for one trial twist (the twist of the reading is
# nearly linear in the drift where it is small).
_DRIFT_ITERATIONS = 8
# A window whose twist left is this many times the median window's is left out (a jump).
_OUTLIER_RATIO = 3.0


def _reading_twist(N: Array) -> Array:
    """The twist about ``e_z`` left in rotations ``N`` (K, 3, 3), rad (K,): ``N = S Exp(tau
    e_z)`` with ``S`` a swing about an axis in the xy-plane (a PCC bend), ``tau = 2 atan2(z,
    w)`` of ``N``'s quaternion, ``= 2 atan2(N[1,0] - N[0,1], 1 + trace N)``."""
    tr = N[:, 0, 0] + N[:, 1, 1] + N[:, 2, 2]
    return wrap_angle(2.0 * np.arctan2(N[:, 1, 0] - N[:, 0, 1], 1.0 + tr))


def _twist_coefficients(M: Array, g: Array) -> tuple[Array, ...]:
    """What the twist of ``N = Exp(-theta g) M`` needs of ``M`` (K, 3, 3) and ``g`` (K, 3),
    computed once for every ``theta`` (:func:`_twist_and_slope`).

    ``Exp(-theta g) = c I + (1 - c) g g^T - s [g]x`` (c, s of theta), so the two entries the
    twist reads, ``a = N[1,0] - N[0,1]`` and ``b = 1 + tr N``, are ``a = c A1 + (1 - c) A2 -
    s A3`` and ``b = 1 + c B1 + (1 - c) B2 - s B3`` with ``A1 = M[1,0] - M[0,1]``,
    ``A2 = g_1 (g^T M)_0 - g_0 (g^T M)_1``, ``A3 = g_2 (M[0,0] + M[1,1]) - g_0 M[2,0] -
    g_1 M[2,1]``, ``B1 = tr M``, ``B2 = g^T M g``, ``B3 = tr([g]x M)``: six numbers per frame
    instead of a 3x3 product per frame and trial drift."""
    gM = np.einsum("ki,kij->kj", g, M)
    A1 = M[:, 1, 0] - M[:, 0, 1]
    A2 = g[:, 1] * gM[:, 0] - g[:, 0] * gM[:, 1]
    A3 = g[:, 2] * (M[:, 0, 0] + M[:, 1, 1]) - g[:, 0] * M[:, 2, 0] - g[:, 1] * M[:, 2, 1]
    B1 = M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2]
    B2 = np.einsum("kj,kj->k", gM, g)
    B3 = (
        g[:, 0] * (M[:, 1, 2] - M[:, 2, 1])
        + g[:, 1] * (M[:, 2, 0] - M[:, 0, 2])
        + g[:, 2] * (M[:, 0, 1] - M[:, 1, 0])
    )
    return A1, A2, A3, B1, B2, B3


def _twist_and_slope(
    M: Array, g: Array, theta: Array, coefficients: tuple[Array, ...] | None = None
) -> tuple[Array, Array]:
    """The twist left in ``N = Exp(-theta g) M`` (:func:`_reading_twist`) and its derivative in
    ``theta`` (``dN/dtheta = -[g]x N``), rad and dimensionless, each (K,); ``coefficients``
    from :func:`_twist_coefficients` of the same ``M`` and ``g`` (computed when None)."""
    A1, A2, A3, B1, B2, B3 = _twist_coefficients(M, g) if coefficients is None else coefficients
    c, s = np.cos(theta), np.sin(theta)
    a = c * A1 + (1.0 - c) * A2 - s * A3
    b = 1.0 + c * B1 + (1.0 - c) * B2 - s * B3
    da = -s * A1 + s * A2 - c * A3
    db = -s * B1 + s * B2 - c * B3
    return wrap_angle(2.0 * np.arctan2(a, b)), 2.0 * (b * da - a * db) / (a * a + b * b)


@dataclass(frozen=True)
class _Windows:
    """Frames grouped into drift windows: index (K,), position in the window in [-1, 1] (K,),
    count."""

    index: NDArray[np.int_]
    u: Array
    count: int

    @classmethod
    def of(cls, t: Array, window_s: float) -> _Windows:
        raw = np.floor((t - t[0]) / window_s).astype(int)
        _, index = np.unique(raw, return_inverse=True)
        count = int(index.max()) + 1
        lo = np.full(count, np.inf)
        hi = np.full(count, -np.inf)
        np.minimum.at(lo, index, t)
        np.maximum.at(hi, index, t)
        mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-9)
        return cls(index, (t - mid[index]) / half[index], count)

    def sums(self, x: Array) -> Array:
        return np.bincount(self.index, weights=x, minlength=self.count)


def _fit_drift(
    M: Array, g: Array, win: _Windows, huber: float, keep: NDArray[np.bool_] | None = None
) -> tuple[Array, Array, Array, float]:
    """The drift, linear in each window, that leaves the least twist in the readings ``M``
    (K, 3, 3) with gravity ``g`` (K, 3) in their base frames: Gauss-Newton, Huber weights
    (``huber`` rad) re-weighted every iteration; windows not in ``keep`` (count,) weigh nothing.

    Returns the drift (K,), the twist left (K,), rad, the weights (K,) and the Huber cost.
    """
    kept = np.ones(len(M)) if keep is None else keep[win.index].astype(float)
    ab = np.zeros((win.count, 2))
    theta = np.zeros(len(M))
    coefficients = _twist_coefficients(M, g)
    for _ in range(_DRIFT_ITERATIONS):
        r, d = _twist_and_slope(M, g, theta, coefficients)
        w = kept * np.minimum(1.0, huber / np.maximum(np.abs(r), 1e-300))
        wd = w * d
        a11, a12, a22 = win.sums(wd * d), win.sums(wd * d * win.u), win.sums(wd * d * win.u**2)
        b1, b2 = win.sums(wd * r), win.sums(wd * r * win.u)
        # A window where the drift is invisible (o ~ 0 throughout) leaves its drift free; the
        # small ridge keeps it at the last value instead of solving a singular system.
        ridge = 1e-9 * (1.0 + a11)
        a11, a22 = a11 + ridge, a22 + ridge
        det = a11 * a22 - a12 * a12
        ab[:, 0] -= (a22 * b1 - a12 * b2) / det
        ab[:, 1] -= (a11 * b2 - a12 * b1) / det
        theta = ab[win.index, 0] + ab[win.index, 1] * win.u
    r = _twist_and_slope(M, g, theta, coefficients)[0]
    w = kept * np.minimum(1.0, huber / np.maximum(np.abs(r), 1e-300))
    a = np.abs(r)
    cost = float(np.sum(kept * np.where(a <= huber, 0.5 * r * r, huber * (a - 0.5 * huber))))
    return theta, r, w, cost


def _steady_windows(r: Array, win: _Windows) -> NDArray[np.bool_]:
    """Windows (count,) whose RMS twist left is within ``_OUTLIER_RATIO`` of the median window's:
    the others hold what a drift linear in time cannot follow (a magnetometer-loss jump) and
    would pull the twist."""
    rms = np.sqrt(win.sums(r * r) / np.maximum(win.sums(np.ones_like(r)), 1.0))
    return rms <= _OUTLIER_RATIO * np.median(rms)


@dataclass(frozen=True)
class _Imu:
    """One IMU's frames: ``M(psi) = P Exp(psi e_z) Y Exp(-psi e_z)`` (module docstring) and
    gravity in the segment base frames."""

    P: Array  # (K, 3, 3): R_prev^T R_W_0
    Y: Array  # (K, 3, 3): R_W_0^T A R~ R_mount^T, the reading in the base frame
    g: Array  # (K, 3)

    def M(self, psi: float) -> Array:
        Z = rot_z(psi)
        return self.P @ (Z @ self.Y @ Z.T)


def _grid_refine(cost: Callable[[float], float], centre: float, step: float) -> float:
    """The minimum of ``cost`` within ``step`` of ``centre`` to ``step / 64``, by three rounds
    of nine evaluations on a shrinking grid: all the mismatch check needs (it compares the twist
    with 5 deg), without importing scipy.optimize (0.7 s of every ``pcc reprocess``)."""
    for _ in range(3):
        xs = centre + step * np.linspace(-1.0, 1.0, 9)
        centre = float(xs[int(np.argmin([cost(float(x)) for x in xs]))])
        step /= 4.0
    return centre


def _fit_twist(
    imu: _Imu, win: _Windows, huber: float, grid_deg: float | None, refine: bool = True
) -> tuple[float, float, Array, float]:
    """One IMU's twist (rad) relative to its mounting in the calibration, its std (rad), the
    drift per frame (K,) and the RMS twist left in the readings (deg).

    A grid of ``grid_deg`` over (-180, 180] deg first (the twist is unknown), then a bounded
    refinement (scipy's ``minimize_scalar`` to 1e-7 rad; with ``refine=False`` a finer grid,
    :func:`_grid_refine`); ``grid_deg=None`` holds the mounting (the gauge) and fits only the
    drift.
    """
    if grid_deg is None:
        theta, r, _, _ = _fit_drift(imu.M(0.0), imu.g, win, huber)
        return 0.0, 0.0, theta, math.degrees(math.sqrt(float(np.mean(r * r))))

    keep = None

    def cost(psi: float) -> float:
        return _fit_drift(imu.M(psi), imu.g, win, huber, keep)[3]

    step = math.radians(grid_deg)
    grid = np.arange(-math.pi + step, math.pi + step / 2, step)
    k = int(np.argmin([cost(x) for x in grid]))
    keep = _steady_windows(_fit_drift(imu.M(grid[k]), imu.g, win, huber)[1], win)
    if refine:
        from scipy.optimize import minimize_scalar  # here: scipy.optimize takes 0.7 s to import

        best = minimize_scalar(
            cost, bounds=(grid[k] - step, grid[k] + step), method="bounded", options={"xatol": 1e-7}
        )
        psi = float(wrap_angle(best.x))
    else:
        psi = float(wrap_angle(_grid_refine(cost, float(grid[k]), step)))
    theta, r, w, _ = _fit_drift(imu.M(psi), imu.g, win, huber, keep)
    # The profile's sensitivity: the twist left as psi moves, the windows' drifts re-fitted.
    r_plus = _fit_drift(imu.M(psi + 1e-5), imu.g, win, huber, keep)[1]
    r_minus = _fit_drift(imu.M(psi - 1e-5), imu.g, win, huber, keep)[1]
    J = (r_plus - r_minus) / 2e-5
    sw = np.sqrt(w)
    rw, Jw = (sw * r)[w > 0], (sw * J)[w > 0]
    info = float(Jw @ Jw)
    dof = max(len(rw) - 2 * int(keep.sum()) - 1, 1)
    s2 = float(rw @ rw) / dof
    # Torsion and drift errors are slow: count correlated frames once, and take the block
    # jackknife over time where it says more (a drift that is not linear within a window).
    formal = math.sqrt(s2 / info * len(r) / _effective_count(rw)) if info > 0 else math.inf
    std = max(formal, _block_jackknife_std(Jw, rw))
    return psi, std, theta, math.degrees(math.sqrt(float(np.mean(r * r))))


def _motion_frames(
    recording: Recording, max_frames: int, window_s: float = DEFAULT_WINDOW_S
) -> NDArray[np.int_]:
    """Indices of the valid frames after the straight window, thinned to at most
    ``max_frames`` in blocks of consecutive frames spread over the recording.

    Blocks, not every k-th frame: the drift is fitted linear in each ``window_s`` window, so a
    window needs many frames. Every k-th frame of a long recording left one or two per window
    (2.5 h at 20 Hz thinned to 5000 frames: one every 1.8 s), each window's drift then fitted
    its frames exactly, and the twist came out anything with a std of ~0 (a false -66 +/- 0.0 deg
    mismatch on the seed's protocol)."""
    use = np.flatnonzero(
        recording.valid & (recording.t > recording.meta.calibration.straight_until)
    )
    if len(use) < 100:
        raise RecordingError(
            f"{recording.source}: self-calibration: {len(use)} valid frames after the straight "
            "window, need at least 100 of varied motion"
        )
    return use[thinned(len(use), max_frames, recording.meta.rate_hz, window_s)]


def thinned(
    count: int, max_frames: int, rate_hz: float, window_s: float = DEFAULT_WINDOW_S
) -> NDArray[np.int_]:
    """Which of ``count`` consecutive motion frames the fits use: all up to ``max_frames``,
    else blocks of consecutive frames (four drift windows each at ``rate_hz``, at least 10
    blocks) spread evenly over them; indices (K,) into the ``count``."""
    if count <= max_frames:
        return np.arange(count)
    block = int(min(max(4.0 * window_s * rate_hz, 8.0), max_frames / 10.0))
    blocks = max(1, max_frames // max(block, 1))
    starts = np.linspace(0, count - block, blocks).astype(int)
    return (starts[:, None] + np.arange(block)[None, :]).ravel()


def _fit_chain(
    recording: Recording,
    cal: Calibration,
    window_s: float,
    max_frames: int,
    grid_deg: float,
    refine: bool = True,
) -> tuple[Array, Array, Array, NDArray[np.int_], Array]:
    """Twists (n,) and each one's std relative to the IMU below (n,), rad, the RMS twist left
    (n,), deg, base to tip with IMU 1 held (the gauge), the frames used (K,) and their ``q``
    (K, n, 2), rad."""
    use = _motion_frames(recording, max_frames, window_s)
    win = _Windows.of(recording.t[use], window_s)
    R_rep = recording.R_imu()[use]
    sigma = orientation_sigma(cal)
    n = cal.n
    R_prev = np.broadcast_to(cal.R_W_0, (len(use), 3, 3)).copy()
    Rt0 = cal.R_W_0.T
    psi, std, resid = np.zeros(n), np.zeros(n), np.zeros(n)
    q_all = np.zeros((len(use), n, 2))
    for i in range(n):
        P = np.swapaxes(R_prev, -1, -2) @ cal.R_W_0
        Y = Rt0 @ cal.A[i] @ R_rep[:, i] @ cal.R_mount[i].T
        imu = _Imu(P, Y, np.swapaxes(R_prev, -1, -2)[:, :, 2])
        # The twist of a reading carries the noise of two IMUs (this one and the chain below).
        huber = 3.0 * math.sqrt(2.0) * max(float(sigma[i]), math.radians(0.3))
        grid = grid_deg if i > 0 else None
        psi[i], std[i], theta, resid[i] = _fit_twist(imu, win, huber, grid, refine)
        q, _ = rotation_to_q(remove_drift(imu.M(psi[i]), imu.g, theta), cal.imu_s[i])
        q_all[:, i] = q
        R_prev = R_prev @ segment_rotation(q)
    return psi, std, resid, use, q_all


def estimate_twist_from_motion(
    recording: Recording,
    base: Calibration | None = None,
    *,
    window_s: float = DEFAULT_WINDOW_S,
    max_frames: int = MAX_FRAMES,
) -> MountingEstimate:
    """Board twists from ordinary motion, without bends or motion capture (module docstring).

    Parameters
    ----------
    recording : Recording
        Motion after the straight window that bends the segments in varied directions, with
        the drift changing slowly within ``window_s`` (a jump spoils one window, down-weighted).
    base : Calibration, optional
        The straight-window calibration (``R_W_0``, declared mountings ``R_mount``, alignments
        ``A``); computed if omitted.
    window_s : float
        Length of the windows in which the drift is modelled as linear in time, s.
    max_frames : int
        Longer recordings are thinned to about this many frames.

    Returns
    -------
    MountingEstimate
        ``method="self"``; ``twist`` (n,), rad, relative to the declared mountings, with IMU 1's
        held at 0 (``gauge``); ``twist_std`` (n,), rad, of each twist given the chain below
        it (the larger of the formal one, with the effective number of independent frames, and
        a block jackknife over time); ``residual_deg`` the RMS twist left in the readings.
    """
    if window_s <= 0:
        raise ValueError(f"window_s must be > 0 s, got {window_s}")
    base = (
        calibrate_window(recording.quat_wxyz[recording.calibration_mask], recording.robot)
        if base is None
        else base
    )
    psi, rel_std, resid, use, q = _fit_chain(recording, base, window_s, max_frames, 5.0)
    # Each fit sees the twist relative to the IMU below (the chain carries that one's estimate),
    # so relative to the gauge the errors add up base to tip.
    std = np.sqrt(np.cumsum(rel_std**2))
    gauge = GAUGE_FIRST
    common = _common_twist_from_tendons(recording, use, q)
    if common is not None:
        k, c, c_std = common
        psi = wrap_angle(psi + c)
        std = np.sqrt(c_std**2 + np.abs(std**2 - std[k] ** 2))
        gauge = GAUGE_TENDONS
    rot_std = np.full((base.n, 3), np.nan)
    rot_std[:, 2] = std
    return MountingEstimate(
        method="self",
        R_mount=rot_z(psi) @ base.R_mount,
        twist=psi,
        twist_std=std,
        rotation_std=rot_std,
        frames=np.full(base.n, len(use)),
        residual_deg=resid,
        gauge=gauge,
    )


# Frames count for the tendons' gauge where both bends exceed this, rad: below it the direction
# of a bend is mostly noise.
_GAUGE_MIN_BEND = math.radians(5.0)


def _common_twist_from_tendons(
    recording: Recording, use: NDArray[np.int_], q_imu: Array
) -> tuple[int, float, float] | None:
    """The segment ``k`` (0-based) nearest the base whose ``q`` the tendons determine, the
    twist (rad) to add to every IMU's so that IMU k's is right, and its std; None without.

    A twist error ``c`` of IMU k (with the ones below right) turns the estimated bend of
    segment k by ``-c`` about its backbone (module docstring); the tendons read the bend in its
    base frame, so ``c`` is the angle from the IMU's ``q`` (K, n, 2) to the tendons' (a
    weighted circular mean over bent frames; a gain error scales a bend, it does not turn it).
    Segment k alone: the bends above it also carry the errors of the relative twists."""
    readings = recording.tendon_lengths()
    if readings is None:
        return None
    tc = calibrate_tendons(recording.robot, readings[recording.calibration_mask])
    if tc is None:
        return None
    solver = tc.q_solver(np.ones(len(tc.gain), dtype=bool))
    if not len(solver.segments):
        return None
    y = tc.corrected(readings[use])
    ok = np.isfinite(y).all(axis=1)
    x = (y[ok] - solver.rhs_offset) @ solver.solve.T  # (K', k)
    k = int(solver.segments[0])
    q_t = x[:, solver.rows[0]]  # (K', 2)
    q_i = q_imu[ok][:, k]
    cross = q_i[..., 0] * q_t[..., 1] - q_i[..., 1] * q_t[..., 0]
    dot = np.einsum("ka,ka->k", q_i, q_t)
    bent = (np.linalg.norm(q_i, axis=-1) > _GAUGE_MIN_BEND) & (
        np.linalg.norm(q_t, axis=-1) > _GAUGE_MIN_BEND
    )
    if bent.sum() < 10:
        return None
    c = math.atan2(float(cross[bent].sum()), float(dot[bent].sum()))
    # Per-frame angles about c, weighted by the bends' size; slow errors counted once.
    w = np.hypot(cross, dot)[bent]
    d = wrap_angle(np.arctan2(cross, dot)[bent] - c)
    var = float(np.sum(w * d * d) / np.sum(w))
    sw = np.sqrt(w)
    formal = math.sqrt(var / _effective_count(d))
    # The weighted mean as a least-squares fit (Jacobian sqrt(w)): its jackknife over time
    # sees slow errors (a drift the windows follow only in part) that the scatter does not.
    return k, c, max(formal, _block_jackknife_std(sw, sw * d))


@dataclass(frozen=True, eq=False)
class TwistMismatch:
    """How far each IMU's readings are from PCC plus a slow drift under a calibration.

    Attributes
    ----------
    relative_twist : ndarray, shape (n,)
        Apparent twist of IMU i about the backbone relative to IMU i-1 that the readings ask
        for beyond the calibration's mountings, rad (entry 0, IMU 1's, is not observable: 0).
    std : ndarray, shape (n,)
        Its standard deviation, rad.
    flagged : ndarray of bool, shape (n,)
        ``|relative_twist| > MISMATCH_MIN_DEG`` and ``> MISMATCH_SIGMAS`` std.
    """

    relative_twist: Array
    std: Array
    flagged: NDArray[np.bool_]


def twist_mismatch(
    recording: Recording,
    calibration: Calibration,
    *,
    window_s: float = DEFAULT_WINDOW_S,
    max_frames: int = CHECK_MAX_FRAMES,
) -> TwistMismatch:
    """Check a calibration against the motion: the self-calibration's twists relative to it.

    A neighbour's twist the calibration does not know shows as a persistent torsion between
    the two IMUs, which every drift-aware estimator books as drift (pose-dependent, hundreds of
    degrees where the backbone lies across gravity). The self-calibration under this
    calibration measures it: IMU i's twist relative to IMU i-1 with its std.

    Parameters
    ----------
    recording : Recording
    calibration : Calibration
        The calibration the estimators will use (declared or estimated mountings).
    window_s, max_frames
        As :func:`estimate_twist_from_motion` (thinned to fewer frames by default).

    Returns
    -------
    TwistMismatch
    """
    # A coarser grid than the calibration's: the check needs the size, not the last 0.1 deg.
    psi, std, _, _, _ = _fit_chain(recording, calibration, window_s, max_frames, 15.0, False)
    rel = np.concatenate([[0.0], np.diff(psi)])
    rel_std = std  # each fit's own: the chain below carries IMU i-1's estimate
    flagged = (np.abs(rel) > math.radians(MISMATCH_MIN_DEG)) & (
        np.abs(rel) > MISMATCH_SIGMAS * rel_std
    )
    return TwistMismatch(relative_twist=rel, std=rel_std, flagged=flagged)
