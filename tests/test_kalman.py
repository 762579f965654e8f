"""Square-root Kalman filter (controllers.estimation.kalman) against independent references.

References: ``scipy.linalg.solve_discrete_are`` for the steady state, the conventional Riccati step
written out here with ``numpy.linalg.solve`` and ``numpy.linalg.cholesky``, exact rational
arithmetic (``fractions``) for the ill-conditioned measurement, and the observer equations of
paper 000 (eqs 28-30) written out element by element.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from controllers.estimation.kalman import (
    CorrectorPredictorObserver,
    KalmanError,
    KalmanGain,
    PredictorObserver,
    sqrt_update,
    steady_state,
)

# Named tolerances, one per kind of comparison: ||x - ref|| <= ATOL + RTOL * ||ref||.
EPS = np.finfo(float).eps
# Steady state against scipy's DARE solver on drawn systems (the C loop is held to the same). Not
# tightened: the error varies with the draw, through the conditioning of the Riccati equation (of
# scipy's solution and of the iteration's stop), which the test does not compute. Measured over the
# derandomized draws: 7e-13 relative for P and the gains, 4.5e-11 for the filtered covariance.
RTOL_DARE = 1e-9
ATOL_DARE = 1e-12
# The same on the fixed systems written in the tests: measured 1.2e-13 (identity noise input) and
# 2.3e-14 (dlqe) relative, so 2e-12 is within two orders of both; no absolute floor.
RTOL_DARE_FIXED = 2e-12
# One combined update against the conventional Riccati step: 100 eps times cond(Ry) on the drawn
# systems (measured at most 2.8 eps cond(Ry) for the gain, 1.8 for the covariance), 100 eps on the
# fixed rank-one case (measured 3.2e-16). No absolute floor (the gain's norm goes down to 1e-5).
RTOL_STEP = 100 * EPS
ATOL_STEP = 0.0
# Observers against the equations written out here: measured 1.3e-15 relative for the states and
# 1.3e-14 for the innovation (a difference y - C x), so 1e-13 is within two orders; no floor.
RTOL_OBS = 1e-13
ATOL_OBS = 0.0
# Ill-conditioned case against exact arithmetic (||P0|| = 1): measured 1.1e-12, within two orders.
ATOL_EXACT = 1e-11


def close(x, ref, rtol, atol) -> bool:
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    return float(np.linalg.norm(x - ref)) <= atol + rtol * float(np.linalg.norm(ref))


# ---------------------------------------------------------------------------------------------
# random systems
# ---------------------------------------------------------------------------------------------


def _pbh_margin(A, M, left: bool) -> float:
    """Smallest PBH singular value over the eigenvalues of A with |lambda| >= 0.999.

    ``left=False``: ``[A - lambda I, M]`` (stabilisability of (A, M));
    ``left=True``: ``[A - lambda I; M]`` (detectability of (M, A)).
    """
    margin = np.inf
    nx = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 0.999:
            continue
        K = A - lam * np.eye(nx)
        W = np.vstack([K, M]) if left else np.hstack([K, M])
        margin = min(margin, np.linalg.svd(W, compute_uv=False)[-1])
    return margin


@st.composite
def systems(draw):
    """A, C, G, Sq, Sr with a unique stabilising DARE solution, noise factors of all shapes.

    ``Sq`` is drawn square, rectangular (wide) or rank deficient, ``G`` a single column or a full
    matrix, ``Sr`` square or rectangular with full row rank (so that ``Rv > 0``).
    """
    seed = draw(st.integers(0, 2**32 - 1))
    nx = draw(st.integers(1, 6))
    ny = draw(st.integers(1, min(3, nx)))
    nw = draw(st.sampled_from([1, nx, nx + 1]))
    sq_kind = draw(st.sampled_from(["square", "wide", "rank-deficient", "scaled-identity"]))
    r = draw(st.integers(ny, ny + 2))
    radius = draw(st.floats(0.2, 1.15))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(nx, nx))
    A *= radius / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-3)
    C = rng.normal(size=(ny, nx))
    G = rng.normal(size=(nx, nw))
    if sq_kind == "square":
        Sq = rng.normal(size=(nw, nw))
    elif sq_kind == "wide":
        Sq = rng.normal(size=(nw, nw + 2))
    elif sq_kind == "rank-deficient":
        k = max(1, nw - 1)
        Sq = rng.normal(size=(nw, k)) @ rng.normal(size=(k, nw))  # rank k < nw when nw > 1
    else:
        Sq = 0.3 * np.eye(nw)
    Sr = rng.normal(size=(ny, r)) * 10.0 ** rng.uniform(-2, 1)
    GQ = G @ Sq
    # Existence and uniqueness of the stabilising solution, with a margin so that scipy's
    # reference is itself accurate: detectable (C, A) and no uncontrollable mode of (A, G Sq) on
    # or outside the unit circle.
    assume(_pbh_margin(A, C, left=True) > 1e-2)
    assume(_pbh_margin(A, GQ, left=False) > 1e-2)
    assume(np.linalg.svd(Sr, compute_uv=False)[-1] > 1e-3 * max(1.0, np.linalg.norm(Sr)))
    return dict(A=A, C=C, G=G, Sq=Sq, Sr=Sr)


def riccati_reference(A, C, G, Sq, Sr):
    """Steady-state P, kfg, filtered covariance from scipy's DARE (independent of the module)."""
    Qw = Sq @ Sq.T
    Rv = Sr @ Sr.T
    P = scipy.linalg.solve_discrete_are(A.T, C.T, G @ Qw @ G.T, Rv)
    K = np.linalg.solve(C @ P @ C.T + Rv, C @ P).T
    Sigma = P - K @ C @ P
    return P, K, Sigma


