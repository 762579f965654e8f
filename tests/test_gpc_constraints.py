"""Constrained GPC (controllers.gpc.controller with bounds, controllers.gpc.qp) against independent references.

The reference QP is built here without any code of the controller: the prediction by simulating
the model for each unit decision vector (superposition), the inputs and increments by evaluating
the move-blocking / integration rule on unit vectors, the Hessian ``2 (Gc^T Qy^T Qy Gc + Qu^T Qu)``
formed explicitly, and solved by ``quadprog`` (Goldfarb-Idnani on the dense Hessian, its own code).
The KKT conditions are checked with the multipliers the controller reports, on these matrices.
"""

from __future__ import annotations

import numpy as np
import pytest
import quadprog
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from controllers.gpc.controller import GPC, SLACK_REF, GPCError
from controllers.gpc.qp import QPError, QPStatus, solve_box_ls

# Agreement with the independent solver: the criterion Hessians here have condition numbers below
# about 1e5 (Qu >= 0.1 against unit-scale Markov parameters), so both solutions carry errors of
# about eps * 1e5 ~ 1e-11 relative; 1e-8 is the criterion and three orders above that.
RTOL_REF = 1e-8
# KKT residuals are formed from the reported solution alone; they are rounding of sums of products
# of the terms, 1e-9 of the terms' magnitude leaves a factor 1e4 over eps * cond.
RTOL_KKT = 1e-9


# ---------------------------------------------------------------------------------------------
# the independent problem
# ---------------------------------------------------------------------------------------------


def _system(rng, nx, nu, ny):
    A = rng.standard_normal((nx, nx))
    A *= rng.uniform(0.5, 1.05) / max(abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))


def _inputs(dec, base, Nu, nu, N, incremental):
    """Applied inputs u(k..k+N-1) for the decision vector (held / integrated as the algorithm says)."""
    d = dec.reshape(Nu, nu)
    if incremental:
        u = base + np.cumsum(d, axis=0)
    else:
        u = d.copy()
    return np.vstack([u, np.repeat(u[-1:], N - Nu, axis=0)])


def _simulate(A, B, Cs, x0, useq):
    out, x = [], x0.copy()
    for u in useq:
        x = A @ x + B @ u
        out.append([Ci @ x for Ci in Cs])
    return out


class Reference:
    """Criterion and constraints of one solve as affine maps of the decision vector."""

    def __init__(self, A, B, C, N, Nu, N0, Qy, Qu, incremental, X, w, u_prev, Cz=None):
        nx, nu = B.shape
        n = Nu * nu
        self.n, self.nu, self.Nu, self.N, self.N0 = n, nu, Nu, N, N0
        Cz = C if Cz is None else Cz
        x0 = X[:nx]
        base = X[nx:] if incremental else None
        if incremental and u_prev is not None:
            base_applied = u_prev
        else:
            base_applied = base
        # prediction from the model state and the effective u(k-1) of X (eq 5)
        def pred(dec, x0, base):
            out = _simulate(A, B, [C, Cz], x0, _inputs(dec, base, Nu, nu, N, incremental))
            return np.array([o[0] for o in out]).ravel(), np.array([o[1] for o in out]).ravel()

        zero = np.zeros(n)
        self.f, self.fz = pred(zero, x0, base)
        cols = [pred(e, np.zeros(nx), None if base is None else np.zeros(nu)) for e in np.eye(n)]
        self.G = np.array([c[0] for c in cols]).T
        self.Gz = np.array([c[1] for c in cols]).T
        ny, nz = C.shape[0], Cz.shape[0]
        self.ny, self.nz = ny, nz
        rows = slice(N0 * ny, N * ny)
        self.Wy = np.kron(np.eye(N - N0), Qy)
        self.Gc, self.fc, self.wc = self.G[rows], self.f[rows], np.tile(w, N)[rows]
        self.Wu = np.kron(np.eye(Nu), Qu)
        # applied inputs and increments over the control horizon as affine maps U dec + u0
        ub = base_applied if incremental else None
        self.u0 = _inputs(zero, ub, Nu, nu, Nu, incremental).ravel() if incremental else np.zeros(n)
        self.U = np.array([_inputs(e, None if ub is None else np.zeros(nu), Nu, nu, Nu, incremental).ravel()
                           for e in np.eye(n)]).T
        prev = u_prev if u_prev is not None else (base_applied if incremental else np.zeros(nu))
        self.prev = prev
        def incs(dec, u0, p):
            u = (self.U @ dec + u0).reshape(Nu, nu)
            return np.diff(np.vstack([p, u]), axis=0).ravel()
        self.d0 = incs(zero, self.u0, prev)
        self.D = np.array([incs(e, np.zeros(n), np.zeros(nu)) for e in np.eye(n)]).T
        zrows = slice(N0 * nz, N * nz)
        self.Gzc, self.fzc = self.Gz[zrows], self.fz[zrows]

    def J(self, dec):
        e = self.Wy @ (self.Gc @ dec + self.fc - self.wc)
        q = self.Wu @ dec
        return float(e @ e + q @ q)

    def grad(self, dec):
        return 2 * self.Gc.T @ self.Wy.T @ self.Wy @ (self.Gc @ dec + self.fc - self.wc) + 2 * self.Wu.T @ self.Wu @ dec

    def hessian(self):
        return 2 * (self.Gc.T @ self.Wy.T @ self.Wy @ self.Gc + self.Wu.T @ self.Wu)

    def hard_rows(self, u_min, u_max, du_min, du_max, z_min=None, z_max=None):
        """``Ci x >= bi`` rows (quadprog form) of the hard problem: inputs, increments, outputs."""
        Ci, bi = [], []
        Nu, steps = self.Nu, self.N - self.N0
        for M, off, lo, hi in ((self.U, self.u0, u_min, u_max), (self.D, self.d0, du_min, du_max)):
            for sign, bnd in ((1.0, np.tile(lo, Nu)), (-1.0, np.tile(hi, Nu))):
                keep = np.isfinite(bnd)
                Ci.append(sign * M[keep]); bi.append(sign * (bnd - off)[keep])
        if z_min is not None:
            for sign, bnd in ((1.0, np.tile(z_min, steps)), (-1.0, np.tile(z_max, steps))):
                keep = np.isfinite(bnd)
                Ci.append(sign * self.Gzc[keep]); bi.append(sign * (bnd - self.fzc)[keep])
        return np.vstack(Ci), np.concatenate(bi)


