"""Recursive identification against batch references (numpy.linalg.lstsq) and simulated plants."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.adaptive.rls import (
    BallProjection,
    IdentificationError,
    RecursiveLeastSquares,
    StableRegionProjection,
)
from controllers.adaptive.estimators import ExtendedLeastSquares, ProcessIdentifier, ResidualModel
from controllers.numerics.polynomial import Polynomial

# Tolerances (atol + rtol * |ref|), one per comparison kind.
EPS = np.finfo(float).eps
# Recursive vs batch solution of the same problem, normwise: ||theta - ref|| <= RECURSION_K * eps *
# cond(information) * ||ref||. Measured ratio to eps * cond: 0.8 to 1.7 on well-conditioned data,
# 0.002 to 3.4 on the ill case (seeds 0-7; it varies with the data's direction against the nearly
# collinear one) on one CPU, up to 5.3 with another BLAS kernel (OpenBLAS Haswell against
# Sandybridge: 5.3 and 2.3), so 50 is about ten times the hardest measurement.
RECURSION_K = 50.0
# Plain lstsq vs RLS with a large prior P0: to first order the prior shifts the estimate by
# (Phi^T Phi + I / P0)^-1 theta / P0, of norm at most ||theta|| / (P0 lambda_min(Phi^T Phi)); measured
# 0.67 to 1.0004 of that bound on one CPU, 0.84 to 1.03 with other BLAS kernels (the excess is
# rounding over the recursion, and it moves with the kernel), so five times the bound.
PRIOR_BIAS_FACTOR = 5.0
CONVERGENCE_ATOL = 0.02  # estimate vs true parameters after a long, well-excited, low-noise run
ELS_ATOL = 0.05  # RELS noise estimate after a long run (statistical)
# |P info - I| per unit of cond(info): measured 2e-13 on the ill case on one CPU, 2.6e-13 and
# 2.2e-13 with two OpenBLAS kernels on another; about ten times the largest
P_INVERSE_TOL = 3e-12


def recursion_close(x, ref, cond) -> bool:
    """Normwise agreement of a recursive and a batch solution, scaled by the problem's conditioning."""
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    return x.shape == ref.shape and float(np.linalg.norm(x - ref)) <= RECURSION_K * EPS * cond * float(np.linalg.norm(ref))


def prior_close(x, ref, regressors) -> bool:
    """RLS with a large prior P0 against the unregularised fit: within the prior's bias bound."""
    gram = np.atleast_2d(np.asarray(regressors, float).T @ np.asarray(regressors, float))
    bound = float(np.linalg.norm(ref)) / (LARGE_P0 * float(np.linalg.eigvalsh(gram)[0]))
    return float(np.linalg.norm(np.asarray(x, float) - ref)) <= PRIOR_BIAS_FACTOR * bound


LARGE_P0 = 1e8  # the "large prior" of the comparisons with plain least squares


def close(x, ref, rtol, atol):
    x, ref = np.asarray(x, dtype=float), np.asarray(ref, dtype=float)
    return x.shape == ref.shape and bool(np.all(np.abs(x - ref) <= atol + rtol * np.abs(ref)))


def regression_data(seed: int, T: int = 60, n: int = 4, ill: bool = False):
    rng = np.random.default_rng(seed)
    Phi = rng.standard_normal((T, n))
    if ill:  # nearly collinear columns: cond(Phi) ~ 1e4, cond(Phi^T Phi) ~ 1e8
        Phi[:, -1] = Phi[:, 0] + 1e-4 * rng.standard_normal(T)
    theta = rng.standard_normal(n)
    y = Phi @ theta + 0.1 * rng.standard_normal(T)
    return Phi, y


def run_rls(rls: RecursiveLeastSquares, Phi, y):
    for phi, yy in zip(Phi, y):
        rls.update(phi, yy)
    return rls.theta


# --------------------------------------------------------------------------------------------
# RLS equals batch least squares
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("ill", [False, True])
def test_rls_equals_regularised_batch_least_squares(seed, ill):
    Phi, y = regression_data(seed, ill=ill)
    n = Phi.shape[1]
    # ill: a prior so weak (1 / P0 = 1e-8) that it does not regularise the collinear direction,
    # whose data information is ~ T * 1e-8 / 2; well conditioned: a prior that dominates it
    P0, theta0 = (1e8 if ill else 10.0), np.linspace(-1, 1, n)
    rls = RecursiveLeastSquares(n, 1.0, P0, theta0=theta0)
    theta = run_rls(rls, Phi, y)
    # reference: minimise ||Phi th - y||^2 + ||(th - th0)||^2 / P0 as one stacked lstsq
    M = np.vstack([Phi, np.eye(n) / np.sqrt(P0)])
    rhs = np.concatenate([y, theta0 / np.sqrt(P0)])
    ref = np.linalg.lstsq(M, rhs, rcond=None)[0]
    info = M.T @ M
    cond = np.linalg.cond(info)
    if ill:  # the case is genuinely ill conditioned, and by the data rather than the prior
        assert cond > 1e8
        assert np.linalg.eigvalsh(Phi.T @ Phi)[0] > 10.0 / P0
    else:
        assert cond < 1e4
    assert recursion_close(theta, ref, cond), np.linalg.norm(theta - ref) / (EPS * cond * np.linalg.norm(ref))
    # and P is the inverse information matrix, to the accuracy its conditioning allows
    tol = P_INVERSE_TOL * cond
    assert close(rls.P @ info, np.eye(n), 0.0, tol)


