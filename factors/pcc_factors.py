"""Error functions and factor builders (see the package docstring).

Every Python callback costs: a fixed-lag smoother relinearises its whole window when it
marginalises, so the error functions here are thin: they read the variables and call the IMU
measurement model's single-frame form (:func:`pcc_estimation.model.imu.imu_residual_single`,
plain numpy on 3x3 matrices, no scipy objects), with Jacobians only when gtsam asks for them.
"""

from __future__ import annotations

import math
from functools import partial

import gtsam
import numpy as np
from numpy.typing import NDArray

from pcc_estimation.model.imu import B_BEND, frame_residuals  # noqa: F401 (B_BEND: old import path)
from pcc_estimation.model.imu import imu_residual_single as imu_residual
from pcc_estimation.model.so3 import exp_so3_single as rodrigues  # noqa: F401 (old import path)
from pcc_estimation.model.so3 import left_jacobian_inverse_single as left_jacobian_inverse  # noqa: F401
from pcc_estimation.model.so3 import log_so3_single as so3_log  # noqa: F401 (old import path)
from pcc_estimation.model.so3 import right_jacobian_single as right_jacobian  # noqa: F401
from pcc_estimation.model.so3 import rot_z_single as rot_z  # noqa: F401 (old import path)

Array = NDArray[np.float64]


# From this many IMUs the frame factor is vectorised over them (frame_orientation_error).
_BATCHED_FROM = 4

# Segments per frame the key layout leaves room for.
_MAX_SEGMENTS = 1000


def q_key(i: int, k: int) -> int:
    """Key of ``q_i`` (0-based segment i) at frame k."""
    return gtsam.symbol("q", k * _MAX_SEGMENTS + i)


def drift_key(i: int, k: int) -> int:
    """Key of ``theta_i`` (0-based IMU i) at frame k."""
    return gtsam.symbol("d", k * _MAX_SEGMENTS + i)


def velocity_key(i: int, k: int) -> int:
    """Key of ``v_i = dq_i/dt`` (0-based segment i) at frame k."""
    return gtsam.symbol("v", k * _MAX_SEGMENTS + i)


def torsion_key(i: int, k: int) -> int:
    """Key of ``tau_i``, the material's twist about the backbone at IMU i (0-based), frame k."""
    return gtsam.symbol("t", k * _MAX_SEGMENTS + i)


# --------------------------------------------------------------------------------------------
# IMU orientation factor
# --------------------------------------------------------------------------------------------
def imu_orientation_error(
    R_measured: Array,
    R_W_0: Array,
    imu_s: float,
    R_mount: Array,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: list[Array] | None,
) -> Array:
    """Residual of IMU i's calibrated orientation reading (keys ``q_1..q_i, theta_i``).

    The model (conventions.md, "Chain" and "Drift") is

        R_hat = Exp(theta e_z) R_W_0 R(q_1) ... R(q_{i-1}) R(s_i q_i) R_mount_i

    and the residual ``e = Log(R_hat^T R_measured)`` is the rotation from the prediction to the
    reading, in the IMU frame: for a reading ``R_true Exp(n)`` with sensor-frame noise ``n`` it is
    ``n``, so the noise model is the IMU's orientation accuracy per axis.

    Parameters
    ----------
    R_measured : ndarray, shape (3, 3)
        Calibrated drifting reading ``R~_W_imu_i = A_i R~_i`` (bound with partial).
    R_W_0 : ndarray, shape (3, 3)
        Base orientation.
    imu_s : float
        Arc fraction of IMU i on segment i.
    R_mount : ndarray, shape (3, 3)
        Board mounting ``R_Si_imu``.
    this, values, H
        gtsam's CustomFactor callback arguments; ``H`` (when not None) receives one Jacobian per
        key: (3, 2) for each ``q_j``, (3, 1) for ``theta_i``.

    Returns
    -------
    ndarray, shape (3,)
        rad.
    """
    keys = this.keys()
    nq = len(keys) - 1
    qs = [values.atVector(keys[j]) for j in range(nq)]
    theta = values.atDouble(keys[nq])
    e, blocks = imu_residual(R_measured, R_W_0, imu_s, R_mount, qs, theta, H is not None)
    if H is not None:
        for j, b in enumerate(blocks):
            H[j] = b
    return e


