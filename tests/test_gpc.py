"""State-space GPC (controllers.gpc.controller) against references built element by element in this file.

The reference criterion is written from paper 000, eq 9, by stepping the *original* model
forward with the decision vector (move blocking or integrated increments done by hand, no
augmented matrices, no G), and minimised with numpy.linalg.lstsq.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.gpc.controller import GPC, GPCError, GPCRankError, GPCSolution, prediction_matrices

# prediction matrices against a simulation: same operations in another order; the error is
# measured at 3e-15 of the largest entry (300 random systems, unstable ones included), so
# 1e-12 of it sits within three orders of the measurement with room for longer horizons
PRED_RTOL = 1e-12
PRED_ATOL = 1e-12
# the QR solution against lstsq of the element-by-element criterion: the error in the
# column-scaled norm against the least-squares perturbation bound eps (kappa + kappa^2 rho),
# rho = ||r|| / (||M|| ||z||) (Golub & Van Loan, thm 5.3.1), with the factor covering both the
# reference's and the QR solution's own error. On the hard cases the measured error is at most
# 0.53 times eps (kappa + kappa^2 rho); on small, well-conditioned random problems the rounding
# floor of the comparison itself dominates the first-order bound and the measured ratio reaches
# 26 (3000 random draws, at kappa 137), so the random cases take ten times that worst draw.
LS_BOUND_FACTOR = 4.0
RANDOM_LS_BOUND_FACTOR = 300.0
EPS = np.finfo(float).eps
# optimal cost against the criterion evaluated at the solution (a sum of squares of order 1 to
# 1e3 here): the relative error is measured at 1.2e-14 at most, so 1e-12 is within two orders
COST_RTOL = 1e-12
COST_ATOL = 0.0

#: examples per property here (the suite's hypothesis profile is loaded in conftest.py)
EXAMPLES = 40


# ---------------------------------------------------------------------------------------------
# references
# ---------------------------------------------------------------------------------------------


def random_system(rng, nx, nu, ny, radius=0.95):
    A = rng.standard_normal((nx, nx))
    A *= radius / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-3)
    return A, rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))


def weight_matrix(q, n):
    """Per-step square-root weight as a matrix, from the three accepted forms."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 0:
        return q * np.eye(n)
    if q.ndim == 1:
        return np.diag(q)
    return q


def simulate_criterion(A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental, z):
    """Residual vector of eq 9 and the predicted outputs, by stepping the model forward.

    ``z`` is the decision vector (Nu*nu,). Absolute: u(k+j) = z_j for j < Nu, then u(k+Nu-1) held.
    Incremental: X = [X(k); u(k-1)], u(k+j) = u(k+j-1) + z_j for j < Nu, then constant.
    """
    nx, nu = B.shape
    ny = C.shape[0]
    Wy, Wu = weight_matrix(Qy, ny), weight_matrix(Qu, nu)
    zs = np.asarray(z).reshape(Nu, nu)
    x = np.array(X[:nx], dtype=float)
    u = np.array(X[nx:], dtype=float) if incremental else None
    residual, outputs = [], []
    for j in range(N):
        if incremental:
            if j < Nu:
                u = u + zs[j]
        else:
            u = zs[min(j, Nu - 1)]
        x = A @ x + B @ u
        y = C @ x  # y(k+1+j)
        outputs.append(y)
        if j >= N0:
            residual.extend(Wy @ (y - W[j]))
    for j in range(Nu):
        residual.extend(Wu @ zs[j])
    return np.array(residual), np.array(outputs)


def criterion_matrix(A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental):
    """The criterion as ``r(z) = M z - b``, column by column from unit decision vectors.

    The columns come from simulations at zero state and zero reference, where ``r`` is linear in
    ``z``, so they carry no cancellation against a large free response; ``b = -r(0)`` comes from
    the simulation at the actual ``X`` and ``W``.
    """
    nx, nu = B.shape
    n = Nu * nu
    X0, W0 = np.zeros_like(X), np.zeros_like(W)
    M = np.column_stack(
        [simulate_criterion(A, B, C, X0, W0, Qy, Qu, N, Nu, N0, incremental, e)[0] for e in np.eye(n)]
    )
    r0, _ = simulate_criterion(A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental, np.zeros(n))
    return M, -r0