# ---------------------------------------------------------------------------------------------
# steady state == DARE
# ---------------------------------------------------------------------------------------------


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(systems())
def test_steady_state_matches_dare(sys):
    A, C, G, Sq, Sr = sys["A"], sys["C"], sys["G"], sys["Sq"], sys["Sr"]
    try:
        P_ref, K_ref, Sigma_ref = riccati_reference(A, C, G, Sq, Sr)
    except (ValueError, np.linalg.LinAlgError):
        assume(False)  # scipy's QZ reordering gave up (it says "very ill-conditioned"): no reference to hold to
    # Keep the iteration count reasonable: the Riccati recursion contracts with the square of the
    # closed-loop spectral radius.
    rho = np.max(np.abs(np.linalg.eigvals(A - A @ K_ref @ C)))
    assume(rho < 0.97)

    gain = steady_state(A, C, Sq, Sr, G=G, tol=1e-13, max_iter=20_000)

    assert isinstance(gain, KalmanGain)
    assert gain.converged, gain
    assert close(gain.P, P_ref, RTOL_DARE, ATOL_DARE), np.linalg.norm(gain.P - P_ref) / np.linalg.norm(P_ref)
    assert close(gain.filter_gain, K_ref, RTOL_DARE, ATOL_DARE)
    assert close(gain.predictor_gain, A @ K_ref, RTOL_DARE, ATOL_DARE)
    # the filtered covariance is P - Kb Kb^T: its error is that of P, measured against the size of
    # P (the iteration stops on the gain; Sigma may be far smaller than P, 340 times on one draw)
    assert close(gain.S @ gain.S.T, Sigma_ref, RTOL_DARE * float(np.linalg.norm(P_ref)) / float(np.linalg.norm(Sigma_ref)),
                 ATOL_DARE)
    assert close(gain.Re @ gain.Re.T, C @ P_ref @ C.T + Sr @ Sr.T, RTOL_DARE, ATOL_DARE)
    # the factors are lower triangular with a non-negative diagonal
    assert np.array_equal(gain.S, np.tril(gain.S)) and np.all(np.diagonal(gain.S) >= 0)
    assert np.array_equal(gain.Re, np.tril(gain.Re)) and np.all(np.diagonal(gain.Re) > 0)
    assert np.array_equal(gain.P, gain.P.T)


