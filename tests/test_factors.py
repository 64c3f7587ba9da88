"""GTSAM factors: error functions against the kinematics, Jacobians against gtsam's numerical
derivatives at seeded random points and at exactly q = 0."""

from __future__ import annotations

import math
from functools import partial

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11
from scipy.spatial.transform import Rotation

from pcc_estimation import factors as F
from pcc_estimation import kinematics as k

from .conftest import TOL_FRAME_FACTOR, TOL_JACOBIAN

SIGMA = gtsam.noiseModel.Isotropic.Sigma(3, 0.01)


def _values(q: np.ndarray, theta: float, i: int, frame: int = 0) -> gtsam.Values:
    v = gtsam.Values()
    for j in range(i + 1):
        v.insert(F.q_key(j, frame), np.asarray(q[j], dtype=float))
    v.insert(F.drift_key(i, frame), float(theta))
    return v


def _case(rng, n, zero=False):
    q = np.zeros((n, 2)) if zero else rng.normal(scale=0.7, size=(n, 2))
    R0 = Rotation.from_rotvec(rng.normal(scale=0.5, size=3)).as_matrix()
    s = rng.uniform(0.3, 1.0, n)
    mount = Rotation.from_rotvec(rng.normal(scale=0.4, size=(n, 3))).as_matrix()
    return q, R0, s, mount


def test_so3_helpers_match_kinematics(rng):
    for _ in range(50):
        w = rng.normal(size=3) * rng.uniform(0, 3.0)
        np.testing.assert_allclose(F.rodrigues(w), k.exp_so3(w), atol=1e-14)
        np.testing.assert_allclose(F.so3_log(k.exp_so3(w)), k.log_so3(k.exp_so3(w)), atol=1e-10)
    for angle in (np.pi - 1e-7, np.pi - 3e-3):
        w = angle * np.array([0.6, -0.64, 0.48])
        np.testing.assert_allclose(F.so3_log(k.exp_so3(w)), w, atol=1e-7)
    np.testing.assert_array_equal(F.so3_log(np.eye(3)), np.zeros(3))


def test_right_jacobian_and_left_inverse_numerically(rng):
    for w in [np.zeros(3), np.array([1e-6, 0, 2e-6]), *rng.normal(size=(5, 3))]:
        J = F.right_jacobian(w)
        h = 1e-6
        for a in range(3):
            d = np.zeros(3)
            d[a] = h
            num = F.so3_log(F.rodrigues(w).T @ F.rodrigues(w + d)) / h
            np.testing.assert_allclose(num, J[:, a], atol=1e-5)
        e = w
        Jl_inv = F.left_jacobian_inverse(e)
        for a in range(3):
            d = np.zeros(3)
            d[a] = h
            num = (F.so3_log(F.rodrigues(d) @ F.rodrigues(e)) - e) / h
            np.testing.assert_allclose(num, Jl_inv[:, a], atol=1e-5)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_imu_error_is_zero_on_the_model(rng, n):
    q, R0, s, mount = _case(rng, n)
    theta = rng.uniform(-1, 1, n)
    R_imu = k.imu_orientations(q, R0, s, mount)
    for i in range(n):
        R_meas = k.drift_rotation(theta[i]) @ R_imu[i]
        f = F.imu_orientation_factor(i, 0, R_meas, R0, s[i], mount[i], SIGMA)
        np.testing.assert_allclose(f.unwhitenedError(_values(q, theta[i], i)), 0, atol=1e-12)
        # and a known sensor-frame perturbation comes back as the residual
        n_true = np.array([0.01, -0.02, 0.015])
        f = F.imu_orientation_factor(i, 0, R_meas @ k.exp_so3(n_true), R0, s[i], mount[i], SIGMA)
        np.testing.assert_allclose(f.unwhitenedError(_values(q, theta[i], i)), n_true, atol=1e-12)