def lstsq_reference(A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental):
    """numpy.linalg.lstsq of the criterion, on equilibrated columns (inputs of different units).

    Returns the solution, the column norms ``d`` and the condition number of ``M / d``.
    """
    M, b = criterion_matrix(A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental)
    d = np.linalg.norm(M, axis=0)
    zs, *_ = np.linalg.lstsq(M / d, b, rcond=None)
    return zs / d, d, np.linalg.cond(M / d)


def ls_error_and_bound(z, A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental, factor=LS_BOUND_FACTOR):
    """Scaled error of ``z`` against the lstsq reference and the perturbation bound on it."""
    args = (A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental)
    M, b = criterion_matrix(*args)
    z_ref, d, kappa = lstsq_reference(*args)
    rho = np.linalg.norm(M @ z_ref - b) / (np.linalg.norm(M / d, 2) * np.linalg.norm(d * z_ref))
    bound = factor * EPS * (kappa + kappa**2 * rho)
    err = np.linalg.norm(d * (z - z_ref)) / np.linalg.norm(d * z_ref)
    return err, bound, z_ref, kappa, rho


def assert_solution_matches(sol, A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental):
    nu = B.shape[1]
    args = (A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental)
    z = sol.sequence.ravel()
    err, bound, z_ref, kappa, rho = ls_error_and_bound(z, *args, factor=RANDOM_LS_BOUND_FACTOR)
    assert err <= bound, f"scaled error {err:.3g} > bound {bound:.3g} (kappa {kappa:.3g}, rho {rho:.3g})"
    np.testing.assert_array_equal(sol.move, sol.sequence[0])
    assert sol.sequence.shape == (Nu, nu)
    residual, outputs = simulate_criterion(*args, z)
    np.testing.assert_allclose(sol.cost, residual @ residual, rtol=COST_RTOL, atol=COST_ATOL)
    r_ref, _ = simulate_criterion(*args, z_ref)
    np.testing.assert_allclose(sol.cost, r_ref @ r_ref, rtol=COST_RTOL, atol=COST_ATOL)
    y_atol = PRED_ATOL * np.abs(outputs).max()
    np.testing.assert_allclose(sol.predicted, outputs, rtol=PRED_RTOL, atol=y_atol)


# ---------------------------------------------------------------------------------------------
# prediction matrices (eqs 7-8)
# ---------------------------------------------------------------------------------------------


@settings(max_examples=EXAMPLES)
@given(
    seed=st.integers(0, 2**32 - 1),
    nx=st.integers(1, 5),
    nu=st.integers(1, 3),
    ny=st.integers(1, 3),
    N=st.integers(1, 7),
)
def test_prediction_matrices_against_simulation(seed, nx, nu, ny, N):
    rng = np.random.default_rng(seed)
    A, B, C = random_system(rng, nx, nu, ny, radius=1.3)  # unstable too
    F, G = prediction_matrices(A, B, C, N)
    assert F.shape == (N * ny, nx) and G.shape == (N * ny, N * nu)

    def outputs(x0, inputs):
        x, ys = x0.copy(), []
        for j in range(N):
            x = A @ x + B @ inputs[j]
            ys.append(C @ x)
        return np.concatenate(ys)

    zero_u = np.zeros((N, nu))
    F_ref = np.column_stack([outputs(np.eye(nx)[l], zero_u) for l in range(nx)])
    G_ref = np.empty((N * ny, N * nu))
    for j in range(N):
        for i in range(nu):
            inputs = np.zeros((N, nu))
            inputs[j, i] = 1.0  # unit input at step k+j only
            G_ref[:, j * nu + i] = outputs(np.zeros(nx), inputs)
    np.testing.assert_allclose(F, F_ref, rtol=PRED_RTOL, atol=PRED_ATOL * np.abs(F_ref).max())
    np.testing.assert_allclose(G, G_ref, rtol=PRED_RTOL, atol=PRED_ATOL * np.abs(G_ref).max())
    for i in range(N):  # lower block triangular, exactly zero above
        assert np.all(G[i * ny : (i + 1) * ny, (i + 1) * nu :] == 0.0)