@pytest.mark.parametrize("seed", range(4))
def test_rls_with_large_prior_equals_plain_lstsq(seed):
    Phi, y = regression_data(seed, T=80)
    rls = RecursiveLeastSquares(Phi.shape[1], forgetting=1.0, P0=LARGE_P0)
    theta = run_rls(rls, Phi, y)
    ref = np.linalg.lstsq(Phi, y, rcond=None)[0]
    assert prior_close(theta, ref, Phi)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("lam", [0.98, 0.9])
def test_forgetting_equals_exponentially_weighted_least_squares(seed, lam):
    Phi, y = regression_data(seed, T=70)
    T, n = Phi.shape
    P0 = 5.0
    rls = RecursiveLeastSquares(n, lam, P0)
    theta = run_rls(rls, Phi, y)
    # reference: residual i weighted lam^(T-1-i), prior weighted lam^T
    wts = np.sqrt(lam ** (T - 1 - np.arange(T)))
    M = np.vstack([Phi * wts[:, None], np.sqrt(lam**T / P0) * np.eye(n)])
    rhs = np.concatenate([y * wts, np.zeros(n)])
    ref = np.linalg.lstsq(M, rhs, rcond=None)[0]
    assert recursion_close(theta, ref, np.linalg.cond(M.T @ M))


# --------------------------------------------------------------------------------------------
# convergence on a simulated plant
# --------------------------------------------------------------------------------------------


def simulate_plant(A, B, u, r):
    """y from A y = B u + r, element by element (plant at rest before t = 0)."""
    a, b = np.asarray(A, float), np.asarray(B, float)
    y = np.zeros(len(u))
    for t in range(len(u)):
        acc = r[t]
        for i in range(1, len(a)):
            if t - i >= 0:
                acc -= a[i] * y[t - i]
        for j in range(len(b)):
            if t - j >= 0:
                acc += b[j] * u[t - j]
        y[t] = acc
    return y


@pytest.mark.parametrize("seed", range(3))
def test_process_identifier_converges_under_persistent_excitation(seed):
    rng = np.random.default_rng(seed)
    A = [1.0, -1.5, 0.7]
    B = [0.0, 1.0, 0.5]
    T = 600
    u = np.sign(rng.standard_normal(T))  # random binary: persistently exciting of any order
    # residual: a load step (removed by differencing) plus integrated small noise
    r = np.where(np.arange(T) >= 200, 2.0, 0.0) + np.cumsum(0.002 * rng.standard_normal(T))
    y = simulate_plant(A, B, u, r)
    ident = ProcessIdentifier(2, 2, theta0=[0, 0, 1, 0], P0=1.0)
    for t in range(T):
        ident.update(y[t], u[t - 1] if t else 0.0)
    assert close(ident.theta, [-1.5, 0.7, 1.0, 0.5], 0.0, CONVERGENCE_ATOL)
    assert close(ident.A.coefficients, A, 0.0, CONVERGENCE_ATOL)
    assert close(ident.B.coefficients, B, 0.0, CONVERGENCE_ATOL)


def test_process_identifier_with_delay_and_filter():
    rng = np.random.default_rng(7)
    A = [1.0, -0.7]
    B = [0.0, 0.0, 0.0, 1.0, 0.4]  # b = [1, 0.4] after two samples of extra delay
    T = 400
    u = np.sign(rng.standard_normal(T))
    y = simulate_plant(A, B, u, np.full(T, 3.0))  # constant offset
    ident = ProcessIdentifier(1, 2, delay=2, P0=1e8)  # noise-free: the prior's bias ~ 1 / (P0 sum phi^2)
    for t in range(T):
        ident.update(y[t], u[t - 1] if t else 0.0)
    # measured: 4.1e-11 off the true parameters and a residual of 5.9e-11; 1e-9 is within two orders
    assert close(ident.theta, [-0.7, 1.0, 0.4], 0.0, 1e-9)
    assert abs(ident.residual) < 1e-9  # filtered residual of a constant offset