def _solve_qp(P, q, Ci, bi):
    """min 1/2 x^T P x + q^T x  s.t. Ci x >= bi, by quadprog; returns x and the multipliers."""
    if len(bi) == 0:  # every bound infinite
        return np.linalg.solve(P, -q), np.zeros(0)
    x, _, _, _, lam, _ = quadprog.solve_qp(P, -q, Ci.T, bi)
    return x, lam


# ---------------------------------------------------------------------------------------------
# random problems
# ---------------------------------------------------------------------------------------------


def _problem(seed):
    rng = np.random.default_rng(seed)
    incremental = bool(rng.integers(2))
    nx, nu, ny = int(rng.integers(2, 5)), int(rng.integers(1, 4)), int(rng.integers(1, 3))
    A, B, C = _system(rng, nx, nu, ny)
    N = int(rng.integers(3, 9))
    Nu = int(rng.integers(1, N + 1))
    N0 = int(rng.integers(0, min(3, N)))
    Qy = np.diag(rng.uniform(0.5, 2.0, ny))
    Qu = np.diag(rng.uniform(0.1, 1.0, nu))
    kw = dict(N=N, Nu=Nu, N0=N0, Qy=Qy, Qu=Qu, incremental=incremental)
    X = rng.standard_normal(nx + (nu if incremental else 0))
    w = 3.0 * rng.standard_normal(ny)
    free = GPC(A, B, C, **kw).solve(X, w)
    if incremental:
        useq = free.u + np.cumsum(free.sequence, axis=0) - free.move  # u(k-1) + cumsum
        dseq = free.sequence
    else:
        useq = free.sequence
        dseq = np.diff(np.vstack([np.zeros(nu), useq]), axis=0)
    # boxes that cut the unconstrained sequence in some entries; some sides infinite
    su = np.max(np.abs(useq)) + 1e-3
    sd = np.max(np.abs(dseq)) + 1e-3
    u_min = -su * rng.uniform(0.2, 1.2, nu)
    u_max = su * rng.uniform(0.2, 1.2, nu)
    du_min = -sd * rng.uniform(0.3, 1.5, nu)
    du_max = sd * rng.uniform(0.3, 1.5, nu)
    for arr in (u_min, u_max, du_min, du_max):
        arr[rng.random(nu) < 0.2] = np.inf * np.sign(arr[0])
    u_prev = rng.uniform(np.where(np.isfinite(u_min), u_min, -su), np.where(np.isfinite(u_max), u_max, su))
    return dict(A=A, B=B, C=C, kw=kw, X=X, w=w, bounds=dict(u_min=u_min, u_max=u_max, du_min=du_min, du_max=du_max),
                u_prev=u_prev)