def test_incremental_prediction_model_is_eq5():
    rng = np.random.default_rng(11)
    A, B, C = random_system(rng, 3, 2, 2)
    g = GPC(A, B, C, N=5, Nu=2, N0=1, Qu=0.1, incremental=True)
    np.testing.assert_array_equal(g.A_pred, np.block([[A, B], [np.zeros((2, 3)), np.eye(2)]]))
    np.testing.assert_array_equal(g.B_pred, np.vstack([B, np.eye(2)]))
    np.testing.assert_array_equal(g.C_pred, np.hstack([C, np.zeros((2, 2))]))
    assert (g.nx, g.nu, g.ny, g.nx_pred, g.N, g.Nu, g.N0, g.incremental) == (3, 2, 2, 5, 5, 2, 1, True)
    a = GPC(A, B, C, N=5, Nu=2)
    np.testing.assert_array_equal(a.A_pred, A)
    assert a.nx_pred == 3 and not a.incremental
    with pytest.raises(ValueError):
        a.A_pred[0, 0] = 1.0  # read-only


def test_move_blocking_matrix():
    # G over the decision variable == full G times the blocking matrix written out by hand
    rng = np.random.default_rng(5)
    A, B, C = random_system(rng, 4, 2, 3)
    N, Nu = 7, 3
    _, G_full = prediction_matrices(A, B, C, N)
    E_abs = np.zeros((N * 2, Nu * 2))
    E_inc = np.zeros((N * 2, Nu * 2))
    for j in range(N):
        E_abs[j * 2 : j * 2 + 2, min(j, Nu - 1) * 2 : min(j, Nu - 1) * 2 + 2] = np.eye(2)
        if j < Nu:
            E_inc[j * 2 : j * 2 + 2, j * 2 : j * 2 + 2] = np.eye(2)
    g = GPC(A, B, C, N, Nu, Qu=0.1)
    np.testing.assert_allclose(g.G, G_full @ E_abs, rtol=PRED_RTOL, atol=PRED_ATOL)
    gi = GPC(A, B, C, N, Nu, Qu=0.1, incremental=True)
    _, G_aug = prediction_matrices(gi.A_pred, gi.B_pred, gi.C_pred, N)
    np.testing.assert_allclose(gi.G, G_aug @ E_inc, rtol=PRED_RTOL, atol=PRED_ATOL)


# ---------------------------------------------------------------------------------------------
# the QR solution against lstsq (eqs 9-15)
# ---------------------------------------------------------------------------------------------

NX, NU, NY, N_, NU_, N0_ = 5, 3, 2, 9, 3, 2

_wrng = np.random.default_rng(2024)
WEIGHTS = {
    "scalar": (1.5, 0.3),
    "vector": ([1.0, 2.5], [0.1, 0.5, 0.2]),
    # non-symmetric, non-triangular factors, to catch Qy vs Qy^T mix-ups
    "matrix": (
        _wrng.standard_normal((NY, NY)) + 2.0 * np.eye(NY),
        _wrng.standard_normal((NU, NU)) * 0.3 + 0.5 * np.eye(NU),
    ),
}


@pytest.mark.parametrize("incremental", [False, True], ids=["absolute", "incremental"])
@pytest.mark.parametrize("weights", list(WEIGHTS), ids=list(WEIGHTS))
@pytest.mark.parametrize("reference", ["setpoint", "trajectory"])
@pytest.mark.parametrize("seed", [0, 1])
def test_solution_equals_lstsq_mimo(incremental, weights, reference, seed):
    rng = np.random.default_rng(seed)
    A, B, C = random_system(rng, NX, NU, NY)
    Qy, Qu = WEIGHTS[weights]
    g = GPC(A, B, C, N=N_, Nu=NU_, N0=N0_, Qy=Qy, Qu=Qu, incremental=incremental)
    X = rng.standard_normal(NX + (NU if incremental else 0))
    if reference == "setpoint":
        w = rng.standard_normal(NY)
        W = np.tile(w, (N_, 1))
    else:
        W = w = rng.standard_normal((N_, NY))
    sol = g.solve(X, w)
    assert_solution_matches(sol, A, B, C, X, W, Qy, Qu, N_, NU_, N0_, incremental)


