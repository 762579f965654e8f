"""MAPC (paper 002) and the classical GPC baseline against independent references.

References: direct element-by-element simulation of difference equations written here,
scipy.signal.lfilter impulse responses, scipy.linalg.solve_discrete_are, numpy.linalg.lstsq, and
the covariance-form Riccati recursion of eqs 11-12 written out here.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.signal import lfilter

from controllers.adaptive.classical_gpc import diophantine, gpc_predictor
from controllers.adaptive.classical_gpc import ClassicalGPC, classical_gpc_gain
from controllers.adaptive.mapc import (
    MAPC,
    Adaptation,
    Commissioning,
    DisturbanceModel,
    MAPCError,
    canonical_realisation,
    control_gain,
    reference_trajectory,
    step_response,
)
from controllers.numerics.polynomial import DELTA, Polynomial

# Tolerances (atol + rtol * |ref|), one per comparison kind.
SIM_RTOL, SIM_ATOL = 1e-10, 1e-10  # realisation / prediction vs direct simulation of the same model
LSQ_RTOL, LSQ_ATOL = 1e-9, 1e-11  # QR solution vs numpy.linalg.lstsq
DARE_RTOL, DARE_ATOL = 1e-8, 1e-10  # square-root iteration vs scipy DARE
POLY_ATOL = 1e-12  # polynomial identities


def close(x, ref, rtol, atol):
    x, ref = np.asarray(x, dtype=float), np.asarray(ref, dtype=float)
    return x.shape == ref.shape and bool(np.all(np.abs(x - ref) <= atol + rtol * np.abs(ref)))


def difference_equation(a, inputs, t, y):
    """y(t) from a(z^-1) y = sum_k b_k(z^-1) x_k, element by element; y, x before 0 are zero.

    ``inputs`` is a list of (b, x) pairs with coefficient sequences b and signals x.
    """
    acc = 0.0
    for b, x in inputs:
        for j, bj in enumerate(b):
            if t - j >= 0:
                acc += bj * x[t - j]
    for i in range(1, len(a)):
        if t - i >= 0:
            acc -= a[i] * y[t - i]
    return acc / a[0]


def random_monic_stable(rng, degree, radius=0.9):
    roots = []
    while len(roots) < degree:
        if degree - len(roots) >= 2 and rng.random() < 0.5:
            r = radius * rng.random() * np.exp(1j * np.pi * rng.random())
            roots += [r, np.conj(r)]
        else:
            roots.append(radius * (2 * rng.random() - 1))
    return np.atleast_1d(np.real(np.poly(roots)))


# --------------------------------------------------------------------------------------------
# step response, realisation, prediction
# --------------------------------------------------------------------------------------------


def test_step_response_definition_example():
    # the defining example: A = 1 - 0.5 z^-1, B = z^-1
    g = step_response([1.0, -0.5], [0.0, 1.0], 3)
    y = np.zeros(5)
    u = np.ones(5)
    for t in range(5):
        y[t] = difference_equation([1.0, -0.5], [([0.0, 1.0], u)], t, y)
    assert close(g, y[1:4], SIM_RTOL, SIM_ATOL)
    assert close(g, [1.0, 1.5, 1.75], SIM_RTOL, SIM_ATOL)


@pytest.mark.parametrize("seed", range(6))
def test_step_response_equals_simulation(seed):
    rng = np.random.default_rng(seed)
    a = random_monic_stable(rng, rng.integers(1, 4))
    b = np.concatenate([np.zeros(rng.integers(1, 4)), rng.standard_normal(rng.integers(1, 4))])
    n = 15
    u = np.ones(n + 1)
    y = np.zeros(n + 1)
    for t in range(n + 1):
        y[t] = difference_equation(a, [(b, u)], t, y)
    assert close(step_response(a, b, n), y[1:], SIM_RTOL, SIM_ATOL)


@pytest.mark.parametrize("seed", range(8))
def test_canonical_realisation_reproduces_the_impulse_responses(seed):
    rng = np.random.default_rng(seed)
    Am = random_monic_stable(rng, rng.integers(1, 5))
    k = int(rng.integers(0, 4))
    Bd = np.concatenate([np.zeros(1 + k), rng.standard_normal(rng.integers(1, 4))])
    C = random_monic_stable(rng, rng.integers(0, 3), 0.8)
    m = canonical_realisation(Am, Bd, C)
    n = 30
    impulse = np.zeros(n + 1)
    impulse[0] = 1.0
    h_u = lfilter(Bd, Am, impulse)
    h_e = lfilter(C, Am, impulse)
    markov_u, markov_e = [], []
    v_u, v_e = m.Lam.copy(), m.Gam.copy()
    for _ in range(n):
        markov_u.append(m.H @ v_u)
        markov_e.append(m.H @ v_e)
        v_u, v_e = m.Phi @ v_u, m.Phi @ v_e
    assert close(markov_u, h_u[1:], SIM_RTOL, SIM_ATOL)
    assert close(markov_e, h_e[1:], SIM_RTOL, SIM_ATOL)  # y = H x + e: h_e[0] = 1 is the direct term
    assert m.n_states == max(len(Am), len(Bd), len(C)) - 1
    # the delay is in the state: the last k entries of Lam (b_1 .. b_k) are zero
    if k:
        assert np.all(m.Lam[-k:] == 0.0)


def test_canonical_realisation_padding_keeps_the_transfer_function():
    m = canonical_realisation([1.0, -0.5], [0.0, 1.0], n_states=4)
    assert m.n_states == 4
    v = m.Lam.copy()
    g = []
    for _ in range(6):
        g.append(m.H @ v)
        v = m.Phi @ v
    assert close(g, 0.5 ** np.arange(6), SIM_RTOL, SIM_ATOL)


def innovations_plant(A, B, C, D, delay, T, rng, sigma):
    """Arrays for A y = B u(t-k) + r, Delta r = (C / D) e, closed by a controller later."""
    Am = np.convolve(np.convolve(A, D), [1.0, -1.0])
    Bd = np.concatenate([np.zeros(delay), np.convolve(B, D)])
    e = sigma * rng.standard_normal(T)
    return Am, Bd, e


@pytest.mark.parametrize("seed", range(3))
def test_prediction_equals_direct_simulation_case1(seed):
    """f + G v from the Kalman state equals the difference equation run forward from the data."""
    rng = np.random.default_rng(seed)
    A, B, C, D, k = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5], [1.0, -0.6, 0.2], [1.0, -0.5], 1
    N1, N2, Nu = 2, 7, 3
    Am, Bd, e = innovations_plant(A, B, C, D, k, 80, rng, 0.1)
    ctrl = MAPC(A, B, delay=k, N1=N1, N2=N2, Nu=Nu, lam=0.3,
                disturbance=DisturbanceModel(case=1, C=C, D=D))
    T = 40
    y, du = np.zeros(T + N2 + 1), np.zeros(T + N2 + 1)
    u_prev = 0.0
    for t in range(T):
        y[t] = difference_equation(Am, [(Bd, du), (C, e)], t, y)
        u = ctrl.step(y[t], np.sin(0.2 * t))
        du[t] = u - u_prev
        u_prev = u
        assert abs(ctrl.last.innovation - e[t]) <= 1e-10  # the exact innovations model
    # from time t = T-1 (the last step), predict with a random future move sequence
    t0 = T - 1
    dv = rng.standard_normal(Nu)
    ys, dus = y.copy(), du.copy()
    dus[t0:] = 0.0
    dus[t0:t0 + Nu] = dv
    es = e.copy()
    es[t0 + 1:] = 0.0  # future innovations unknown: zero
    for t in range(t0 + 1, t0 + N2 + 1):
        ys[t] = difference_equation(Am, [(Bd, dus), (C, es)], t, ys)
    pred = ctrl.last.f + ctrl.G @ dv
    assert close(pred, ys[t0 + N1:t0 + N2 + 1], SIM_RTOL, SIM_ATOL)
    # and G holds the step response of B / A, lower-triangular Toeplitz
    g = step_response(np.convolve(A, D), np.concatenate([np.zeros(k), np.convolve(B, D)]), N2)
    for r in range(N2 - N1 + 1):
        for j in range(Nu):
            i = N1 + r
            assert ctrl.G[r, j] == pytest.approx(g[i - j - 1] if i - j - 1 >= 0 else 0.0, abs=1e-12)


def test_prediction_matrices_equal_state_space_simulation_case2():
    rng = np.random.default_rng(3)
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    ctrl = MAPC(A, B, N1=1, N2=5, Nu=2, disturbance=DisturbanceModel(case=2, Rw=0.01, Rv=0.01))
    for t in range(20):
        ctrl.step(rng.standard_normal(), 1.0)
    m = ctrl.model
    # z = x(t+1|t) with v(t) = 0 is the state after the step minus Lam v(t)
    z = ctrl.state - m.Lam * ctrl.last.v
    dv = rng.standard_normal(2)
    x = z + m.Lam * dv[0]
    ys = [m.H @ x]
    for i in range(1, 5):
        x = m.Phi @ x + m.Lam * (dv[1] if i == 1 else 0.0)
        ys.append(m.H @ x)
    assert close(ctrl.last.f + ctrl.G @ dv, ys, SIM_RTOL, SIM_ATOL)


def test_steady_state_gain_equals_dare_case2():
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    Rw, Rv = 0.01, 0.02
    ctrl = MAPC(A, B, N1=1, N2=5, Nu=1, disturbance=DisturbanceModel(case=2, Rw=Rw, Rv=Rv))
    ctrl.step(0.0, 0.0)
    m = ctrl.model
    H = m.H[None, :]
    P = solve_discrete_are(m.Phi.T, H.T, Rw * np.eye(m.n_states), np.array([[Rv]]))
    K_ref = (m.Phi @ P @ H.T / (H @ P @ H.T + Rv)).ravel()  # eq 13, predictor form
    assert close(ctrl.last.kalman_gain, K_ref, DARE_RTOL, DARE_ATOL)


def _adaptive_case2_steady_run(samples, **disturbance):
    """Adaptive MAPC with the steady-state gain on the noisy Fig 3-5 plant; yields the controller per sample."""
    rng = np.random.default_rng(3)
    A, B, C = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5], [1.0, -1.0, 0.2]
    ctrl = MAPC([1.0], [0.0, 1.0], N1=1, N2=5, Nu=1,
                disturbance=DisturbanceModel(case=2, Rw=0.01, Rv=0.01, **disturbance),
                adaptation=Adaptation(na=2, nb=2, theta0=[0, 0, 1, 0], P0=1.0))
    At = np.convolve(A, [1.0, -1.0])
    e = 0.1 * rng.standard_normal(samples)
    y, du = np.zeros(samples), np.zeros(samples)
    u_prev = 0.0
    for t in range(samples):
        y[t] = difference_equation(At, [(B, du), (C, e)], t, y)
        u = ctrl.step(y[t], 1.0 if (t // 25) % 2 == 0 else 0.0)
        du[t] = u - u_prev
        u_prev = u
        yield ctrl


def test_adaptive_steady_state_gain_is_capped_warm_started_and_counted():
    cap = 3
    unconverged, sweeps = 0, []
    for ctrl in _adaptive_case2_steady_run(120, kalman_sweeps=cap):
        info = ctrl.last
        assert info.kalman_sweeps <= cap
        sweeps.append(info.kalman_sweeps)
        unconverged += info.kalman_converged is False
        assert ctrl.kalman_unconverged_samples == unconverged
    assert unconverged > 0  # 3 sweeps from a changing model do not meet the 1e-12 test everywhere
    assert sum(s > 0 for s in sweeps) > 100  # the estimate changes (and the gain is updated) nearly every sample
    # the warm-started, capped iteration still tracks the steady-state gain of the model in use,
    # though its last sample has not met the convergence test: its distance to the DARE gain of
    # that model is measured at 1.2e-7 of the gain, held at 1e-5 (within two orders)
    assert info.kalman_converged is False
    assert close(info.kalman_gain, dare_gain(ctrl.model), 1e-5, 0.0)


def dare_gain(m):
    """Steady-state predictor gain of the disturbance model ``m`` from scipy's DARE solver."""
    H = m.H[None, :]
    P = solve_discrete_are(m.Phi.T, H.T, 0.01 * np.eye(m.n_states), np.array([[0.01]]))
    return (m.Phi @ P @ H.T / (H @ P @ H.T + 0.01)).ravel()