def test_identity_noise_input_is_default():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(3, 3)) * 0.5
    C = rng.normal(size=(2, 3))
    Sq = np.diag([0.1, 0.0, 0.4])  # singular: one state gets no noise
    Sr = np.array([[0.2, 0.05], [0.0, 0.3]])
    g_default = steady_state(A, C, Sq, Sr)
    P_ref, K_ref, _ = riccati_reference(A, C, np.eye(3), Sq, Sr)
    assert close(g_default.P, P_ref, RTOL_DARE_FIXED, 0.0)
    assert close(g_default.filter_gain, K_ref, RTOL_DARE_FIXED, 0.0)


def test_predictor_gain_is_python_control_dlqe():
    control = pytest.importorskip("control")
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    A *= 1.05 / np.max(np.abs(np.linalg.eigvals(A)))
    C = rng.normal(size=(2, 4))
    G = rng.normal(size=(4, 1))
    Sq = np.array([[0.5]])
    Sr = np.array([[0.1, 0.02, 0.0], [0.0, 0.2, 0.03]])
    L, P, _ = control.dlqe(A, G, C, Sq @ Sq.T, Sr @ Sr.T)
    gain = steady_state(A, C, Sq, Sr, G=G)
    assert close(gain.predictor_gain, L, RTOL_DARE_FIXED, 0.0)
    assert close(gain.P, P, RTOL_DARE_FIXED, 0.0)


# ---------------------------------------------------------------------------------------------
# one combined update == one conventional Riccati step
# ---------------------------------------------------------------------------------------------


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(systems(), st.integers(0, 2**32 - 1), st.integers(0, 3))
def test_sqrt_update_is_one_riccati_step(sys, seed, extra_cols):
    A, C, G, Sq, Sr = sys["A"], sys["C"], sys["G"], sys["Sq"], sys["Sr"]
    nx, ny = A.shape[0], C.shape[0]
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(nx, nx + extra_cols))  # any factor, rectangular too

    S_next, Re, kfg = sqrt_update(A, C, G, Sq, Sr, S)

    # Conventional step, written independently: time update, then measurement update.
    P = A @ (S @ S.T) @ A.T + G @ (Sq @ Sq.T) @ G.T
    Ry = C @ P @ C.T + Sr @ Sr.T
    K = np.linalg.solve(Ry, C @ P).T
    Sigma = P - K @ C @ P
    Sigma = 0.5 * (Sigma + Sigma.T)

    assert S_next.shape == (nx, nx) and Re.shape == (ny, ny) and kfg.shape == (nx, ny)
    assert close(kfg, K, RTOL_STEP * np.linalg.cond(Ry), ATOL_STEP)
    # Re is the Cholesky factor of the innovation covariance (lower, positive diagonal: unique).
    assert close(Re, np.linalg.cholesky(Ry), RTOL_STEP * np.linalg.cond(Ry), ATOL_STEP)
    scale = np.linalg.norm(P)
    assert float(np.linalg.norm(S_next @ S_next.T - Sigma)) <= ATOL_STEP + RTOL_STEP * np.linalg.cond(Ry) * scale
    assert np.array_equal(S_next, np.tril(S_next)) and np.all(np.diagonal(S_next) >= 0)


def test_sqrt_update_rank_one_noise_column():
    """Qw = G G^T with G one column and Sq a scalar, S a single column: everything rectangular."""
    A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.9]])
    C = np.array([[1.0, 0.0, 0.0]])
    G = np.array([[0.0], [0.0], [1.0]])
    Sq = 0.3
    Sr = [[0.05, 0.01]]
    S = np.array([[0.2], [0.1], [0.0]])
    S_next, Re, kfg = sqrt_update(A, C, G, Sq, Sr, S)
    P = A @ S @ S.T @ A.T + 0.09 * G @ G.T
    Ry = C @ P @ C.T + 0.05**2 + 0.01**2
    K = P @ C.T / Ry
    assert close(Re @ Re.T, Ry, RTOL_STEP, ATOL_STEP)
    assert close(kfg, K, RTOL_STEP, ATOL_STEP)
    assert close(S_next @ S_next.T, P - K @ C @ P, RTOL_STEP, ATOL_STEP)


# ---------------------------------------------------------------------------------------------
# ill-conditioned measurement: conventional update loses definiteness, square root does not
# ---------------------------------------------------------------------------------------------


