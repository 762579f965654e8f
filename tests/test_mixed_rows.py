"""Soft output rows that mix the state and the input, ``z(k+j) = Cz X(k+j) + Dz u(k+j-1)``.

Against an independent QP: the criterion, the soft rows and the hard bounds are built here by
simulating the model input by input (no prediction matrices of the product), and solved by
quadprog with the documented slack penalty ``w s + (w / (SLACK_REF scale)) s^2``. Both numpy
solvers; the compiled loop's are checked against the same reference in
``tests/test_c_mixed_rows.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from controllers.gpc.bounds import SLACK_REF
from controllers.gpc.controller import GPC, GPCError

#: Solution agreement, relative to the reference's norm. The problems are O(1) with Hessians of
#: condition below about 1e4 (weights 0.5..2, Qu >= 0.1). The active-set solution agrees with
#: quadprog's to 1e-13 (measured); the interior point stops at scaled residuals of 1e-11
#: (controllers.gpc.ipm.TOL), measured 1e-9 at worst here: 100 times that.
RTOL = 1e-7
#: Slack weights: 1 makes some slacks positive (the soft rows are violated at the optimum), 1e3
#: exceeds the hard problem's multipliers (the exact-penalty regime, every slack zero). The
#: interior point is tested at 1 only: at 1e3 its dual residual is scaled by the penalty weight and
#: it stops at 1e-7 to 1e-5 of the solution on some of these problems (docs/solvers.md section 5).
WEIGHTS = {"condensed": (1.0, 1e3), "riccati": (1.0,)}


def _problem(seed, incremental, Nu_full=False):
    rng = np.random.default_rng(seed)
    nx, nu, ny, nz = 3, 2, 2, 2
    A = rng.standard_normal((nx, nx))
    A *= rng.uniform(0.6, 1.0) / max(abs(np.linalg.eigvals(A)))
    B, C = rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))
    N = 8
    Nu = N if Nu_full else 3
    N0 = int(rng.integers(0, 2))
    Cz, Dz = rng.standard_normal((nz, nx)), rng.standard_normal((nz, nu))
    X = rng.standard_normal(nx + (nu if incremental else 0))
    u_prev = rng.standard_normal(nu) if incremental else None
    w = 3.0 * rng.standard_normal(ny)
    kw = dict(N=N, Nu=Nu, N0=N0, Qy=np.diag(rng.uniform(0.5, 2.0, ny)), Qu=np.diag(rng.uniform(0.1, 1.0, nu)),
              incremental=incremental)
    return dict(A=A, B=B, C=C, Cz=Cz, Dz=Dz, X=X, u_prev=u_prev, w=w, kw=kw)


def _trajectory(p, dec):
    """Outputs y(k+1..k+N) and z(k+1..k+N) for a decision vector, by simulation."""
    A, B, C, Cz, Dz, X, kw = p["A"], p["B"], p["C"], p["Cz"], p["Dz"], p["X"], p["kw"]
    nx, nu = B.shape
    N, Nu, inc = kw["N"], kw["Nu"], kw["incremental"]
    d = dec.reshape(Nu, nu)
    x = X[:nx].copy()
    u_model = X[nx:].copy() if inc else None  # the prediction's u(k-1): the estimate's input part
    u_applied = p["u_prev"].copy() if inc else None  # the bounds' u(k-1)
    ys, zs, us = [], [], []
    for j in range(N):
        if inc:
            step = d[j] if j < Nu else np.zeros(nu)
            u_model = u_model + step
            u_applied = u_applied + step
            u_drive, u_seen = u_model, u_applied
        else:
            u_drive = u_seen = d[min(j, Nu - 1)]
        x = A @ x + B @ u_drive
        ys.append(C @ x)
        zs.append(Cz @ x + Dz @ u_seen)
        us.append(u_seen)
    return np.array(ys), np.array(zs), np.array(us)


def _affine(p, fn):
    """``fn(dec)`` (flattened) as ``M dec + m0``: the maps here are affine, so exact by columns."""
    n = p["kw"]["Nu"] * p["B"].shape[1]
    m0 = fn(np.zeros(n)).ravel()
    M = np.array([fn(e).ravel() - m0 for e in np.eye(n)]).T
    return M, m0


def _reference(p, z_min, z_max, weight, u_min=None, u_max=None):
    """The soft QP over ``[dec; s_lo; s_hi]`` by quadprog."""
    kw, N0 = p["kw"], p["kw"]["N0"]
    nu = p["B"].shape[1]
    n = kw["Nu"] * nu
    Gy, fy = _affine(p, lambda dec: _trajectory(p, dec)[0][N0:] - p["w"])
    Gz, fz = _affine(p, lambda dec: _trajectory(p, dec)[1][N0:])
    Gu, fu = _affine(p, lambda dec: _trajectory(p, dec)[2][: kw["Nu"]])
    steps, nz = kw["N"] - N0, p["Cz"].shape[0]
    Wy = np.kron(np.eye(steps), kw["Qy"])
    Wu = np.kron(np.eye(kw["Nu"]), kw["Qu"])
    lo, hi = np.flatnonzero(np.isfinite(z_min)), np.flatnonzero(np.isfinite(z_max))
    ns = lo.size + hi.size
    b = np.vstack([z_min, z_max, z_max - z_min])
    scale = np.max(np.where(np.isfinite(b), np.abs(b), 0.0), axis=0)
    scale[scale == 0] = 1.0
    quad = weight / (SLACK_REF * scale)
    P = np.zeros((n + ns, n + ns))
    P[:n, :n] = 2 * (Gy.T @ Wy.T @ Wy @ Gy + Wu.T @ Wu)
    P[n:, n:] = np.diag(2 * np.concatenate([quad[lo], quad[hi]]))
    q = np.concatenate([2 * Gy.T @ Wy.T @ Wy @ fy, weight[lo], weight[hi]])
    rows, rhs = [], []
    Gz3, fz3 = Gz.reshape(steps, nz, n), fz.reshape(steps, nz)
    for i in range(steps):
        for a, l in enumerate(lo):  # z + s_lo >= z_min
            r = np.zeros(n + ns); r[:n] = Gz3[i, l]; r[n + a] = 1.0
            rows.append(r); rhs.append(z_min[l] - fz3[i, l])
        for a, l in enumerate(hi):  # -z + s_hi >= -z_max
            r = np.zeros(n + ns); r[:n] = -Gz3[i, l]; r[n + lo.size + a] = 1.0
            rows.append(r); rhs.append(fz3[i, l] - z_max[l])
    for a in range(ns):
        r = np.zeros(n + ns); r[n + a] = 1.0
        rows.append(r); rhs.append(0.0)
    for sign, bnd in ((1.0, u_min), (-1.0, u_max)):
        if bnd is not None:
            for r_u, f_u, b_u in zip(Gu, fu, np.tile(bnd, kw["Nu"])):
                rows.append(np.concatenate([sign * r_u, np.zeros(ns)])); rhs.append(sign * (b_u - f_u))
    x = quadprog.solve_qp(P, -q, np.array(rows).T, np.array(rhs))[0]
    zs = (Gz @ x[:n] + fz).reshape(steps, nz)
    return x[:n], x[n:], zs


def _bounds_that_bind(p, rng):
    """z bounds cutting the unconstrained trajectory's z (so that the mixed rows bind)."""
    free = GPC(p["A"], p["B"], p["C"], **p["kw"]).solve(p["X"], p["w"], u_prev=p["u_prev"])
    _, z, _ = _trajectory(p, free.sequence.ravel())
    z = z[p["kw"]["N0"]:]
    mid, half = (z.max(axis=0) + z.min(axis=0)) / 2, (z.max(axis=0) - z.min(axis=0)) / 2
    return mid - half * rng.uniform(0.3, 0.7, 2), mid + half * rng.uniform(0.3, 0.7, 2)