def test_default_sweep_cap_converges_on_the_adaptive_run():
    total = 0
    for ctrl in _adaptive_case2_steady_run(120):
        assert ctrl.last.kalman_sweeps <= DisturbanceModel.kalman_sweeps
        total += ctrl.last.kalman_sweeps
    assert ctrl.last.kalman_converged is True
    assert total <= 50 * 120
    # a converged gain equals the DARE solution of the model in use: measured at 1.9e-14 of the
    # gain, held at 1e-12 (within two orders)
    assert close(ctrl.last.kalman_gain, dare_gain(ctrl.model), 1e-12, 0.0)


def test_non_adaptive_steady_state_gain_is_reported_converged():
    ctrl = MAPC([1.0, -1.5, 0.7], [0.0, 1.0, 0.5], N2=5, disturbance=DisturbanceModel(case=2, Rw=0.01, Rv=0.01))
    for _ in range(3):
        ctrl.step(0.0, 1.0)
        assert ctrl.last.kalman_converged is True and ctrl.last.kalman_sweeps == 0
    assert ctrl.kalman_unconverged_samples == 0
    other = MAPC([1.0, -1.5, 0.7], [0.0, 1.0, 0.5], N2=5)
    other.step(0.0, 1.0)
    assert other.last.kalman_converged is None and other.kalman_unconverged_samples == 0


