"""The interior-point method (controllers.gpc.ipm, bounds with ``solver="riccati"``) against references.

References: the dense QP of tests/test_gpc_constraints.py (built there by superposition of
simulations, no code of the controller) solved by quadprog, and the dual active-set method of
the condensed controller (:mod:`controllers.gpc.qp`, another algorithm); the KKT conditions are checked
with the multipliers the interior-point method reports, on the reference's matrices.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.gpc.controller import GPC
from test_gpc_constraints import Reference, _problem, _soft_problem, _soft_reference, _solve_qp
from test_riccati import robot_model
from conftest import slow_beyond

# Agreement of the three solutions: the interior-point iteration stops at scaled residuals of
# ipm.TOL = 1e-11 (or at its stall level 1e-8); the measured differences to quadprog and to the
# active set are at most 9e-10 relative (200 random draws of the problems below, Hessian condition
# numbers below 1e5) and 1.4e-9 on the soft-bound problems, so 4e-8 is within two orders of them
# and inside the 1e-7 that the issue asks for
RTOL_SOL = 4e-8
# KKT residuals of the interior-point solution on the reference's matrices, relative to the
# magnitude of the terms that cancel: measured at most 6.5e-11 (stationarity), 9.5e-12 (primal)
# and 2.6e-11 (complementarity, |mu gap| against 1 + J) on the same draws; 3e-9 is within two orders
RTOL_KKT = 3e-9


def _kkt(ref, x, mu_u, mu_du, bounds, Nu):
    """Stationarity, primal violation and complementarity, each relative to its terms' magnitude."""
    gJ = ref.grad(x)
    station = gJ + ref.U.T @ mu_u + ref.D.T @ mu_du
    scale = (np.linalg.norm(ref.hessian() @ x) + np.linalg.norm(ref.grad(np.zeros(ref.n)))
             + np.linalg.norm(ref.U.T @ mu_u) + np.linalg.norm(ref.D.T @ mu_du))
    res = {"stationarity": np.linalg.norm(station) / scale, "primal": 0.0, "complementarity": 0.0}
    for M, off, mu, lo, hi in ((ref.U, ref.u0, mu_u, bounds["u_min"], bounds["u_max"]),
                               (ref.D, ref.d0, mu_du, bounds["du_min"], bounds["du_max"])):
        val = M @ x + off
        lo, hi = np.tile(lo, Nu), np.tile(hi, Nu)
        mag = np.abs(M) @ np.abs(x) + np.abs(off) + np.where(np.isfinite(lo), np.abs(lo), 0) + np.where(
            np.isfinite(hi), np.abs(hi), 0)
        viol = np.maximum(np.maximum(lo - val, val - hi), 0.0) / np.maximum(mag, 1e-300)
        res["primal"] = max(res["primal"], float(np.max(viol, initial=0.0)))
        assert np.all((mu <= 0) | np.isfinite(hi)) and np.all((mu >= 0) | np.isfinite(lo))
        gap = np.where(mu > 0, hi - val, np.where(mu < 0, val - lo, 0.0))
        res["complementarity"] = max(res["complementarity"],
                                     float(np.max(np.abs(mu * gap), initial=0.0)) / (1.0 + ref.J(x)))
    return res


@pytest.mark.parametrize("seed", range(40))
def test_random_problems_match_active_set_quadprog_and_kkt(seed):
    p = _problem(seed)
    A, B, C, kw, X, w = p["A"], p["B"], p["C"], p["kw"], p["X"], p["w"]
    b = p["bounds"]
    has_rate = np.any(np.isfinite(b["du_min"])) or np.any(np.isfinite(b["du_max"]))
    u_prev = p["u_prev"] if kw["incremental"] or has_rate else None
    sol = GPC(A, B, C, **kw, **b, solver="riccati").solve(X, w, u_prev=u_prev)
    act = GPC(A, B, C, **kw, **b).solve(X, w, u_prev=u_prev)
    assert sol.status == act.status == "optimal"
    ref = Reference(A, B, C, kw["N"], kw["Nu"], kw["N0"], kw["Qy"], kw["Qu"], kw["incremental"], X, w, p["u_prev"])
    Ci, bi = ref.hard_rows(**b)
    x_ref, _ = _solve_qp(ref.hessian(), ref.grad(np.zeros(ref.n)), Ci, bi)
    x = sol.sequence.ravel()
    scale = np.linalg.norm(x_ref)
    assert np.linalg.norm(x - x_ref) <= RTOL_SOL * scale
    assert np.linalg.norm(x - act.sequence.ravel()) <= RTOL_SOL * scale
    if sol.multipliers is None:
        return
    res = _kkt(ref, x, sol.multipliers.u.ravel(), sol.multipliers.du.ravel(), b, kw["Nu"])
    assert max(res.values()) <= RTOL_KKT, res
    np.testing.assert_allclose(sol.cost, ref.J(x), rtol=1e-12)
    # the reported active set is the active set's (strict complementarity on these draws)
    np.testing.assert_array_equal(sol.active.u, act.active.u)
    np.testing.assert_array_equal(sol.active.du, act.active.du)


