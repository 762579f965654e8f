"""Bounds on the applied input ``u + v0`` (``u_out_min``, ``u_out_max``): the drives' terminal voltage.

* The step's input interval (controllers.gpc.bounds.offset_bounds) on random intervals and
  offsets: always inside the ``u_out`` interval shifted by ``v0``; the intersection with
  ``[u_min, u_max]`` where they meet; else the one point of the shifted interval nearest
  ``[u_min, u_max]``, found here by a scan of the interval.
* The numpy GPC with ``u_out`` bounds and an offset solves the problem the GPC with the shifted
  input bounds solves (both solvers), so the offset reaches every row.
* The five-bar's global model (its output offset is the back-EMF compensation) in closed loop with
  terminal-voltage bounds that the unconstrained run exceeds: the C loop and its numpy twin agree
  at every sample, and every applied input meets the bounds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.bench import robot_cases
from controllers.engine import harness
from controllers.gpc import bounds as gpc_bounds
from controllers.gpc.controller import GPC
from controllers.gpc.problem import PredictionProblem
from conftest import slow_beyond
from test_c_robot import _both, _check_agreement


def _constraints(nu, u_min, u_max, uo_min, uo_max):
    p = PredictionProblem(nx=1, nu=nu, ny=1, N=3, Nu=2, N0=0, incremental=True, Qy=np.eye(1), Qu=np.eye(nu),
                          solver="condensed")
    return gpc_bounds.Constraints(p, u_min, u_max, None, None, None, None, None, 1.0, 10, uo_min, uo_max)


def test_the_step_interval_is_inside_the_shifted_u_out_interval_and_nearest_the_u_interval():
    rng = np.random.default_rng(3)
    for _ in range(500):
        a, b = np.sort(rng.uniform(-5, 5, 2))
        oa, ob = np.sort(rng.uniform(-5, 5, 2))
        v0 = rng.uniform(-6, 6)
        con = gpc_bounds.offset_bounds(_constraints(1, a, b, oa, ob), np.array([v0]))
        lo, hi = float(con.u_min[0]), float(con.u_max[0])
        assert oa - v0 - 1e-12 <= lo <= hi <= ob - v0 + 1e-12
        if max(a, oa - v0) <= min(b, ob - v0):
            assert (lo, hi) == (max(a, oa - v0), min(b, ob - v0))
        else:                                   # a single point, the nearest to [a, b] on a fine scan
            assert lo == hi
            scan = np.linspace(oa - v0, ob - v0, 2001)
            dist = np.maximum(a - scan, 0.0) + np.maximum(scan - b, 0.0)
            step = (ob - oa) / 2000
            assert abs(lo - scan[np.argmin(dist)]) <= step + 1e-12


def test_without_u_out_bounds_the_constraints_are_kept():
    con = _constraints(2, -1.0, 1.0, None, None)
    assert not con.has_uo and gpc_bounds.offset_bounds(con, np.array([3.0, -3.0])) is con


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
def test_the_offset_reaches_the_solver_as_shifted_input_bounds(solver):
    rng = np.random.default_rng(7)
    nx, nu, ny = 4, 2, 2
    A = rng.standard_normal((nx, nx)) * 0.5
    A /= max(1.0, 1.1 * np.max(np.abs(np.linalg.eigvals(A))))
    B, C = rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))
    X = rng.standard_normal(nx + nu)
    w = np.array([3.0, -2.0])
    kw = dict(N=8, Nu=3, Qy=1.0, Qu=0.1, incremental=True, solver=solver)
    v0 = np.array([0.4, -0.7])
    uo = 0.3
    ours = GPC(A, B, C, u_min=[-0.5, -np.inf], u_max=[0.5, np.inf], u_out_min=-uo, u_out_max=uo, **kw)
    lo, hi = np.maximum([-0.5, -np.inf], -uo - v0), np.minimum([0.5, np.inf], uo - v0)
    shifted = GPC(A, B, C, u_min=lo, u_max=hi, **kw)
    sol = ours.solve(X, w, u_prev=np.zeros(nu), u_offset=v0)
    ref = shifted.solve(X, w, u_prev=np.zeros(nu))
    assert np.any(np.isclose(sol.u, hi) | np.isclose(sol.u, lo))          # a bound is active
    # the same problem through the same solver: rounding of the bounds' sums only
    assert np.max(np.abs(sol.sequence - ref.sequence)) <= 1e-9 * (1.0 + np.max(np.abs(ref.sequence)))
    assert np.all(sol.u + v0 <= uo + 1e-9) and np.all(sol.u + v0 >= -uo - 1e-9)


def test_an_offset_without_u_out_bounds_is_refused():
    from controllers.gpc.checks import GPCError

    gpc = GPC(np.eye(1) * 0.9, np.ones((1, 1)), np.ones((1, 1)), N=3, Nu=1, u_min=-1.0, u_max=1.0)
    with pytest.raises(GPCError, match="u_offset"):
        gpc.solve(np.zeros(1), 1.0, u_offset=[0.1])


@pytest.mark.parametrize("solver", slow_beyond(["condensed", "riccati"], keep=["condensed"]))
def test_terminal_voltage_bounds_on_both_backends(build, tmp_path, solver):
    """The five-bar's global model: the applied input is the terminal voltage u_r + back-EMF."""
    setup, _, log_c, _ = _both("fivebar-global", build, tmp_path / "free")
    v_max = 0.8 * np.max(np.abs(log_c.u), axis=0)        # the free run's applied input exceeds it
    settings = dataclasses.replace(setup.settings, u_out_min=-v_max, u_out_max=v_max, solver=solver)
    bounded = dataclasses.replace(setup, settings=settings)
    res = robot_cases.run_robot_c(bounded, tmp_path / "bounded", build_dir=build)
    assert res.returncode == 0, res.stderr
    log_cb, log_pb = harness.log_from_result(res), robot_cases.run_robot_python(bounded)
    _check_agreement(bounded, res, log_cb, log_pb)
    # log.u is the loop's output u_out = u_r + v0: the terminal voltage, bounded at every sample
    tol = 1e-9 * float(np.max(v_max))
    assert np.all(np.abs(log_cb.u) <= v_max + tol)
    at = np.isclose(np.abs(log_cb.u), v_max, rtol=1e-9, atol=0.0).any(axis=1)
    assert np.count_nonzero(at) >= 20
