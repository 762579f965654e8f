"""The dual active-set solver on problems whose active rows are linearly dependent, both twins.

:func:`controllers.gpc.qp.solve_box_ls` and its C twin ``controllers/clib/qp.c`` (compiled here with
``linalg.c`` behind a two-function harness, called through ctypes, in double and in single
precision) on problems with more rows at their bound at the optimum than those rows' rank:

* a row twice, and a row with a positive multiple of it (its bounds scaled alike);
* an input's amplitude and rate bounds meeting at the first move (``u(k) = u(k-1) + du(k)``: the
  rate row and the amplitude row are one normal), incremental and absolute moves;
* stage-structured problems (the condensed criterion of a random system over the control horizon)
  whose rate bounds reach the amplitude bound after ``k`` moves, ``u(k-1) + k du_max = u_max``:
  the amplitude row of move ``k`` is the sum of the ``k`` rate rows, and all of them bind;
* an input pinned by its bounds (``u_min = u_max = u(k-1)``, ``du_min = du_max = 0``): every one of
  its rows is at its bound and each amplitude row is a sum of rate rows;

each against quadprog (Goldfarb-Idnani on the explicit Hessian, its own code): status, minimiser,
objective, multipliers' signs, KKT stationarity, primal feasibility. quadprog itself stops with
"constraints are inconsistent" on many of these problems as given (the degeneracy this file is
about), so each problem is built from a core whose rows at the optimum are independent, with rows
added that leave the feasible set as it is (a copy, a multiple, a side implied by other rows, the
rows of a pinned input's zero moves), and the reference solves the core. Rows that contradict each
other through a dependency (``x1 <= 0`` with ``2 x1 >= 2``, a sum of rate rows below an amplitude
bound) stay infeasible in every solver.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import quadprog

from c_harness import build_c_harness
from controllers.gpc.qp import QPStatus, ldp_matrix, solve_box_ls

# Tolerances against the reference. Both solvers' minimisers carry rounding errors of about
# n eps kappa(H) times the size of what the solution cancels (the unconstrained minimiser x_u and
# the solution itself), H = 2 R^T R the Hessian quadprog factorises, n the unknowns (the length of
# the sums); the KKT residual of the reported multipliers is that of the triangular factor,
# n eps kappa(R) of the terms it sums. Measured at most 0.7 of these estimates (0.15 for the KKT
# residual, 0.4 for the objective's bound below) over 60 seeds of every problem below, numpy and C,
# double and single; SAFETY is the order of magnitude above them.
SAFETY = 10.0
SEEDS = range(12)

HARNESS = r"""
/* ctypes entry to qp.c: the solver's arrays laid out in work (qp_harness_worksize bytes). */
#include "gpcgen_internal.h"

size_t qp_harness_worksize(int nv, int m)
{
    return gpcgen_qp_worksize(nv, m);
}

int qp_harness_solve(int nv, int m, void *work, const gpcgen_real *R, const gpcgen_real *c,
                     const gpcgen_real *A, const gpcgen_real *M, const gpcgen_real *lo,
                     const gpcgen_real *hi, int *working, gpcgen_real *x, gpcgen_real *mult)
{
    gpcgen_qp q;
    int iterations = 0;
    gpcgen_qp_init(&q, work, nv, m);
    return (int)gpcgen_qp_solve(&q, R, c, A, M, lo, hi, working, 1000, x, mult, &iterations);
}
"""
C_STATUS = {0: QPStatus.OPTIMAL, 1: QPStatus.MAX_ITER, 2: QPStatus.INFEASIBLE}


@dataclass
class Outcome:
    """A solver's answer in double: status, minimiser, working set, multipliers, its ``eps``."""

    status: QPStatus
    x: np.ndarray
    active: np.ndarray
    multipliers: np.ndarray
    eps: float