def test_random_problems_bind():
    binding = 0
    for seed in range(40):
        p = _problem(seed)
        b = p["bounds"]
        has_rate = np.any(np.isfinite(b["du_min"])) or np.any(np.isfinite(b["du_max"]))
        u_prev = p["u_prev"] if p["kw"]["incremental"] or has_rate else None
        sol = GPC(p["A"], p["B"], p["C"], **p["kw"], **b, solver="riccati").solve(p["X"], p["w"], u_prev=u_prev)
        binding += sol.iterations > 0 and np.count_nonzero(sol.active.u) + np.count_nonzero(sol.active.du) > 0
    assert binding >= 30


@pytest.mark.parametrize("seed", range(4))
def test_soft_bounds_match_the_independent_soft_qp(seed):
    A, B, C, Cz, kw, X, w, z_min, z_max = _soft_problem(seed)
    ub = (np.full(2, -10.0), np.full(2, 10.0), np.full(2, -np.inf), np.full(2, np.inf))
    ref = Reference(A, B, C, kw["N"], kw["Nu"], kw["N0"], np.eye(2), 0.3 * np.eye(2), kw["incremental"], X, w, None, Cz)
    largest = 0.0
    for weight in (1e-1, 1e1, 1e3):
        opts = dict(u_min=ub[0], u_max=ub[1], Cz=Cz, z_min=z_min, z_max=z_max, soft_weight=weight)
        sol = GPC(A, B, C, **kw, **opts, solver="riccati").solve(X, w)
        act = GPC(A, B, C, **kw, **opts).solve(X, w)
        assert sol.status == "optimal" and sol.iterations > 0
        x_ref, s_ref = _soft_reference(ref, z_min, z_max, np.full(2, weight), ub)
        scale = max(np.linalg.norm(x_ref), 1e-3)
        assert np.linalg.norm(sol.sequence.ravel() - x_ref) <= RTOL_SOL * scale
        assert np.linalg.norm(sol.sequence.ravel() - act.sequence.ravel()) <= RTOL_SOL * scale
        np.testing.assert_allclose(sol.slack, s_ref, rtol=0, atol=RTOL_SOL * max(np.max(np.abs(s_ref)), 1e-3))
        largest = max(largest, np.max(sol.slack))
    assert largest > 1e-4  # the soft bounds do bind (at the low weights; the high one may be exact)


@pytest.mark.parametrize("N, Nu", slow_beyond([(20, 19), (60, 59)], keep=[(20, 19)], ids=lambda v: f"{v[0]}-{v[1]}"))
def test_robot_matches_active_set_and_quadprog(models, N, Nu):
    # platform-4rrr global model at home, the bench's design, a 5 mm step under |du| <= 2 V,
    # |u| <= 6 V and a soft bound on x that the free step would cross
    model = models["platform-4rrr"]
    A, B, C = robot_model(model, "global")
    nu = B.shape[1]
    kw = dict(N=N, Nu=Nu, N0=1, Qy=1e3, Qu=1e-2, incremental=True)
    X = np.concatenate([model.home, np.zeros(A.shape[0] - model.dof), np.zeros(nu)])
    w = model.home + np.array([0.005, 0.005, 0.0])
    bounds = dict(u_min=-6.0, u_max=6.0, du_min=-2.0, du_max=2.0)
    sol = GPC(A, B, C, **kw, **bounds, solver="riccati").solve(X, w, u_prev=np.zeros(nu))
    # the active set needs many iterations here (measured 578 at N = 20, 2550 at N = 60, against
    # 11 and 12 of the interior-point method): its cap is raised for the comparison
    act = GPC(A, B, C, **kw, **bounds, max_iter=20000).solve(X, w, u_prev=np.zeros(nu))
    assert sol.status == act.status == "optimal" and act.iterations > 100 and sol.iterations < 30
    ref = Reference(A, B, C, N, Nu, 1, 1e3 * np.eye(3), 1e-2 * np.eye(nu), True, X, w, np.zeros(nu))
    Ci, bi = ref.hard_rows(**{k: np.full(nu, v) for k, v in bounds.items()})
    x_ref, _ = _solve_qp(ref.hessian(), ref.grad(np.zeros(ref.n)), Ci, bi)
    x = sol.sequence.ravel()
    assert np.linalg.norm(x - x_ref) <= RTOL_SOL * np.linalg.norm(x_ref)
    assert np.linalg.norm(x - act.sequence.ravel()) <= RTOL_SOL * np.linalg.norm(x_ref)
    res = _kkt(ref, x, sol.multipliers.u.ravel(), sol.multipliers.du.ravel(),
               {k: np.full(nu, v) for k, v in bounds.items()}, Nu)
    assert max(res.values()) <= RTOL_KKT, res


