"""The closed-loop engine (controllers.engine) and the offset behaviour of paper 000 on the scenarios.

References: ``scipy.linalg.expm`` for the zero-order hold, and a closed loop written out here
from the equations (prediction matrices element by element, the move by ``numpy.linalg.lstsq``,
the gain from ``scipy.linalg.solve_discrete_are``, the observer from eqs 28-30).
"""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest
import scipy.linalg

from controllers.gpc.controller import GPC
from controllers.engine.control import ObservedGPC, kalman_design, make_observer
from controllers.engine.plants import LTIPlant, SimulationError, StepDisturbance, discretise_system
from controllers.engine.simulate import simulate
from controllers.experiments.lti import run_scenario
from controllers.experiments.lti_scenario import load_scenario, parse_scenario
from controllers.experiments.scenario_file import SCENARIO_DIR

RTOL_ZOH = 1e-12  # ZOH against scipy's expm
ATOL_ZOH = 1e-14
# A whole closed-loop run against the loop written out here (with scipy's DARE gain, where the run
# uses the square-root iteration stopped at 1e-13), normwise over the run. Measured: 7e-15 (y) and
# 2e-14 (u) with absolute inputs, 9e-14 (y) and 6.9e-13 (u) with increments, whose integrating state
# carries the gain's last digits further; each tolerance within two orders of its formulation's largest.
RTOL_LOOP = {False: 1e-12, True: 3e-11}  # keyed by `incremental`
OFFSET_FREE = 1e-9  # steady-state error of the incremental loop ("zero to rounding")
CLEARLY_NONZERO = 1e-3  # steady-state error of the absolute loop under d = -0.5


def close(x, ref, rtol, atol) -> bool:
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    return float(np.linalg.norm(x - ref)) <= atol + rtol * float(np.linalg.norm(ref))


def _scipy_zoh(Ac, Bc, Ts):
    nx, nu = Bc.shape
    E = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((nu, nx + nu))]]) * Ts)
    return E[:nx, :nx], E[:nx, nx:]


# ---------------------------------------------------------------------------------------------
# components
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_zoh_matches_scipy_expm(seed):
    rng = np.random.default_rng(seed)
    Ac = rng.normal(size=(5, 5)) * 3.0
    Bc = rng.normal(size=(5, 2))
    C = rng.normal(size=(1, 5))
    for Ts in (0.001, 0.1, 2.0):
        A, B, C2 = discretise_system("continuous", Ac, Bc, C, Ts)
        A_ref, B_ref = _scipy_zoh(Ac, Bc, Ts)
        assert close(A, A_ref, RTOL_ZOH, ATOL_ZOH) and close(B, B_ref, RTOL_ZOH, ATOL_ZOH)
        assert np.array_equal(C2, C)
    A, B, _ = discretise_system("discrete", Ac, Bc, C, 0.1)
    assert np.array_equal(A, Ac) and np.array_equal(B, Bc)
    with pytest.raises(SimulationError, match="^form:"):
        discretise_system("laplace", Ac, Bc, C, 0.1)


def test_plant_disturbances_and_timing():
    A, B, C = np.array([[0.5]]), np.array([[1.0]]), np.array([[2.0]])
    plant = LTIPlant(A, B, C, Ts=0.5, x0=[1.0], disturbances=[
        StepDisturbance("input", 1.0, np.array([0.25])), StepDisturbance("output", 1.5, np.array([-3.0]))])
    ys = [plant.step(None)]
    for k in range(1, 6):
        ys.append(plant.step([1.0]))
    # written out: x(k+1) = 0.5 x(k) + u + d_u(k), d_u = 0.25 from t = 1.0 (k = 2); y = 2 x + d_y, d_y from k = 3
    x, expected = 1.0, []
    for k in range(6):
        expected.append(2.0 * x + (-3.0 if k >= 3 else 0.0))
        x = 0.5 * x + 1.0 + (0.25 if k >= 2 else 0.0)
    assert np.allclose(np.ravel(ys), expected, rtol=0, atol=1e-15)
    with pytest.raises(SimulationError, match="^u:"):
        plant.step(None)
    with pytest.raises(SimulationError, match="^u:"):
        LTIPlant(A, B, C, 0.1).step([1.0])