def imu_orientation_factor(
    i: int,
    k: int,
    R_measured: Array,
    R_W_0: Array,
    imu_s: float,
    R_mount: Array,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """The :func:`imu_orientation_error` factor of IMU i (0-based) at frame k.

    Keys ``q_0..q_i`` and ``theta_i`` of frame k; ``noise`` is 3-dimensional (IMU frame, rad).
    """
    keys = [q_key(j, k) for j in range(i + 1)] + [drift_key(i, k)]
    fn = partial(
        imu_orientation_error,
        np.ascontiguousarray(R_measured, dtype=float),
        np.ascontiguousarray(R_W_0, dtype=float),
        float(imu_s),
        np.ascontiguousarray(R_mount, dtype=float),
    )
    return gtsam.CustomFactor(noise, gtsam.KeyVector(keys), fn)


def frame_orientation_error(
    R_measured: Array | tuple[Array, ...],
    R_W_0: Array,
    imu_s: Array | tuple[float, ...],
    R_mount: Array | tuple[Array, ...],
    torsion_axes: Array | tuple[Array, ...] | None,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: list[Array] | None,
    cache: dict | None = None,
) -> Array:
    """All n IMU residuals of one frame, stacked (keys ``q_1..q_n, theta_1..theta_n`` and, with
    ``torsion_axes``, ``tau_1..tau_n``).

    The same model and residuals as :func:`imu_orientation_error` for IMU 1..n, in one
    callback: every Python callback a smoother makes copies its window (see the module
    docstring), so one per frame instead of one per IMU. With torsion, IMU i's model gains the
    twist ``Exp(tau_i e_z)`` between ``R(s_i q_i)`` and its mounting, i.e. ``Exp(tau_i a_i)`` on
    the right with ``a_i = R_mount_i^T e_z`` (the backbone tangent in the IMU frame, bound in
    ``torsion_axes``); then ``d e / d tau_i = -J_l^{-1}(e) a_i``.

    Vectorised over the IMUs, and linear in n where IMU by IMU it is quadratic: the chain's
    rotations ``R(q_j)`` and right Jacobians are computed once for all IMUs, and with the prefix
    products ``C_i = R(q_1) ... R(q_{i-1})`` the block of IMU i on segment j < i factors as
    ``(-J_l^{-1}(e_i) T_i^T C_i^T) (C_{j+1} J_r(q_j) B)``, ``T_i = R(s_i q_i) R_mount_i``: an
    (n, n) grid of 3x3 by 3x2 products in one ``einsum``. Equal to the IMU-by-IMU form to
    rounding (the chain products are associated differently). Its ~60 numpy calls cost more
    than the loop below 4 IMUs (measured per linearisation: 2 IMUs 223 / 112 us batched / loop,
    4: 229 / 285, 8: 272 / 784 us), so fewer IMUs take the loop.

    Parameters
    ----------
    R_measured : ndarray, shape (n, 3, 3), or tuple of n (3, 3)
        Calibrated drifting readings.
    R_W_0 : ndarray, shape (3, 3)
        Base orientation.
    imu_s : ndarray, shape (n,), or tuple of float
        Arc fractions.
    R_mount : ndarray, shape (n, 3, 3), or tuple of n (3, 3)
        Board mountings.
    torsion_axes : ndarray, shape (n, 3), tuple of n (3,), or None
        ``a_i``; None without torsion variables.
    this, values, H
        gtsam's CustomFactor callback arguments; ``H`` (when not None) receives one Jacobian per
        key: (3 n, 2) for each ``q_j``, (3 n, 1) for each ``theta_i`` and ``tau_i``.

    ``cache`` (a dict bound per factor by :func:`frame_orientation_factor`) keeps the last
    residual and Jacobians with the variable values they were computed at, and returns them when
    gtsam asks again at exactly those values. ISAM2 moves a variable's linearisation point only
    when it relinearises that variable, so its batch steps, which relinearise every factor of the
    window (a fixed-lag smoother's marginalisation triggers them), find most frames unmoved: the
    cached answer is the one the computation would give, bit for bit, without its cost.

    Returns
    -------
    ndarray, shape (3 n,)
        rad; rows ``3 i : 3 i + 3`` belong to IMU i+1.
    """
    at = None
    if cache is not None:
        keys = this.keys()
        n = len(imu_s)
        at = (
            *(float(x) for j in range(n) for x in values.atVector(keys[j])),
            *(values.atDouble(keys[j]) for j in range(n, len(keys))),
        )
        if cache.get("at") == at and (H is None or "H" in cache):
            if H is not None:
                # gtsam takes over the arrays handed to it: hand it copies, keep our own
                for j, b in enumerate(cache["H"]):
                    H[j] = b.copy()
            return cache["e"]
    form = _frame_error_loop if len(imu_s) < _BATCHED_FROM else _frame_error_batched
    out = form(R_measured, R_W_0, imu_s, R_mount, torsion_axes, this, values, H)
    if cache is not None:
        cache.clear()
        cache["at"] = at
        cache["e"] = out
        if H is not None:
            cache["H"] = [np.array(b, dtype=float) for b in H]
    return out


def _frame_error_loop(
    R_measured: Array | tuple[Array, ...],
    R_W_0: Array,
    imu_s: Array | tuple[float, ...],
    R_mount: Array | tuple[Array, ...],
    torsion_axes: Array | tuple[Array, ...] | None,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: list[Array] | None,
) -> Array:
    """:func:`frame_orientation_error` IMU by IMU (:func:`imu_residual` each)."""
    keys = this.keys()
    n = len(R_measured)
    qs = [values.atVector(keys[j]) for j in range(n)]
    want = H is not None
    J = [np.zeros((3 * n, 2)) for _ in range(n)] + [np.zeros((3 * n, 1)) for _ in range(n)]
    if torsion_axes is not None:
        J += [np.zeros((3 * n, 1)) for _ in range(n)]
    out = np.empty(3 * n)
    for i in range(n):
        theta = values.atDouble(keys[n + i])
        mount = R_mount[i]
        if torsion_axes is not None:
            mount = rot_z(values.atDouble(keys[2 * n + i])) @ mount
        e, blocks = imu_residual(R_measured[i], R_W_0, imu_s[i], mount, qs[: i + 1], theta, want)
        out[3 * i : 3 * i + 3] = e
        if want:
            for j in range(i + 1):
                J[j][3 * i : 3 * i + 3] = blocks[j]
            J[n + i][3 * i : 3 * i + 3] = blocks[i + 1]
            if torsion_axes is not None:
                J[2 * n + i][3 * i : 3 * i + 3, 0] = -left_jacobian_inverse(e) @ torsion_axes[i]
    if want:
        for j, b in enumerate(J):
            H[j] = b
    return out


def _frame_error_batched(
    R_measured: Array | tuple[Array, ...],
    R_W_0: Array,
    imu_s: Array | tuple[float, ...],
    R_mount: Array | tuple[Array, ...],
    torsion_axes: Array | tuple[Array, ...] | None,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: list[Array] | None,
) -> Array:
    """:func:`frame_orientation_error` vectorised over the IMUs (:func:`frame_residuals` on
    one frame)."""
    keys = this.keys()
    n = len(imu_s)
    q = np.array([values.atVector(keys[j]) for j in range(n)])
    theta = np.array([values.atDouble(keys[n + i]) for i in range(n)])
    tau = None
    if torsion_axes is not None:
        tau = np.array([[values.atDouble(keys[2 * n + i]) for i in range(n)]])
    e, jac = frame_residuals(
        np.asarray(R_measured, dtype=float)[None],
        R_W_0,
        np.asarray(imu_s, dtype=float),
        np.asarray(R_mount, dtype=float),
        None if torsion_axes is None else np.asarray(torsion_axes, dtype=float),
        q[None],
        theta[None],
        tau,
        H is not None,
    )
    if H is None:
        return e.reshape(-1)
    for j, b in enumerate(_column_blocks(jac)[0]):
        H[j] = b
    return e.reshape(-1)


def _column_blocks(jac: tuple[Array, Array, Array | None]) -> list[list[Array]]:
    """:func:`frame_residuals`' Jacobians of K frames as the frame factor hands them to gtsam:
    per frame, one (3 n, c) column block per key, in the factor's key order (``q_1..q_n``,
    ``theta_1..theta_n``, then ``tau_1..tau_n`` with torsion)."""
    blocks, jd, jt = jac
    K, n = jd.shape[:2]
    # (frame, IMU i, key j, 3, 2) -> per frame and key j, the (3 n, 2) column block
    Hq = np.ascontiguousarray(np.transpose(blocks, (0, 2, 1, 3, 4)).reshape(K, n, 3 * n, 2))
    idx = np.arange(n)
    rows = 3 * idx[:, None] + np.arange(3)
    Hd = np.zeros((K, n, 3 * n, 1))
    Hd[:, idx[:, None], rows, 0] = jd
    Ht = None
    if jt is not None:
        Ht = np.zeros((K, n, 3 * n, 1))
        Ht[:, idx[:, None], rows, 0] = jt
    return [[*Hq[k], *Hd[k], *([] if Ht is None else Ht[k])] for k in range(K)]


def frame_orientation_factor(
    k: int,
    R_measured: Array,
    R_W_0: Array,
    imu_s: Array,
    R_mount: Array,
    sigmas: Array,
    torsion: bool = False,
    cache: dict | None = None,
) -> gtsam.CustomFactor:
    """:func:`frame_orientation_error` of frame k.

    Parameters
    ----------
    k : int
        Frame.
    R_measured : ndarray, shape (n, 3, 3)
        Calibrated drifting readings of all IMUs.
    R_W_0 : ndarray, shape (3, 3)
    imu_s : ndarray, shape (n,)
    R_mount : ndarray, shape (n, 3, 3)
    sigmas : ndarray, shape (n,)
        Orientation noise per IMU (per axis), rad.
    torsion : bool
        Also connect the frame's torsion variables ``tau_i`` (:func:`torsion_key`).
    cache : dict, optional
        The factor's cache (see :func:`frame_orientation_error`; default: its own, empty), for
        a caller that fills it ahead of gtsam's calls (:func:`prime_frame_caches`) or shares it
        between factors with the same readings.
    """
    n = len(imu_s)
    keys = [q_key(i, k) for i in range(n)] + [drift_key(i, k) for i in range(n)]
    mount = np.ascontiguousarray(np.asarray(R_mount, dtype=float).reshape(n, 3, 3))
    axes = None
    if torsion:
        keys += [torsion_key(i, k) for i in range(n)]
        axes = np.ascontiguousarray(mount[:, 2, :])  # a_i = R_mount_i^T e_z
    fn = partial(
        frame_orientation_error,
        np.ascontiguousarray(np.asarray(R_measured, dtype=float).reshape(n, 3, 3)),
        np.ascontiguousarray(R_W_0, dtype=float),
        np.asarray(imu_s, dtype=float).reshape(n).copy(),
        mount,
        axes,
        cache={} if cache is None else cache,
    )
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.repeat(np.asarray(sigmas, dtype=float), 3))
    return gtsam.CustomFactor(noise, gtsam.KeyVector(keys), fn)