def _check_against_reference(seed):
    p = _problem(seed)
    A, B, C, kw, X, w = p["A"], p["B"], p["C"], p["kw"], p["X"], p["w"]
    g = GPC(A, B, C, **kw, **p["bounds"])
    b = p["bounds"]
    has_rate = np.any(np.isfinite(b["du_min"])) or np.any(np.isfinite(b["du_max"]))
    sol = g.solve(X, w, u_prev=p["u_prev"] if kw["incremental"] or has_rate else None)
    assert sol.status == "optimal"
    ref = Reference(A, B, C, kw["N"], kw["Nu"], kw["N0"], kw["Qy"], kw["Qu"], kw["incremental"], X, w, p["u_prev"])
    Ci, bi = ref.hard_rows(**p["bounds"])
    x_ref, _ = _solve_qp(ref.hessian(), ref.grad(np.zeros(ref.n)), Ci, bi)
    x = sol.sequence.ravel()
    assert np.linalg.norm(x - x_ref) <= RTOL_REF * np.linalg.norm(x_ref)
    # KKT with the reported multipliers on the independent matrices
    if sol.multipliers is None:  # every bound drawn infinite: a controller without bounds
        assert not any(np.any(np.isfinite(v)) for v in b.values()) and sol.active is None
        return 0
    mu_u, mu_du = sol.multipliers.u.ravel(), sol.multipliers.du.ravel()
    gJ = ref.grad(x)
    station = gJ + ref.U.T @ mu_u + ref.D.T @ mu_du
    # magnitude of the terms that cancel: the two parts of grad J and the constraint forces
    scale = (np.linalg.norm(ref.hessian() @ x) + np.linalg.norm(ref.grad(np.zeros(ref.n)))
             + np.linalg.norm(ref.U.T @ mu_u) + np.linalg.norm(ref.D.T @ mu_du))
    assert np.linalg.norm(station) <= RTOL_KKT * scale
    for M, off, mu, lo, hi in ((ref.U, ref.u0, mu_u, b["u_min"], b["u_max"]), (ref.D, ref.d0, mu_du, b["du_min"], b["du_max"])):
        val = M @ x + off
        lo, hi = np.tile(lo, kw["Nu"]), np.tile(hi, kw["Nu"])
        mag = np.abs(M) @ np.abs(x) + np.abs(off) + np.where(np.isfinite(lo), np.abs(lo), 0) + np.where(np.isfinite(hi), np.abs(hi), 0)
        assert np.all(val >= lo - RTOL_KKT * mag) and np.all(val <= hi + RTOL_KKT * mag)  # primal
        assert np.all((mu <= 0) | np.isfinite(hi)) and np.all((mu >= 0) | np.isfinite(lo))  # no mu on no bound
        gap = np.where(mu > 0, hi - val, np.where(mu < 0, val - lo, 0.0))
        assert np.all(np.abs(gap) <= RTOL_KKT * mag)  # complementarity (dual sign is by construction)
        act = (sol.active.u if M is ref.U else sol.active.du).ravel()
        assert np.all(np.sign(mu[mu != 0]) == act[mu != 0])
        assert np.all(mu * act >= 0)  # dual feasibility: upper >= 0, lower <= 0
    return int(np.count_nonzero(sol.active.u) + np.count_nonzero(sol.active.du))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_random_problems_match_independent_qp_and_kkt(seed):
    _check_against_reference(seed)


def test_random_problems_do_make_constraints_active():
    # the boxes above are meant to bind: the comparison is only worth something if they do
    counts = [_check_against_reference(seed) for seed in range(40)]
    assert sum(c > 0 for c in counts) >= 30
    assert max(counts) >= 4


def test_hard_case_equal_bounds_and_redundant_rows():
    # u_min = u_max pins an input; input and rate rows of the incremental algorithm are then dependent
    rng = np.random.default_rng(7)
    A, B, C = _system(rng, 3, 2, 2)
    kw = dict(N=6, Nu=4, N0=1, Qy=1.0, Qu=0.3, incremental=True)
    X = rng.standard_normal(5)
    bounds = dict(u_min=[0.1, -1.0], u_max=[0.1, 1.0], du_min=-0.5, du_max=0.5)
    u_prev = np.array([0.1, 0.2])
    sol = GPC(A, B, C, **kw, **bounds).solve(X, [4.0, -4.0], u_prev=u_prev)
    ref = Reference(A, B, C, 6, 4, 1, np.eye(2), 0.3 * np.eye(2), True, X, np.array([4.0, -4.0]), u_prev)
    Ci, bi = ref.hard_rows(np.array([0.1, -1.0]), np.array([0.1, 1.0]), np.full(2, -0.5), np.full(2, 0.5))
    # quadprog wants the equality once: drop the duplicate lower/upper rows of the pinned input
    keep = np.ones(len(bi), bool)
    x_ref, _ = _solve_qp(ref.hessian(), ref.grad(np.zeros(ref.n)), Ci[keep], bi[keep] - 1e-15)
    assert sol.status == "optimal"
    np.testing.assert_allclose(sol.u[0], 0.1, rtol=0, atol=1e-14)
    assert np.linalg.norm(sol.sequence.ravel() - x_ref) <= RTOL_REF * np.linalg.norm(x_ref)