def _harness(build: Path, single: bool) -> ctypes.CDLL:
    """qp.c and linalg.c with the harness as a shared library in ``build``, named by content."""
    out = build_c_harness(build, "qp-harness", HARNESS, ["qp.c", "linalg.c"], single)
    out.qp_harness_worksize.restype = ctypes.c_size_t
    out.qp_harness_worksize.argtypes = [ctypes.c_int, ctypes.c_int]
    out.qp_harness_solve.restype = ctypes.c_int
    out.qp_harness_solve.argtypes = [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 10
    return out


def _c_solver(lib: ctypes.CDLL, single: bool):
    real = np.float32 if single else np.float64

    def solve(R, c, A, lo, hi) -> Outcome:
        n, m = R.shape[0], A.shape[0]
        cols = [np.ascontiguousarray(np.asarray(a, dtype=real).T) for a in (R, A, ldp_matrix(R, A))]
        vecs = [np.asarray(a, dtype=real).copy() for a in (c, lo, hi)]
        work = np.zeros(lib.qp_harness_worksize(n, m) // 8 + 1)
        working = np.zeros(m, dtype=np.intc)  # an empty warm start: the cold start, and the final set out
        x, mult = np.zeros(n, dtype=real), np.zeros(m, dtype=real)
        ptr = [a.ctypes.data for a in (work, cols[0], vecs[0], cols[1], cols[2], vecs[1], vecs[2], working, x, mult)]
        status = lib.qp_harness_solve(n, m, *ptr)
        return Outcome(C_STATUS[status], x.astype(float), working.astype(np.int8), mult.astype(float),
                       float(np.finfo(real).eps))

    return solve


def _numpy_solver(R, c, A, lo, hi) -> Outcome:
    res = solve_box_ls(R, c, A, lo, hi)
    return Outcome(res.status, np.array(res.x), np.array(res.active), np.array(res.multipliers), float(np.finfo(float).eps))


SOLVERS = ("numpy", "C double", "C single")


@pytest.fixture(scope="module")
def solvers(build):
    """The three solvers by name, each ``(R, c, A, lo, hi) -> Outcome``."""
    return {"numpy": _numpy_solver, "C double": _c_solver(_harness(build, False), False),
            "C single": _c_solver(_harness(build, True), True)}


# ---------------------------------------------------------------------------------------------
# the problems: (R, c, A, lo, hi) and the core the reference solves, with the map of its unknowns
# ---------------------------------------------------------------------------------------------


@dataclass
class Problem:
    R: np.ndarray
    c: np.ndarray
    A: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    core: tuple  # (R, c, A, lo, hi) of the core, on the unknowns `free` of the problem
    free: np.ndarray


def _problem(R, c, A, lo, hi, core_A=None, core_lo=None, core_hi=None, free=None) -> Problem:
    n = R.shape[0]
    free = np.arange(n) if free is None else free
    core_A = A if core_A is None else core_A
    core = (R[:, free], c, core_A[:, free], lo if core_lo is None else core_lo, hi if core_hi is None else core_hi)
    return Problem(R, c, A, lo, hi, core, free)


def _random_R(rng, n, kappa=100.0):
    """The triangular factor of a random matrix with singular values from 1 down to ``1 / kappa``."""
    Q1, Q2 = (np.linalg.qr(rng.standard_normal((n, n)))[0] for _ in range(2))
    R = np.linalg.qr(Q1 @ np.diag(np.logspace(0.0, -np.log10(kappa), n)) @ Q2, mode="r")
    return R * np.sign(np.diagonal(R))[:, None]


def _criterion(rng, nu, Nu):
    """``R`` of the condensed incremental criterion of a random stable system, ``||G du - w||^2 + qu ||du||^2``."""
    nx, ny, N = int(rng.integers(1, 4)), int(rng.integers(1, 3)), Nu + int(rng.integers(0, 4))
    A = rng.standard_normal((nx, nx))
    A *= rng.uniform(0.5, 1.0) / max(abs(np.linalg.eigvals(A)))
    B, C = rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))
    S, P, acc = [], np.eye(nx), np.zeros((ny, nu))
    for _ in range(N):  # step responses
        acc = acc + C @ P @ B
        P = A @ P
        S.append(acc)
    G = np.zeros((N * ny, Nu * nu))
    for i in range(N):
        for j in range(min(i + 1, Nu)):
            G[i * ny:(i + 1) * ny, j * nu:(j + 1) * nu] = S[i - j]
    R = np.linalg.qr(np.vstack([G, np.sqrt(10 ** rng.uniform(-2, 0)) * np.eye(Nu * nu)]), mode="r")
    return R * np.sign(np.diagonal(R))[:, None]