def test_solution_equals_lstsq_without_input_weight():
    # Qu = 0 is fine when the outputs see every input (ny >= nu here)
    rng = np.random.default_rng(3)
    A, B, C = random_system(rng, 4, 2, 3)
    for incremental in (False, True):
        g = GPC(A, B, C, N=6, Nu=3, N0=1, Qy=[1.0, 0.5, 2.0], Qu=0.0, incremental=incremental)
        X = rng.standard_normal(g.nx_pred)
        W = rng.standard_normal((6, 3))
        assert_solution_matches(g.solve(X, W), A, B, C, X, W, [1.0, 0.5, 2.0], 0.0, 6, 3, 1, incremental)


@settings(max_examples=EXAMPLES)
@given(
    seed=st.integers(0, 2**32 - 1),
    nx=st.integers(1, 5),
    nu=st.integers(1, 3),
    ny=st.integers(1, 3),
    N=st.integers(1, 8),
    data=st.data(),
)
def test_solution_equals_lstsq_random(seed, nx, nu, ny, N, data):
    Nu = data.draw(st.integers(1, N), label="Nu")
    N0 = data.draw(st.integers(0, N - 1), label="N0")
    incremental = data.draw(st.booleans(), label="incremental")
    rng = np.random.default_rng(seed)
    A, B, C = random_system(rng, nx, nu, ny)
    Qy = rng.uniform(0.2, 2.0, ny)
    Qu = rng.uniform(0.05, 1.0, nu)
    g = GPC(A, B, C, N, Nu, N0, Qy=Qy, Qu=Qu, incremental=incremental)
    X = rng.standard_normal(g.nx_pred)
    W = rng.standard_normal((N, ny))
    assert_solution_matches(g.solve(X, W), A, B, C, X, W, Qy, Qu, N, Nu, N0, incremental)


def _hard_redundant(rng):
    # four drives on three degrees of freedom (dependent columns of B), small input weight
    A, B3, C = random_system(rng, 6, 3, 3)
    B = B3 @ rng.standard_normal((3, 4))
    return A, B, C, dict(N=10, Nu=4, N0=0, Qy=1.0, Qu=1e-3, incremental=False)


def _hard_double_integrator(rng):
    # platform positions and velocities at Ts = 10 ms, long horizon, marginally stable
    Ts = 0.01
    I2, Z2 = np.eye(2), np.zeros((2, 2))
    A = np.block([[I2, Ts * I2], [Z2, I2]])
    B = np.vstack([0.5 * Ts**2 * I2, Ts * I2 * (1.0 + rng.uniform(0, 0.1))])
    C = np.hstack([I2, Z2])
    return A, B, C, dict(N=30, Nu=10, N0=1, Qy=1.0, Qu=0.01, incremental=True)


def _hard_unstable(rng):
    A, B, C = random_system(rng, 4, 2, 2, radius=1.2)
    return A, B, C, dict(N=15, Nu=5, N0=0, Qy=[1.0, 3.0], Qu=0.1, incremental=False)


def _hard_badly_scaled(rng):
    # inputs in different units (volts and newton metres, say): columns 1e6 apart
    A, B, C = random_system(rng, 4, 2, 2)
    B = B * np.array([1e-3, 1e3])
    return A, B, C, dict(N=8, Nu=3, N0=1, Qy=1.0, Qu=[1e-4, 1e2], incremental=True)


HARD = {f.__name__[6:]: f for f in (_hard_redundant, _hard_double_integrator, _hard_unstable, _hard_badly_scaled)}


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("case", list(HARD), ids=list(HARD))
def test_solution_hard_cases(case, seed):
    rng = np.random.default_rng(100 + seed)
    A, B, C, kw = HARD[case](rng)
    g = GPC(A, B, C, **kw)
    X = rng.standard_normal(g.nx_pred)
    W = rng.standard_normal((kw["N"], C.shape[0]))
    args = (A, B, C, X, W, kw["Qy"], kw["Qu"], kw["N"], kw["Nu"], kw["N0"], kw["incremental"])
    z = g.solve(X, W).sequence.ravel()
    err, bound, _, kappa, rho = ls_error_and_bound(z, *args)
    assert err <= bound, f"scaled error {err:.3g} > bound {bound:.3g} (kappa {kappa:.3g}, rho {rho:.3g})"
    residual, _ = simulate_criterion(*args, z)
    np.testing.assert_allclose(g.solve(X, W).cost, residual @ residual, rtol=COST_RTOL, atol=COST_ATOL)