# ---------------------------------------------------------------------------------------------
# no active constraint
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("incremental", [False, True])
def test_inactive_bounds_give_the_unconstrained_law_bit_for_bit(incremental):
    rng = np.random.default_rng(3)
    A, B, C = _system(rng, 4, 2, 2)
    kw = dict(N=7, Nu=3, N0=1 if incremental else 0, Qy=[1.0, 2.0], Qu=0.2, incremental=incremental)
    X = rng.standard_normal(4 + (2 if incremental else 0))
    free = GPC(A, B, C, **kw).solve(X, [1.0, -1.0])
    wide = GPC(A, B, C, **kw, u_min=-1e6, u_max=np.inf, du_min=-1e6, du_max=1e6, z_max=1e6)
    sol = wide.solve(X, [1.0, -1.0], u_prev=np.zeros(2))
    assert sol.iterations == 0 and sol.status == "optimal"
    assert not np.any(sol.active.u) and not np.any(sol.active.du) and not np.any(sol.active.z)
    np.testing.assert_array_equal(sol.slack, 0.0)
    for name in ("sequence", "predicted"):
        np.testing.assert_array_equal(getattr(sol, name), getattr(free, name))
    assert sol.cost == free.cost
    if not incremental:
        np.testing.assert_array_equal(sol.u, free.u)


# ---------------------------------------------------------------------------------------------
# soft output bounds: exact penalty
# ---------------------------------------------------------------------------------------------


def _soft_problem(seed):
    rng = np.random.default_rng(seed)
    A, B, C = _system(rng, 3, 2, 2)
    Cz = rng.standard_normal((2, 3))
    incremental = bool(seed % 2)
    kw = dict(N=8, Nu=4, N0=1, Qy=1.0, Qu=0.3, incremental=incremental)
    X = 0.3 * rng.standard_normal(3 + (2 if incremental else 0))
    w = np.array([3.0, -2.0])
    free = GPC(A, B, C, **kw, Cz=Cz, z_max=1e9).solve(X, w)
    zfree = (Reference(A, B, C, 8, 4, 1, np.eye(2), 0.3 * np.eye(2), incremental, X, w, None, Cz))
    zpred = zfree.Gzc @ free.sequence.ravel() + zfree.fzc
    zr = zpred.reshape(-1, 2)
    z_min = np.array([-np.inf, zr[:, 1].min() + 0.3 * np.ptp(zr[:, 1])])
    z_max = np.array([zr[:, 0].max() - 0.3 * np.ptp(zr[:, 0]), np.inf])
    return A, B, C, Cz, kw, X, w, z_min, z_max


def _slack_rho(z_min, z_max, weight):
    """rho_l of the documented penalty weight * s + weight / (SLACK_REF * scale_l) * s^2."""
    b = np.vstack([z_min, z_max, z_max - z_min])
    scale = np.max(np.where(np.isfinite(b), np.abs(b), 0.0), axis=0)
    scale[scale == 0] = 1.0
    return weight / (SLACK_REF * scale)


@pytest.mark.parametrize("seed", range(6))
def test_soft_bounds_equal_the_hard_solution_above_the_multiplier_bound(seed):
    A, B, C, Cz, kw, X, w, z_min, z_max = _soft_problem(seed)
    ref = Reference(A, B, C, kw["N"], kw["Nu"], kw["N0"], np.eye(2), 0.3 * np.eye(2), kw["incremental"], X, w, None, Cz)
    u_min, u_max = np.full(2, -np.inf), np.full(2, np.inf)
    Ci, bi = ref.hard_rows(u_min, u_max, u_min, u_max, z_min, z_max)
    x_hard, lam = _solve_qp(ref.hessian(), ref.grad(np.zeros(ref.n)), Ci, bi)
    # multipliers of the hard output rows (J units: quadprog's objective is 1/2 x^T (2H) x + ...),
    # summed per output and side over the horizon: that is what one shared slack must outweigh
    steps = kw["N"] - kw["N0"]
    lam_lo = lam[:steps].sum()  # rows: z_min of output 1 (output 0 has none), then z_max of output 0
    lam_hi = lam[steps:].sum()
    bound = max(lam_lo, lam_hi)
    assert bound > 0  # the hard bounds do bind
    g = GPC(A, B, C, **kw, Cz=Cz, z_min=z_min, z_max=z_max, soft_weight=2.0 * bound)
    sol = g.solve(X, w)
    assert sol.status == "optimal"
    assert np.linalg.norm(sol.sequence.ravel() - x_hard) <= RTOL_REF * np.linalg.norm(x_hard)
    np.testing.assert_allclose(sol.slack, 0.0, rtol=0, atol=1e-12 * np.max(np.abs(z_max[np.isfinite(z_max)])))
    # below the bound the penalty is not exact: the binding side takes a positive slack
    weak = GPC(A, B, C, **kw, Cz=Cz, z_min=z_min, z_max=z_max, soft_weight=0.25 * bound).solve(X, w)
    assert np.max(weak.slack) > 1e-6