# --------------------------------------------------------------------------------------------
# robustness measures
# --------------------------------------------------------------------------------------------


def test_constant_regressor_winds_up_without_bound_and_not_with_it():
    phi = np.array([1.0, 1.0, 0.0])  # constant: only one direction is excited
    lam, steps, trace_max = 0.95, 300, 50.0
    plain = RecursiveLeastSquares(3, lam, 1.0)
    bounded = RecursiveLeastSquares(3, lam, 1.0, trace_max=trace_max)
    traces_plain, traces_bounded = [], []
    for _ in range(steps):
        plain.update(phi, 2.0)
        bounded.update(phi, 2.0)
        traces_plain.append(np.trace(plain.P))
        traces_bounded.append(np.trace(bounded.P))
    # without the bound: the unexcited directions grow like lam^-t (windup)
    assert traces_plain[-1] > 1e5 * traces_plain[0]
    assert traces_plain[-1] > lam ** (-steps) * 0.5
    # with it: bounded for all time, and still estimating the excited direction
    assert max(traces_bounded) <= trace_max
    assert bounded.suspended_forgetting > 0
    assert abs(bounded.predict(phi) - 2.0) < 1e-3


def test_dead_zone_skips_small_errors():
    rls = RecursiveLeastSquares(2, 1.0, 1.0, theta0=[1.0, 0.0], dead_zone=0.1)
    P_before = rls.P.copy()
    rls.update([1.0, 0.0], 1.05)  # error 0.05 inside the zone
    assert np.array_equal(rls.theta, [1.0, 0.0]) and np.array_equal(rls.P, P_before)
    assert rls.skipped == 1 and rls.updates == 0
    rls.update([1.0, 0.0], 1.5)  # error 0.5 outside
    assert rls.updates == 1 and rls.theta[0] > 1.0


def test_normalisation_equals_rls_on_scaled_data():
    Phi, y = regression_data(3, T=30)
    Phi = 20.0 * Phi  # most regressors have norm > 1
    normed = RecursiveLeastSquares(4, 0.99, 2.0, normalise=True)
    plain = RecursiveLeastSquares(4, 0.99, 2.0)
    for phi, yy in zip(Phi, y):
        s = max(1.0, float(np.linalg.norm(phi)))
        normed.update(phi, yy)
        plain.update(phi / s, yy / s)
    assert close(normed.theta, plain.theta, 1e-12, 1e-12)
    assert close(normed.P, plain.P, 1e-12, 1e-12)


def test_covariance_resetting():
    Phi, y = regression_data(1, T=20)
    periodic = RecursiveLeastSquares(4, 1.0, 3.0, reset_every=5)
    for k, (phi, yy) in enumerate(zip(Phi, y), start=1):
        periodic.update(phi, yy)
        if k % 5 == 0:
            assert np.array_equal(periodic.P, 3.0 * np.eye(4))
    assert periodic.resets == 4
    floor = RecursiveLeastSquares(4, 1.0, 3.0, reset_below=0.5, reset_to=2.0)
    for phi, yy in zip(Phi, y):
        floor.update(phi, yy)
        assert np.trace(floor.P) >= 0.5 or np.array_equal(floor.P, 2.0 * np.eye(4))
    assert floor.resets >= 1


def test_stable_region_projection():
    proj = StableRegionProjection(slice(0, 2), radius=0.95)
    theta = np.array([-2.5, 1.5, 0.3])  # A = 1 - 2.5 z^-1 + 1.5 z^-2: roots 1.5 and 1.0
    out = proj(theta)
    roots = np.roots(np.concatenate([[1.0], out[:2]]))
    # a double root is computed to about sqrt(eps)
    assert np.all(np.abs(np.abs(roots) - 0.95) <= 1e-7)
    assert out[2] == 0.3
    stable = np.array([-1.5, 0.7, 9.0])  # |roots| = sqrt(0.7) < 0.95
    assert proj(stable) is stable
    # complex pair outside: moved radially, conjugacy kept
    out = proj(np.array([0.0, 1.21, 0.0]))  # roots +-1.1j
    assert np.allclose(out[:2], [0.0, 0.95**2])