def test_plant_noise_is_seeded():
    A, B, C = np.eye(2) * 0.9, np.ones((2, 1)), np.eye(2)
    runs = []
    for seed in (7, 7, 8):
        plant = LTIPlant(A, B, C, 0.1, measurement_noise=[0.1, 0.0], seed=seed)
        ys = [plant.step(None)] + [plant.step([0.0]) for _ in range(4000)]
        runs.append(np.array(ys))
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])
    assert np.all(runs[0][:, 1] == 0.0)  # no noise on the second output, zero state
    # 4001 samples of N(0, 0.1^2): the sample std is within 5 % of 0.1 (seeded, so deterministic)
    assert abs(np.std(runs[0][:, 0]) - 0.1) < 0.005


def test_log_csv_columns(tmp_path):
    sc = load_scenario(SCENARIO_DIR / "mimo-offset.toml")
    res = run_scenario(sc)
    log = res.runs[-1].log  # incremental: xhat has nx + nu = 6 entries
    assert log.columns() == ["t", "w0", "w1", "y0", "y1", "u0", "u1", "du0", "du1"] + [f"xhat{i}" for i in range(6)]
    path = log.write_csv(tmp_path / "run.csv")
    data = np.genfromtxt(path, delimiter=",", names=True)
    assert list(data.dtype.names) == log.columns()
    assert np.array_equal(data["y1"], log.y[:, 1])  # %.17g round-trips exactly
    assert np.array_equal(data["du0"], log.du[:, 0])


# ---------------------------------------------------------------------------------------------
# the whole loop against the loop written out from the equations
# ---------------------------------------------------------------------------------------------


def _reference_loop(Ap, Bp, Cp, A, B, C, N, Nu, N0, lam, incremental, structure, Sq, Sr, d_in, t_d, w, n):
    """Closed loop from the equations, independent of controllers.*: returns y, u (n samples)."""
    nx, nu = B.shape
    ny = C.shape[0]
    if incremental:  # eq 5
        Am = np.block([[A, B], [np.zeros((nu, nx)), np.eye(nu)]])
        Bm = np.vstack([B, np.eye(nu)])
        Cm = np.hstack([C, np.zeros((ny, nu))])
    else:
        Am, Bm, Cm = A, B, C
    nm = Am.shape[0]
    # prediction matrices element by element (eq 8), over the decision variable
    F = np.vstack([Cm @ np.linalg.matrix_power(Am, i + 1) for i in range(N)])
    G = np.zeros((N * ny, Nu * nu))
    for i in range(N):  # output step k+1+i
        for j in range(N):  # input step k+j
            if j > i:
                continue
            H = Cm @ np.linalg.matrix_power(Am, i - j) @ Bm
            col = min(j, Nu - 1) if not incremental else j
            if incremental and j >= Nu:
                continue  # increments after the control horizon are zero
            G[i * ny:(i + 1) * ny, col * nu:(col + 1) * nu] += H  # absolute: u held after Nu
    rows = slice(N0 * ny, N * ny)
    M = np.vstack([G[rows], lam * np.eye(Nu * nu)])
    # Kalman gain from scipy's DARE
    Qw, Rv = Sq @ Sq.T, Sr @ Sr.T
    P = scipy.linalg.solve_discrete_are(Am.T, Cm.T, Qw, Rv)
    K = np.linalg.solve(Cm @ P @ Cm.T + Rv, Cm @ P).T

    x = np.zeros(Ap.shape[0])
    x_prior = np.zeros(nm)
    u_prev = np.zeros(nu)
    ys, us = [], []
    for k in range(n):
        y = Cp @ x
        e = y - Cm @ x_prior
        x_filt = x_prior + K @ e  # eq 29
        xc = x_prior if structure == "predictor" else x_filt  # eq 28 uses X(k|k-1)
        f = F @ xc
        wk = w[k + 1:k + 1 + N].reshape(-1)
        z = np.linalg.lstsq(M, np.concatenate([(wk - f)[rows], np.zeros(Nu * nu)]), rcond=None)[0]
        move = z[:nu]
        u = u_prev + move if incremental else move
        v = move  # observer input
        if structure == "predictor":
            x_prior = Am @ x_prior + (Am @ K) @ e + Bm @ v  # eq 28
        else:
            x_prior = Am @ x_filt + Bm @ v  # eq 30
        ys.append(y)
        us.append(u)
        x = Ap @ x + Bp @ (u + (d_in if k * 0.1 >= t_d - 1e-12 else 0.0))
        u_prev = u
    return np.array(ys), np.array(us)