def _stage_rows(nu, Nu, incremental):
    """Rate rows then amplitude rows of ``Nu`` moves of ``nu`` inputs, as functions of the unknowns."""
    n, eye = nu * Nu, np.eye(nu * Nu)
    if incremental:  # unknowns du: rates themselves, amplitudes u(k-1) + cumulative sums
        return np.vstack([eye, np.kron(np.tril(np.ones((Nu, Nu))), np.eye(nu))])
    D = eye.copy()  # unknowns u: rates u(k+j) - u(k+j-1), amplitudes themselves
    D[nu:, : n - nu] -= eye[nu:, nu:]
    return np.vstack([D, eye])


def _stage_bounds(Nu, u_min, u_max, du_min, du_max, u_prev, incremental):
    nu = len(u_prev)
    if incremental:
        return (np.concatenate([np.tile(du_min, Nu), np.tile(u_min - u_prev, Nu)]),
                np.concatenate([np.tile(du_max, Nu), np.tile(u_max - u_prev, Nu)]))
    dlo, dhi = np.tile(du_min, Nu).astype(float), np.tile(du_max, Nu).astype(float)
    dlo[:nu] += u_prev
    dhi[:nu] += u_prev
    return np.concatenate([dlo, np.tile(u_min, Nu)]), np.concatenate([dhi, np.tile(u_max, Nu)])


def _optimal_at(R, A, x, mu):
    """``c`` that makes ``x`` stationary with the multipliers ``mu``: ``2 R^T (R x - c) + A^T mu = 0``."""
    return R @ x + np.linalg.solve(R.T, A.T @ mu) / 2.0


def duplicated(rng, scale):
    """A row and ``scale`` times it (bounds scaled alike) at their bound, two rows inside; the core
    has the row once. The minimiser is made, with a multiplier on the first copy."""
    n = int(rng.integers(2, 6))
    R, x = _random_R(rng, n), rng.standard_normal(n)
    a = rng.standard_normal(n)
    A = np.vstack([a, scale * a, rng.standard_normal((2, n))])
    ax = A @ x
    lo = np.concatenate([[-np.inf, -np.inf], ax[2:] - rng.uniform(0.5, 2.0, 2)])
    hi = np.concatenate([[ax[0], scale * ax[0]], ax[2:] + rng.uniform(0.5, 2.0, 2)])
    mu = np.zeros(4)
    mu[0] = rng.uniform(0.5, 2.0)
    if rng.random() < 0.5:  # the lower sides instead
        lo[:2], hi[:2], mu[0] = hi[:2], np.inf, -mu[0]
    keep = [0, 2, 3]
    return _problem(R, _optimal_at(R, A, x, mu), A, lo, hi, A[keep], lo[keep], hi[keep])


def meeting(rng, incremental):
    """Every input's first rate and amplitude bounds meet and bind.

    Per input either on one side (``u_max - u(k-1) = du_max``, the first move pushed to both) or
    on opposite sides (``u(k-1) = u_min - du_max``: only the largest rise brings ``u`` back to
    ``u_min``, the first move is pinned). The minimiser is made: the first move at both bounds,
    later moves inside, a multiplier on one of the two rows (the other is the same normal).
    """
    nu, Nu = int(rng.integers(1, 3)), int(rng.integers(2, 6))
    n = nu * Nu
    R = _criterion(rng, nu, Nu)
    back = rng.random(nu) < 0.5  # the inputs whose bounds meet on opposite sides
    du_max, u_max = np.full(nu, 0.2), np.full(nu, 0.5)
    u_prev = np.where(back, -u_max - du_max, u_max - du_max)
    lo, hi = _stage_bounds(Nu, -u_max, u_max, -du_max, du_max, u_prev, incremental)
    A = _stage_rows(nu, Nu, incremental)
    later = rng.uniform(0.02, 0.08, (Nu - 1, nu)) * np.where(back, 1.0, -1.0)  # u moves back inside
    moves = np.vstack([du_max, later])
    x = (moves if incremental else u_prev + np.cumsum(moves, axis=0)).ravel()
    mu = np.zeros(2 * n)
    rate_side = ~back | (rng.random(nu) < 0.5)  # the rate row's upper side, or the amplitude row's lower one
    mu[:nu][rate_side] = rng.uniform(0.5, 2.0, int(np.sum(rate_side)))
    mu[n:n + nu][~rate_side] = -rng.uniform(0.5, 2.0, int(np.sum(~rate_side)))
    first = n + np.arange(nu)  # the first amplitude rows: the rate rows 0..nu-1 again; the core merges them
    core_lo, core_hi = lo.copy(), hi.copy()
    core_lo[:nu] = np.where(back, hi[:nu], np.maximum(lo[:nu], lo[first]))  # pinned: one value, an equality
    core_hi[:nu] = np.minimum(hi[:nu], hi[first])
    keep = np.setdiff1d(np.arange(2 * n), first)
    return _problem(R, _optimal_at(R, A, x, mu), A, lo, hi, A[keep], core_lo[keep], core_hi[keep])