def _check_jacobians(q, theta, R_meas, R0, s, mount, i):
    f = F.imu_orientation_factor(i, 0, R_meas, R0, s, mount, SIGMA)
    values = _values(q, theta, i)
    H = [None] * (i + 2)
    # analytic: the error function fills H
    err = F.imu_orientation_error(R_meas, R0, s, mount, f, values, H)
    assert err.shape == (3,)
    for j in range(i + 1):

        def h(x, j=j):
            qq = q.copy()
            qq[j] = x
            return F.imu_orientation_error(R_meas, R0, s, mount, f, _values(qq, theta, i), None)

        num = numericalDerivative11(h, np.asarray(q[j], dtype=float), delta=1e-6)
        np.testing.assert_allclose(H[j], num, atol=TOL_JACOBIAN, err_msg=f"q_{j}")

    def ht(x):
        return F.imu_orientation_error(R_meas, R0, s, mount, f, _values(q, float(x[0]), i), None)

    num = numericalDerivative11(ht, np.array([theta], dtype=float), delta=1e-6)
    np.testing.assert_allclose(H[i + 1], num, atol=TOL_JACOBIAN)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_imu_jacobians_random_points(rng, n):
    for _ in range(5):
        q, R0, s, mount = _case(rng, n)
        theta = rng.uniform(-2, 2)
        # a reading off the model, so the residual (and J_l^-1) is not trivial
        R_meas = k.exp_so3(rng.normal(scale=0.3, size=3)) @ k.imu_orientations(q, R0, s, mount)[-1]
        _check_jacobians(q, theta, R_meas, R0, s[-1], mount[-1], n - 1)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_imu_jacobians_at_exactly_zero(rng, n):
    q, R0, s, mount = _case(rng, n, zero=True)
    R_meas = k.imu_orientations(q, R0, s, mount)[-1]
    _check_jacobians(q, 0.0, R_meas, R0, s[-1], mount[-1], n - 1)
    _check_jacobians(q, 0.3, k.exp_so3([0.1, 0.2, -0.1]) @ R_meas, R0, s[-1], mount[-1], n - 1)


def test_gtsam_linearize_uses_the_jacobians(rng):
    """The factor linearises through gtsam: whitened Jacobian blocks equal ours / sigma."""
    q, R0, s, mount = _case(rng, 2)
    R_meas = k.exp_so3([0.05, 0.0, 0.1]) @ k.imu_orientations(q, R0, s, mount)[1]
    f = F.imu_orientation_factor(1, 0, R_meas, R0, s[1], mount[1], SIGMA)
    values = _values(q, 0.2, 1)
    A, b = f.linearize(values).jacobian()
    H = [None] * 3
    e = F.imu_orientation_error(R_meas, R0, s[1], mount[1], f, values, H)
    np.testing.assert_allclose(A, np.hstack(H) / 0.01, atol=1e-9)
    np.testing.assert_allclose(b, -e / 0.01, atol=1e-9)


def test_constant_velocity_jacobians(rng):
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 0.1)
    f = F.constant_velocity_factor(0, 1, 0.05, noise)
    q0, v0, q1 = rng.normal(size=(3, 2))
    v = gtsam.Values()
    v.insert(F.q_key(0, 0), q0)
    v.insert(F.velocity_key(0, 0), v0)
    v.insert(F.q_key(0, 1), q1)
    np.testing.assert_allclose(f.unwhitenedError(v), q1 - q0 - 0.05 * v0)
    H = [None] * 3
    F.constant_velocity_error(0.05, f, v, H)
    args = [q0, v0, q1]
    for j in range(3):

        def h(x, j=j):
            vals = gtsam.Values()
            a = list(args)
            a[j] = x
            vals.insert(F.q_key(0, 0), a[0])
            vals.insert(F.velocity_key(0, 0), a[1])
            vals.insert(F.q_key(0, 1), a[2])
            return F.constant_velocity_error(0.05, f, vals, None)

        np.testing.assert_allclose(H[j], numericalDerivative11(h, args[j]), atol=TOL_JACOBIAN)


def test_drift_walk_is_robust():
    f = F.drift_random_walk_factor(0, 1, sigma=0.01, robust="huber")
    v = gtsam.Values()
    v.insert(F.drift_key(0, 0), 0.0)
    v.insert(F.drift_key(0, 1), 0.5)  # a 50-sigma jump
    gauss = F.drift_random_walk_factor(0, 1, sigma=0.01, robust="none")
    assert f.error(v) < 0.1 * gauss.error(v)  # linear, not quadratic, in the tail
    with pytest.raises(ValueError, match="robust must be"):
        F.drift_random_walk_factor(0, 1, 0.01, robust="tukey")


