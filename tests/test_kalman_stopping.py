"""The stopping rule of the steady-state Kalman iteration from ``S = 0`` (numpy and C).

The iteration stops on the change of the filter gain between two updates,
``||K_j - K_(j-1)||_F <= tol ||K_j||_F`` (:func:`controllers.estimation.kalman.steady_state`, the
compiled loop's ``loop_kalman.c``). Checked here on the shipped robots' augmented models (the
noise design of ``scenarios/robot-s-curve.toml``, the model at the home pose) at Ts = 0.5, 1 and
2 ms:

* numpy and C converge within the default ``kalman_max_iter``, with the default ``kalman_tol`` and
  with the scenario's settings, and their gain equals an independent reference: scipy's DARE on the
  observable part of the model, refined by one Newton (Hewer) step, and the cross-covariance of
  the unobservable part from its Stein equation (the redundant robots have an integrator that moves
  no output, on which ``solve_discrete_are`` itself fails);
* the C loop and its numpy twin make the same number of updates (one apart at most) and agree on
  the gain to the tolerance;
* with a perturbed kernel (the triangular factor of every update multiplied by ``1 + delta u``,
  ``|u| <= 1``, ``delta`` up to 1e-13), with a factor that creeps in a direction the output does not
  see, and with the compiled library built with fused multiply-adds, the rule still stops with the
  same gain to the tolerance;
* a model with no steady state reports not converged (numpy) and ``GPCGEN_ERR_KALMAN_NOT_CONVERGED``
  (C) rather than a gain.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg

from conftest import slow_beyond
from controllers.estimation import kalman
from controllers.estimation.kalman import steady_state
from controllers.experiments.robot_scenario import load_robot_scenario
from controllers.loop import binding
from controllers.loop import build as loopbuild
from controllers.loop import model as loop_model
from controllers.loop.reference import LoopStepError, ReferenceLoop
from controllers.robot.noise import robot_process_noise
from modelgen.description import shipped_robots
from modelgen.discretize import discretize

EPS = np.finfo(float).eps
#: The loop's default kalman_tol (gpcgen.h, controllers.loop.model.LoopSettings.make).
TOL = 1e-12
#: The default kalman_max_iter.
MAX_ITER = 10_000
#: Safety factor of every gain tolerance below over its first-order estimate (see _gain_bound).
SAFETY = 10.0
TS = (5e-4, 1e-3, 2e-3)
CASES = [(robot, kind, Ts) for robot in shipped_robots() for kind in ("global", "mechanical") for Ts in TS]
#: The default run takes the global models (the augmented platform-4rrr global model is the one on
#: which the old rule on the factor failed); the mechanical ones are marked slow.
DEFAULT = [c for c in CASES if c[1] == "global"]


def _name(case) -> str:
    robot, kind, Ts = case
    return f"{robot}-{kind}-{Ts * 1e3:g}ms"


def _robot_system(model, kind: str, Ts: float) -> dict:
    """The loop's filter model at home: ``A_g = [[A, B], [0, I]]``, ``C_g = [C, 0]``, the scenario's noise."""
    sc = load_robot_scenario("robot-s-curve")
    i = model.dof
    if kind == "mechanical":
        lin, nx = model.functions["exact_linearization"], 2 * i
    else:
        lin, nx = model.functions["global_linearization"], 2 * i + model.n_drives
    X = np.zeros(nx)
    X[:i] = model.home
    out = lin(X)
    Ac, Bc = np.array(out[0], dtype=float), np.array(out[1], dtype=float)
    if kind == "mechanical":
        Bc = Bc @ np.array(model.input_map(model.home), dtype=float)  # torques in: F = R^T T tau
    A, B = discretize(Ac, Bc, Ts)[:2]
    nu = B.shape[1]
    C = np.hstack([np.eye(i), np.zeros((i, nx - i))])
    Ap = np.block([[A, B], [np.zeros((nu, nx)), np.eye(nu)]])
    Cp = np.hstack([C, np.zeros((i, nu))])
    G, Sq = robot_process_noise(model, kind, model.home, sc.kalman_state_noise[0], sc.kalman_state_noise[1],
                                np.array(sc.kalman_input_noise[:i]))
    Sr = np.diag(sc.kalman_measurement_noise[:i])
    return {"A": A, "B": B, "C": C, "Ap": Ap, "Cp": Cp, "G": G, "Sq": Sq, "Sr": Sr, "scenario": sc}


def _observable_split(A, C):
    """Orthogonal ``T = [V, N]`` with ``N`` spanning the unobservable subspace, and the smallest
    nonzero singular value of the (row-scaled) observability matrix, relative to its largest."""
    n = A.shape[0]
    blocks, M = [], C.copy()
    for _ in range(n):  # C (A - I)^k spans what C A^k spans, better conditioned for A near I
        blocks.append(M / np.linalg.norm(M, axis=1, keepdims=True))
        M = M @ (A - np.eye(n))
    _, s, Vt = np.linalg.svd(np.vstack(blocks))
    s = s / s[0]
    r = int(np.sum(s > 1e-10))  # the measured gap: 1.2e-5 above, 1e-16 below
    return Vt.T, r, float(s[r - 1])


def _reference_gain(A, C, Q, R):
    """Steady-state filter gain ``P C^T (C P C^T + R)^-1`` without the square-root iteration.

    The observable part ``(A11, C1)`` by ``scipy.linalg.solve_discrete_are`` in coordinates scaled
    by powers of two (exact) to unit variance, then one Newton step (a Stein equation on the
    closed loop, ``solve_discrete_lyapunov``); the unobservable rows from the Stein equation
    ``P21 = A22 P21 F^T + A21 Sigma11 A11^T + Q21``, ``F = A11 (I - K1 C1)``. Returns the gain, the
    spectral radius of ``F`` and the observability measure of :func:`_observable_split`.
    """
    n = A.shape[0]
    T, r, sigma = _observable_split(A, C)
    Az, Cz, Qz = T.T @ A @ T, C @ T, T.T @ Q @ T
    A11, A21, A22, C1, Q11 = Az[:r, :r], Az[r:, :r], Az[r:, r:], Cz[:, :r], Qz[:r, :r]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
        P = scipy.linalg.solve_discrete_are(A11.T, C1.T, Q11, R)
        d = 2.0 ** np.round(np.log2(np.sqrt(np.diag(P))))
        As, Cs, Qs = A11 * (d[None, :] / d[:, None]), C1 * d[None, :], Q11 / np.outer(d, d)
        P = scipy.linalg.solve_discrete_are(As.T, Cs.T, Qs, R)
        Kp = As @ P @ Cs.T @ np.linalg.inv(Cs @ P @ Cs.T + R)
        P = scipy.linalg.solve_discrete_lyapunov(As - Kp @ Cs, Kp @ R @ Kp.T + Qs)
    P11 = 0.5 * (P + P.T) * np.outer(d, d)
    Re = C1 @ P11 @ C1.T + R
    K1 = np.linalg.solve(Re, C1 @ P11).T
    F = A11 @ (np.eye(r) - K1 @ C1)
    Z = A21 @ (P11 - K1 @ C1 @ P11) @ A11.T + Qz[r:, :r]
    m = n - r
    P21 = np.linalg.solve(np.eye(m * r) - np.kron(F, A22), Z.reshape(-1, order="F")).reshape((m, r), order="F")
    K2 = np.linalg.solve(Re, C1 @ P21.T).T
    return T @ np.vstack([K1, K2]), float(np.max(np.abs(np.linalg.eigvals(F)))), sigma


def _gain_bound(tol: float, rho: float, sigma: float, n: int, noise: float = EPS) -> float:
    """Relative gain error allowed against the reference: SAFETY times the first-order estimate.

    The stop leaves ``tol r / (1 - r)`` in the gain (``r = rho^2``, the contraction of the
    gain's change per update; steady_state's docstring). Rounding (or a perturbation of relative
    size ``noise`` per update) is damped at the same rate and amplified by how weakly the output
    sees the weakest observable mode: ``n noise / ((1 - r) sigma)``. Measured against this
    estimate (without SAFETY) on the 18 cases at kalman_tol 1e-12 and 1e-9, numpy and C: 0.008 to
    1.4 of it, so SAFETY leaves a margin of 7 at least.
    """
    r = rho**2
    return SAFETY * (tol * r / (1 - r) + n * noise / ((1 - r) * sigma))


def _rel(K, ref) -> float:
    return float(np.linalg.norm(np.asarray(K) - ref) / np.linalg.norm(ref))


@pytest.fixture(scope="module")
def systems(models):
    out = {}
    for case in CASES:
        robot, kind, Ts = case
        sysd = _robot_system(models[robot], kind, Ts)
        Q, R = sysd["G"] @ sysd["Sq"] @ sysd["Sq"].T @ sysd["G"].T, sysd["Sr"] @ sysd["Sr"].T
        sysd["K"], sysd["rho"], sysd["sigma"] = _reference_gain(sysd["Ap"], sysd["Cp"], Q, R)
        out[case] = sysd
    return out


@pytest.fixture(scope="module")
def clib(systems, build):
    """One compiled library with every case's discrete model as an LTI model of the loop."""
    specs = {case: loop_model.lti_model("stop_" + _name(case).replace("-", "_").replace(".", "_"), s["A"], s["B"],
                                        s["C"], "discrete", build / "kalman_stopping")
             for case, s in systems.items()}
    lib = binding.CLibrary(loopbuild.build_library(list(specs.values()), build / "kalman_stopping"))
    return lib, specs