def test_warm_start_keeps_the_answer_and_saves_iterations():
    rng = np.random.default_rng(11)
    from test_gpc_constraints import _system
    A, B, C = _system(rng, 4, 2, 2)
    kw = dict(N=30, Nu=20, N0=1, Qy=1.0, Qu=0.2, incremental=True,
              u_min=-0.4, u_max=0.4, du_min=-0.15, du_max=0.15, solver="riccati")
    warm, cold = GPC(A, B, C, **kw), GPC(A, B, C, **kw)
    x, u = np.zeros(4), np.zeros(2)
    it_warm = it_cold = 0
    for k in range(30):
        w = np.array([2.0, -1.5]) if k < 15 else np.array([-1.0, 1.0])
        Xg = np.concatenate([x, u])
        sw = warm.solve(Xg, w, u_prev=u)
        cold.reset_warm_start()
        sc = cold.solve(Xg, w, u_prev=u)
        assert sw.status == sc.status == "optimal"
        np.testing.assert_allclose(sw.sequence, sc.sequence, rtol=0, atol=RTOL_SOL * max(1.0, np.max(np.abs(sc.sequence))))
        it_warm += sw.iterations
        it_cold += sc.iterations
        x, u = A @ x + B @ sw.u, sw.u
    assert it_warm < it_cold  # measured 219 against 288 (docs/solvers.md section 5)


def test_interior_start_carries_the_point_to_a_new_controller_and_refuses_bad_values():
    from controllers.gpc.checks import GPCError
    from test_gpc_constraints import _system

    rng = np.random.default_rng(11)
    A, B, C = _system(rng, 4, 2, 2)
    kw = dict(N=30, Nu=20, N0=1, Qy=1.0, Qu=0.2, incremental=True,
              u_min=-0.4, u_max=0.4, du_min=-0.15, du_max=0.15, solver="riccati")
    first, X, w = GPC(A, B, C, **kw), np.zeros(6), np.array([2.0, -1.5])
    assert first.interior_start is None
    first.solve(X, w, u_prev=np.zeros(2))
    t, lam, shift = first.interior_start
    assert t.shape == lam.shape == (2 * 2 * 2 * 20,) and np.all(t > 0) and np.all(lam > 0)
    assert shift is False  # a cold solve has no start of its own to judge the shift by
    # a controller per sample (a changing model) carries the point over: the same as one kept
    kept, fresh = GPC(A, B, C, **kw), GPC(A, B, C, **kw)
    kept.interior_start = first.interior_start
    kept.solve(X, w, u_prev=np.zeros(2))
    first.solve(X, w, u_prev=np.zeros(2))
    fresh.interior_start = None
    cold = fresh.solve(X, w, u_prev=np.zeros(2))
    assert kept.interior_start[0].tolist() == first.interior_start[0].tolist()
    assert cold.iterations > 0
    fresh.interior_start = (t, lam)  # a pair is taken as it is
    assert fresh.interior_start[2] is False
    for bad in ((t, lam[:-1]), (-t, lam), (t, np.full_like(lam, np.nan)), "start", (t,), (t, lam, "yes"),
                (t, lam, True, 1)):
        with pytest.raises(GPCError, match="interior_start"):
            fresh.interior_start = bad


@pytest.mark.parametrize("incremental", [False, True])
def test_iteration_cap_returns_its_status_and_an_input_within_the_hard_bounds(incremental):
    rng = np.random.default_rng(5)
    from test_gpc_constraints import _system
    A, B, C = _system(rng, 4, 2, 2)
    bounds = dict(u_min=[-0.2, -0.3], u_max=[0.25, 0.1], du_min=-0.05, du_max=0.05)
    kw = dict(N=10, Nu=6, N0=1, Qy=1.0, Qu=0.1, incremental=incremental, solver="riccati")
    X = rng.standard_normal(4 + (2 if incremental else 0))
    u_prev = np.array([0.2, -0.25])
    full = GPC(A, B, C, **kw, **bounds).solve(X, [5.0, -5.0], u_prev=u_prev)
    assert full.status == "optimal" and full.iterations > 2
    capped = GPC(A, B, C, **kw, **bounds, max_iter=2).solve(X, [5.0, -5.0], u_prev=u_prev)
    assert capped.status == "max_iter" and capped.iterations == 2
    assert np.all(np.isfinite(capped.u))
    lo = np.maximum(bounds["u_min"], u_prev - 0.05)
    hi = np.minimum(bounds["u_max"], u_prev + 0.05)
    assert np.all(capped.u >= lo) and np.all(capped.u <= hi)


def test_inactive_bounds_give_the_unconstrained_recursion():
    rng = np.random.default_rng(7)
    from test_gpc_constraints import _system
    A, B, C = _system(rng, 3, 2, 2)
    kw = dict(N=12, Nu=5, N0=1, Qy=1.0, Qu=0.3, incremental=True, solver="riccati")
    X = 0.1 * rng.standard_normal(5)
    free = GPC(A, B, C, **kw).solve(X, [0.1, -0.1])
    boxed = GPC(A, B, C, **kw, u_min=-1e3, u_max=1e3).solve(X, [0.1, -0.1])
    np.testing.assert_array_equal(boxed.sequence, free.sequence)
    assert boxed.iterations == 0 and boxed.status == "optimal"
