"""Settings with no steady-state Kalman filter are refused the same way by both paths.

``controllers.estimation.kalman.steady_state`` (the numpy filter) and the creation of the state-dependent loop
(``controllers.loop.reference.ReferenceLoop`` and the compiled ``CLoop`` both run
``controllers.loop.reference.check_estimable`` before any step) must refuse a
singular measurement noise, a non-detectable ``(A, C)`` and a non-stabilisable ``(A, G Sq)`` with
the same message; a detectable case still converges to scipy's DARE solution. Run with
``-W error::RuntimeWarning``: no numpy warning may escape.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from controllers.estimation.kalman import KalmanError, steady_state
from controllers.loop.model import LoopError, LoopSettings, lti_model

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

I2 = np.eye(2)

#: (label, A, C, G, Sq, Sr, argument named, words of the reason)
REFUSED = [
    ("zero measurement noise", np.diag([0.9, 0.5]), np.array([[1.0, 1.0]]), None, I2, np.zeros((1, 1)),
     "Sr", "positive definite"),
    ("rank-deficient measurement noise", np.diag([0.9, 0.5]), I2, None, I2, np.array([[1.0], [1.0]]),
     "Sr", "positive definite"),
    ("unseen excited integrator", np.diag([1.0, 0.5]), np.array([[0.0, 1.0]]), None, I2, np.eye(1),
     "C", "not detectable"),
    ("unseen excited unstable mode", np.diag([1.2, 0.5]), np.array([[0.0, 1.0]]), None, I2, np.eye(1),
     "C", "not detectable"),
    ("unseen oscillator through G", np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.3]]),
     np.array([[0.0, 0.0, 1.0]]), np.array([[1.0], [0.0], [0.0]]), np.eye(1), np.eye(1), "C", "not detectable"),
    ("unexcited unstable mode", np.diag([1.2, 0.5]), np.array([[1.0, 1.0]]), None, np.diag([0.0, 1.0]),
     np.eye(1), "Sq", "not stabilisable"),
]


def _loop_settings(tmp_path, label, A, C, G, Sq, Sr):
    """The settings of a loop on this model, and the loop created from them (where the check runs)."""
    from controllers.loop.reference import ReferenceLoop

    name = "m_" + "".join(ch if ch.isalnum() else "_" for ch in label)
    spec = lti_model(name, A, np.ones((A.shape[0], 1)), C, "discrete", tmp_path)
    settings = LoopSettings.make(spec, N=5, Nu=2, Ts=1.0, Qy=1.0, Qu=0.1, G=G, Sq=Sq, Sr=Sr)
    return ReferenceLoop(spec, settings)


@pytest.mark.parametrize("label, A, C, G, Sq, Sr, argument, words", REFUSED, ids=[c[0] for c in REFUSED])
def test_refused_by_both_paths_with_the_same_reason(tmp_path, label, A, C, G, Sq, Sr, argument, words):
    with pytest.raises(KalmanError) as kalman:
        steady_state(A, C, Sq, Sr, G=G)
    with pytest.raises(LoopError) as loop:
        _loop_settings(tmp_path, label, A, C, G, Sq, Sr)
    assert str(kalman.value) == str(loop.value)
    assert str(kalman.value).startswith(f"{argument}: ") and words in str(kalman.value)
    assert "\n" not in str(kalman.value)


def test_unseen_unexcited_integrator_is_allowed_and_keeps_zero_covariance(tmp_path):
    # the robot global model's case: an integrator nothing drives and nothing measures
    A, C, Sq = np.diag([1.0, 0.5]), np.array([[0.0, 1.0]]), np.diag([0.0, 0.3])
    gain = steady_state(A, C, Sq, np.eye(1))
    assert gain.converged and np.all(np.isfinite(gain.P))
    assert gain.P[0, 0] == 0.0 and gain.filter_gain[0, 0] == 0.0
    # the seen part: the scalar DARE p = a^2 p r / (p + r) + q, solved by scipy
    p = sla.solve_discrete_are(np.array([[0.5]]), np.array([[1.0]]), np.array([[0.09]]), np.array([[1.0]]))
    assert gain.P[1, 1] == pytest.approx(p[0, 0], rel=1e-9)  # stopping rule tol 1e-12, contraction ~0.25
    _loop_settings(tmp_path, "allowed", A, C, None, Sq, np.eye(1))


@pytest.mark.parametrize("seed", range(5))
def test_detectable_case_converges_to_scipy_dare(tmp_path, seed):
    rng = np.random.default_rng(seed)
    nx, ny = 4, 2
    A = rng.standard_normal((nx, nx))
    A *= 1.3 / max(abs(np.linalg.eigvals(A)))      # unstable: spectral radius 1.3
    C = rng.standard_normal((ny, nx))
    Sq = rng.standard_normal((nx, nx))
    Sr = rng.standard_normal((ny, ny)) + 2 * np.eye(ny)
    gain = steady_state(A, C, Sq, Sr)
    assert gain.converged
    # steady_state's P is the predicted covariance, the solution of the filtering DARE
    P = sla.solve_discrete_are(A.T, C.T, Sq @ Sq.T, Sr @ Sr.T)
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + Sr @ Sr.T)
    # stopping tolerance 1e-12 relative on the factor, amplified by 1/(1 - rho^2) of the closed
    # loop and by the conditioning of P: 1e-10 cond(P) is two orders above the stop
    cond = np.linalg.cond(P)
    assert np.allclose(gain.P, P, rtol=0, atol=1e-10 * cond * np.abs(P).max())
    assert np.allclose(gain.filter_gain, K, rtol=0, atol=1e-10 * cond * np.abs(K).max())
    _loop_settings(tmp_path, f"ok{seed}", A, C, None, Sq, Sr)


def test_warm_started_sweeps_are_not_rechecked_but_never_return_non_finite():
    A, C = np.diag([1e200, 0.5]), np.array([[0.0, 1.0]])
    with pytest.raises(KalmanError, match="not detectable"):
        steady_state(A, C, I2, np.eye(1))
    with pytest.raises(KalmanError, match="not finite"):
        steady_state(A, C, I2, np.eye(1), S0=I2, max_iter=5)


def test_repeated_eigenvalue_with_an_unseen_excited_direction_is_refused(tmp_path):
    """A = I: one direction seen and unexcited, the other unseen and excited. Per-eigenvector tests
    take them for one harmless mode; the subspace test does not, and the covariance really grows."""
    A, C, Sq = np.eye(2), np.array([[1.0, 0.0]]), np.array([[0.0], [1.0]])
    with pytest.raises(KalmanError, match=r"^C: \(A, C\) is not detectable"):
        steady_state(A, C, Sq, np.eye(1))
    with pytest.raises(LoopError, match=r"^C: \(A, C\) is not detectable"):
        _loop_settings(tmp_path, "repeated", A, C, None, Sq, np.eye(1))
    P = Sq @ Sq.T  # the recursion written out: the unseen variance grows by 1 every sample
    for _ in range(50):
        P = A @ P @ A.T + Sq @ Sq.T - A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + 1.0) @ C @ P @ A.T
    assert P[1, 1] == pytest.approx(51.0)


def test_unseen_integrator_reached_only_through_seen_states_is_allowed():
    """An equilibrium direction x = (I - A)^-1 B d, d in the null space of the DC gain: unseen, and the
    noise on x never moves d, so it is not reached; the recursion converges (checked written out)."""
    rng = np.random.default_rng(14)
    nx, nu, ny = 4, 2, 1
    A = rng.normal(size=(nx, nx))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    B, C = rng.normal(size=(nx, nu)), rng.normal(size=(ny, nx))
    Ag = np.block([[A, B], [np.zeros((nu, nx)), np.eye(nu)]])
    Cg = np.hstack([C, np.zeros((ny, nu))])
    K = C @ np.linalg.solve(np.eye(nx) - A, B)
    G = np.zeros((nx + nu, nx + ny))
    G[:nx, :nx] = np.eye(nx)
    G[nx:, nx:] = np.linalg.pinv(K)
    Sq, Sr = np.diag(np.r_[np.full(nx, 0.01), np.full(ny, 0.1)]), 0.01 * np.eye(ny)
    gain = steady_state(Ag, Cg, Sq, Sr, G=G, max_iter=100_000)
    assert gain.converged and np.all(np.isfinite(gain.P))
    Q, R, P = G @ Sq @ Sq.T @ G.T, Sr @ Sr.T, G @ Sq @ Sq.T @ G.T
    traces = []
    for k in range(20_000):
        S = Cg @ P @ Cg.T + R
        P = Ag @ P @ Ag.T + Q - Ag @ P @ Cg.T @ np.linalg.solve(S, Cg @ P @ Ag.T)
        traces.append(np.trace(P))
    assert abs(traces[-1] - traces[-10_000]) <= 1e-9 * traces[-1]  # bounded: the written-out recursion settles