def torsion_factors(
    i: int, k: int, dt: float | None, sigma: float, time: float, sigma0: float
) -> list[gtsam.NonlinearFactor]:
    """The torsion ``tau_i`` as a stationary, mean-reverting process (gtsam's own factors).

    A walk ``tau^k - tau^{k-1} ~ N(0, 2 sigma^2 dt / T)`` and a pull to zero on every frame,
    ``tau^k ~ N(0, 2 sigma^2 T / dt)``: on a long chain together they give a process of
    stationary std ``sigma`` and correlation time ``T`` (the information form of an
    Ornstein-Uhlenbeck process, for ``dt << T``), without a Python callback.

    Parameters
    ----------
    i, k : int
        IMU (0-based) and frame.
    dt : float or None
        Time since frame k-1, s; None for the first frame (prior ``N(0, sigma0^2)`` only).
    sigma : float
        Stationary std, rad.
    time : float
        Correlation time ``T``, s.
    sigma0 : float
        Std at the first frame, rad.
    """
    key = torsion_key(i, k)
    if dt is None:
        return [gtsam.PriorFactorDouble(key, 0.0, gtsam.noiseModel.Isotropic.Sigma(1, sigma0))]
    pull = sigma * math.sqrt(2.0 * time / dt)
    step = sigma * math.sqrt(2.0 * dt / time)
    return [
        gtsam.PriorFactorDouble(key, 0.0, gtsam.noiseModel.Isotropic.Sigma(1, pull)),
        gtsam.BetweenFactorDouble(
            torsion_key(i, k - 1), key, 0.0, gtsam.noiseModel.Isotropic.Sigma(1, step)
        ),
    ]