def test_priors_and_keys_are_distinct():
    keys = {F.q_key(i, kk) for i in range(4) for kk in range(50)}
    keys |= {F.drift_key(i, kk) for i in range(4) for kk in range(50)}
    keys |= {F.velocity_key(i, kk) for i in range(4) for kk in range(50)}
    keys |= {F.torsion_key(i, kk) for i in range(4) for kk in range(50)}
    assert len(keys) == 800
    pri = F.prior_factors(2, 0, np.zeros((2, 2)), np.zeros(2), 1e-3, 1e-3)
    assert len(pri) == 4


@pytest.mark.parametrize("zero", [False, True])
@pytest.mark.parametrize("n", [3, 8])
def test_frame_factor_stacks_the_imu_factors(rng, zero, n):
    """The frame factor, vectorised over the IMUs, equals the IMU-by-IMU factors (3 and 8
    segments: the 8 IMUs' chains are where the two forms' products differ most)."""
    q, R0, s, mount = _case(rng, n, zero=zero)
    theta = np.zeros(n) if zero else rng.uniform(-1, 1, n)
    R_imu = k.imu_orientations(q, R0, s, mount)
    R_meas = np.array([k.exp_so3(rng.normal(scale=0.1, size=3)) @ R for R in R_imu])
    f = F.frame_orientation_factor(0, R_meas, R0, s, mount, np.full(n, 0.01))
    v = gtsam.Values()
    for i in range(n):
        v.insert(F.q_key(i, 0), q[i].copy())
        v.insert(F.drift_key(i, 0), float(theta[i]))
    H = [None] * (2 * n)
    e = F.frame_orientation_error(tuple(R_meas), R0, tuple(s), tuple(mount), None, f, v, H)
    for i in range(n):
        fi = F.imu_orientation_factor(i, 0, R_meas[i], R0, s[i], mount[i], SIGMA)
        Hi = [None] * (i + 2)
        ei = F.imu_orientation_error(R_meas[i], R0, s[i], mount[i], fi, _values(q, theta[i], i), Hi)
        np.testing.assert_allclose(e[3 * i : 3 * i + 3], ei, atol=1e-15)
        for j in range(i + 1):
            np.testing.assert_allclose(H[j][3 * i : 3 * i + 3], Hi[j], atol=1e-15)
        np.testing.assert_allclose(H[n + i][3 * i : 3 * i + 3], Hi[i + 1], atol=1e-15)
    # and straight against gtsam's numerical derivative, one key at a time
    for j in range(2 * n):
        x0 = q[j].copy() if j < n else np.array([theta[j - n]])

        def h(x, j=j):
            qq, tt = q.copy(), theta.copy()
            if j < n:
                qq[j] = x
            else:
                tt[j - n] = x[0]
            vv = gtsam.Values()
            for i in range(n):
                vv.insert(F.q_key(i, 0), qq[i].copy())
                vv.insert(F.drift_key(i, 0), float(tt[i]))
            return F.frame_orientation_error(
                tuple(R_meas), R0, tuple(s), tuple(mount), None, f, vv, None
            )

        np.testing.assert_allclose(
            H[j], numericalDerivative11(h, x0, delta=1e-6), atol=TOL_JACOBIAN
        )