def coupled(rng, nu, Nu, incremental=True):
    """Rate bounds that reach ``u_max`` after ``k`` moves, ``u(k-1) + k du_max = u_max``.

    The amplitude rows of moves ``1..k`` are then implied by the rate rows (the core leaves their
    upper sides out). The minimiser is made: ``k`` moves at ``du_max``, then ``u`` held at
    ``u_max``, positive multipliers on the ``k`` rate rows and on the amplitude rows after move
    ``k``; the amplitude row of move ``k``, the sum of the ``k`` rate rows, binds with them.
    """
    n = nu * Nu
    R = _criterion(rng, nu, Nu)
    k = rng.integers(1, Nu + 1, nu)
    du_max = 0.1 * rng.integers(1, 4, nu)
    u_max = np.full(nu, 0.6)
    u_prev = u_max - k * du_max
    lo, hi = _stage_bounds(Nu, u_prev - 1.0, u_max, -du_max, du_max, u_prev, incremental)
    A = _stage_rows(nu, Nu, incremental)
    step = np.arange(n) // nu  # the move of each unknown (0-based), its input is the remainder
    ki = np.tile(k, Nu)
    moves = np.where(step < ki, np.tile(du_max, Nu), 0.0)
    x = moves if incremental else (u_prev + np.cumsum(moves.reshape(Nu, nu), axis=0)).ravel()
    mu = np.zeros(2 * n)
    mu[:n][step < ki] = rng.uniform(0.5, 2.0, int(np.sum(step < ki)))
    mu[n:][step >= ki] = rng.uniform(0.5, 2.0, int(np.sum(step >= ki)))
    core_hi = hi.copy()
    core_hi[n:][step < ki] = np.inf  # u(k+j) <= u_prev + (j+1) du_max <= u_max for j < k
    return _problem(R, _optimal_at(R, A, x, mu), A, lo, hi, core_hi=core_hi)


def pinned(rng, nu, Nu):
    """Input 0 pinned (``u_min = u_max = u(k-1)``, rates zero), its unconstrained first move large
    and its later ones tiny; the others boxed. The core is the other inputs' problem."""
    n = nu * Nu
    R = _random_R(rng, n) if nu == 1 else _criterion(rng, nu, Nu)
    xu = 2.0 * rng.standard_normal(n)
    xu[0::nu] = np.concatenate([[10.0 * rng.choice([-1.0, 1.0])], 1e-8 * rng.standard_normal(Nu - 1)])
    u_prev = np.concatenate([[0.2], rng.uniform(-0.2, 0.2, nu - 1)])
    width = np.concatenate([[0.0], rng.uniform(0.2, 1.0, nu - 1)])
    u_min, u_max = u_prev - width, u_prev + width
    du = np.concatenate([[0.0], rng.uniform(0.1, 0.5, nu - 1)])
    lo, hi = _stage_bounds(Nu, u_min, u_max, -du, du, u_prev, True)
    A = _stage_rows(nu, Nu, True)
    free = np.flatnonzero(np.arange(n) % nu != 0)
    rows = np.flatnonzero(np.any(A[:, free] != 0.0, axis=1))  # the other inputs' rows
    return _problem(R, R @ xu, A, lo, hi, A[rows], lo[rows], hi[rows], free=free)


# ---------------------------------------------------------------------------------------------
# the checks
# ---------------------------------------------------------------------------------------------