def _exact_measurement_update(P, C, Rv):
    """P - P C^T (C P C^T + Rv)^-1 C P in exact rational arithmetic (ny = 2)."""
    F = Fraction
    P = [[F(float(x)) for x in row] for row in P]
    C = [[F(float(x)) for x in row] for row in C]
    Rv = [[F(float(x)) for x in row] for row in Rv]
    n, m = len(P), len(C)

    def mm(X, Y):
        return [[sum(X[i][k] * Y[k][j] for k in range(len(Y))) for j in range(len(Y[0]))] for i in range(len(X))]

    def tr(X):
        return [list(r) for r in zip(*X)]

    PCt = mm(P, tr(C))
    Ry = [[a + b for a, b in zip(r1, r2)] for r1, r2 in zip(mm(C, PCt), Rv)]
    assert m == 2
    det = Ry[0][0] * Ry[1][1] - Ry[0][1] * Ry[1][0]
    inv = [[Ry[1][1] / det, -Ry[0][1] / det], [-Ry[1][0] / det, Ry[0][0] / det]]
    K = mm(PCt, inv)
    KCP = mm(K, mm(C, P))
    Sigma = [[P[i][j] - KCP[i][j] for j in range(n)] for i in range(n)]
    return np.array([[float(x) for x in r] for r in Sigma]), np.array([[float(x) for x in r] for r in K])


def test_ill_conditioned_measurement_keeps_definiteness():
    """The Dyer-McReynolds / Kaminski example (Grewal & Andrews, Kalman Filtering, ex. 6.2).

    ``P0 = I``, ``C = [[1, 1, 1], [1, 1, 1 + d]]``, ``Rv = d^2 I`` with ``d = 2^-16``: two nearly
    parallel, very accurate measurements. No process noise and ``A = I`` so that one combined
    update is exactly one measurement update.
    """
    d = 2.0**-16
    A = np.eye(3)
    C = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0 + d]])
    Sr = d * np.eye(2)
    Rv = Sr @ Sr.T
    P0 = np.eye(3)
    Sigma_exact, K_exact = _exact_measurement_update(P0, C, Rv)
    eig_exact = np.linalg.eigvalsh(Sigma_exact)
    assert eig_exact[0] > 0.0  # the true posterior is positive definite (smallest ~ 4e-11)

    # conventional covariance update P - K C P
    K = P0 @ C.T @ np.linalg.inv(C @ P0 @ C.T + Rv)
    Sigma_conv = P0 - K @ C @ P0
    eig_conv = np.linalg.eigvalsh(0.5 * (Sigma_conv + Sigma_conv.T))
    assert eig_conv[0] < 0.0, eig_conv  # lost positive definiteness (about -4e-8)
    assert not close(Sigma_conv, Sigma_exact, 0.0, ATOL_EXACT)

    # square-root combined update
    S1, Re, kfg = sqrt_update(A, C, None, np.zeros((3, 1)), Sr, np.linalg.cholesky(P0))
    Sigma_sqrt = S1 @ S1.T
    eig_sqrt = np.linalg.eigvalsh(Sigma_sqrt)
    assert eig_sqrt[0] > 0.0, eig_sqrt
    assert close(Sigma_sqrt, Sigma_exact, 0.0, ATOL_EXACT), np.abs(Sigma_sqrt - Sigma_exact).max()
    # Weyl: an eigenvalue of a symmetric matrix moves by at most the 2-norm of the perturbation,
    # plus the rounding of the two eigvalsh calls (measured 1.8e-16; the bound is about 1e-12)
    weyl = np.linalg.norm(Sigma_sqrt - Sigma_exact, 2) + 4 * EPS * np.linalg.norm(Sigma_exact, 2)
    assert abs(eig_sqrt[0] - eig_exact[0]) <= weyl
    # The gain itself is ill-conditioned (entries ~ 1/d); compare relative to its size. A backward
    # stable update is only bound to eps cond(Ry) = 4e-6 here; the square-root update measures
    # 4.3e-12, and 1e-10 is within two orders of that.
    assert close(kfg, K_exact, 1e-10, 0.0)


# ---------------------------------------------------------------------------------------------
# stopping, warm start, errors
# ---------------------------------------------------------------------------------------------