def test_time_varying_gain_follows_the_riccati_recursion_case2():
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    Rw, Rv, P0 = 0.01, 0.01, 2.0
    ctrl = MAPC(A, B, N1=1, N2=5, Nu=1,
                disturbance=DisturbanceModel(case=2, Rw=Rw, Rv=Rv, P0=P0, kalman="time-varying"))
    m = None
    rng = np.random.default_rng(0)
    for t in range(60):
        ctrl.step(rng.standard_normal(), 0.5)
        if m is None:
            m = ctrl.model
            H = m.H[None, :]
            Q = Rw * np.eye(m.n_states)
            # Sigma(-1|-1) = P0 I, so P(0|-1) = Phi Sigma Phi^T + Rw
            P = m.Phi @ (P0 * np.eye(m.n_states)) @ m.Phi.T + Q
        # eqs 11-12 in covariance form
        K = (m.Phi @ P @ H.T / (H @ P @ H.T + Rv)).ravel()
        assert close(ctrl.last.kalman_gain, K, 1e-9, 1e-12)
        P = m.Phi @ P @ m.Phi.T - np.outer(K, H @ P @ m.Phi.T) + Q
    # and it tends to the steady-state gain
    Pss = solve_discrete_are(m.Phi.T, H.T, Q, np.array([[Rv]]))
    Kss = (m.Phi @ Pss @ H.T / (H @ Pss @ H.T + Rv)).ravel()
    assert close(ctrl.last.kalman_gain, Kss, 1e-6, 1e-8)