def _settings(spec, s, **kw):
    base = dict(N=2, Nu=1, N0=0, incremental=True, Ts=1.0, Qy=1.0, Qu=1.0, G=s["G"], Sq=s["Sq"], Sr=s["Sr"],
                kalman_sweeps=0, kalman_tol=TOL, kalman_max_iter=MAX_ITER)
    base.update(kw)
    return loop_model.LoopSettings.make(spec, **base)


@pytest.mark.parametrize("robot, kind, Ts", slow_beyond(CASES, DEFAULT, ids=_name))
def test_numpy_and_c_converge_to_the_reference_gain(systems, clib, robot, kind, Ts):
    case = (robot, kind, Ts)
    s = systems[case]
    lib, specs = clib
    n = s["Ap"].shape[0]
    bound = _gain_bound(TOL, s["rho"], s["sigma"], n)
    gain = steady_state(s["Ap"], s["Cp"], s["Sq"], s["Sr"], G=s["G"], tol=TOL, max_iter=MAX_ITER)
    assert gain.converged and gain.change <= TOL
    assert _rel(gain.filter_gain, s["K"]) <= bound
    settings = _settings(specs[case], s)
    loop = binding.CLoop(lib, specs[case], settings)
    twin = ReferenceLoop(specs[case], settings)
    it_c, it_p = loop.stats()["kalman_init_iterations"], twin.kalman_init_iterations
    assert it_p == gain.iterations
    # the change shrinks by r = rho^2 per update and carries a rounding of about 1e-16 / TOL = 1e-4
    # of itself at the stop: the two twins stop at the same update unless the change crosses TOL
    # within that share of a step, and then one update apart (measured: the same on all 18 cases)
    assert abs(it_c - it_p) <= 1
    # both gains are those of one update from S_init (kalman_sweeps = 0)
    assert _rel(loop.filter_gain, s["K"]) <= bound
    assert _rel(twin.kfg, s["K"]) <= bound
    # one update apart at most: they differ by at most the change of one update, TOL, plus rounding
    assert _rel(loop.filter_gain, twin.kfg) <= 2 * TOL
    # the scenario's own settings (tol 1e-9, 10000 updates) converge at create too
    sc = s["scenario"]
    shipped = binding.CLoop(lib, specs[case], _settings(specs[case], s, kalman_tol=sc.kalman_tol,
                                                        kalman_max_iter=sc.kalman_max_iter))
    assert 1 < shipped.stats()["kalman_init_iterations"] < it_c
    assert _rel(shipped.filter_gain, s["K"]) <= _gain_bound(sc.kalman_tol, s["rho"], s["sigma"], n)