@pytest.mark.parametrize("zero", [False, True])
def test_frame_factor_with_torsion(rng, zero):
    """The torsion twist between R(s q) and the mounting: zero torsion is the plain factor, a
    twist tau is the plain factor with mounting Exp(tau e_z) R_mount, and every Jacobian
    (torsion included) matches gtsam's numerical derivative, at random points and at 0."""
    n = 3
    q, R0, s, mount = _case(rng, n, zero=zero)
    theta = np.zeros(n) if zero else rng.uniform(-1, 1, n)
    tau = np.zeros(n) if zero else rng.uniform(-0.2, 0.2, n)
    R_meas = np.array(
        [k.exp_so3(rng.normal(scale=0.1, size=3)) @ R for R in k.imu_orientations(q, R0, s, mount)]
    )
    f = F.frame_orientation_factor(0, R_meas, R0, s, mount, np.full(n, 0.01), torsion=True)
    assert len(f.keys()) == 3 * n
    axes = tuple(np.asarray(m).T[:, 2].copy() for m in mount)

    def values(qq, tt, uu):
        vv = gtsam.Values()
        for i in range(n):
            vv.insert(F.q_key(i, 0), qq[i].copy())
            vv.insert(F.drift_key(i, 0), float(tt[i]))
            vv.insert(F.torsion_key(i, 0), float(uu[i]))
        return vv

    H = [None] * (3 * n)
    e = F.frame_orientation_error(
        tuple(R_meas), R0, tuple(s), tuple(mount), axes, f, values(q, theta, tau), H
    )
    twisted = tuple(k.drift_rotation(tau[i]) @ mount[i] for i in range(n))
    plain = F.frame_orientation_factor(0, R_meas, R0, s, np.array(twisted), np.full(n, 0.01))
    v2 = gtsam.Values()
    for i in range(n):
        v2.insert(F.q_key(i, 0), q[i].copy())
        v2.insert(F.drift_key(i, 0), float(theta[i]))
    e2 = F.frame_orientation_error(tuple(R_meas), R0, tuple(s), twisted, None, plain, v2, None)
    np.testing.assert_allclose(e, e2, atol=1e-15)
    for j in range(3 * n):
        x0 = q[j].copy() if j < n else np.array([(theta if j < 2 * n else tau)[j % n]])

        def h(x, j=j):
            qq, tt, uu = q.copy(), theta.copy(), tau.copy()
            if j < n:
                qq[j] = x
            elif j < 2 * n:
                tt[j - n] = x[0]
            else:
                uu[j - 2 * n] = x[0]
            return F.frame_orientation_error(
                tuple(R_meas), R0, tuple(s), tuple(mount), axes, f, values(qq, tt, uu), None
            )

        np.testing.assert_allclose(
            H[j], numericalDerivative11(h, x0, delta=1e-6), atol=TOL_JACOBIAN
        )


def test_frame_factor_cache_answers_exactly_as_the_computation(rng):
    """The frame factor's cache (what spares ISAM2's batch relinearisations) gives the residual
    and Jacobians the computation gives, bit for bit, at the values it was computed at, and
    recomputes at any other: linearising the cached factor and a cache-free twin at a sequence
    of points (repeats, moves of one variable, errors without Jacobians in between) agrees."""
    n = 2
    q, R0, s, mount = _case(rng, n)
    R_meas = np.array(
        [k.exp_so3(rng.normal(scale=0.1, size=3)) @ R for R in k.imu_orientations(q, R0, s, mount)]
    )
    cached = F.frame_orientation_factor(0, R_meas, R0, s, mount, np.full(n, 0.01), torsion=True)
    axes = tuple(np.asarray(m).T[:, 2].copy() for m in mount)
    fn = partial(F.frame_orientation_error, tuple(R_meas), R0, tuple(s), tuple(mount), axes)
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.full(3 * n, 0.01))
    fresh = gtsam.CustomFactor(noise, cached.keys(), fn)
    base = np.concatenate([q.ravel(), rng.uniform(-1, 1, n), rng.uniform(-0.1, 0.1, n)])
    moves = [None, None, 0, None, 5, 5, None, 3]
    x = base.copy()
    for move in moves:
        if move is not None:
            x[move] += 1e-3
        v = gtsam.Values()
        for i in range(n):
            v.insert(F.q_key(i, 0), x[2 * i : 2 * i + 2].copy())
            v.insert(F.drift_key(i, 0), float(x[2 * n + i]))
            v.insert(F.torsion_key(i, 0), float(x[3 * n + i]))
        assert cached.error(v) == fresh.error(v)
        a, b = cached.linearize(v), fresh.linearize(v)
        np.testing.assert_array_equal(a.jacobian()[0], b.jacobian()[0])
        np.testing.assert_array_equal(a.jacobian()[1], b.jacobian()[1])