def _soft_reference(ref, z_min, z_max, weight, u_bounds):
    """The soft QP over [dec; s_lo; s_hi] solved by quadprog, built from the documented penalty."""
    n, steps = ref.n, ref.N - ref.N0
    lo_idx, hi_idx = np.flatnonzero(np.isfinite(z_min)), np.flatnonzero(np.isfinite(z_max))
    ns = lo_idx.size + hi_idx.size
    rho2 = _slack_rho(z_min, z_max, weight)
    P = np.zeros((n + ns, n + ns))
    P[:n, :n] = ref.hessian()
    P[n:, n:] = np.diag(2 * np.concatenate([rho2[lo_idx], rho2[hi_idx]]))
    q = np.concatenate([ref.grad(np.zeros(n)), np.concatenate([weight[lo_idx], weight[hi_idx]])])
    rows, rhs = [], []
    Gz = ref.Gzc.reshape(steps, ref.nz, n)
    fz = ref.fzc.reshape(steps, ref.nz)
    for a, l in enumerate(lo_idx):  # z + s_lo >= z_min
        for i in range(steps):
            r = np.zeros(n + ns); r[:n] = Gz[i, l]; r[n + a] = 1.0
            rows.append(r); rhs.append(z_min[l] - fz[i, l])
    for a, l in enumerate(hi_idx):  # -z + s_hi >= -z_max
        for i in range(steps):
            r = np.zeros(n + ns); r[:n] = -Gz[i, l]; r[n + lo_idx.size + a] = 1.0
            rows.append(r); rhs.append(fz[i, l] - z_max[l])
    for a in range(ns):
        r = np.zeros(n + ns); r[n + a] = 1.0
        rows.append(r); rhs.append(0.0)
    Ci, bi = ref.hard_rows(*u_bounds)
    rows.extend(np.hstack([Ci, np.zeros((len(bi), ns))])); rhs.extend(bi)
    x, _ = _solve_qp(P, q, np.array(rows), np.array(rhs))
    return x[:n], x[n:]


@pytest.mark.parametrize("seed", range(4))
def test_soft_bounds_when_the_hard_problem_is_infeasible(seed):
    A, B, C, Cz, kw, X, w, z_min, z_max = _soft_problem(seed)
    # inputs pinned near zero: the free response alone decides z, the output bounds cannot all hold
    ub = (np.full(2, -1e-3), np.full(2, 1e-3), np.full(2, -np.inf), np.full(2, np.inf))
    ref = Reference(A, B, C, kw["N"], kw["Nu"], kw["N0"], np.eye(2), 0.3 * np.eye(2), kw["incremental"], X, w, None, Cz)
    zmax_tight = z_max.copy(); zmax_tight[0] = ref.fzc.reshape(-1, 2)[:, 0].max() - 1.0
    slacks = []
    for weight in (1e1, 1e3, 1e5):
        g = GPC(A, B, C, **kw, u_min=ub[0], u_max=ub[1], Cz=Cz, z_min=z_min, z_max=zmax_tight, soft_weight=weight)
        sol = g.solve(X, w)  # incremental: u(k-1) = X[nx:], as in the reference
        assert sol.status == "optimal"
        assert np.all(np.isfinite(sol.sequence)) and np.all(np.isfinite(sol.slack))
        x_ref, s_ref = _soft_reference(ref, z_min, zmax_tight, np.full(2, weight), ub)
        assert np.linalg.norm(sol.sequence.ravel() - x_ref) <= RTOL_REF * max(np.linalg.norm(x_ref), 1e-3)
        np.testing.assert_allclose(sol.slack, s_ref, rtol=RTOL_REF, atol=RTOL_REF * np.max(np.abs(s_ref)))
        slacks.append((sol.slack.sum(), ref.J(sol.sequence.ravel()), weight))
    # the least violation the penalty allows: against the minimum total slack (an LP), the excess is
    # bounded by (J(x_lp) - J(x)) / weight (compare the soft cost at the LP point with the optimum)
    n, steps = ref.n, kw["N"] - kw["N0"]
    lo_idx, hi_idx = np.flatnonzero(np.isfinite(z_min)), np.flatnonzero(np.isfinite(zmax_tight))
    ns = lo_idx.size + hi_idx.size
    Gz, fz = ref.Gzc.reshape(steps, 2, n), ref.fzc.reshape(steps, 2)
    Aub, bub = [], []
    for a, l in enumerate(lo_idx):
        for i in range(steps):
            r = np.zeros(n + ns); r[:n] = -Gz[i, l]; r[n + a] = -1.0; Aub.append(r); bub.append(fz[i, l] - z_min[l])
    for a, l in enumerate(hi_idx):
        for i in range(steps):
            r = np.zeros(n + ns); r[:n] = Gz[i, l]; r[n + lo_idx.size + a] = -1.0; Aub.append(r); bub.append(zmax_tight[l] - fz[i, l])
    Ci, bi = ref.hard_rows(*ub)
    Aub.extend(np.hstack([-Ci, np.zeros((len(bi), ns))])); bub.extend(-bi)
    lp = linprog(np.concatenate([np.zeros(n), np.ones(ns)]), A_ub=np.array(Aub), b_ub=np.array(bub),
                 bounds=[(None, None)] * n + [(0, None)] * ns, method="highs")
    assert lp.status == 0 and lp.fun > 0.1  # infeasible hard problem by a clear margin
    J_lp = ref.J(lp.x[:n])
    for total, J, weight in slacks:
        assert total >= lp.fun * (1 - 1e-9)
        assert total - lp.fun <= max(J_lp - J, 0.0) / weight + 1e-9 * lp.fun
    # more weight, no more violation (to rounding of the slack, eps times its size and the bounds)
    for (s1, _, _), (s2, _, _) in zip(slacks, slacks[1:]):
        assert s1 >= s2 * (1 - 1e-12)