def test_projection_inside_rls_and_ball():
    ball = BallProjection(center=[0.0, 0.0], radius=1.0)
    rls = RecursiveLeastSquares(2, 1.0, 1e4, projection=ball)
    for _ in range(5):
        rls.update([1.0, 0.0], 10.0)  # unconstrained estimate would go to 10
    assert np.isclose(np.linalg.norm(rls.theta), 1.0) and rls.projections >= 1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"forgeting": 0.9}, "unknown robustness option"),
        ({"dead_zone": -1.0}, "dead_zone"),
        ({"trace_max": 0.0}, "trace_max"),
        ({"reset_every": 0}, "reset_every"),
        ({"projection": 3}, "projection"),
        ({"normalise": "yes"}, "normalise"),
    ],
)
def test_bad_robustness_options(kwargs, match):
    with pytest.raises(IdentificationError, match=match):
        RecursiveLeastSquares(2, **kwargs)


@pytest.mark.parametrize(
    "args, kwargs, match",
    [
        ((0,), {}, "n:"),
        ((2, 1.5), {}, "forgetting"),
        ((2, 1.0, -1.0), {}, "P0"),
        ((2, 1.0, np.ones((2, 3))), {}, "P0"),
        ((2,), {"theta0": [1.0]}, "theta0"),
    ],
)
def test_bad_settings(args, kwargs, match):
    with pytest.raises(IdentificationError, match=match):
        RecursiveLeastSquares(*args, **kwargs)


def test_non_finite_data_are_errors():
    rls = RecursiveLeastSquares(2)
    with pytest.raises(IdentificationError, match="phi"):
        rls.update([1.0, np.nan], 1.0)
    with pytest.raises(IdentificationError, match="y"):
        rls.update([1.0, 0.0], np.inf)
    with pytest.raises(IdentificationError, match="phi"):
        rls.update([1.0], 1.0)
    ident = ProcessIdentifier(1, 1)
    with pytest.raises(IdentificationError, match="y"):
        ident.update(np.nan, 0.0)
    with pytest.raises(IdentificationError, match="u_prev"):
        ident.update(0.0, np.inf)
    assert issubclass(IdentificationError, ValueError)


# --------------------------------------------------------------------------------------------
# stage two and RELS
# --------------------------------------------------------------------------------------------


def test_residual_model_learns_the_load_dynamics():
    # Delta d = e / (1 - 0.9 z^-1) with isolated pulses e: the AR(1) model of w = Delta d is exact
    T = 200
    e = np.zeros(T)
    e[[10, 60, 120]] = [1.0, -0.5, 0.8]
    w = Polynomial([1.0, -0.9]).inverse_filter(e)
    model = ResidualModel(1, P0=LARGE_P0)  # noise-free: a large prior leaves only its bias bound
    for wt in w:
        model.update(wt)
    # the batch least-squares fit of w(t) = -f1 w(t-1) on the same data
    ref = np.linalg.lstsq(-w[:-1, None], w[1:], rcond=None)[0]
    assert prior_close(model.theta, ref, w[:-1, None])
    # the later pulses enter the regression as errors, so the fit is close to, not exactly, 0.9
    assert close(model.Fr.coefficients, [1.0, -0.9], 0.0, 1e-3)


# RELS converges when 1/C - 1/2 is strictly positive real (|C(e^jw) - 1| < 1 is sufficient), which
# holds for these two. It does not for the paper's C = 1 - z^-1 + 0.2 z^-2 (Re 1/C(-1) = 1/2.2 < 1/2),
# so no convergence is asserted for it.
@pytest.mark.parametrize("C", [[1.0, 0.5], [1.0, -0.6, 0.2]])
def test_extended_least_squares_estimates_the_noise_polynomial(C):
    rng = np.random.default_rng(11)
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    T = 20000
    u = np.sign(rng.standard_normal(T))
    e = 0.1 * rng.standard_normal(T)
    # A y = B u + C e / Delta
    r = np.cumsum(Polynomial(C).filter(e))
    y = simulate_plant(A, B, u, r)
    els = ExtendedLeastSquares(len(C) - 1, A=A, B=B, P0=1.0)
    for t in range(T):
        els.update(y[t], u[t - 1] if t else 0.0)
    assert close(els.C.coefficients, C, 0.0, ELS_ATOL)
    assert els.C.is_stable(radius=0.99 + 1e-9)


def test_extended_least_squares_joint_model():
    rng = np.random.default_rng(5)
    A, B, C = [1.0, -0.7], [0.0, 1.0], [1.0, 0.4]
    T = 20000
    u = np.sign(rng.standard_normal(T))
    e = 0.1 * rng.standard_normal(T)
    y = simulate_plant(A, B, u, np.cumsum(Polynomial(C).filter(e)))
    els = ExtendedLeastSquares(1, na=1, nb=1, P0=10.0)
    for t in range(T):
        els.update(y[t], u[t - 1] if t else 0.0)
    assert close(els.theta, [-0.7, 1.0, 0.4], 0.0, ELS_ATOL)
    with pytest.raises(IdentificationError, match="both"):
        ExtendedLeastSquares(1, A=A)