def _perturbed_triangularise(delta: float, seed: int):
    rng = np.random.default_rng(seed)
    original = kalman._triangularise

    def perturbed(W):
        R = original(W)
        return R * (1.0 + delta * rng.uniform(-1.0, 1.0, R.shape))
    return perturbed


@pytest.mark.parametrize("delta", [1e-15, 1e-14, 1e-13])
def test_perturbed_kernel_stops_with_the_same_gain(systems, monkeypatch, delta):
    """Every update's triangular factor perturbed by a relative ``delta``: the rule stops, on the
    same gain to the tolerance (the perturbation's share of it grows with delta)."""
    case = ("platform-4rrr", "global", 5e-4)
    s = systems[case]
    clean = steady_state(s["Ap"], s["Cp"], s["Sq"], s["Sr"], G=s["G"], tol=TOL, max_iter=MAX_ITER)
    monkeypatch.setattr(kalman, "_triangularise", _perturbed_triangularise(delta, 3))
    gain = steady_state(s["Ap"], s["Cp"], s["Sq"], s["Sr"], G=s["G"], tol=TOL, max_iter=MAX_ITER)
    assert gain.converged
    # the change shrinks by 7 % per update here (r = 0.93), so a perturbed change crosses TOL a
    # few updates away from the clean one at most
    assert abs(gain.iterations - clean.iterations) <= 3
    n = s["Ap"].shape[0]
    assert _rel(gain.filter_gain, s["K"]) <= _gain_bound(TOL, s["rho"], s["sigma"], n, noise=max(delta, EPS))