def test_torsion_factors_are_a_stationary_process():
    """Walk plus pull: a long chain's marginal std is sigma, its lag-T correlation about 1/e."""
    sigma, T, dt, frames = 0.01, 1.0, 0.05, 400
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    for kk in range(frames):
        for f in F.torsion_factors(0, kk, None if kk == 0 else dt, sigma, T, sigma):
            g.add(f)
        v.insert(F.torsion_key(0, kk), 0.0)
    marg = gtsam.Marginals(g, v)
    mid = frames // 2
    std = math.sqrt(marg.marginalCovariance(F.torsion_key(0, mid))[0, 0])
    assert abs(std / sigma - 1.0) < 0.05, std / sigma
    keys = gtsam.KeyVector([F.torsion_key(0, mid), F.torsion_key(0, mid + int(T / dt))])
    C = marg.jointMarginalCovariance(keys).fullMatrix()
    rho = C[0, 1] / math.sqrt(C[0, 0] * C[1, 1])
    assert abs(rho - math.exp(-1.0)) < 0.05, rho


@pytest.mark.parametrize("n", [1, 3, 8])
def test_frame_factor_batched_equals_loop(rng, n):
    """The two forms of the frame factor (vectorised from 4 IMUs, IMU by IMU below) agree,
    residuals and every Jacobian, torsion included."""
    from pcc_estimation.factors.pcc_factors import _frame_error_batched, _frame_error_loop

    q, R0, s, mount = _case(rng, n)
    R_meas = np.array(
        [k.exp_so3(rng.normal(scale=0.1, size=3)) @ R for R in k.imu_orientations(q, R0, s, mount)]
    )
    f = F.frame_orientation_factor(0, R_meas, R0, s, mount, np.full(n, 0.01), torsion=True)
    v = gtsam.Values()
    for i in range(n):
        v.insert(F.q_key(i, 0), q[i].copy())
        v.insert(F.drift_key(i, 0), float(rng.uniform(-1, 1)))
        v.insert(F.torsion_key(i, 0), float(rng.uniform(-0.2, 0.2)))
    axes = mount[:, 2, :].copy()
    H1, H2 = [None] * (3 * n), [None] * (3 * n)
    e1 = _frame_error_loop(R_meas, R0, s, mount, axes, f, v, H1)
    e2 = _frame_error_batched(R_meas, R0, s, mount, axes, f, v, H2)
    np.testing.assert_allclose(e2, e1, atol=TOL_FRAME_FACTOR)
    for a, b in zip(H1, H2, strict=True):
        np.testing.assert_allclose(b, a, atol=TOL_FRAME_FACTOR)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_primed_frame_factor_caches_equal_the_callback(rng, n):
    """Caches filled by one vectorised pass over frames (the smoother's gtsam batch graph) give
    gtsam the linearisation the factor computes itself, q = 0 exactly in one frame, torsion
    included; and gtsam takes the primed answer."""
    frames = 4
    q, R0, s, mount = _case(rng, n)
    qs = np.array([q * (f / 2) for f in range(frames)])  # frame 0: q = 0
    theta = rng.uniform(-1, 1, (frames, n))
    tau = rng.uniform(-0.2, 0.2, (frames, n))
    R_meas = np.array(
        [
            [
                k.exp_so3(rng.normal(scale=0.1, size=3)) @ R
                for R in k.imu_orientations(qf, R0, s, mount)
            ]
            for qf in qs
        ]
    )
    sig = np.full(n, 0.01)
    v = gtsam.Values()
    for f in range(frames):
        for i in range(n):
            v.insert(F.q_key(i, f), qs[f, i].copy())
            v.insert(F.drift_key(i, f), float(theta[f, i]))
            v.insert(F.torsion_key(i, f), float(tau[f, i]))
    caches = [{} for _ in range(frames)]
    F.prime_frame_caches(caches, v, 0, R_meas, R0, s, mount, True, True)
    for f in range(frames):
        plain = F.frame_orientation_factor(f, R_meas[f], R0, s, mount, sig, torsion=True)
        primed = F.frame_orientation_factor(f, R_meas[f], R0, s, mount, sig, True, caches[f])
        A_plain, b_plain = plain.linearize(v).jacobian()
        A_primed, b_primed = primed.linearize(v).jacobian()
        np.testing.assert_allclose(A_primed, A_plain, atol=TOL_FRAME_FACTOR / 0.01)
        np.testing.assert_allclose(b_primed, b_plain, atol=TOL_FRAME_FACTOR / 0.01)
    caches[0]["e"] = caches[0]["e"] + 1.0
    primed = F.frame_orientation_factor(0, R_meas[0], R0, s, mount, sig, True, caches[0])
    np.testing.assert_array_equal(primed.unwhitenedError(v), caches[0]["e"])
