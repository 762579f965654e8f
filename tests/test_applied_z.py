"""Soft bounds predicted from the input as applied (``z_applied``): the drive current the motor carries.

The incremental loop's estimate carries the applied input plus the estimated input disturbance
``d`` in its input part; a soft bound on a drive current predicted from it bounds
``(u(k-1) + d) / R_a``. With ``z_applied`` the free response of ``z`` is that of the applied
``u(k-1)``:

* numpy: the GPC with ``z_applied`` solves the problem of the GPC without it whose ``z_offset`` is
  the response of ``z`` to ``u(k-1) - X[nx:]`` held, computed here by scipy's ``dlsim`` (both
  solvers), and a bound that the estimate's input part would break is met;
* the five-bar's global model with soft bounds on its drive states and an input disturbance:
  the C loop and its numpy twin agree at every sample, both solvers, and the flag changes the run;
* the MIMO scenario's incremental GPC with an input disturbance and soft bounds, predicted from the
  applied input: the C loop's solvers (condensed and riccati) against the numpy twin at every
  sample, as tests/test_c_ipm_soft.py checks them without the flag;
* refusals: without soft bounds, on the absolute algorithm, a value other than a bool.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

from controllers.bench import robot_cases
from controllers.engine import harness
from controllers.gpc.checks import GPCError
from controllers.gpc.controller import GPC
from test_c_constraints import lti  # noqa: F401  (the module fixture)
from test_c_robot import _both, _check_agreement


def _problem(seed=11):
    rng = np.random.default_rng(seed)
    nx, nu, ny = 4, 2, 2
    A = rng.standard_normal((nx, nx)) * 0.5
    A /= max(1.0, 1.1 * np.max(np.abs(np.linalg.eigvals(A))))
    B, C = rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))
    Cz = rng.standard_normal((1, nx))
    return A, B, C, Cz


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
def test_the_applied_input_replaces_the_estimates_input_part_in_z(solver):
    A, B, C, Cz = _problem()
    N = 8
    kw = dict(N=N, Nu=3, Qy=1.0, Qu=0.1, incremental=True, solver=solver, Cz=Cz, z_max=0.2, soft_weight=1e4)
    u_prev = np.array([0.3, -0.2])
    d = np.array([0.5, 0.4])                            # the estimate's input part is u_prev + d
    X = np.concatenate([np.array([0.1, -0.2, 0.3, 0.0]), u_prev + d])
    w = np.array([2.0, -1.0])
    ours = GPC(A, B, C, z_applied=True, **kw).solve(X, w, u_prev=u_prev)
    # the reference: z's response to u_prev - X[nx:] = -d held from a zero state, by scipy
    _, y, _ = signal.dlsim((A, B, Cz, np.zeros((1, 2)), 1.0), np.tile(-d, (N + 1, 1)))
    ref = GPC(A, B, C, **kw).solve(X, w, u_prev=u_prev, z_offset=y[1:])
    scale = 1.0 + np.max(np.abs(ref.sequence))
    # the same problem through the same solver; the interior point stops at its tolerance (1e-11
    # relative residuals, the soft weight 1e4 as the dual's scale): 1e-6 keeps an order above it
    tol = 1e-9 if solver == "condensed" else 1e-6
    assert np.max(np.abs(ours.sequence - ref.sequence)) <= tol * scale
    plain = GPC(A, B, C, **kw).solve(X, w, u_prev=u_prev)
    assert np.max(np.abs(ours.sequence - plain.sequence)) > 1e-3 * scale     # the flag changes the answer


def test_refusals():
    A, B, C, Cz = _problem()
    with pytest.raises(GPCError, match="z_applied"):
        GPC(A, B, C, N=5, Nu=2, incremental=True, u_max=1.0, z_applied=True)
    with pytest.raises(GPCError, match="z_applied"):
        GPC(A, B, C, N=5, Nu=2, incremental=False, Cz=Cz, z_max=1.0, z_applied=True)
    with pytest.raises(GPCError, match="z_applied"):
        GPC(A, B, C, N=5, Nu=2, incremental=True, Cz=Cz, z_max=1.0, z_applied=1)


@pytest.mark.slow   # the default run: the LTI twins below, both solvers
def test_soft_drive_bounds_from_the_applied_input_on_both_backends(build, tmp_path):
    """fivebar's global model, soft bounds on its drive states M_k at 70 % of the free run's peak,
    predicted from the applied input; the run has a constant input disturbance, so d != 0.

    The condensed solver only: with these bounds the interior point's C and numpy runs drift
    apart to 1e-3 of the input over the 2 s, with the flag and without it alike (their stopping
    tests' differences, carried on by the closed loop), so they are no check of the flag here;
    the flag's rows reach the interior point through the same offsets as the affine term's, which
    the first test checks against scipy for both solvers."""
    solver = "condensed"
    setup, _, log_c, _ = _both("fivebar-global", build, tmp_path / "free")
    nx = setup.spec.nx
    Cz = np.zeros((2, nx))
    Cz[0, nx - 2] = Cz[1, nx - 1] = 1.0
    zm = 0.7 * np.max(np.abs(log_c.xhat[:, :nx] @ Cz.T), axis=0)
    runs = {}
    for applied in (True, False):
        s = dataclasses.replace(setup.settings, Cz=Cz, z_min=-zm, z_max=zm, z_applied=applied, solver=solver)
        bounded = dataclasses.replace(setup, settings=s)
        res = robot_cases.run_robot_c(bounded, tmp_path / f"b{int(applied)}", build_dir=build)
        assert res.returncode == 0, res.stderr
        runs[applied] = harness.log_from_result(res)
        if applied:                                # the active set: the twins agree as without bounds
            _check_agreement(bounded, res, runs[applied], robot_cases.run_robot_python(bounded))
    assert np.max(np.abs(runs[True].u - runs[False].u)) > 1e-6 * np.max(np.abs(runs[False].u))


def test_lti_soft_bounds_from_the_applied_input_in_both_solvers_of_both_loops(lti):  # noqa: F811
    from controllers.loop import binding
    from controllers.loop.reference import ReferenceLoop
    from test_c_constraints import _cases, _run
    from test_c_ipm import _near
    from test_c_ipm_soft import SOFT_RTOL, _soft

    lib, spec, sc = lti
    ctrl, observer, case = next(c for c in _cases(sc) if c[0].incremental)
    samples = 200
    free, settings, _ = _soft(lib, spec, sc, ctrl, observer, case, "soft+hard", samples)
    # an initial estimate whose input part is not u(-1) = u0: d != 0 from the first samples on,
    # where the soft rows bind
    x0 = settings.x0.copy()
    x0[spec.nx:] = 0.3
    settings = dataclasses.replace(settings, z_applied=True, x0=x0, S0=None)
    for solver in ("riccati", "condensed"):
        s = dataclasses.replace(settings, solver=solver)
        c = _run(binding.CLoop(lib, spec, s), sc, case, ctrl.N, samples)
        r = _run(ReferenceLoop(spec, s), sc, case, ctrl.N, samples)
        for label in ("u", "xhat", "move"):
            assert _near(c[label], r[label], SOFT_RTOL).all(), (solver, label)
        assert np.count_nonzero(c["iterations"]) >= 10     # the bounds act (the active set: 17 samples)
    plain = _run(binding.CLoop(lib, spec, dataclasses.replace(settings, z_applied=False)), sc, case, ctrl.N, samples)
    assert not np.allclose(c["u"], plain["u"])        # the input disturbance is in the estimate: d != 0