# ---------------------------------------------------------------------------------------------
# warm start and iteration cap
# ---------------------------------------------------------------------------------------------


def test_warm_start_changes_iterations_not_the_answer():
    rng = np.random.default_rng(11)
    A, B, C = _system(rng, 4, 2, 2)
    kw = dict(N=10, Nu=6, N0=1, Qy=1.0, Qu=0.2, incremental=True,
              u_min=-0.4, u_max=0.4, du_min=-0.15, du_max=0.15)
    warm, cold = GPC(A, B, C, **kw), GPC(A, B, C, **kw)
    x, u = np.zeros(4), np.zeros(2)
    it_warm = it_cold = 0
    for k in range(40):
        w = np.array([2.0, -1.5]) if k < 20 else np.array([-1.0, 1.0])
        Xg = np.concatenate([x, u])
        sw = warm.solve(Xg, w, u_prev=u)
        cold.reset_warm_start()
        sc = cold.solve(Xg, w, u_prev=u)
        assert sw.status == sc.status == "optimal"
        # both are the unique minimiser; rounding of different operation sequences only
        np.testing.assert_allclose(sw.sequence, sc.sequence, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(sc.sequence))))
        it_warm += sw.iterations
        it_cold += sc.iterations
        x, u = A @ x + B @ sw.u, sw.u
    assert it_warm < it_cold


@pytest.mark.parametrize("incremental", [False, True])
def test_iteration_cap_returns_its_status_and_an_input_within_the_hard_bounds(incremental):
    rng = np.random.default_rng(5)
    A, B, C = _system(rng, 4, 2, 2)
    bounds = dict(u_min=[-0.2, -0.3], u_max=[0.25, 0.1], du_min=-0.05, du_max=0.05)
    kw = dict(N=10, Nu=6, N0=1, Qy=1.0, Qu=0.1, incremental=incremental)
    X = rng.standard_normal(4 + (2 if incremental else 0))
    u_prev = np.array([0.2, -0.25])
    full = GPC(A, B, C, **kw, **bounds).solve(X, [5.0, -5.0], u_prev=u_prev)
    assert full.status == "optimal" and full.iterations > 2
    capped = GPC(A, B, C, **kw, **bounds, max_iter=1).solve(X, [5.0, -5.0], u_prev=u_prev)
    assert capped.status == "max_iter" and capped.iterations == 1
    assert np.all(np.isfinite(capped.u))
    lo = np.maximum(bounds["u_min"], u_prev - 0.05)
    hi = np.minimum(bounds["u_max"], u_prev + 0.05)
    assert np.all(capped.u >= lo) and np.all(capped.u <= hi)


# ---------------------------------------------------------------------------------------------
# the solver on its own
# ---------------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_qp_solver_matches_quadprog_on_general_rows(seed):
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 7)), int(rng.integers(1, 10))
    R = np.triu(rng.standard_normal((n, n)))
    R[np.diag_indices(n)] = np.abs(np.diagonal(R)) + 0.3
    c = 3 * rng.standard_normal(n)
    A = rng.standard_normal((m, n))
    if m > 1:
        A[-1] = A[0]  # a repeated row: dependent normals on purpose
    lo = -rng.uniform(0.1, 1.0, m)
    hi = rng.uniform(0.1, 1.0, m)
    lo[rng.random(m) < 0.2] = -np.inf
    res = solve_box_ls(R, c, A, lo, hi)
    assert res.status is QPStatus.OPTIMAL
    keep_lo, keep_hi = np.isfinite(lo), np.isfinite(hi)
    Ci = np.vstack([A[keep_lo], -A[keep_hi]])
    bi = np.concatenate([lo[keep_lo], -hi[keep_hi]])
    x_ref, _ = _solve_qp(2 * R.T @ R, -2 * R.T @ c, Ci, bi)
    assert np.linalg.norm(res.x - x_ref) <= RTOL_REF * max(np.linalg.norm(x_ref), 1.0)
    gJ = 2 * R.T @ (R @ res.x - c)
    scale = np.linalg.norm(2 * R.T @ (R @ res.x)) + np.linalg.norm(2 * R.T @ c) + np.linalg.norm(A.T @ res.multipliers)
    assert np.linalg.norm(gJ + A.T @ res.multipliers) <= RTOL_KKT * scale


