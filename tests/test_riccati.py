"""The stage-wise solver (controllers.gpc.riccati, ``GPC(..., solver="riccati")``) against references.

References: the element-by-element criterion of tests/test_gpc.py minimised by numpy lstsq, the
condensed QR of the same controller class (another algorithm on the same criterion), and for
the ill-conditioned long horizon a 50-digit solution computed here with mpmath: the criterion's
gradient is evaluated exactly by stepping the model and its adjoint in 50-digit arithmetic, and
Newton corrections preconditioned by a float QR of the stacked matrix (iterative refinement of
the normal equations) converge to the least-squares solution of the exact data.
"""

from __future__ import annotations

import mpmath
import numpy as np
import pytest
from mpmath import mp, mpf

from controllers.gpc import riccati
from controllers.gpc.controller import GPC, GPCError, GPCRankError
from modelgen.discretize import discretize
from test_gpc import (COST_ATOL, COST_RTOL, RANDOM_LS_BOUND_FACTOR, ls_error_and_bound, random_system,
                      simulate_criterion)

EPS = np.finfo(float).eps
# first move of the two solvers against each other and against lstsq, on the random and the robot
# problems: the largest measured difference is 2.2e-12 relative (200 random draws here, condition
# numbers of the column-scaled stacks up to 1.3e3; the robot models at home: 1.6e-13), so 2e-10 is
# within two orders of it (and inside the 1e-9 that the long-horizon issue asks for)
MOVE_RTOL = 2e-10