def test_scalar_reference_for_single_output():
    rng = np.random.default_rng(8)
    A, B, C = random_system(rng, 3, 1, 1)
    g = GPC(A, B, C, N=6, Nu=2, Qu=0.2)
    X = rng.standard_normal(3)
    s1, s2, s3 = g.solve(X, 0.7), g.solve(X, [0.7]), g.solve(X, np.full((6, 1), 0.7))
    np.testing.assert_array_equal(s1.sequence, s2.sequence)
    np.testing.assert_array_equal(s1.sequence, s3.sequence)
    assert s1.cost == s3.cost


def test_reference_rows_before_N0_are_not_used():
    rng = np.random.default_rng(9)
    A, B, C = random_system(rng, 4, 2, 2)
    g = GPC(A, B, C, N=8, Nu=3, N0=3, Qu=0.1, incremental=True)
    X = rng.standard_normal(6)
    W = rng.standard_normal((8, 2))
    W2 = W.copy()
    W2[:3] += 100.0
    a, b = g.solve(X, W), g.solve(X, W2)
    np.testing.assert_array_equal(a.sequence, b.sequence)
    assert a.cost == b.cost
    W3 = W.copy()
    W3[3] += 1.0
    assert not np.array_equal(g.solve(X, W3).sequence, a.sequence)


# ---------------------------------------------------------------------------------------------
# applied input (eq 16) and solution object
# ---------------------------------------------------------------------------------------------


def test_applied_input():
    rng = np.random.default_rng(4)
    A, B, C = random_system(rng, 4, 3, 2)
    absolute = GPC(A, B, C, N=6, Nu=2, Qu=0.2)
    X = rng.standard_normal(4)
    s = absolute.solve(X, [1.0, -1.0])
    np.testing.assert_array_equal(s.u, s.move)

    inc = GPC(A, B, C, N=6, Nu=2, N0=1, Qu=0.2, incremental=True)
    Xg = rng.standard_normal(7)
    u_prev = rng.standard_normal(3)
    s_est = inc.solve(Xg, [1.0, -1.0])
    s_prev = inc.solve(Xg, [1.0, -1.0], u_prev=u_prev)
    np.testing.assert_array_equal(s_est.u, Xg[4:] + s_est.move)
    np.testing.assert_array_equal(s_prev.u, u_prev + s_prev.move)
    # u_prev changes the applied input only: the prediction uses the estimated X_g in full
    np.testing.assert_array_equal(s_prev.sequence, s_est.sequence)
    assert s_prev.cost == s_est.cost


def test_solution_is_immutable_and_solve_has_no_side_effects():
    rng = np.random.default_rng(6)
    A, B, C = random_system(rng, 3, 2, 2)
    g = GPC(A, B, C, N=5, Nu=2, Qu=0.1)
    X = rng.standard_normal(3)
    X0 = X.copy()
    s1 = g.solve(X, [0.5, 0.2])
    s2 = g.solve(X, [0.5, 0.2])
    np.testing.assert_array_equal(X, X0)
    np.testing.assert_array_equal(s1.sequence, s2.sequence)
    assert isinstance(s1, GPCSolution)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s1.cost = 0.0
    for name in ("sequence", "move", "u", "predicted"):
        with pytest.raises(ValueError):
            getattr(s1, name)[0] = 1.0
    assert isinstance(s1.cost, float)


def _siso_eq31(Ts=0.1):
    # y'' + 2 y' + y = u (paper 000, eq 31), states [y, y'], zero-order hold via expm
    Ac = np.array([[0.0, 1.0], [-1.0, -2.0]])
    Bc = np.array([[0.0], [1.0]])
    E = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * Ts)
    return E[:2, :2], E[:2, 2:], np.array([[1.0, 0.0]])