# --------------------------------------------------------------------------------------------
# control law and reference
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_control_gain_equals_weighted_least_squares(seed):
    rng = np.random.default_rng(seed)
    Ny, Nu = int(rng.integers(2, 8)), 0
    Nu = int(rng.integers(1, Ny + 1))
    G = rng.standard_normal((Ny, Nu))
    lam = float(rng.choice([0.0, 0.1, 2.0]))
    L = rng.standard_normal((Ny, Ny))
    Gy = L @ L.T + 0.5 * np.eye(Ny)
    Kc = control_gain(G, lam, Gy)
    # reference: minimise (r - G v)^T Gy (r - G v) + lam v^T v for each unit r, by lstsq
    Ly = np.linalg.cholesky(Gy)
    M = np.vstack([Ly.T @ G, np.sqrt(lam) * np.eye(Nu)])
    ref = np.linalg.lstsq(M, np.vstack([Ly.T, np.zeros((Nu, Ny))]), rcond=None)[0]
    assert close(Kc, ref, LSQ_RTOL, LSQ_ATOL)
    # eq 20 written out (well-conditioned here)
    eq20 = np.linalg.solve(G.T @ Gy @ G + lam * np.eye(Nu), G.T @ Gy)
    assert close(Kc, eq20, 1e-7, 1e-9)


def test_applied_move_is_the_first_row_of_the_law():
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    ctrl = MAPC(A, B, N1=1, N2=5, Nu=2, lam=0.5, alpha=0.6)
    rng = np.random.default_rng(1)
    for _ in range(10):
        u_prev = ctrl._u_hist[0]
        y = rng.standard_normal()
        u = ctrl.step(y, 1.0)
        info = ctrl.last
        M = np.vstack([ctrl.G, np.sqrt(0.5) * np.eye(2)])
        rhs = np.concatenate([info.yref - info.f, np.zeros(2)])
        dv = np.linalg.lstsq(M, rhs, rcond=None)[0]
        assert u - u_prev == pytest.approx(dv[0], abs=1e-10)
        # the reference is the first-order lag of eqs 21-22 written out
        ref, prev = [], y
        for _ in range(5):
            prev = 0.6 * prev + 0.4 * 1.0
            ref.append(prev)
        assert close(info.yref, ref, 1e-14, 1e-14)


def test_reference_trajectory():
    assert close(reference_trajectory(0.2, 1.0, 0.0, 4), np.ones(4), 0, 0)
    assert close(reference_trajectory(0.2, 1.0, 1.0, 3), np.full(3, 0.2), 0, 0)
    w = np.array([1.0, 2.0, 3.0])
    ref = []
    prev = -1.0
    for wi in w:
        prev = 0.5 * prev + 0.5 * wi
        ref.append(prev)
    assert close(reference_trajectory(-1.0, w, 0.5, 3), ref, 1e-15, 1e-15)