@pytest.mark.parametrize("solver, weight", [(s, w) for s, ws in WEIGHTS.items() for w in ws])
@pytest.mark.parametrize("incremental", [False, True], ids=["absolute", "incremental"])
@pytest.mark.parametrize("seed", range(4))
def test_mixed_rows_match_an_independent_qp(seed, incremental, solver, weight):
    p = _problem(seed, incremental, Nu_full=seed % 2 == 1)
    rng = np.random.default_rng(100 + seed)
    z_min, z_max = _bounds_that_bind(p, rng)
    weight = np.full(2, weight)
    kw = dict(p["kw"], Cz=p["Cz"], Dz=p["Dz"], z_min=z_min, z_max=z_max, soft_weight=weight, solver=solver)
    sol = GPC(p["A"], p["B"], p["C"], **kw).solve(p["X"], p["w"], u_prev=p["u_prev"])
    x_ref, s_ref, z_ref = _reference(p, z_min, z_max, weight)
    assert sol.status == "optimal"
    assert np.linalg.norm(sol.sequence.ravel() - x_ref) <= RTOL * np.linalg.norm(x_ref)
    np.testing.assert_allclose(sol.slack, s_ref, rtol=0, atol=RTOL * max(1.0, np.max(np.abs(s_ref))))
    # the rows bind: some z of the reference sits on a bound (or beyond it, with a slack)
    on = np.isclose(z_ref, z_min, rtol=1e-6) | np.isclose(z_ref, z_max, rtol=1e-6) | (z_ref > z_max) | (z_ref < z_min)
    assert on.any()


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
def test_mixed_rows_with_hard_input_bounds(solver):
    p = _problem(7, True)
    rng = np.random.default_rng(7)
    z_min, z_max = _bounds_that_bind(p, rng)
    u_min, u_max = p["u_prev"] - 0.5, p["u_prev"] + 0.5
    weight = np.full(2, 1.0)
    kw = dict(p["kw"], Cz=p["Cz"], Dz=p["Dz"], z_min=z_min, z_max=z_max, soft_weight=weight, solver=solver,
              u_min=u_min, u_max=u_max)
    sol = GPC(p["A"], p["B"], p["C"], **kw).solve(p["X"], p["w"], u_prev=p["u_prev"])
    x_ref, _, _ = _reference(p, z_min, z_max, weight, u_min, u_max)
    assert sol.status == "optimal"
    assert np.linalg.norm(sol.sequence.ravel() - x_ref) <= RTOL * np.linalg.norm(x_ref)
    assert np.any(sol.active.u != 0)


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
def test_a_model_s_own_cz_is_the_constructors_with_that_cz(solver):
    """``update(..., Cz=)`` gives the answer of a controller built with that ``Cz``."""
    p = _problem(3, True)
    z_min, z_max = _bounds_that_bind(p, np.random.default_rng(3))
    kw = dict(p["kw"], Dz=p["Dz"], z_min=z_min, z_max=z_max, soft_weight=1.0, solver=solver)
    Cz2 = p["Cz"] + 0.3
    g = GPC(p["A"], p["B"], p["C"], Cz=p["Cz"], **kw)
    g.update(p["A"], p["B"], p["C"], Cz=Cz2)
    got = g.solve(p["X"], p["w"], u_prev=p["u_prev"])
    fresh = GPC(p["A"], p["B"], p["C"], Cz=Cz2, **kw).solve(p["X"], p["w"], u_prev=p["u_prev"])
    np.testing.assert_array_equal(got.sequence, fresh.sequence)
    g.update(p["A"], p["B"], p["C"])  # back to the constructor's
    g.reset_warm_start()
    back = g.solve(p["X"], p["w"], u_prev=p["u_prev"])
    first = GPC(p["A"], p["B"], p["C"], Cz=p["Cz"], **kw).solve(p["X"], p["w"], u_prev=p["u_prev"])
    np.testing.assert_array_equal(back.sequence, first.sequence)