def test_steady_state_on_target():
    # Paper 000, Figs 3-4 settings: at an equilibrium with y = w the incremental algorithm asks
    # for no move; the absolute one, penalising u itself, moves away from the equilibrium input.
    A, B, C = _siso_eq31()
    w = 1.0
    u_ss = 1.0  # static gain of eq 31 is 1
    X_ss = np.linalg.solve(np.eye(2) - A, B[:, 0] * u_ss)
    inc = GPC(A, B, C, N=10, Nu=9, N0=1, Qu=0.01, incremental=True)
    s = inc.solve(np.concatenate([X_ss, [u_ss]]), w)
    scale = 1e-12
    np.testing.assert_allclose(s.sequence, 0.0, atol=scale)
    np.testing.assert_allclose(s.u, u_ss, rtol=1e-12)
    assert s.cost <= scale**2 * 1e3
    absolute = GPC(A, B, C, N=10, Nu=10, N0=0, Qu=0.01)
    sa = absolute.solve(X_ss, w)
    assert sa.u[0] < u_ss - 1e-6, f"absolute algorithm kept u = {sa.u[0]!r} at the target"


# ---------------------------------------------------------------------------------------------
# update()
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("incremental", [False, True], ids=["absolute", "incremental"])
def test_update_equals_fresh_controller(incremental):
    rng = np.random.default_rng(12)
    A1, B1, C1 = random_system(rng, 4, 3, 2)
    A2, B2, C2 = random_system(rng, 4, 3, 2)
    kw = dict(N=8, Nu=3, N0=2, Qy=[1.0, 2.0], Qu=WEIGHTS["matrix"][1], incremental=incremental)
    g = GPC(A1, B1, C1, **kw)
    X = rng.standard_normal(g.nx_pred)
    W = rng.standard_normal((8, 2))
    before = g.solve(X, W)
    g.update(A2, B2, C2)
    fresh = GPC(A2, B2, C2, **kw)
    after, ref = g.solve(X, W), fresh.solve(X, W)
    # one code path on the same numbers: bit-identical, the property the C comparison relies on
    np.testing.assert_array_equal(after.sequence, ref.sequence)
    np.testing.assert_array_equal(after.predicted, ref.predicted)
    assert after.cost == ref.cost
    for name in ("A_pred", "B_pred", "C_pred", "F", "G"):
        np.testing.assert_array_equal(getattr(g, name), getattr(fresh, name))
    assert not np.allclose(after.sequence, before.sequence)
    g.update(A1, B1, C1)  # and back (the spare arrays are reused)
    np.testing.assert_array_equal(g.solve(X, W).sequence, before.sequence)


def test_failed_update_leaves_controller_unchanged():
    rng = np.random.default_rng(13)
    A, B, C = random_system(rng, 3, 2, 2)
    g = GPC(A, B, C, N=5, Nu=2, Qu=0.0)
    X = rng.standard_normal(3)
    before = g.solve(X, [1.0, 0.0])
    B_blind = B.copy()
    B_blind[:, 1] = 0.0  # input 1 reaches nothing, and Qu = 0
    with pytest.raises(GPCRankError):
        g.update(A, B_blind, C)
    with pytest.raises(GPCError, match="^B:"):
        g.update(A, B[:, :1], C)
    after = g.solve(X, [1.0, 0.0])
    np.testing.assert_array_equal(after.sequence, before.sequence)
    np.testing.assert_array_equal(g.B_pred, B)


# ---------------------------------------------------------------------------------------------
# bad arguments
# ---------------------------------------------------------------------------------------------

_brng = np.random.default_rng(99)
A0, B0, C0 = random_system(_brng, 3, 2, 2)
GOOD = dict(A=A0, B=B0, C=C0, N=6, Nu=3, N0=1, Qy=1.0, Qu=0.1, incremental=False)


def _nan(a):
    a = np.array(a, dtype=float)
    a.flat[0] = np.nan
    return a