def test_input_limits_are_enforced_through_the_reference():
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    lo, hi = -0.3, 0.25
    ctrl = MAPC(A, B, N1=1, N2=5, Nu=2, lam=0.0, u_limits=(lo, hi))
    y = np.zeros(200)
    u = np.zeros(200)
    du = np.zeros(200)
    w = lambda t: 1.0 if (t // 50) % 2 == 0 else -1.0  # noqa: E731
    limited = 0
    for t in range(200):
        y[t] = difference_equation(np.convolve(A, DELTA.coefficients), [(B, du)], t, y)
        u[t] = ctrl.step(y[t], w(t))
        du[t] = u[t] - (u[t - 1] if t else 0.0)
        info = ctrl.last
        assert lo - 1e-12 <= u[t] <= hi + 1e-12
        if info.limited:
            limited += 1
            # the applied move is the law applied to the adjusted reference (no clipping after it)
            assert info.v == pytest.approx(float(ctrl.gain[0] @ (info.yref - info.f)), abs=1e-9)
            assert info.alpha > 0.0 or info.beta < 1.0
    assert limited > 0 and ctrl.limit_samples == limited


# --------------------------------------------------------------------------------------------
# closed loop: disturbance cases, adaptation, commissioning
# --------------------------------------------------------------------------------------------


def load_plant_run(ctrl, T=240, pulses=((50, 1.0), (90, -1.0), (160, 1.0), (180, -1.0), (225, 1.0))):
    """A = 1 - 0.7 z^-1, B = z^-1, d = e / (1 - 1.9 z^-1 + 0.9 z^-2); returns y, e."""
    e = np.zeros(T)
    for t, v in pulses:
        e[t] = v
    d = np.zeros(T)
    for t in range(T):
        d[t] = difference_equation([1.0, -1.9, 0.9], [([1.0], e)], t, d)
    y, u = np.zeros(T), np.zeros(T)
    for t in range(T):
        y[t] = difference_equation([1.0, -0.7], [([0.0, 1.0], u), ([1.0], d)], t, y)
        u[t] = ctrl.step(y[t], 0.0)
    return y, e


def test_exact_disturbance_model_cancels_the_load():
    """Case 1 with D = 1 - 0.9 z^-1: with N1 = N2 = Nu = 1 and lam = 0 the error is e(t) alone."""
    ctrl = MAPC([1.0, -0.7], [0.0, 1.0], N1=1, N2=1, Nu=1,
                disturbance=DisturbanceModel(case=1, D=[1.0, -0.9]))
    y, e = load_plant_run(ctrl)
    assert close(y, e, 0.0, 1e-12)


def test_residual_modelling_learns_the_load():
    ctrl = MAPC([1.0, -0.7], [0.0, 1.0], N1=1, N2=1, Nu=1,
                disturbance=DisturbanceModel(case=3, residual_order=10))
    load_plant_run(ctrl)
    # the AR model of Delta r is 1 - 0.9 z^-1; ten parameters, started at zero with P(0) = I,
    # learnt from five isolated pulses: the first coefficient dominates and heads for -0.9
    fr = ctrl.residual_model.Fr.padded(10)
    assert abs(fr[1] + 0.9) < 0.2
    assert np.sum(np.abs(fr[2:])) < abs(fr[1])
    # after learning, the error of a pulse is far below that of the step model (no prior information)
    y_np, e = load_plant_run(MAPC([1.0, -0.7], [0.0, 1.0], N1=1, N2=1, Nu=1))
    y_res, _ = load_plant_run(MAPC([1.0, -0.7], [0.0, 1.0], N1=1, N2=1, Nu=1,
                                   disturbance=DisturbanceModel(case=3, residual_order=10)))
    late = slice(225, 240)
    assert np.sum(np.abs(y_res[late])) < 0.5 * np.sum(np.abs(y_np[late]))


def test_offset_free_tracking_with_an_exact_model():
    """A y = B u + r with an unmeasured step r = 0.3 from t = 60: no offset (F = Delta)."""
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    ctrl = MAPC(A, B, N1=1, N2=5, Nu=2, lam=0.1)
    Am = np.convolve(A, DELTA.coefficients)
    T = 150
    dr = np.zeros(T)
    dr[60] = 0.3  # Delta r
    y, du = np.zeros(T), np.zeros(T)
    u_prev = 0.0
    for t in range(T):
        y[t] = difference_equation(Am, [(B, du), ([1.0], dr)], t, y)
        u = ctrl.step(y[t], 1.0)
        du[t] = u - u_prev
        u_prev = u
    assert abs(y[59] - 1.0) < 1e-9 and abs(y[61] - 1.0) > 0.1  # settled, then disturbed
    assert abs(y[-1] - 1.0) < 1e-9


def test_adaptive_mapc_learns_the_tracking_plant():
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    ctrl = MAPC([1.0], [0.0, 1.0], N1=1, N2=5, Nu=2, lam=0.0,
                adaptation=Adaptation(na=2, nb=2, theta0=[0, 0, 1, 0], P0=1.0))
    Am = np.convolve(A, DELTA.coefficients)
    T = 300
    y, du = np.zeros(T), np.zeros(T)
    u_prev = 0.0
    for t in range(T):
        y[t] = difference_equation(Am, [(B, du)], t, y)
        u = ctrl.step(y[t], 1.0 if (t // 50) % 2 == 0 else -1.0)
        du[t] = u - u_prev
        u_prev = u
    assert close(ctrl.identifier.theta, [-1.5, 0.7, 1.0, 0.5], 0.0, 0.05)
    assert np.max(np.abs(y[280:] - (-1.0))) < 1e-3  # settled on the last setpoint


def test_commissioning_applies_open_loop_excitation_first():
    A, B = [1.0, -0.7], [0.0, 1.0]
    ctrl = MAPC([1.0], [0.0], N1=1, N2=5, Nu=2, lam=1.0,
                adaptation=Adaptation(na=2, nb=2, theta0=[0, 0, 0, 0]),
                commissioning=Commissioning(samples=30, amplitude=0.5, signal="prbs", seed=4))
    y, u = np.zeros(60), np.zeros(60)
    for t in range(60):
        y[t] = difference_equation(A, [(B, u)], t, y)
        u[t] = ctrl.step(y[t], 1.0)
        assert ctrl.last.commissioning == (t < 30)
    assert np.all(np.abs(np.abs(u[:30]) - 0.5) == 0.0)
    # the excitation by its properties, not by a copy of the generator: both signs occur, the seed
    # fixes the sequence and another seed changes it
    assert 0 < np.count_nonzero(u[:30] > 0) < 30

    def excitation(seed):
        c = MAPC([1.0], [0.0], N1=1, N2=5, Nu=2, lam=1.0, adaptation=Adaptation(na=2, nb=2, theta0=[0, 0, 0, 0]),
                 commissioning=Commissioning(samples=30, amplitude=0.5, signal="prbs", seed=seed))
        yy, uu = np.zeros(30), np.zeros(30)
        for k in range(30):
            yy[k] = difference_equation(A, [(B, uu)], k, yy)
            uu[k] = c.step(yy[k], 1.0)
        return uu

    np.testing.assert_array_equal(excitation(4), u[:30])
    assert not np.array_equal(excitation(5), u[:30])


# --------------------------------------------------------------------------------------------
# bad inputs
# --------------------------------------------------------------------------------------------


A2, B2 = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(N1=3, N2=2), "N2"),
        (dict(N1=1, N2=3, Nu=4), "Nu"),
        (dict(N1=0, N2=3), "N1"),
        (dict(N2=3, delay=3), "delay"),
        (dict(N2=3, lam=-1.0), "lam"),
        (dict(N2=3, alpha=1.5), "alpha"),
        (dict(N2=3, disturbance=DisturbanceModel(case=1, D=[1.0, -1.2])), "D: must be stable"),
        (dict(N2=3, disturbance=DisturbanceModel(case=2, D=[1.0, -2.0, 1.0], Rw=1.0, Rv=1.0)), "D: must be stable"),
        (dict(N2=3, disturbance=DisturbanceModel(case=1, C=[1.0, 1.5])), "C: must be stable"),
        (dict(N2=3, disturbance=DisturbanceModel(case=4)), "case"),
        (dict(N2=3, disturbance=DisturbanceModel(case=1, Rw=0.1)), "Rw"),
        (dict(N2=3, disturbance=DisturbanceModel(case=2, Rw=0.1)), "Rv"),
        (dict(N2=3, disturbance=DisturbanceModel(case=2, Rw=0.1, Rv=0.0)), "Rv"),
        (dict(N2=3, disturbance=DisturbanceModel(case=3)), "residual_order"),
        (dict(N2=3, disturbance=DisturbanceModel(case=1, kalman_sweeps=5)), "kalman_sweeps: only used in case 2"),
        (dict(N2=3, disturbance=DisturbanceModel(case=2, Rw=0.1, Rv=0.1, kalman_sweeps=0)), "kalman_sweeps: expected an integer >= 1, got 0"),
        (dict(N2=3, disturbance=DisturbanceModel(case=2, Rw=0.1, Rv=0.1, kalman="time-varying", kalman_sweeps=5)), "kalman_sweeps: only used with kalman = 'steady'"),
        (dict(N2=3, disturbance=DisturbanceModel(case=1, residual_P0=10.0)), "residual_P0: only used in case 3"),
        (dict(N2=3, disturbance=DisturbanceModel(case=1, residual_forgetting=0.9)), "residual_forgetting: only used in case 3"),
        (dict(N2=3, disturbance=DisturbanceModel(case=2, Rw=0.1, Rv=0.1, residual_P0=10.0)), "residual_P0: only used in case 3"),
        (dict(N2=3, disturbance=DisturbanceModel(case=2, Rw=0.1, Rv=0.1, residual_forgetting=0.9)), "residual_forgetting: only used in case 3"),
        (dict(N2=3, u_limits=(1.0, -1.0)), "u_limits"),
        (dict(N2=3, u_limits=(0.5, 1.0)), "u0"),
        (dict(N1=1, N2=2, Nu=2, delay=1), "singular"),
    ],
)
def test_bad_settings_are_errors(kwargs, match):
    with pytest.raises(MAPCError, match=match):
        MAPC(A2, B2, **kwargs)
    assert issubclass(MAPCError, ValueError)