def test_qp_solver_reports_infeasible_constraints():
    R = np.eye(2)
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    res = solve_box_ls(R, [0.0, 0.0], A, [1.0, -np.inf], [np.inf, 0.0])
    assert res.status is QPStatus.INFEASIBLE


def test_qp_warm_start_from_a_wrong_set_is_made_dual_feasible():
    rng = np.random.default_rng(2)
    R = np.triu(rng.standard_normal((4, 4))) + 2 * np.eye(4)
    c = rng.standard_normal(4)
    A = np.eye(4)
    lo, hi = np.full(4, -0.1), np.full(4, 0.1)
    cold = solve_box_ls(R, c, A, lo, hi)
    wrong = -np.array(cold.active)
    wrong[wrong == 0] = 1
    warm = solve_box_ls(R, c, A, lo, hi, working=wrong)
    hot = solve_box_ls(R, c, A, lo, hi, working=cold.active)
    for r in (warm, hot):
        assert r.status is QPStatus.OPTIMAL
        np.testing.assert_allclose(r.x, cold.x, rtol=0, atol=1e-13)
    assert hot.iterations == 0 < cold.iterations


QP_ERRORS = [
    (dict(lo=[1.0], hi=[0.0]), "lo, hi: expected lo <= hi"),
    (dict(lo=[np.nan], hi=[0.0]), "lo: expected no NaN"),
    (dict(c=[np.inf]), "c: expected finite numbers"),
    (dict(R=[[0.0]]), "R: expected a non-zero diagonal"),
    (dict(A=[[1.0, 2.0]]), "A: expected a finite matrix with 1 columns"),
    (dict(max_iter=-1), "max_iter: expected a non-negative integer"),
    (dict(working=[2]), "working: expected shape"),
]


@pytest.mark.parametrize("changes, message", QP_ERRORS)
def test_qp_errors_name_the_argument(changes, message):
    args = {**dict(R=[[1.0]], c=[0.0], A=[[1.0]], lo=[-1.0], hi=[1.0]), **changes}
    kw = {k: args.pop(k) for k in ("max_iter", "working") if k in args}
    with pytest.raises(QPError, match=message):
        solve_box_ls(**args, **kw)
    assert issubclass(QPError, GPCError)


# ---------------------------------------------------------------------------------------------
# errors of the constrained controller
# ---------------------------------------------------------------------------------------------

A0 = np.array([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.0, 0.0, 0.7]])
B0 = np.array([[0.0, 0.1], [0.2, 0.0], [0.1, 0.3]])
C0 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
BASE = dict(A=A0, B=B0, C=C0, N=5, Nu=3, Qu=0.1)

BAD_CONSTRUCT = [
    ("u_min > u_max", dict(u_min=[0.0, 1.0], u_max=[1.0, 0.5]), r"u_min, u_max: expected u_min <= u_max"),
    ("u_min +inf", dict(u_min=np.inf), r"u_min: expected a finite bound or -inf"),
    ("u_max -inf", dict(u_max=-np.inf), r"u_max: expected a finite bound or \+inf"),
    ("u_max nan", dict(u_max=[np.nan, 1.0]), r"u_max: expected numbers or \+-inf"),
    ("u_min shape", dict(u_min=[0.0, 0.0, 0.0]), r"u_min: expected a scalar or shape \(2,\)"),
    ("du_min positive", dict(du_min=0.1), r"du_min, du_max: expected du_min <= 0 <= du_max"),
    ("du_max negative", dict(du_max=[-0.1, 1.0]), r"du_min, du_max: expected du_min <= 0 <= du_max"),
    ("z_min > z_max", dict(z_min=2.0, z_max=1.0), r"z_min, z_max: expected z_min <= z_max"),
    ("Cz shape", dict(Cz=np.ones((1, 2)), z_max=1.0), r"Cz: expected shape \(rows, 3\)"),
    ("Cz alone", dict(Cz=np.ones((1, 3))), r"Cz: expected z_min or z_max with it"),
    ("z_max for Cz", dict(Cz=np.ones((1, 3)), z_max=[1.0, 2.0]), r"z_max: expected a scalar or shape \(1,\)"),
    ("soft_weight inf", dict(z_max=1.0, soft_weight=np.inf), "soft_weight: expected finite numbers"),
    ("soft_weight nan", dict(z_max=1.0, soft_weight=np.nan), "soft_weight: expected finite numbers"),
    ("soft_weight zero", dict(z_max=1.0, soft_weight=0.0), "soft_weight: expected a positive scalar"),
    ("soft_weight shape", dict(z_max=1.0, soft_weight=[1.0, 2.0, 3.0]), r"soft_weight: expected a positive scalar or shape \(2,\)"),
    ("max_iter zero", dict(u_max=1.0, max_iter=0), "max_iter: expected an iteration cap >= 1"),
    ("max_iter float", dict(u_max=1.0, max_iter=2.5), "max_iter: expected an integer"),
    ("unknown keyword", dict(u_maximum=1.0), "unexpected keyword"),
]