BAD_CONSTRUCTION = [
    ("A 1-D", dict(A=np.ones(3)), "A: expected a 2-D array"),
    ("A not square", dict(A=np.ones((3, 2))), r"A: expected a square matrix \(nx, nx\), got shape \(3, 2\)"),
    ("A nan", dict(A=_nan(A0)), "A: expected finite numbers, got 1 non-finite entry"),
    ("A strings", dict(A=[["a"]]), "A: expected an array of real numbers"),
    ("B rows", dict(B=np.ones((2, 2))), r"B: expected shape \(3, cols\), got \(2, 2\)"),
    ("B 1-D", dict(B=np.ones(3)), "B: expected a 2-D array"),
    ("B no input", dict(B=np.ones((3, 0))), "B: expected a non-empty matrix"),
    ("B inf", dict(B=np.full((3, 2), np.inf)), "B: expected finite numbers, got 6 non-finite entries"),
    ("C cols", dict(C=np.ones((2, 4))), r"C: expected shape \(rows, 3\), got \(2, 4\)"),
    ("C nan", dict(C=_nan(C0)), "C: expected finite numbers"),
    ("N zero", dict(N=0), "N: expected a prediction horizon >= 1, got 0"),
    ("N float", dict(N=6.0), "N: expected an integer, got 6.0 of type float"),
    ("N bool", dict(N=True), "N: expected an integer, got the boolean True"),
    ("Nu zero", dict(Nu=0), r"Nu: expected a control horizon with 1 <= Nu <= N = 6, got 0"),
    ("Nu above N", dict(Nu=7), r"Nu: expected a control horizon with 1 <= Nu <= N = 6, got 7"),
    ("N0 negative", dict(N0=-1), r"N0: expected an initial insensitivity horizon with 0 <= N0 < N = 6, got -1"),
    ("N0 equal N", dict(N0=6), r"N0: .*0 <= N0 < N = 6, got 6"),
    ("Qy negative scalar", dict(Qy=-1.0), r"Qy: expected non-negative weights, got -1.0"),
    ("Qy negative entry", dict(Qy=[1.0, -0.5]), r"Qy: expected non-negative weights, got \[1.0, -0.5\]"),
    ("Qy vector length", dict(Qy=[1.0, 2.0, 3.0]), r"Qy: expected a scalar, a vector of shape \(2,\) .*\(3,\)"),
    ("Qy matrix not square", dict(Qy=np.ones((2, 3))), r"Qy: expected a square matrix of shape \(2, 2\).*\(2, 3\)"),
    ("Qy matrix size", dict(Qy=np.eye(3)), r"Qy: expected a square matrix of shape \(2, 2\).*\(3, 3\)"),
    ("Qy 3-D", dict(Qy=np.ones((2, 2, 2))), r"Qy: expected a square matrix .*got shape \(2, 2, 2\)"),
    ("Qy nan", dict(Qy=np.nan), "Qy: expected finite numbers"),
    ("Qu negative", dict(Qu=-0.1), "Qu: expected non-negative weights"),
    ("Qu vector length", dict(Qu=[0.1]), r"Qu: expected a scalar, a vector of shape \(2,\) \(one per input"),
    ("Qu matrix size", dict(Qu=np.eye(3)), r"Qu: expected a square matrix of shape \(2, 2\)"),
    ("incremental string", dict(incremental="yes"), "incremental: expected True or False, got 'yes'"),
]


@pytest.mark.parametrize(
    "changes, message", [c[1:] for c in BAD_CONSTRUCTION], ids=[c[0] for c in BAD_CONSTRUCTION]
)
def test_bad_construction(changes, message):
    with pytest.raises(GPCError, match=message):
        GPC(**{**GOOD, **changes})


def test_unknown_option_is_an_error():
    with pytest.raises(TypeError):
        GPC(**GOOD, lamda=0.1)