@pytest.mark.parametrize(
    "key, value, expected",
    [
        ("residual_P0", -1.0, "residual_P0: expected a positive number, got -1.0"),
        ("residual_P0", 0.0, "residual_P0: expected a positive number, got 0.0"),
        ("residual_forgetting", 1.5, "residual_forgetting: expected a value in (0, 1], got 1.5"),
    ],
)
def test_bad_stage_two_settings_name_the_disturbance_key(key, value, expected):
    d = DisturbanceModel(case=3, residual_order=2, **{key: value})
    with pytest.raises(MAPCError) as err:
        MAPC(A2, B2, N2=3, disturbance=d)
    assert str(err.value) == expected


def test_bad_polynomials_are_errors():
    with pytest.raises(MAPCError, match="A: must be monic"):
        MAPC([2.0, 1.0], B2, N2=3)
    with pytest.raises(MAPCError, match="strictly proper"):
        MAPC(A2, [1.0, 0.5], N2=3)
    with pytest.raises(MAPCError, match="finite"):
        MAPC([1.0, np.nan], B2, N2=3)


def test_non_finite_samples_are_errors():
    ctrl = MAPC(A2, B2, N2=3)
    with pytest.raises(MAPCError, match="y"):
        ctrl.step(np.nan, 1.0)
    with pytest.raises(MAPCError, match="w"):
        ctrl.step(0.0, np.inf)
    with pytest.raises(MAPCError, match="w"):
        ctrl.step(0.0, [1.0, 2.0])  # neither a scalar nor N2 values
    gpc = ClassicalGPC(A2, B2, N2=3)
    with pytest.raises(MAPCError, match="y"):
        gpc.step(np.inf, 0.0)


# --------------------------------------------------------------------------------------------
# classical GPC (Clarke, Mohtadi & Tuffs 1987)
# --------------------------------------------------------------------------------------------

# A textbook first-order plant with a numerator zero (Camacho & Bordons, Model Predictive Control,
# ch. 4): y(t) = 0.8 y(t-1) + 0.4 u(t-1) + 0.6 u(t-2).
TEXTBOOK_A, TEXTBOOK_B = [1.0, -0.8], [0.0, 0.4, 0.6]