# --------------------------------------------------------------------------------------------
# Motion and priors
# --------------------------------------------------------------------------------------------
def q_random_walk_factor(i: int, k: int, noise: gtsam.noiseModel.Base) -> gtsam.BetweenFactorVector:
    """``q_i^k - q_i^{k-1} ~ N(0, noise)`` (gtsam's own factor: no Python callback)."""
    return gtsam.BetweenFactorVector(q_key(i, k - 1), q_key(i, k), np.zeros(2), noise)


def constant_velocity_error(
    dt: float, this: gtsam.CustomFactor, values: gtsam.Values, H: list[Array] | None
) -> Array:
    """``q^k - q^{k-1} - dt v^{k-1}`` (keys ``q^{k-1}, v^{k-1}, q^k``), rad.

    The velocity itself walks with ``BetweenFactorVector`` on ``v``.
    """
    keys = this.keys()
    q0 = values.atVector(keys[0])
    v0 = values.atVector(keys[1])
    q1 = values.atVector(keys[2])
    if H is not None:
        H[0] = -np.eye(2)
        H[1] = -dt * np.eye(2)
        H[2] = np.eye(2)
    return q1 - q0 - dt * v0


def constant_velocity_factor(
    i: int, k: int, dt: float, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """:func:`constant_velocity_error` of segment i between frames k-1 and k, ``dt`` in s."""
    keys = [q_key(i, k - 1), velocity_key(i, k - 1), q_key(i, k)]
    return gtsam.CustomFactor(noise, gtsam.KeyVector(keys), partial(constant_velocity_error, dt))


def drift_random_walk_factor(
    i: int, k: int, sigma: float, robust: str = "huber", robust_k: float = 1.345
) -> gtsam.BetweenFactorDouble:
    """``theta_i^k - theta_i^{k-1} ~ N(0, sigma^2)`` with a robust loss.

    Parameters
    ----------
    i, k : int
        IMU (0-based) and frame.
    sigma : float
        Standard deviation of one step, rad.
    robust : {"huber", "cauchy", "none"}
        M-estimator: a magnetometer-loss jump is far out in the tail of the random walk, and a
        robust loss lets the IMU factors pull the estimate across it within a few frames instead
        of smearing it over the window.
    robust_k : float
        The M-estimator's threshold, in units of sigma.
    """
    base = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
    if robust == "huber":
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(robust_k), base
        )
    elif robust == "cauchy":
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Cauchy.Create(robust_k), base
        )
    elif robust == "none":
        noise = base
    else:
        raise ValueError(f"robust must be 'huber', 'cauchy' or 'none', got {robust!r}")
    return gtsam.BetweenFactorDouble(drift_key(i, k - 1), drift_key(i, k), 0.0, noise)