def test_rank_deficient_stack_names_the_input():
    B = B0.copy()
    B[:, 1] = 0.0  # input 1 reaches nothing
    with pytest.raises(GPCRankError, match=r"\[Qy G; Qu\]: expected full column rank 6 .*u\(k\+0\)\[1\]"):
        GPC(**{**GOOD, "B": B, "Qu": 0.0})
    # the input weight on that input alone removes the deficiency
    GPC(**{**GOOD, "B": B, "Qu": [0.0, 0.1]})
    # two identical actuators (redundant drives) without input weight
    B2 = np.column_stack([B0[:, 0], B0[:, 0]])
    with pytest.raises(GPCRankError, match=r"du\(k\+0\)\[1\]"):
        GPC(**{**GOOD, "B": B2, "Qu": 0.0, "incremental": True})
    # all weights zero
    with pytest.raises(GPCRankError):
        GPC(**{**GOOD, "Qy": 0.0, "Qu": 0.0})
    assert issubclass(GPCRankError, GPCError) and issubclass(GPCError, ValueError)


def test_prediction_matrices_bad_arguments():
    with pytest.raises(GPCError, match="N: expected a prediction horizon >= 1"):
        prediction_matrices(A0, B0, C0, 0)
    with pytest.raises(GPCError, match=r"B: expected shape \(3, cols\)"):
        prediction_matrices(A0, B0.T, C0, 3)


_abs = GPC(**GOOD)
_inc = GPC(**{**GOOD, "incremental": True})
X_ABS, X_INC, W_OK = np.zeros(3), np.zeros(5), np.zeros(2)

BAD_SOLVE = [
    ("X short", _abs, dict(X=np.zeros(2)), r"X: expected shape \(3,\) \(nx: X\(k\)\), got \(2,\)"),
    ("X column", _abs, dict(X=np.zeros((3, 1))), r"X: expected shape \(3,\)"),
    ("X not augmented", _inc, dict(X=np.zeros(3)), r"X: expected shape \(5,\) \(nx \+ nu: \[X\(k\); u\(k-1\)"),
    ("X nan", _abs, dict(X=_nan(X_ABS)), "X: expected finite numbers"),
    ("w wrong length", _abs, dict(w=np.zeros(3)), r"w: expected a reference trajectory of shape \(6, 2\)"),
    ("w wrong rows", _abs, dict(w=np.zeros((5, 2))), r"w: .*got shape \(5, 2\)"),
    ("w transposed", _abs, dict(w=np.zeros((2, 6))), r"w: .*got shape \(2, 6\)"),
    ("w scalar for ny=2", _abs, dict(w=1.0), r"w: .*setpoint of shape \(2,\), got shape \(\)"),
    ("w nan", _abs, dict(w=_nan(np.zeros((6, 2)))), "w: expected finite numbers"),
    ("u_prev absolute", _abs, dict(u_prev=np.zeros(2)), "u_prev: expected None for the absolute algorithm"),
    ("u_prev length", _inc, dict(u_prev=np.zeros(3)), r"u_prev: expected shape \(2,\)"),
    ("u_prev inf", _inc, dict(u_prev=[np.inf, 0.0]), "u_prev: expected finite numbers"),
]


@pytest.mark.parametrize("ctrl, changes, message", [c[1:] for c in BAD_SOLVE], ids=[c[0] for c in BAD_SOLVE])
def test_bad_solve(ctrl, changes, message):
    args = {"X": X_INC if ctrl.incremental else X_ABS, "w": W_OK, **changes}
    with pytest.raises(GPCError, match=message):
        ctrl.solve(**args)


BAD_UPDATE = [
    ("A size", dict(A=np.eye(4)), r"A: expected shape \(3, 3\), got \(4, 4\)"),
    ("B inputs", dict(B=np.ones((3, 3))), r"B: expected shape \(3, 2\), got \(3, 3\)"),
    ("C outputs", dict(C=np.ones((1, 3))), r"C: expected shape \(2, 3\), got \(1, 3\)"),
    ("A nan", dict(A=_nan(A0)), "A: expected finite numbers"),
    ("C inf", dict(C=np.full((2, 3), -np.inf)), "C: expected finite numbers"),
]


@pytest.mark.parametrize("changes, message", [c[1:] for c in BAD_UPDATE], ids=[c[0] for c in BAD_UPDATE])
@pytest.mark.parametrize("incremental", [False, True], ids=["absolute", "incremental"])
def test_bad_update(changes, message, incremental):
    g = GPC(**{**GOOD, "incremental": incremental})
    with pytest.raises(GPCError, match=message):
        g.update(**{"A": A0, "B": B0, "C": C0, **changes})