def _random_problem(seed):
    rng = np.random.default_rng(seed)
    incremental = bool(seed % 2)
    nx, nu, ny = int(rng.integers(1, 6)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
    A, B, C = random_system(rng, nx, nu, ny)
    N = int(rng.integers(1, 16))
    Nu = int(rng.integers(1, N + 1))
    N0 = int(rng.integers(0, N))
    Qy = rng.uniform(0.5, 2.0, ny)
    Qu = np.diag(rng.uniform(0.1, 1.0, nu)) + 0.05 * np.triu(rng.standard_normal((nu, nu)), 1)
    X = rng.standard_normal(nx + (nu if incremental else 0))
    W = rng.standard_normal((N, ny))
    return A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental


def _assert_same_move(a, b, rtol=MOVE_RTOL):
    scale = max(np.max(np.abs(a)), np.max(np.abs(b)))
    assert np.max(np.abs(a - b)) <= rtol * scale, (a, b)


@pytest.mark.parametrize("seed", range(60))
def test_random_problems_equal_condensed_and_lstsq(seed):
    args = _random_problem(seed)
    A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental = args
    kw = dict(N=N, Nu=Nu, N0=N0, Qy=Qy, Qu=Qu, incremental=incremental)
    ric = GPC(A, B, C, **kw, solver="riccati").solve(X, W)
    con = GPC(A, B, C, **kw).solve(X, W)
    _assert_same_move(ric.move, con.move)
    err, bound, z_ref, kappa, rho = ls_error_and_bound(ric.sequence.ravel(), A, B, C, X, W, Qy, Qu, N, Nu, N0,
                                                       incremental, factor=RANDOM_LS_BOUND_FACTOR)
    assert err <= bound, f"scaled error {err:.3g} > bound {bound:.3g} (kappa {kappa:.3g})"
    _assert_same_move(ric.move, z_ref[: B.shape[1]])
    residual, outputs = simulate_criterion(A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental, ric.sequence.ravel())
    np.testing.assert_allclose(ric.cost, residual @ residual, rtol=COST_RTOL, atol=COST_ATOL)
    # the forward pass's outputs against the simulation: the same sums in another order
    np.testing.assert_allclose(ric.predicted, outputs, rtol=1e-12, atol=1e-12 * np.max(np.abs(outputs)))
    u = ric.move + (X[A.shape[0]:] if incremental else 0.0)
    np.testing.assert_array_equal(ric.u, u)


def test_random_problems_cover_the_cases():
    # the draws above are worth something only if they include every case of the criterion
    drawn = [_random_problem(s) for s in range(60)]
    assert any(p[10] for p in drawn) and any(not p[10] for p in drawn)
    assert sum(p[8] < p[7] for p in drawn) >= 20 and sum(p[9] > 0 for p in drawn) >= 20  # Nu < N, N0 > 0
    assert sum(p[1].shape[1] > 1 and p[2].shape[0] > 1 for p in drawn) >= 15  # MIMO


def robot_model(model, kind, Ts=1e-3):
    """Discrete model at home, at rest, from the generated linearisations (pose measured)."""
    i, m = model.dof, model.n_drives
    if kind == "global":
        Xg = np.concatenate([model.home, np.zeros(i + m)])
        Ac, Bc, _ = (np.array(v, dtype=float) for v in model.global_linearization(Xg))
    else:
        X = np.concatenate([model.home, np.zeros(i)])
        Ac, Bf = (np.array(v, dtype=float) for v in model.exact_linearization(X))
        Bc = Bf @ np.array(model.input_map(model.home), dtype=float)
    A, B = discretize(Ac, Bc, Ts)[:2]
    C = np.zeros((i, A.shape[0]))
    C[:, :i] = np.eye(i)
    return A, B, C


@pytest.mark.parametrize("name", ["fivebar", "fivebar-redundant", "platform-4rrr"])
@pytest.mark.parametrize("kind", ["mechanical", "global"])
def test_robot_models_equal_condensed_and_lstsq(models, name, kind):
    model = models[name]
    A, B, C = robot_model(model, kind)
    N, Nu, N0, Qy, Qu = 20, 19, 1, 1e3, 1e-2
    X = np.concatenate([model.home, np.zeros(A.shape[0] - model.dof), np.zeros(B.shape[1])])
    W = np.tile(model.home + 0.005, (N, 1))
    kw = dict(N=N, Nu=Nu, N0=N0, Qy=Qy, Qu=Qu, incremental=True)
    ric = GPC(A, B, C, **kw, solver="riccati").solve(X, W)
    con = GPC(A, B, C, **kw).solve(X, W)
    _assert_same_move(ric.move, con.move)
    err, bound, z_ref, kappa, rho = ls_error_and_bound(ric.sequence.ravel(), A, B, C, X, W, Qy, Qu, N, Nu, N0, True)
    assert err <= bound, f"scaled error {err:.3g} > bound {bound:.3g} (kappa {kappa:.3g})"


# ---------------------------------------------------------------------------------------------
# the ill-conditioned long horizon
# ---------------------------------------------------------------------------------------------


def _mp_reference(A, B, C, X, w, qy, qu, N, Nu, N0):
    """The incremental criterion's minimiser to ~40 digits (scalar weights; see the module docstring)."""
    mp.dps = 50
    nx, nu = B.shape
    Am, Bm, Cm = ([[mpf(float(v)) for v in row] for row in M] for M in (A, B, C))
    wm = [mpf(float(v)) for v in w]
    qy, qu = mpf(qy), mpf(qu)

    def mv(M, v):
        return [mpmath.fsum(a * b for a, b in zip(row, v)) for row in M]

    def mtv(M, v):
        return [mpmath.fsum(M[i][j] * v[i] for i in range(len(v))) for j in range(len(M[0]))]

    def gradient(z):  # half the gradient of J = ||r(z)||^2: forward simulation, then the adjoint
        x, u, outs = [mpf(float(v)) for v in X[:nx]], [mpf(float(v)) for v in X[nx:]], []
        for j in range(N):
            if j < Nu:
                u = [a + b for a, b in zip(u, z[j])]
            x = [a + b for a, b in zip(mv(Am, x), mv(Bm, u))]
            outs.append([qy * (c - r) for c, r in zip(mv(Cm, x), wm)] if j + 1 > N0 else None)
        p, acc, g = [mpf(0)] * nx, [mpf(0)] * nu, [None] * Nu
        for j in range(N - 1, -1, -1):
            if outs[j] is not None:
                p = [a + b for a, b in zip(p, mtv(Cm, [qy * r for r in outs[j]]))]
            acc = [a + b for a, b in zip(acc, mtv(Bm, p))]
            if j < Nu:
                g[j] = [a + qu * qu * zz for a, zz in zip(acc, z[j])]
            p = mtv(Am, p)
        return g

    # preconditioner: R of the float stack [Qy G; Qu] built by simulating unit increments
    n = Nu * nu
    x, u, rows = np.zeros((nx, n)), np.zeros((nu, n)), []
    for j in range(N):
        if j < Nu:
            u = u + np.eye(n)[j * nu : (j + 1) * nu]
        x = A @ x + B @ u
        if j + 1 > N0:
            rows.append(float(qy) * (C @ x))
    M = np.vstack(rows + [float(qu) * np.eye(n)])
    R = np.linalg.qr(M, mode="r")
    z = [[mpf(0)] * nu for _ in range(Nu)]
    for _ in range(10):
        gf = np.array([float(v) for gj in gradient(z) for v in gj])
        dz = np.linalg.solve(R, np.linalg.solve(R.T, -gf))
        z = [[z[j][i] + mpf(float(dz[j * nu + i])) for i in range(nu)] for j in range(Nu)]
        zmax = max(abs(float(v)) for zj in z for v in zj)
        if np.max(np.abs(dz)) <= 1e-35 * zmax:
            break
    else:
        raise AssertionError("the refinement did not converge")
    return np.array([[float(v) for v in zj] for zj in z]), M


def test_long_horizon_accuracy_against_50_digits(models):
    # platform-4rrr global model at home, incremental, N = 100, Nu = 99, N0 = 1, Qy = 1e3 I,
    # Qu = 1e-2 I, a reference 5 mm away in x: the bench's configuration at a long horizon
    model = models["platform-4rrr"]
    A, B, C = robot_model(model, "global")
    N, Nu, N0, qy, qu = 100, 99, 1, 1e3, 1e-2
    X = np.concatenate([model.home, np.zeros(A.shape[0] - model.dof), np.zeros(B.shape[1])])
    w = model.home + np.array([0.005, 0.0, 0.0])
    z_ref, M = _mp_reference(A, B, C, X, w, qy, qu, N, Nu, N0)
    kappa = np.linalg.cond(M)
    assert kappa**2 > 1e9  # the condensed Hessian M^T M is as ill-conditioned as claimed (measured 1.4e10)
    errors = {}
    for solver in ("condensed", "riccati"):
        g = GPC(A, B, C, N=N, Nu=Nu, N0=N0, Qy=qy, Qu=qu, incremental=True, solver=solver)
        move = g.solve(X, np.tile(w, (N, 1))).move
        errors[solver] = np.max(np.abs(move - z_ref[0])) / np.max(np.abs(z_ref[0]))
    # condensed QR: backward stable for the condensed least-squares problem, error eps * kappa of
    # the stack (kappa 1.2e5; measured 3.5e-12 = 0.13 eps kappa); 10 eps kappa is within two orders
    assert errors["condensed"] <= 10 * EPS * kappa, errors
    # recursion: the stage arrays are well conditioned, no Markov parameters of A^99 are summed; the
    # measured error is 1.2e-15 (6 eps), so 100 eps is within two orders
    assert errors["riccati"] <= 100 * EPS, errors
    assert errors["riccati"] < errors["condensed"]


# ---------------------------------------------------------------------------------------------
# the option, update, errors
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("incremental", [False, True], ids=["absolute", "incremental"])
def test_update_equals_fresh_controller_and_condensed_matrices(incremental):
    rng = np.random.default_rng(12)
    A1, B1, C1 = random_system(rng, 4, 3, 2)
    A2, B2, C2 = random_system(rng, 4, 3, 2)
    kw = dict(N=8, Nu=3, N0=2, Qy=[1.0, 2.0], Qu=0.3, incremental=incremental, solver="riccati")
    g = GPC(A1, B1, C1, **kw)
    X = rng.standard_normal(g.nx_pred)
    W = rng.standard_normal((8, 2))
    before = g.solve(X, W)
    g.update(A2, B2, C2)
    fresh = GPC(A2, B2, C2, **kw)
    after, ref = g.solve(X, W), fresh.solve(X, W)
    np.testing.assert_array_equal(after.sequence, ref.sequence)
    assert after.cost == ref.cost and not np.allclose(after.sequence, before.sequence)
    cond = GPC(A2, B2, C2, **{**kw, "solver": "condensed"})
    for name in ("A_pred", "B_pred", "C_pred", "F", "G"):  # same construction, bit for bit
        np.testing.assert_array_equal(getattr(g, name), getattr(cond, name))
    assert g.solver == "riccati" and cond.solver == "condensed" and "riccati" in repr(g)


def test_rank_deficiency_names_the_input():
    rng = np.random.default_rng(3)
    A, B, C = random_system(rng, 3, 2, 2)
    B[:, 1] = 0.0  # input 1 reaches nothing
    with pytest.raises(GPCRankError, match=r"Riccati.*u\(k\+0\)\[1\]"):
        GPC(A, B, C, N=5, Nu=3, Qu=0.0, solver="riccati")
    GPC(A, B, C, N=5, Nu=3, Qu=[0.0, 0.1], solver="riccati")
    B2 = np.column_stack([B[:, 0], B[:, 0]])  # two identical actuators without input weight
    with pytest.raises(GPCRankError, match=r"du\(k\+0\)\[1\]"):
        GPC(A, B2, C, N=5, Nu=3, N0=1, Qu=0.0, incremental=True, solver="riccati")


@pytest.mark.parametrize("bad", ["qr", "Riccati", None, 1])
def test_unknown_solver_is_an_error(bad):
    rng = np.random.default_rng(4)
    A, B, C = random_system(rng, 3, 1, 1)
    with pytest.raises(GPCError, match=r"^solver: expected one of 'condensed', 'riccati', 'auto'"):
        GPC(A, B, C, N=5, Nu=2, Qu=0.1, solver=bad)


def test_auto_follows_the_crossover_rule():
    rng = np.random.default_rng(5)
    A, B, C = random_system(rng, 10, 4, 3)
    for N, Nu in ((10, 5), (20, 19), (40, 39), (100, 99), (200, 5)):
        g = GPC(A, B, C, N=N, Nu=Nu, N0=1, Qu=0.1, incremental=True, solver="auto")
        want = "riccati" if riccati.prefer_riccati(N, Nu, 10, 4, 3) else "condensed"
        assert g.solver == want
    # the measured rule, at sizes of the measurement far from the crossover (docs/solvers.md
    # section 4): condensed at short horizons and at short control horizons, the recursion at long ones
    assert not riccati.prefer_riccati(5, 4, 2, 1, 1)  # measured 0.18 ms against 0.30 ms
    assert not riccati.prefer_riccati(80, 5, 14, 4, 3)  # 1.1 ms against 3.0 ms
    assert riccati.prefer_riccati(80, 79, 14, 4, 3)  # 67 ms against 5.5 ms