def _siso_augmented():
    """The incremental model of paper 000 eq 31 (Ts = 0.1 s), from scipy's ZOH."""
    Ac = np.array([[0.0, 1.0], [-1.0, -2.0]])
    Bc = np.array([[0.0], [1.0]])
    E = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * 0.1)
    A, B = E[:2, :2], E[:2, 2:]
    C = np.array([[1.0, 0.0]])
    Ag = np.block([[A, B], [np.zeros((1, 2)), np.eye(1)]])
    Bg = np.vstack([B, np.eye(1)])
    Cg = np.hstack([C, np.zeros((1, 1))])
    return A, B, C, Ag, Bg, Cg


def test_spread_in_time_and_warm_start():
    _, _, _, Ag, _, Cg = _siso_augmented()
    Sq = np.diag([1e-3, 1e-3, 0.1])
    Sr = np.array([[0.01]])
    full = steady_state(Ag, Cg, Sq, Sr)
    assert full.converged and full.iterations > 3

    few = steady_state(Ag, Cg, Sq, Sr, max_iter=3)
    assert not few.converged and few.iterations == 3 and few.change > 0

    # continuing from where the short run stopped reaches the same answer as one long run
    S = few.S
    total = few.iterations
    for _ in range(10_000):
        part = steady_state(Ag, Cg, Sq, Sr, S0=S, max_iter=3)
        S, total = part.S, total + part.iterations
        if part.converged:
            break
    assert part.converged
    # Each run stops with about tol rho^2 / (1 - rho^2) left in S (tol = 1e-12, the default; rho
    # the closed-loop spectral radius, 0.79 here), twice that in P and the gain (ny = 1): the two
    # runs differ by at most 8 times that, 1.3e-11 (measured: bit-identical).
    K = np.array(full.filter_gain)
    rho = np.max(np.abs(np.linalg.eigvals(Ag - Ag @ K @ Cg)))
    stop = 8 * 1e-12 * rho**2 / (1 - rho**2)
    assert close(part.P, full.P, stop, 0.0)
    assert close(part.filter_gain, full.filter_gain, stop, 0.0)

    warm = steady_state(Ag, Cg, Sq, Sr, S0=full.S)
    assert warm.converged and warm.iterations <= 2


def test_result_is_read_only():
    gain = steady_state([[0.5]], [[1.0]], [[1.0]], [[1.0]])
    with pytest.raises(ValueError):
        gain.filter_gain[0, 0] = 1.0
    with pytest.raises(AttributeError):
        gain.iterations = 0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(A=np.ones((2, 3))), "A"),
        (dict(C=np.ones((1, 3))), "C"),
        (dict(G=np.ones((3, 2))), "G"),
        (dict(Sq=np.ones((3, 1))), "Sq"),
        (dict(Sr=np.ones((2, 1))), "Sr"),
        (dict(S=np.ones((3, 2))), "S"),
        (dict(A=[[np.nan, 0], [0, 1]]), "A"),
        (dict(Sq=[[np.inf, 0], [0, 1]]), "Sq"),
        (dict(C=[1.0, 0.0]), "C"),
    ],
)
def test_sqrt_update_errors_name_the_argument(kwargs, name):
    args = dict(A=np.eye(2), C=np.ones((1, 2)), G=np.eye(2), Sq=np.eye(2), Sr=np.eye(1), S=np.eye(2))
    args.update(kwargs)
    with pytest.raises(KalmanError, match=rf"^{name}:"):
        sqrt_update(**args)
    assert issubclass(KalmanError, ValueError)


def test_singular_innovation_is_an_error():
    # no measurement noise and nothing uncertain: Rv + C P C^T = 0
    with pytest.raises(KalmanError, match=r"^Sr:.*singular"):
        sqrt_update(np.eye(2), [[1.0, 0.0]], None, np.zeros((2, 2)), [[0.0]], np.zeros((2, 2)))