def prior_factors(
    n: int,
    k: int,
    q: Array,
    drift: Array,
    q_sigma: Array | float,
    drift_sigma: Array | float,
) -> list[gtsam.NonlinearFactor]:
    """Priors on frame k's ``q_i`` and ``theta_i`` (e.g. ``q = 0``, drift 0 at calibration).

    Parameters
    ----------
    n : int
        Segments.
    k : int
        Frame.
    q : ndarray, shape (n, 2)
        Prior means, rad.
    drift : ndarray, shape (n,)
        Prior means, rad.
    q_sigma, drift_sigma : float or ndarray of shape (n,) / (n, 2)
        Standard deviations, rad.
    """
    q_sigma = np.broadcast_to(np.asarray(q_sigma, dtype=float), (n, 2))
    drift_sigma = np.broadcast_to(np.asarray(drift_sigma, dtype=float), (n,))
    out: list[gtsam.NonlinearFactor] = []
    for i in range(n):
        out.append(
            gtsam.PriorFactorVector(
                q_key(i, k),
                np.asarray(q[i], dtype=float),
                gtsam.noiseModel.Diagonal.Sigmas(q_sigma[i].copy()),
            )
        )
        out.append(
            gtsam.PriorFactorDouble(
                drift_key(i, k),
                float(drift[i]),
                gtsam.noiseModel.Isotropic.Sigma(1, float(drift_sigma[i])),
            )
        )
    return out