@pytest.mark.parametrize("T", [[1.0], [1.0, -0.8], [1.0, -1.0, 0.2]])
def test_diophantine_polynomials_equal_long_division(T):
    At = np.convolve(TEXTBOOK_A, [1.0, -1.0])
    N = 8
    E, F = diophantine(T, At, N)
    impulse = np.zeros(N + 1)
    impulse[0] = 1.0
    series = lfilter(T, At, impulse)  # T / At, element by element by lfilter
    for j in range(1, N + 1):
        assert close(E[j - 1].padded(j - 1), series[:j], 1e-12, POLY_ATOL)
        # T = E_j At + z^-j F_j, coefficient by coefficient
        lhs = (E[j - 1] * Polynomial(At) + F[j - 1].shift(j))
        assert lhs.allclose(Polynomial(T), rtol=0.0, atol=POLY_ATOL)
        assert F[j - 1].degree <= max(len(At) - 2, len(T) - 1 - 0)


@pytest.mark.parametrize("T", [[1.0], [1.0, -0.8], [1.0, -1.0, 0.2]])
def test_gpc_predictor_equals_direct_prediction_on_carima_data(T):
    """With C = T the GPC predictor is y(t+j) minus the future-noise part E_j e(t+j)."""
    rng = np.random.default_rng(0)
    A, B, C = TEXTBOOK_A, TEXTBOOK_B, T
    N1, N2, Nu = 1, 6, 6
    gpc = ClassicalGPC(A, B, N1=N1, N2=N2, Nu=Nu, lam=0.8, T=T)
    At = np.convolve(A, [1.0, -1.0])
    steps = 60
    e = 0.1 * rng.standard_normal(steps + N2 + 1)
    y, du = np.zeros(steps + N2 + 1), np.zeros(steps + N2 + 1)
    u_prev = 0.0
    saved = {}
    for t in range(steps + N2):
        y[t] = difference_equation(At, [(B, du), (C, e)], t, y)
        u = gpc.step(y[t], np.cos(0.1 * t))
        du[t] = u - u_prev
        u_prev = u
        if t in (20, 40):
            saved[t] = gpc.f.copy()
    impulse = np.zeros(N2 + 1)
    impulse[0] = 1.0
    Ej = lfilter(C, At, impulse)  # E_j = first j terms of C / At
    g = step_response(A, B, N2)
    for t0, f in saved.items():
        for j in range(N1, N2 + 1):
            future_noise = sum(Ej[i] * e[t0 + j - i] for i in range(j))
            forced = sum(g[j - 1 - m] * du[t0 + m] for m in range(min(j, Nu)))
            assert f[j - N1] + forced == pytest.approx(y[t0 + j] - future_noise, abs=1e-9)


@pytest.mark.parametrize("N1, N2, Nu, lam", [(1, 3, 3, 0.8), (1, 10, 1, 0.0), (2, 8, 3, 0.1), (1, 5, 2, 0.0)])
def test_gpc_gain_equals_direct_least_squares(N1, N2, Nu, lam):
    # G from a direct simulation of the step response, element by element
    n = N2 + 1
    u = np.ones(n)
    y = np.zeros(n)
    for t in range(n):
        y[t] = difference_equation(TEXTBOOK_A, [(TEXTBOOK_B, u)], t, y)
    g = y[1:]
    G = np.array([[g[j - 1 - m] if j - 1 - m >= 0 else 0.0 for m in range(Nu)] for j in range(N1, N2 + 1)])
    ref = np.linalg.lstsq(np.vstack([G, np.sqrt(lam) * np.eye(Nu)]),
                          np.vstack([np.eye(N2 - N1 + 1), np.zeros((Nu, N2 - N1 + 1))]), rcond=None)[0][0]
    K = classical_gpc_gain(TEXTBOOK_A, TEXTBOOK_B, N1, N2, Nu, lam)
    assert close(K, ref, LSQ_RTOL, LSQ_ATOL)
    # the T filter changes the free response, not the gain
    assert close(classical_gpc_gain(TEXTBOOK_A, TEXTBOOK_B, N1, N2, Nu, lam, T=[1.0, -0.5]), K, 1e-12, 1e-14)
    # and the same G is the one the predictor polynomials give
    assert close(gpc_predictor(TEXTBOOK_A, TEXTBOOK_B, N2).g, g, 1e-12, 1e-14)