def _reference(p: Problem) -> np.ndarray:
    """quadprog's minimiser of the core, on all unknowns (the others zero)."""
    R, c, A, lo, hi = p.core
    eq = lo == hi  # equalities first, once (quadprog's meq)
    fl, fh = np.isfinite(lo) & ~eq, np.isfinite(hi) & ~eq
    C = np.vstack([A[eq], A[fl], -A[fh]])
    b = np.concatenate([lo[eq], lo[fl], -hi[fh]])
    x = np.zeros(p.R.shape[0])
    if R.shape[1]:
        x[p.free] = quadprog.solve_qp(2.0 * R.T @ R, 2.0 * R.T @ c, C.T, b, int(np.sum(eq)))[0]
    return x


def _violation(A, lo, hi, x):
    Ax = A @ x
    return np.maximum(np.where(np.isfinite(lo), lo - Ax, -np.inf), np.where(np.isfinite(hi), Ax - hi, -np.inf))


def _binding_rows_are_dependent(p: Problem, x_ref: np.ndarray, tol_x: float) -> bool:
    """More rows at their bound at the reference minimiser than their rank."""
    Ax, an = p.A @ x_ref, np.linalg.norm(p.A, axis=1)
    at = (np.abs(Ax - p.lo) <= an * tol_x) | (np.abs(Ax - p.hi) <= an * tol_x)
    return int(np.sum(at)) > np.linalg.matrix_rank(p.A[at])


def _check(p: Problem, out: Outcome) -> None:
    """The solver's answer against the reference: status, minimiser, objective, multipliers, KKT."""
    R, c, A, lo, hi = p.R, p.c, p.A, p.lo, p.hi
    n = R.shape[0]
    x_ref = _reference(p)
    kR = np.linalg.cond(R)
    xu = np.linalg.solve(R, c)
    tol_x = SAFETY * n * out.eps * kR**2 * (np.linalg.norm(x_ref) + np.linalg.norm(xu))
    assert _binding_rows_are_dependent(p, x_ref, tol_x)  # the problem is the degenerate kind
    assert out.status is QPStatus.OPTIMAL
    x, mu, act = out.x, out.multipliers, out.active
    assert np.linalg.norm(x - x_ref) <= tol_x
    # J(x_ref + d) - J(x_ref) = g^T d + ||R d||^2 exactly, and J's own rounding
    g_ref = 2.0 * R.T @ (R @ x_ref - c)
    J, J_ref = np.sum((R @ x - c) ** 2), np.sum((R @ x_ref - c) ** 2)
    rounding = SAFETY * n * np.finfo(float).eps * (np.linalg.norm(R, 2) * np.linalg.norm(x) + np.linalg.norm(c)) ** 2
    assert abs(J - J_ref) <= np.linalg.norm(g_ref) * tol_x + np.linalg.norm(R, 2) ** 2 * tol_x**2 + rounding
    # primal: no row missed by more than the reference does plus the distance to it
    an = np.linalg.norm(A, axis=1)
    assert np.all(_violation(A, lo, hi, x) <= np.maximum(_violation(A, lo, hi, x_ref), 0.0) + an * tol_x)
    # multipliers: signed by their side, zero off the working set, the working set at its bounds
    assert np.all(mu[act > 0] >= 0.0) and np.all(mu[act < 0] <= 0.0) and np.all(mu[act == 0] == 0.0)
    side = np.where(act > 0, hi, np.where(act < 0, lo, 0.0))
    assert np.all(np.abs((A @ x - side)[act != 0]) <= an[act != 0] * tol_x)
    # stationarity: grad J(x) + A^T mu = 0
    grad = 2.0 * R.T @ (R @ x - c)
    scale = np.linalg.norm(2.0 * R.T @ (R @ x)) + np.linalg.norm(2.0 * R.T @ c) + np.linalg.norm(np.abs(A).T @ np.abs(mu))
    assert np.linalg.norm(grad + A.T @ mu) <= SAFETY * n * out.eps * kR * scale