@pytest.mark.parametrize("changes, message", [c[1:] for c in BAD_CONSTRUCT], ids=[c[0] for c in BAD_CONSTRUCT])
def test_bad_constraint_arguments(changes, message):
    with pytest.raises((GPCError, TypeError), match=message):
        GPC(**BASE, **changes)


def test_u_prev_that_the_rate_bounds_cannot_bring_back_is_an_error():
    inc = GPC(**BASE, incremental=True, N0=1, u_min=-1.0, u_max=1.0, du_min=-0.1, du_max=0.1)
    Xg = np.zeros(5)
    inc.solve(Xg, [0.0, 0.0], u_prev=[1.1, 0.0])  # reachable in one step: fine
    with pytest.raises(GPCError, match=r"u_prev: expected u\(k-1\) within reach of \[u_min, u_max\]"):
        inc.solve(Xg, [0.0, 0.0], u_prev=[1.2, 0.0])
    Xg[3] = -1.5  # without u_prev the u(k-1) part of X is the base of eq 16
    with pytest.raises(GPCError, match=r"X\[nx:\] \(u\(k-1\); no u_prev given\): expected"):
        inc.solve(Xg, [0.0, 0.0])
    ab = GPC(**BASE, u_min=-1.0, u_max=1.0, du_min=-0.1, du_max=0.1)
    with pytest.raises(GPCError, match=r"u_prev: expected u\(k-1\) within reach"):
        ab.solve(np.zeros(3), [0.0, 0.0], u_prev=[0.0, -1.3])
    with pytest.raises(GPCError, match="u_prev: expected the input applied at k-1"):
        ab.solve(np.zeros(3), [0.0, 0.0])
    no_rate = GPC(**BASE, u_min=-1.0, u_max=1.0)
    with pytest.raises(GPCError, match="u_prev: expected None for the absolute algorithm without rate bounds"):
        no_rate.solve(np.zeros(3), [0.0, 0.0], u_prev=np.zeros(2))


def test_update_keeps_the_bounds_and_gives_the_fresh_controllers_answer():
    rng = np.random.default_rng(9)
    kw = dict(N=6, Nu=3, N0=1, Qy=1.0, Qu=0.2, incremental=True, u_min=-0.3, u_max=0.3, du_min=-0.2,
              du_max=0.2, z_max=0.5)
    A1, B1, C1 = _system(rng, 3, 2, 2)
    A2, B2, C2 = _system(rng, 3, 2, 2)
    g = GPC(A1, B1, C1, **kw)
    X = rng.standard_normal(5)
    g.solve(X, [2.0, 2.0], u_prev=np.zeros(2))
    g.update(A2, B2, C2)
    g.reset_warm_start()
    a = g.solve(X, [2.0, 2.0], u_prev=np.zeros(2))
    b = GPC(A2, B2, C2, **kw).solve(X, [2.0, 2.0], u_prev=np.zeros(2))
    np.testing.assert_array_equal(a.sequence, b.sequence)
    np.testing.assert_array_equal(a.slack, b.slack)


def test_qp_cap_inside_the_warm_start_returns_the_unconstrained_point():
    # the warm-start set has two upper sides whose multipliers have the wrong sign: removals are
    # needed; a cap of one stops there, the solver starts cold and, the unconstrained minimiser
    # violating a bound, returns it with status MAX_ITER
    R = np.eye(3)
    c = np.array([2.0, 0.0, 0.0])
    A = np.eye(3)
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    res = solve_box_ls(R, c, A, lo, hi, working=[1, 1, 1], max_iter=1)
    assert res.status is QPStatus.MAX_ITER and res.iterations == 1
    np.testing.assert_array_equal(res.x, c)
    assert not np.any(res.active)
    free = solve_box_ls(R, c, A, lo, hi, working=[1, 1, 1])
    assert free.status is QPStatus.OPTIMAL and free.iterations == 2
    np.testing.assert_allclose(free.x, [1.0, 0.0, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(free.active, [1, 0, 0])