def test_gpc_with_estimated_c_runs_and_keeps_t_stable():
    rng = np.random.default_rng(2)
    A, B, C = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5], [1.0, -1.0, 0.2]
    gpc = ClassicalGPC(A, B, N1=1, N2=5, Nu=1, estimate_C=2)
    At = np.convolve(A, [1.0, -1.0])
    T = 300
    e = 0.1 * rng.standard_normal(T)
    y, du = np.zeros(T), np.zeros(T)
    u_prev = 0.0
    for t in range(T):
        y[t] = difference_equation(At, [(B, du), (C, e)], t, y)
        u = gpc.step(y[t], 1.0)
        du[t] = u - u_prev
        u_prev = u
        assert gpc.T.is_stable(radius=0.99 + 1e-9)
    assert np.all(np.isfinite(y))


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        (dict(alpha=1.5), "alpha: expected a reference lag in [0, 1], got 1.5"),
        (dict(alpha=-0.1), "alpha: expected a reference lag in [0, 1], got -0.1"),
        (dict(c_radius=1.5, estimate_C=2), "c_radius: expected a root radius in (0, 0.999999)"),
        (dict(c_radius=1.0, estimate_C=2), "c_radius: expected a root radius in (0, 0.999999)"),
        (dict(c_radius=0.0, estimate_C=2), "c_radius: expected a root radius in (0, 0.999999)"),
        (dict(c_radius=1.5), "c_radius: expected a root radius in (0, 0.999999)"),
    ],
)
def test_gpc_settings_are_checked_at_construction(kwargs, expected):
    with pytest.raises(MAPCError) as err:
        ClassicalGPC(A2, B2, N2=3, **kwargs)
    assert str(err.value).startswith(expected)
    assert str(err.value).endswith(f"got {float(kwargs.get('alpha', kwargs.get('c_radius')))}")


def _free_response_with_exact_filtering(A, B, T, N1, N2, y, du, t):
    """GPC free response at t with y_f = y / T and du_f = du / T filtered by lfilter from rest."""
    pred = gpc_predictor(A, B, N2, T)
    Tc = T.coefficients
    yf = lfilter([1.0], Tc, y[: t + 1])[::-1]  # y_f(t), y_f(t-1), ...
    duf = lfilter([1.0], Tc, du[:t])[::-1] if t else np.zeros(0)  # du_f(t-1), ...
    f = []
    for j in range(N1, N2 + 1):
        Fj, Gj = pred.F[j - 1].coefficients, pred.Gamma[j - 1].coefficients
        f.append(sum(c * yf[k] for k, c in enumerate(Fj) if k < yf.size)
                 + sum(c * duf[k] for k, c in enumerate(Gj) if k < duf.size))
    return np.array(f)


def _run_gpc_with_estimated_c(samples, **kwargs):
    rng = np.random.default_rng(5)
    A, B, C = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5], [1.0, -1.0, 0.2]
    gpc = ClassicalGPC(A, B, N1=1, N2=5, Nu=1, estimate_C=2, **kwargs)
    At = np.convolve(A, [1.0, -1.0])
    e = 0.1 * rng.standard_normal(samples)
    y, du = np.zeros(samples), np.zeros(samples)
    u_prev = 0.0
    for t in range(samples):
        y[t] = difference_equation(At, [(B, du), (C, e)], t, y)
        u = gpc.step(y[t], 1.0 if (t // 25) % 2 == 0 else 0.0)
        du[t] = u - u_prev
        u_prev = u
        yield t, gpc, y, du


def test_gpc_refilters_its_history_when_t_changes():
    """Within the window, the free response is the one of y / T and du / T filtered from rest by
    the T in use (not a patchwork of the filters of earlier samples)."""
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    changed = 0
    T_prev = None
    for t, gpc, y, du in _run_gpc_with_estimated_c(90):
        changed += T_prev is not None and gpc.T != T_prev
        T_prev = gpc.T
        ref = _free_response_with_exact_filtering(A, B, gpc.T, 1, 5, y, du, t)
        assert close(gpc.f, ref, SIM_RTOL, 1e-9)
    assert changed > 80  # RELS moves T nearly every sample


def test_gpc_refilter_window_bounds_the_approximation():
    """Beyond the window the old filters' values decay like rho^(W - deg T), rho = max |root of T|."""
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    W = 30
    for t, gpc, y, du in _run_gpc_with_estimated_c(150, refilter_window=W):
        if t < 120:
            continue
        rho = gpc.T.spectral_radius()
        ref = _free_response_with_exact_filtering(A, B, gpc.T, 1, 5, y, du, t)
        scale = max(1.0, float(np.max(np.abs(y[: t + 1]))), float(np.max(np.abs(du[:t]))))
        # signal size x rho^(W - deg T) (observed: below a tenth of it)
        assert np.max(np.abs(gpc.f - ref)) <= scale * rho ** (W - 2)
    assert gpc.refilter_window == W


def test_gpc_bad_settings():
    with pytest.raises(MAPCError, match="N2"):
        classical_gpc_gain(A2, B2, 3, 2, 1, 0.0)
    with pytest.raises(MAPCError, match="T: must be monic and stable"):
        classical_gpc_gain(A2, B2, 1, 3, 1, 0.0, T=[1.0, -1.5])
    with pytest.raises(MAPCError, match="T"):
        ClassicalGPC(A2, B2, N2=3, T=[1.0, 0.5], estimate_C=1)
    with pytest.raises(MAPCError, match=r"refilter_window: expected an integer >= 1, got 0"):
        ClassicalGPC(A2, B2, N2=3, estimate_C=2, refilter_window=0)
    with pytest.raises(MAPCError, match="singular"):
        classical_gpc_gain(A2, [0.0, 0.0, 1.0], 1, 2, 2, 0.0)  # delay: first row of G is zero