@pytest.mark.parametrize("incremental", [False, True])
@pytest.mark.parametrize("structure", ["predictor", "corrector-predictor"])
def test_loop_matches_equations(incremental, structure):
    Ts, n = 0.1, 150
    Ac = np.array([[0.0, 1.0], [-1.0, -2.0]])
    Bc = np.array([[0.0], [1.0]])
    C = np.array([[1.0, 0.0]])
    A, B = _scipy_zoh(Ac, Bc, Ts)
    # plant/model mismatch: the plant is 20 % faster with 10 % more gain
    Ap, Bp = _scipy_zoh(np.array([[0.0, 1.0], [-1.44, -2.4]]), np.array([[0.0], [1.584]]), Ts)
    N, Nu, N0, lam = (10, 9, 1, 0.05) if incremental else (10, 10, 0, 0.05)
    sx, su, sr = 0.02, 0.2, 0.05
    Sq = np.diag([sx, sx, su]) if incremental else np.diag([sx, sx])
    Sr = np.array([[sr]])
    w = np.array([[0.0] if k < 10 else [1.0] for k in range(n + N)])
    d_in, t_d = -0.5, 8.0

    y_ref, u_ref = _reference_loop(Ap, Bp, C, A, B, C, N, Nu, N0, lam, incremental, structure, Sq, Sr,
                                   d_in, t_d, w, n)

    gpc = GPC(A, B, C, N=N, Nu=Nu, N0=N0, Qy=1.0, Qu=lam, incremental=incremental)
    gain = kalman_design(gpc, [sx, sx], [su], [sr], tol=1e-13, max_iter=10_000)
    plant = LTIPlant(Ap, Bp, C, Ts, disturbances=[StepDisturbance("input", t_d, np.array([d_in]))])
    log = simulate(plant, ObservedGPC(gpc, structure, gain), w, n)

    rtol = RTOL_LOOP[incremental]
    assert close(log.y, y_ref, rtol, 0.0), np.linalg.norm(log.y - y_ref) / np.linalg.norm(y_ref)
    assert close(log.u, u_ref, rtol, 0.0), np.linalg.norm(log.u - u_ref) / np.linalg.norm(u_ref)
    # u(k) - u(k-1) recomputed from the log differs from the logged move by one rounding of u
    eps = np.finfo(float).eps
    assert np.allclose(log.du, np.diff(np.vstack([[0.0], log.u]), axis=0), rtol=0, atol=2 * eps * np.abs(log.u).max())


def test_simulate_argument_errors():
    A, B, C = np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]])
    gpc = GPC(A, B, C, N=3, Nu=3)
    gain = kalman_design(gpc, [0.1], [0.0], [0.1], 1e-12, 1000)
    with pytest.raises(SimulationError, match="^samples:"):
        simulate(LTIPlant(A, B, C, 0.1), ObservedGPC(gpc, "predictor", gain), np.zeros((8, 1)), 0)
    with pytest.raises(SimulationError, match="^reference:"):
        simulate(LTIPlant(A, B, C, 0.1), ObservedGPC(gpc, "predictor", gain), np.zeros((4, 1)), 5)
    with pytest.raises(SimulationError, match="^structure:"):
        make_observer("luenberger", A, B, C, gain, [0.0])


# ---------------------------------------------------------------------------------------------
# paper 000: offset behaviour on the shipped scenarios
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def siso():
    return run_scenario(load_scenario(SCENARIO_DIR / "siso-offset.toml"))


@pytest.fixture(scope="module")
def mimo():
    return run_scenario(load_scenario(SCENARIO_DIR / "mimo-offset.toml"))


def _final_error(run) -> float:
    return float(np.max(np.abs(run.log.w[-1] - run.log.y[-1])))


def test_siso_scenario_settings_are_the_papers():
    sc = load_scenario(SCENARIO_DIR / "siso-offset.toml")
    assert sc.Ts == 0.1
    ab, inc = sc.controllers
    assert (ab.algorithm, ab.N, ab.N0, ab.Nu, ab.lam) == ("absolute", 10, 0, 10, 0.01)  # Fig 3
    assert (inc.algorithm, inc.N, inc.N0, inc.Nu, inc.lam) == ("incremental", 10, 1, 9, 0.01)  # Fig 4
    assert {d.at for case in sc.cases for d in case.disturbances} == {"input", "output"}
    assert all(d.value.tolist() == [-0.5] for case in sc.cases for d in case.disturbances)
    assert set(sc.kalman.observers) == {"predictor", "corrector-predictor"}