def prime_frame_caches(
    caches: list[dict],
    values: gtsam.Values,
    k0: int,
    R_measured: Array,
    R_W_0: Array,
    imu_s: Array,
    R_mount: Array,
    torsion: bool,
    jacobians: bool,
) -> None:
    """Fill the caches of the frame factors of frames ``k0 .. k0 + K - 1`` at ``values`` from
    one vectorised pass (:func:`frame_residuals`).

    gtsam then finds every frame factor's answer in its cache (the variables read back and
    compared, bit for bit, so a factor asked at other values computes as before): one numpy
    pass instead of K Python computations per linearisation or error evaluation.

    Parameters
    ----------
    caches : list of dict
        The caches bound to the factors (:func:`frame_orientation_factor`), in frame order.
    values : gtsam.Values
        Where gtsam will evaluate next.
    k0 : int
        Frame of the first cache.
    R_measured : ndarray, shape (K, n, 3, 3)
        The factors' readings.
    R_W_0, imu_s, R_mount, torsion
        As :func:`frame_orientation_factor`.
    jacobians : bool
        For a linearisation (residuals and Jacobians); else residuals only (an error).
    """
    K, n = len(caches), len(imu_s)
    ks = range(k0, k0 + K)
    q = np.array([[values.atVector(q_key(i, k)) for i in range(n)] for k in ks]).reshape(K, n, 2)
    theta = np.array([[values.atDouble(drift_key(i, k)) for i in range(n)] for k in ks])
    theta = theta.reshape(K, n)
    mount = np.ascontiguousarray(np.asarray(R_mount, dtype=float).reshape(n, 3, 3))
    tau = axes = None
    if torsion:
        tau = np.array([[values.atDouble(torsion_key(i, k)) for i in range(n)] for k in ks])
        tau = tau.reshape(K, n)
        axes = np.ascontiguousarray(mount[:, 2, :])
    e, jac = frame_residuals(R_measured, R_W_0, imu_s, mount, axes, q, theta, tau, jacobians)
    e = e.reshape(K, 3 * n)
    columns = _column_blocks(jac) if jacobians else None
    # the callback's key order: q_1..q_n (x, y each), theta_1..theta_n, tau_1..tau_n
    at = np.concatenate([q.reshape(K, 2 * n), theta] + ([tau] if torsion else []), axis=1)
    for j, cache in enumerate(caches):
        cache.clear()
        cache["at"] = tuple(at[j].tolist())
        cache["e"] = e[j]
        if columns is not None:
            cache["H"] = columns[j]
