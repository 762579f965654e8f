"""The initial covariance factor ``S_init``, made at create and reset, and the steps after it.

* every step, the first included, makes the same combined updates, ``kalman_sweeps`` at most (C
  and the numpy twin);
  the iteration from ``S = 0`` is counted apart (``kalman_init_iterations``);
* a controller created with ``S0`` = the initial factor of another (``gpcgen_initial_factor``)
  gives the same log bit for bit, through ctypes and through the harness on a robot;
* a bad ``S0`` is refused (non-finite, not lower triangular, of the wrong shape);
* ``S_init`` against the DARE and against :func:`controllers.estimation.kalman.steady_state`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from controllers.loop import model as loop_model
from controllers.loop import binding
from controllers.engine import harness
from controllers.loop import build as loopbuild
from controllers.bench import robot_cases
from controllers.estimation.kalman import steady_state
from controllers.loop.reference import ReferenceLoop

#: Kalman tolerance of the designs below.
TOL = 1e-12
#: The C iteration against numpy's on the same model, relative to the largest entry (see the uses).
SAME_RECURSION = 1e-14


def _plant():
    """A stable, lightly damped 3-state discrete model with two inputs and two outputs."""
    rng = np.random.default_rng(11)
    A = rng.normal(size=(3, 3))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.normal(size=(3, 2)), rng.normal(size=(2, 3))


@pytest.fixture(scope="session")
def lti(build):
    A, B, C = _plant()
    spec = loop_model.lti_model("test_init_lti", A, B, C, "discrete", build / "init")
    return binding.CLibrary(loopbuild.build_library([spec], build / "init")), spec


def _settings(spec, **kw):
    rng = np.random.default_rng(5)
    nxp = spec.nx + spec.nu
    base = dict(N=8, Nu=4, N0=1, incremental=True, Ts=1.0, observer="corrector-predictor", Qy=1.0, Qu=0.1,
                G=rng.normal(size=(nxp, 4)), Sq=0.1 * rng.normal(size=(4, 3)), Sr=0.05 * rng.normal(size=(2, 3)),
                kalman_tol=TOL, kalman_max_iter=100_000, kalman_sweeps=1)
    base.update(kw)
    return loop_model.LoopSettings.make(spec, **base)


def _data(k, ny=2, N=8):
    rng = np.random.default_rng(100 + k)
    return rng.normal(size=ny), np.tile(np.sin(0.3 * k + np.arange(ny)), (N, 1))


def _run(loop, steps=20):
    """Inputs, estimates, factors and gains of every step, and the stats."""
    out = []
    for k in range(steps):
        u = loop.step(*_data(k))
        out.append((u, loop.estimate, loop.covariance_factor, loop.filter_gain, loop.stats()))
    return out


@pytest.mark.parametrize("sweeps", [1, 3])
def test_every_step_makes_the_same_sweeps(lti, sweeps):
    lib, spec = lti
    settings = _settings(spec, kalman_sweeps=sweeps)
    loop = binding.CLoop(lib, spec, settings)
    init = loop.stats()["kalman_init_iterations"]
    assert init > sweeps  # the iteration from S = 0 runs at create
    # the sweeps stop early once an update meets kalman_tol, a test on the gains of two updates of
    # the same call: from the converged S_init of an LTI model that is the second of them, at
    # create and at every step alike: two updates where two or more are allowed, one where one is
    expected = min(sweeps, 2)
    assert loop.stats()["kalman_iterations"] == expected and loop.stats()["steps"] == 0
    for *_, stats in _run(loop, 10):
        assert stats["kalman_iterations"] == expected
        assert stats["kalman_init_iterations"] == init
    twin = ReferenceLoop(spec, settings)
    assert twin.kalman_init_iterations == init  # the same iteration, stopped at the same update
    assert twin.kalman_iterations == expected
    for k in range(10):
        twin.step(*_data(k))
        assert twin.kalman_iterations == expected


@pytest.mark.parametrize("sweeps", [0, 1, 3])
def test_given_initial_factor_is_bit_identical(lti, sweeps):
    """S0 = gpcgen_initial_factor of a controller that iterated at create: the same numbers, bit
    for bit, at every step and after a reset (which iterates again in one, copies S0 in the other)."""
    lib, spec = lti
    settings = _settings(spec, kalman_sweeps=sweeps)
    a = binding.CLoop(lib, spec, settings)
    S_init = a.initial_factor
    np.testing.assert_array_equal(np.triu(S_init, 1), 0.0)
    b = binding.CLoop(lib, spec, dataclasses.replace(settings, S0=S_init))
    np.testing.assert_array_equal(b.initial_factor, S_init)
    assert b.stats()["kalman_init_iterations"] == 0
    np.testing.assert_array_equal(a.filter_gain, b.filter_gain)
    np.testing.assert_array_equal(a.covariance_factor, b.covariance_factor)
    for ra, rb in zip(_run(a), _run(b)):
        for xa, xb in zip(ra[:4], rb[:4]):
            np.testing.assert_array_equal(xa, xb)
        assert ra[4]["kalman_iterations"] == rb[4]["kalman_iterations"] == min(sweeps, 2)
    a.reset(settings.x0, settings.u0)
    b.reset(settings.x0, settings.u0)
    np.testing.assert_array_equal(a.initial_factor, S_init)
    np.testing.assert_array_equal(b.initial_factor, S_init)
    for ra, rb in zip(_run(a, 5), _run(b, 5)):
        np.testing.assert_array_equal(ra[0], rb[0])


def test_numpy_twin_takes_the_same_initial_factor(lti):
    """The twin's S_init is the C loop's to rounding; given the C loop's S_init as S0, the twin
    starts from it exactly."""
    lib, spec = lti
    settings = _settings(spec)
    c = binding.CLoop(lib, spec, settings)
    twin = ReferenceLoop(spec, settings)
    S = c.initial_factor
    # the same recursion in both, stopped at the same update (test above): they differ by the
    # rounding of the QRs, a few eps per update, which the contraction of the recursion keeps
    # from growing; measured 3e-16 of the largest entry, SAME_RECURSION is 30 times that
    np.testing.assert_allclose(twin.initial_factor @ twin.initial_factor.T, S @ S.T, rtol=0,
                               atol=SAME_RECURSION * np.abs(S @ S.T).max())
    given = ReferenceLoop(spec, dataclasses.replace(settings, S0=S))
    np.testing.assert_array_equal(given.initial_factor, S)
    assert given.kalman_init_iterations == 0


def test_initial_factor_is_the_steady_state(lti):
    """S_init S_init^T against the filtered covariance of the DARE, and S_init against the numpy
    steady state of :func:`controllers.estimation.kalman.steady_state` on the same prediction model."""
    lib, spec = lti
    settings = _settings(spec)
    loop = binding.CLoop(lib, spec, settings)
    S = loop.initial_factor
    A, B, _ = loop.model_matrices()
    nx, nu = spec.nx, spec.nu
    Ap = np.block([[A, B], [np.zeros((nu, nx)), np.eye(nu)]])  # eq 5
    Cp = np.hstack([spec.C, np.zeros((spec.ny, nu))])
    G, Sq, Sr = settings.G, settings.Sq, settings.Sr
    Q, R = G @ Sq @ Sq.T @ G.T, Sr @ Sr.T
    P = scipy.linalg.solve_discrete_are(Ap.T, Cp.T, Q, R)
    Sigma = P - P @ Cp.T @ np.linalg.solve(Cp @ P @ Cp.T + R, Cp @ P)
    # the iteration stops when the gain changes by <= tol relative; the error left is about
    # tol rho^2 / (1 - rho^2) relative (controllers.estimation.kalman.steady_state), rho the spectral radius of the estimator's
    # closed loop (0.47 here), doubled from S to S S^T, and at least tol; times 10 for the DARE
    # solver's own rounding: 2e-11, where 1.6e-13 is measured
    rho = np.max(np.abs(np.linalg.eigvals(Ap - Ap @ loop.filter_gain @ Cp)))
    bound = 10 * 2 * TOL * max(rho**2 / (1 - rho**2), 1.0)
    np.testing.assert_allclose(S @ S.T, Sigma, rtol=0, atol=bound * np.abs(Sigma).max())
    ref = steady_state(Ap, Cp, Sq, Sr, G=G, tol=TOL, max_iter=100_000)
    assert ref.converged and ref.iterations == loop.stats()["kalman_init_iterations"]
    # the same recursion as the C loop's, rounding apart (measured 8.5e-16, as in the twin test)
    np.testing.assert_allclose(S, ref.S, rtol=0, atol=SAME_RECURSION * np.abs(ref.S).max())


def test_bad_initial_factor_is_refused(lti):
    lib, spec = lti
    settings = _settings(spec)
    nxp = spec.nx + spec.nu
    S = binding.CLoop(lib, spec, settings).initial_factor
    upper = S.copy()
    upper[0, 2] = 1e-3
    nan = S.copy()
    nan[3, 1] = np.nan
    for bad, text in ((upper, "lower-triangular"), (nan, "finite"), (S[:-1, :-1], r"shape \(5, 5\)")):
        with pytest.raises(loop_model.LoopError, match=f"^S0: .*{text}"):
            loop_model.LoopSettings.make(spec, **{**_kw(settings), "S0": bad})
    # the C checks of gpcgen_create, without the Python ones
    for bad in (upper, nan):
        with pytest.raises(loop_model.LoopError, match="gpcgen_create: .*GPCGEN_ERR_SETTINGS"):
            binding.CLoop(lib, spec, settings, settings_override={"S0": bad})
    assert nxp == 5


def _kw(settings):
    return dict(N=settings.N, Nu=settings.Nu, N0=settings.N0, incremental=settings.incremental, Ts=settings.Ts,
                observer=settings.observer, Qy=settings.Qy, Qu=settings.Qu, G=settings.G, Sq=settings.Sq,
                Sr=settings.Sr)


def test_robot_harness_log_is_bit_identical_with_the_initial_factor(build, tmp_path):
    """The five-bar robot in the harness (0.3 s at 1 kHz): started from S0 = the initial factor a
    ctypes controller of the same design computed at create, the log equals the run that iterates
    at create, bit for bit; every step's Kalman work is the same sweeps."""
    case = dataclasses.replace(robot_cases.ROBOT_CASES["fivebar-mechanical"], duration=0.3)
    setup = robot_cases.robot_setup(case, build)
    lib = binding.CLibrary(loopbuild.build_library([setup.spec], build))
    loop = binding.CLoop(lib, setup.spec, setup.settings)
    assert loop.stats()["kalman_init_iterations"] > case.kalman_sweeps
    first = robot_cases.run_robot_c(setup, tmp_path / "iterate", build_dir=build)
    given = dataclasses.replace(setup, settings=dataclasses.replace(setup.settings, S0=loop.initial_factor))
    second = robot_cases.run_robot_c(given, tmp_path / "given", build_dir=build)
    assert first.returncode == 0 and second.returncode == 0, (first.stderr, second.stderr)
    assert first.columns == second.columns
    np.testing.assert_array_equal(first.table, second.table)
    cfg = harness.harness_config(given.spec, given.settings, samples=3, W=setup.W[: 3 + setup.settings.N],
                                 preview=True, plant_x0=setup.X0, plant_C=setup.spec.C)
    np.testing.assert_array_equal(cfg["S0"], loop.initial_factor)
    y = setup.spec.C @ setup.X0
    for k in range(5):  # one sweep, never stopped early: every step, the first included, makes it
        loop.step(y, np.tile(setup.W[k + 1], (setup.settings.N, 1)))
        assert loop.stats()["kalman_iterations"] == case.kalman_sweeps == 1