@pytest.mark.parametrize("case", ["input", "output"])
def test_siso_incremental_is_offset_free(siso, case):
    runs = [r for r in siso.runs if r.algorithm == "incremental" and r.case == case]
    assert len(runs) == 2
    for r in runs:
        assert _final_error(r) < OFFSET_FREE, (r.name, _final_error(r))
        # the settled input cancels d = -0.5: u = w - d / DC gain = 1 + 0.5 (DC gain of eq 31 is 1)
        assert abs(r.log.u[-1, 0] - 1.5) < OFFSET_FREE
        # settled, not passing through zero: the last second is flat
        assert np.max(np.abs(r.log.y[-10:] - r.log.y[-1])) < OFFSET_FREE


@pytest.mark.parametrize("case", ["input", "output"])
def test_siso_absolute_keeps_an_offset(siso, case):
    for r in (r for r in siso.runs if r.algorithm == "absolute" and r.case == case):
        assert _final_error(r) > CLEARLY_NONZERO, (r.name, _final_error(r))
        assert np.max(np.abs(r.log.y[-10:] - r.log.y[-1])) < 1e-9  # a steady state, not a transient
        # lambda > 0 on the absolute input: an offset even before the disturbance
        assert abs(r.metrics["error_before_disturbance"][0]) > 1e-5


def test_output_settled_before_the_disturbance(siso):
    for r in siso.runs:
        assert r.metrics["output_movement_before_disturbance"] < 1e-6, r.name


def test_observer_structures_reach_the_same_steady_state(siso, mimo):
    """Incremental: identical steady states (innovation -> 0). Absolute: they differ, and must.

    In the absolute loop the disturbance is not in the model, the innovation stays non-zero, and
    the corrector-predictor's X(k|k) = X(k|k-1) + kfg e differs from the predictor's X(k|k-1) in
    steady state, so the two loops settle at different inputs.
    """
    for res in (siso, mimo):
        by = {(r.controller, r.case, r.observer): r for r in res.runs}
        for (ctrl, case, obs), r in by.items():
            if obs != "predictor":
                continue
            other = by[(ctrl, case, "corrector-predictor")]
            dy = float(np.max(np.abs(r.log.y[-1] - other.log.y[-1])))
            du = float(np.max(np.abs(r.log.u[-1] - other.log.u[-1])))
            if r.algorithm == "incremental":
                assert dy < OFFSET_FREE and du < OFFSET_FREE, (ctrl, case, dy, du)
            else:
                assert dy > CLEARLY_NONZERO * 0.1, (ctrl, case, dy)


def test_mimo_incremental_is_offset_free(mimo):
    for r in mimo.runs:
        err = _final_error(r)
        if r.algorithm == "incremental":
            assert err < OFFSET_FREE, (r.name, err)
            # u settles where it cancels the input disturbance: DC gain (u + d) = w
            sc = mimo.scenario
            A, B, C = discretise_system("continuous", sc.plant.system.A, sc.plant.system.B, sc.plant.system.C, sc.Ts)
            K = C @ np.linalg.solve(np.eye(4) - A, B)
            d = sc.cases[0].disturbances[0].value
            assert close(r.log.u[-1], np.linalg.solve(K, r.log.w[-1]) - d, 1e-9, 1e-9)
        else:
            assert err > CLEARLY_NONZERO, (r.name, err)


def test_mismatch_and_noise_scenario():
    """The incremental loop stays offset-free with a wrong model; noise is reproducible per seed."""
    base = tomllib.loads((SCENARIO_DIR / "siso-offset.toml").read_text())
    data = copy.deepcopy(base)
    data["model"] = {"form": "continuous", "A": [[0.0, 1.0], [-1.2, -2.5]], "B": [[0.0], [1.3]], "C": [[1.0, 0.0]]}
    data["case"] = [data["case"][0]]
    res = run_scenario(parse_scenario(data))
    for r in res.runs:
        if r.algorithm == "incremental":
            assert _final_error(r) < OFFSET_FREE, r.name
        else:
            assert _final_error(r) > CLEARLY_NONZERO, r.name

    noisy = copy.deepcopy(data)
    noisy["plant"]["measurement_noise"] = 0.01
    noisy["plant"]["seed"] = 3
    a = run_scenario(parse_scenario(noisy))
    b = run_scenario(parse_scenario(noisy))
    noisy["plant"]["seed"] = 4
    c = run_scenario(parse_scenario(noisy))
    assert all(np.array_equal(x.log.y, y.log.y) for x, y in zip(a.runs, b.runs))
    assert not np.array_equal(a.runs[0].log.y, c.runs[0].log.y)
    # with noise the incremental loop's mean error over the last 10 s is small against the noise
    for r in a.runs:
        if r.algorithm == "incremental":
            assert abs(np.mean(r.log.w[-100:] - r.log.y[-100:])) < 0.01