# ---------------------------------------------------------------------------------------------
# the tests
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("scale", [1.0, 2.5, 1e3])
def test_a_row_and_a_positive_multiple_of_it(solvers, solver, scale):
    for seed in SEEDS:
        p = duplicated(np.random.default_rng(seed), scale)
        _check(p, solvers[solver](p.R, p.c, p.A, p.lo, p.hi))


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("incremental", [True, False])
def test_amplitude_and_rate_bounds_meeting_at_the_first_move(solvers, solver, incremental):
    for seed in SEEDS:
        p = meeting(np.random.default_rng(seed), incremental)
        _check(p, solvers[solver](p.R, p.c, p.A, p.lo, p.hi))


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("nu, Nu, incremental", [(1, 3, True), (2, 4, True), (3, 5, True), (2, 8, True), (2, 5, False)])
def test_stage_problems_whose_rate_bounds_reach_the_amplitude_bound(solvers, solver, nu, Nu, incremental):
    for seed in SEEDS:
        p = coupled(np.random.default_rng(seed), nu, Nu, incremental)
        _check(p, solvers[solver](p.R, p.c, p.A, p.lo, p.hi))


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("nu, Nu", [(1, 3), (1, 4), (1, 5), (1, 6), (2, 4), (3, 4)])
def test_a_pinned_input(solvers, solver, nu, Nu):
    for seed in SEEDS:
        p = pinned(np.random.default_rng(seed), nu, Nu)
        _check(p, solvers[solver](p.R, p.c, p.A, p.lo, p.hi))


def _infeasible(rng):
    """Rows that contradict each other only through a dependency, with a clear margin."""
    n = int(rng.integers(2, 5))
    R, c = _random_R(rng, n), 3.0 * rng.standard_normal(n)
    e = np.eye(n)
    inf = np.inf
    yield R, c, np.vstack([e[0], 2.0 * e[0]]), np.array([-inf, 2.0]), np.array([0.0, inf])  # x1 <= 0, 2 x1 >= 2
    yield R, c, np.vstack([e[0] + e[1], e[0], e[1]]), np.array([-inf, 1.0, 0.0]), np.array([0.0, inf, inf])
    rows = _stage_rows(1, n, True)  # rates within +-0.1, the last amplitude 0.3 beyond their reach
    lo = np.concatenate([np.full(n, -0.1), np.full(n, -inf)])
    hi = np.concatenate([np.full(n, 0.1), np.full(n, inf)])
    lo[-1] = 0.1 * n + 0.3
    yield R, c, rows, lo, hi


@pytest.mark.parametrize("solver", SOLVERS)
def test_dependent_rows_that_contradict_each_other_stay_infeasible(solvers, solver):
    for seed in SEEDS:
        for R, c, A, lo, hi in _infeasible(np.random.default_rng(seed)):
            assert solvers[solver](R, c, A, lo, hi).status is QPStatus.INFEASIBLE


def test_the_working_factor_stays_orthonormal_with_nearly_dependent_normals():
    """``N = Q T`` of the active normals after additions and removals, the normals ten times above
    the dependence tolerance from the span of the others (a hard case for Gram-Schmidt: one pass
    leaves ``Q`` off orthogonal by about eps / 1e-11), against the normals themselves."""
    from controllers.gpc.qp import DEPENDENT_RTOL, _Working

    eps = np.finfo(float).eps
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        n = int(rng.integers(6, 30))
        W, normals = _Working(n), []
        base = rng.standard_normal((n, 3))
        for step in range(3 * n):
            if W.q and (W.q == n or rng.random() < 0.3):
                k = int(rng.integers(W.q))
                W.drop(k)
                del normals[k]
                continue
            if W.q >= 3 and rng.random() < 0.5:  # in the span of earlier normals, but for a 1e-11 part
                nv = np.column_stack(normals) @ rng.standard_normal(W.q)
                nv += 10.0 * DEPENDENT_RTOL * np.linalg.norm(nv) * rng.standard_normal(n) / np.sqrt(n)
            else:
                nv = base @ rng.standard_normal(3) + rng.standard_normal(n)
            d, z, zn = W.project(nv)
            if zn <= DEPENDENT_RTOL * np.linalg.norm(nv):
                continue
            W.add(d, z, zn, step, 1, 0.0)
            normals.append(nv)
            Q, T = W.Q[:, : W.q], W.T[: W.q, : W.q]
            N = np.column_stack(normals)
            # rounding of n-term sums, a few passes: n eps, with the usual order of magnitude above
            assert np.max(np.abs(Q.T @ Q - np.eye(W.q))) <= 10.0 * n * eps
            assert np.linalg.norm(N - Q @ T) <= 10.0 * n * eps * np.linalg.norm(N)
            assert np.all(np.diag(T) > 0.0) and np.allclose(T, np.triu(T), rtol=0.0, atol=0.0)