@pytest.mark.parametrize("kwargs, name", [(dict(tol=0.0), "tol"), (dict(tol=np.nan), "tol"), (dict(max_iter=0), "max_iter"), (dict(max_iter=2.5), "max_iter"), (dict(S0=np.ones((3, 3))), "S0")])
def test_steady_state_errors(kwargs, name):
    with pytest.raises(KalmanError, match=rf"^{name}:"):
        steady_state(np.eye(2) * 0.5, [[1.0, 0.0]], np.eye(2), [[1.0]], **kwargs)


# ---------------------------------------------------------------------------------------------
# observers (eqs 28-30)
# ---------------------------------------------------------------------------------------------


def _open_loop_data(A, B, C, n, seed, x0, noise=0.0, d_in=None):
    """Plant run with a random input sequence; returns y(0..n-1) and u(0..n-1)."""
    rng = np.random.default_rng(seed)
    nu = B.shape[1]
    x = np.array(x0, float)
    ys, us = [], []
    for k in range(n):
        ys.append(C @ x + noise * rng.normal(size=C.shape[0]))
        u = rng.normal(size=nu) if k < n // 2 else np.full(nu, 0.3)
        us.append(u)
        x = A @ x + B @ (u + (0.0 if d_in is None else d_in))
    return np.array(ys), np.array(us)


def test_observers_follow_equations_28_to_30():
    rng = np.random.default_rng(11)
    A = rng.normal(size=(3, 3))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(3, 2))
    C = rng.normal(size=(2, 3))
    gain = steady_state(A, C, 0.2 * np.eye(3), 0.1 * np.eye(2))
    kfg = np.array(gain.filter_gain)
    ys, us = _open_loop_data(A, B, C, 60, 5, x0=[1.0, -1.0, 0.5], noise=0.05)
    x0 = np.zeros(3)

    pred = PredictorObserver(A, B, C, gain, x0)
    corr = CorrectorPredictorObserver(A, B, C, kfg, x0)  # explicit filter gain
    xp = x0.copy()  # X(k|k-1) of eq 28
    xc = x0.copy()  # X(k|k-1) of eqs 29-30
    for k in range(len(ys)):
        u_prev = None if k == 0 else us[k - 1]
        if k > 0:
            # element by element: eq 28 and eq 30 with the previous sample's quantities
            xp = np.array([sum(A[i, j] * xp[j] for j in range(3)) + sum((A @ kfg)[i, j] * ep[j] for j in range(2))
                           + sum(B[i, j] * us[k - 1][j] for j in range(2)) for i in range(3)])
            xc = np.array([sum(A[i, j] * xf[j] for j in range(3)) + sum(B[i, j] * us[k - 1][j] for j in range(2))
                           for i in range(3)])
        ep = ys[k] - C @ xp
        ec = ys[k] - C @ xc
        xf = xc + np.array([sum(kfg[i, j] * ec[j] for j in range(2)) for i in range(3)])  # eq 29
        got_p = pred.step(ys[k], u_prev)
        got_c = corr.step(ys[k], u_prev)
        assert close(got_p, xp, RTOL_OBS, ATOL_OBS)  # eq 28: control uses X(k|k-1)
        assert close(got_c, xf, RTOL_OBS, ATOL_OBS)  # eqs 29-30: control uses X(k|k)
        assert close(corr.x_prior, xc, RTOL_OBS, ATOL_OBS)
        assert close(pred.innovation, ep, RTOL_OBS, ATOL_OBS)


def test_both_observers_reach_the_same_steady_state():
    """Same data, same gain: identical predictions X(k+1|k), and both converge to the plant state."""
    A, B, C = np.array([[0.9, 0.2], [0.0, 0.7]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])
    gain = steady_state(A, C, np.diag([0.1, 0.3]), [[0.05]])
    x_true0 = np.array([2.0, -1.0])
    ys, us = _open_loop_data(A, B, C, 200, 2, x0=x_true0)
    pred = PredictorObserver(A, B, C, gain, np.zeros(2))
    corr = CorrectorPredictorObserver(A, B, C, gain, np.zeros(2))
    x = x_true0.copy()
    for k in range(len(ys)):
        u_prev = None if k == 0 else us[k - 1]
        xp = pred.step(ys[k], u_prev)
        xc = corr.step(ys[k], u_prev)
        assert close(pred.x_prior, corr.x_prior, RTOL_OBS, ATOL_OBS)  # one recursion, two structures
        x_k = x
        x = A @ x + B @ us[k]
    # after convergence both estimates equal the true state X(k) (no noise, exact model), to the
    # rounding level of the recursion (measured: bit-identical; was 1e-10 with a floor of 1e-10)
    assert close(xp, x_k, RTOL_OBS, 0.0)
    assert close(xc, x_k, RTOL_OBS, 0.0)
    assert close(xp, xc, RTOL_OBS, 0.0)