@pytest.mark.parametrize("changes, message", [
    (dict(Dz=np.ones((2, 2))), "Dz: expected z_min or z_max with it"),
    (dict(Dz=np.ones((2, 3)), z_max=1.0), r"Dz: expected shape \(2, 2\)"),
    (dict(Dz=np.full((2, 2), np.nan), z_max=1.0), "Dz: expected finite numbers"),
])
def test_bad_dz_is_refused_by_name(changes, message):
    p = _problem(0, False)
    with pytest.raises(GPCError, match=message):
        GPC(p["A"], p["B"], p["C"], **p["kw"], **changes)


def test_update_cz_without_soft_bounds_or_in_another_shape_is_refused():
    p = _problem(0, False)
    g = GPC(p["A"], p["B"], p["C"], **p["kw"], u_max=1.0)
    with pytest.raises(GPCError, match="Cz: expected None without soft output bounds"):
        g.update(p["A"], p["B"], p["C"], Cz=np.ones((2, 3)))
    g = GPC(p["A"], p["B"], p["C"], **p["kw"], Cz=p["Cz"], z_max=1.0)
    with pytest.raises(GPCError, match=r"Cz: expected shape \(2, 3\)"):
        g.update(p["A"], p["B"], p["C"], Cz=np.ones((1, 3)))