def test_factor_creeping_where_the_output_does_not_look_changes_nothing(systems, monkeypatch):
    """A factor that grows without bound in the unobservable directions (the robot's null-space
    voltage), as rounding makes it grow slowly: the gain, and so the stop, do not see it, where the
    factor's relative change stays far above any tolerance."""
    case = ("platform-4rrr", "global", 1e-3)
    s = systems[case]
    T, r, _ = _observable_split(s["Ap"], s["Cp"])
    N = T[:, r:]
    clean = steady_state(s["Ap"], s["Cp"], s["Sq"], s["Sr"], G=s["G"], tol=TOL, max_iter=MAX_ITER)
    original = kalman._combined
    count = [0]
    factor_change = []

    def creeping(A, C, G, Sq, Sr, S):
        Re, Kb, S_next, scale = original(A, C, G, Sq, Sr, S)
        count[0] += 1
        S_next = np.hstack([S_next, 1e-3 * np.sqrt(count[0]) * N])  # covariance + 1e-6 k N N^T
        factor_change.append(np.linalg.norm(S_next @ S_next.T - S @ S.T) / np.linalg.norm(S_next @ S_next.T))
        return Re, Kb, S_next, scale

    monkeypatch.setattr(kalman, "_combined", creeping)
    gain = steady_state(s["Ap"], s["Cp"], s["Sq"], s["Sr"], G=s["G"], tol=TOL, max_iter=MAX_ITER)
    assert gain.converged and abs(gain.iterations - clean.iterations) <= 1
    assert min(factor_change[-10:]) > 1e-4  # what the old rule on the factor would have waited for
    # C A N = 0: the added covariance changes P C^T by rounding only
    assert _rel(gain.filter_gain, clean.filter_gain) <= 2 * TOL


@pytest.mark.slow
def test_fused_multiply_add_build_takes_the_same_gain(systems, clib, build):
    """The compiled loop with -mfma -ffp-contract=fast: every product of the Householder kernel rounds
    differently; the iteration stops one update apart at most, on the same gain to the tolerance."""
    lib, specs = clib
    fma = binding.CLibrary(loopbuild.build_library(list(specs.values()), build / "kalman_stopping_fma",
                                                   extra=["-mfma", "-ffp-contract=fast"]))
    for case in DEFAULT:
        s = systems[case]
        settings = _settings(specs[case], s)
        a, b = binding.CLoop(lib, specs[case], settings), binding.CLoop(fma, specs[case], settings)
        assert abs(a.stats()["kalman_init_iterations"] - b.stats()["kalman_init_iterations"]) <= 1
        assert _rel(b.filter_gain, a.filter_gain) <= 2 * TOL
        assert _rel(b.filter_gain, s["K"]) <= _gain_bound(TOL, s["rho"], s["sigma"], s["Ap"].shape[0])


def test_no_steady_state_is_refused_and_a_short_budget_reported(systems, clib):
    """Negative controls. A model with no steady state (an unseen unstable mode, eigenvalue 1.2,
    reached by the noise through the seen state) is refused before any iteration, by the numpy
    filter and by the loop's settings. A budget too short for the rule is reported as not converged
    by numpy and as GPCGEN_ERR_KALMAN_NOT_CONVERGED by the compiled loop's create, never as a gain."""
    A = np.array([[1.2, 0.5], [0.0, 0.5]])
    C = np.array([[0.0, 1.0]])
    Sq, Sr = np.diag([0.0, 1.0]), np.array([[0.1]])
    with pytest.raises(kalman.KalmanError, match="not detectable"):
        steady_state(A, C, Sq, Sr, tol=TOL)
    lib, specs = clib
    case = ("platform-4rrr", "global", 5e-4)
    s = systems[case]
    short = steady_state(s["Ap"], s["Cp"], s["Sq"], s["Sr"], G=s["G"], tol=TOL, max_iter=50)
    assert not short.converged and short.iterations == 50 and short.change > 1e3 * TOL
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_KALMAN_NOT_CONVERGED"):
        binding.CLoop(lib, specs[case], _settings(specs[case], s, kalman_max_iter=50))
    with pytest.raises(LoopStepError, match="GPCGEN_ERR_KALMAN_NOT_CONVERGED"):
        ReferenceLoop(specs[case], _settings(specs[case], s, kalman_max_iter=50))