def test_augmented_observer_absorbs_an_input_disturbance():
    """Incremental model X_g = [X; u(k-1)]: a constant input disturbance moves the u part."""
    A, B, C, Ag, Bg, Cg = _siso_augmented()
    gain = steady_state(Ag, Cg, np.diag([1e-3, 1e-3, 0.1]), [[0.01]])
    d = -0.5
    x = np.zeros(2)
    u_prev = 0.0
    for cls in (PredictorObserver, CorrectorPredictorObserver):
        obs = cls(Ag, Bg, Cg, gain, np.zeros(3))
        x = np.zeros(2)
        u_prev = 0.0
        du_prev = None
        for k in range(800):
            y = C @ x
            obs.step(y, du_prev)
            u = 1.0 if k < 400 else 0.2  # a step in the applied input, plant input disturbed
            du_prev = np.array([u - u_prev])
            x = A @ x + B @ np.array([u + d])
            u_prev = u
        # converged to the rounding level of the output and of the effective input (measured 0 and
        # 3.3e-16, five roundings of 0.3; was 1e-10 and 1e-9)
        assert abs(obs.innovation[0]) <= 100 * EPS * abs(y[0])
        assert abs(obs.x_prior[2] - (u_prev + d)) <= 100 * EPS * abs(u_prev + d)  # the estimated effective input


def test_observer_calling_convention_errors():
    A, B, C = np.eye(2) * 0.5, np.ones((2, 1)), np.array([[1.0, 0.0]])
    obs = CorrectorPredictorObserver(A, B, C, np.array([[0.5], [0.0]]), [0.0, 0.0])
    with pytest.raises(KalmanError, match="^u:.*first step"):
        obs.step([1.0], [0.0])
    obs.step([1.0])
    with pytest.raises(KalmanError, match="^u:"):
        obs.step([1.0])  # u(k-1) missing after the first step
    with pytest.raises(KalmanError, match="^y:"):
        obs.step([1.0, 2.0], [0.0])
    with pytest.raises(KalmanError, match="^u:"):
        obs.step([1.0], [0.0, 1.0])
    with pytest.raises(KalmanError, match="^gain:"):
        PredictorObserver(A, B, C, np.ones((2, 2)), [0.0, 0.0])
    with pytest.raises(KalmanError, match="^x0:"):
        PredictorObserver(A, B, C, np.ones((2, 1)), [0.0])
    with pytest.raises(KalmanError, match="^A:"):
        obs.update(np.eye(3), np.ones((3, 1)), np.ones((1, 3)), np.ones((3, 1)))


def test_observer_update_time_varying_model():
    """update() between steps: the next step propagates with the new A, B and corrects with the new C, gain."""
    A1, A2 = np.array([[0.9, 0.1], [0.0, 0.8]]), np.array([[0.5, 0.0], [0.3, 0.6]])
    B1, B2 = np.array([[0.0], [1.0]]), np.array([[1.0], [0.5]])
    C1, C2 = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])
    K1, K2 = np.array([[0.4], [0.1]]), np.array([[0.2], [0.7]])
    x0 = np.array([0.3, -0.2])
    obs = PredictorObserver(A1, B1, C1, K1, x0)
    obs.step([1.0])
    e0 = 1.0 - C1 @ x0
    obs.update(A2, B2, C2, K2)
    xp = obs.step([0.5], [2.0])
    expected = A2 @ x0 + A2 @ (K1 @ e0) + B2 @ np.array([2.0])  # y(0) weighted with the gain of sample 0
    assert close(xp, expected, RTOL_OBS, ATOL_OBS)
    assert close(obs.innovation, np.array([0.5]) - C2 @ expected, RTOL_OBS, ATOL_OBS)
