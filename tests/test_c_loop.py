"""The compiled C loop against the numpy reference and independent references, on LTI plants.

* ZOH (``gpcgen_zoh``) against ``scipy.linalg.expm`` of the augmented matrix, every Pade degree
  and many squarings, and its split for drive states against the exponential in 30 digits (mpmath);
* one GPC step against ``numpy.linalg.lstsq`` on the stacked system built element by element here;
* the square-root Kalman iteration at create against ``scipy.linalg.solve_discrete_are``;
* whole closed-loop runs of the SISO and MIMO scenario files: inputs and estimates at every sample
  against :func:`controllers.experiments.lti.run_scenario` (the numpy GPC and observers), through ctypes
  and through the C harness;
* the numpy twin of the loop (:class:`controllers.loop.reference.ReferenceLoop`) against the same runs.

The C code is compiled once per pytest run (a fixture of the widest scope; the build is cached
by content in pytest's temporary directory).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from controllers.loop import model as loop_model
from controllers.loop import binding
from controllers.loop import build as loopbuild
from controllers.experiments import lti_c
from controllers.loop.reference import ReferenceLoop
from controllers.engine.plants import LTIPlant, StepDisturbance, discretise_system
from controllers.experiments.lti import run_scenario
from controllers.experiments.lti_scenario import load_scenario
from controllers.experiments.scenario_file import scenario_path
from conftest import LTI_SCENARIOS, random_lti_models as _rng_models

#: Closed-loop agreement of C and numpy, per sample and entry: |c - r| <= RTOL |r| + FLOOR, a
#: relative error of 1e-9 at every sample.
LOOP_RTOL = 1e-9
#: The absolute floor, FLOOR = FLOOR_EPS eps max|r| with the maximum over the run for that signal:
#: where a signal crosses zero its entries are sums of terms of the signal's size that cancel, and
#: both backends carry an absolute rounding error of a few eps times that size there (a pure
#: |r|-relative test would ask for more digits than exist). Measured 50.5 eps of the peak on
#: mimo-offset (with two OpenBLAS kernels alike): the stack's condition number (about 190) times
#: 0.27 eps. 512 eps ~ 1.1e-13 is ten times the measurement, four orders of magnitude below RTOL,
#: so the floor relaxes only entries within ~1e-4 of a zero crossing.
FLOOR_EPS = 512.0
# ZOH against scipy's expm: max |error| <= ZOH_K * eps * ||[A B]|| * (1 + squarings), the squarings
# of scaling and squaring being ceil(log2(||Ac Ts||_1 / 5.37)) (Higham's theta_13). Measured at most
# 1.2 with no squaring and 0.43 per (1 + squarings) at ||Ac Ts||_1 = 3.7e3 (ten squarings); 20 is
# within two orders of both.
ZOH_K = 20.0
# The hand-made hard cases: the stiff drive pole (||Ac Ts||_1 = 4, no squaring, eigenvalues 0 to
# -3.95) is measured at 29 eps ||[A B]|| = 6.4e-15, above the random cases' bound; 1e-13 is 16 times it.
ZOH_HARD_RTOL = 1e-13
#: One GPC solve against lstsq: relative to the solution's norm, scaled by the stack's condition.
#: That is about 450 eps per unit of condition; measured at most 0.75 eps (two OpenBLAS kernels).
GPC_RTOL = 1e-13
#: Kalman factor and gains against the DARE solution (the iteration stops at tol = 1e-12).
KALMAN_RTOL = 1e-9

SCENARIOS = LTI_SCENARIOS


def _floor(r):
    return FLOOR_EPS * np.finfo(float).eps * np.max(np.abs(r), axis=0, keepdims=True)


def _close(c, r, rtol=LOOP_RTOL):
    c, r = np.asarray(c), np.asarray(r)
    return np.abs(c - r) <= rtol * np.abs(r) + _floor(r)


def _worst(c, r, rtol=LOOP_RTOL):
    """The largest |c - r| / (|r| + FLOOR / rtol): at most rtol where :func:`_close` holds."""
    c, r = np.asarray(c), np.asarray(r)
    scale = np.abs(r) + _floor(r) / rtol
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.where(scale > 0, np.abs(c - r) / scale, np.where(c == r, 0.0, np.inf))
    return float(np.max(q))


def test_agreement_is_relative_at_every_sample():
    """The loop check holds every entry to LOOP_RTOL of itself: an entry of 1e-3 of its signal's
    peak off by 1e-10 (1e-7 of itself) fails, one off by 1e-13 (1e-10) passes, and an exact
    zero crossing is held to the rounding floor only."""
    r = np.array([[1.0], [1e-3], [0.0]])
    c = r.copy()
    assert _close(c, r).all()
    c[1, 0] += 1e-10
    assert not _close(c, r).all() and _worst(c, r) > LOOP_RTOL
    c[1, 0] = r[1, 0] + 1e-13
    assert _close(c, r).all() and _worst(c, r) <= LOOP_RTOL
    c[2, 0] = 10 * FLOOR_EPS * np.finfo(float).eps      # ten times the floor (1.1e-12)
    assert not _close(c, r).all()
    c[2, 0] = 1e-15
    assert _close(c, r).all()


@pytest.fixture(scope="session")
def lti(lti_library):
    """Library with the scenario models and the random one-step models; the model specs by key
    (the session's shared build, tests/conftest.py)."""
    return lti_library


@pytest.fixture(scope="session")
def reference_runs(lti_reference_runs):
    return lti_reference_runs


# ---------------------------------------------------------------------------------------------
# zero-order hold
# ---------------------------------------------------------------------------------------------


def _zoh_reference(Ac, Bc, Ts):
    nx, nb = Bc.shape
    Z = np.zeros((nx + nb, nx + nb))
    Z[:nx, :nx] = Ac * Ts
    Z[:nx, nx:] = Bc * Ts
    E = scipy.linalg.expm(Z)
    return E[:nx, :nx], E[:nx, nx:]


def _zoh_bound(Ac, Ts, size):
    norm = np.linalg.norm(np.asarray(Ac) * Ts, 1)
    squarings = max(0, int(np.ceil(np.log2(norm / 5.37)))) if norm > 0 else 0
    return ZOH_K * np.finfo(float).eps * size * (1 + squarings)


@pytest.mark.parametrize("scale", [1e-4, 3e-2, 0.2, 0.7, 1.6, 4.0, 50.0, 3e3])
@pytest.mark.parametrize("seed", [0, 1])
def test_zoh_matches_scipy_expm(lti, scale, seed):
    """Every Pade degree (3, 5, 7, 9 and 13) and up to ~12 squarings, against scipy.linalg.expm."""
    lib, _ = lti
    rng = np.random.default_rng(seed)
    nx, nb = 6, 3
    R = rng.normal(size=(nx, nx))
    if scale > 10:  # stiff but stable, as a drive pole next to slow mechanics: exp stays bounded
        R -= (np.max(np.linalg.eigvals(R).real) + 0.5) * np.eye(nx)
    Ac = R * scale / nx
    Bc = rng.normal(size=(nx, nb))
    Ts = 1.0
    st, A, Bd = lib.zoh(Ac, Bc, Ts)
    assert lib.status_name(st) == "GPCGEN_OK"
    A_ref, B_ref = _zoh_reference(Ac, Bc, Ts)
    size = np.linalg.norm(np.hstack([A_ref, B_ref]))
    bound = _zoh_bound(Ac, Ts, size)
    assert np.max(np.abs(A - A_ref)) <= bound, np.max(np.abs(A - A_ref)) / bound
    assert np.max(np.abs(Bd - B_ref)) <= bound, np.max(np.abs(Bd - B_ref)) / bound


def test_zoh_hard_cases(lti):
    """Nilpotent (a double integrator chain), a stiff drive pole next to slow mechanics, zero."""
    lib, _ = lti
    cases = [
        (np.diag(np.ones(4), 1)[:5, :5], np.eye(5)[:, [4]], 0.1),
        (np.array([[0.0, 1.0, 0.0], [0.0, -0.5, 40.0], [0.0, 0.0, -3950.0]]), np.array([[0.0], [0.0], [377.0]]), 1e-3),
        (np.zeros((3, 3)), np.ones((3, 2)), 0.5),
    ]
    for Ac, Bc, Ts in cases:
        st, A, Bd = lib.zoh(Ac, Bc, Ts)
        assert st == 0
        A_ref, B_ref = _zoh_reference(Ac, Bc, Ts)
        size = np.linalg.norm(np.hstack([A_ref, B_ref]))
        assert np.max(np.abs(A - A_ref)) <= ZOH_HARD_RTOL * size, np.max(np.abs(A - A_ref)) / size
        assert np.max(np.abs(Bd - B_ref)) <= ZOH_HARD_RTOL * size, np.max(np.abs(Bd - B_ref)) / size


# The drive split (zoh.c, zoh_drives) against the whole augmented matrix's exponential in 30 digits
# (mpmath: scipy's own error at a pole of 1e3 / Ts, nine squarings, is larger than the split's): its
# errors are those of the mechanical block's exponential (no squaring) and of one solve with
# (M - d I), whose condition is at most 3 by the split's own test; measured at most 0.44 eps
# ||[A B]|| over the cases below (poles 1 to 1e3 over Ts, mechanics up to the pole's half). 20 eps
# is 45 times that.
ZOH_DRIVES_RTOL = 20 * np.finfo(float).eps


def _zoh_exact(Ac, Bc, Ts):
    import mpmath

    nx, nb = Bc.shape
    Z = np.zeros((nx + nb, nx + nb))
    Z[:nx, :nx] = Ac * Ts
    Z[:nx, nx:] = Bc * Ts
    with mpmath.workdps(30):
        E = np.array(mpmath.expm(mpmath.matrix(Z.tolist())).tolist(), dtype=float)
    return E[:nx, :nx], E[:nx, nx:]


def _drive_model(rng, nm, m, nb_extra, pole, mech):
    """A global-model shape: mechanics [[0, I], [0, A22]] scaled to ``mech`` (1-norm of M Ts with Ts
    = 1), m first-order drive states with poles ``pole`` (1/Ts) and gains, affine columns."""
    half = nm // 2
    M = np.zeros((nm, nm))
    M[:half, half:] = np.eye(half)
    M[half:, half:] = rng.normal(size=(half, half))
    M *= mech / np.linalg.norm(M, 1)
    Ac = np.zeros((nm + m, nm + m))
    Ac[:nm, :nm] = M
    Ac[half:nm, nm:] = rng.normal(size=(half, m)) * 0.3
    Ac[nm:, nm:] = -np.diag(pole * rng.uniform(1.0, 1.5, m))
    Bc = np.zeros((nm + m, m + nb_extra))
    Bc[nm:, :m] = np.diag(rng.uniform(0.5, 2.0, m) * pole)
    Bc[half:nm, m:] = rng.normal(size=(half, nb_extra))
    return Ac, Bc


@pytest.mark.parametrize("pole", [1.0, 3.9, 9.7, 60.0, 1e3])
@pytest.mark.parametrize("mech", [1e-3, 0.2, 0.49])
@pytest.mark.parametrize("seed", [0, 1])
def test_zoh_of_drive_states_matches_the_exact_exponential(lti, pole, mech, seed):
    """Models with trailing first-order drive states, as the robots' global model, in 30 digits; the
    split applies where the pole is at least 1 / Ts and twice ||M Ts||_1 (every case here)."""
    lib, _ = lti
    rng = np.random.default_rng(seed)
    Ac, Bc = _drive_model(rng, 6, 4, 1, pole, mech * pole if pole < 2 else mech)
    st, A, Bd = lib.zoh(Ac, Bc, 1.0)
    assert lib.status_name(st) == "GPCGEN_OK"
    A_ref, B_ref = _zoh_exact(Ac, Bc, 1.0)
    size = np.linalg.norm(np.hstack([A_ref, B_ref]))
    err = max(np.max(np.abs(A - A_ref)), np.max(np.abs(Bd - B_ref)))
    assert err <= ZOH_DRIVES_RTOL * size, err / (np.finfo(float).eps * size)


def test_zoh_of_the_global_robot_model_against_the_general_path(lti):
    """platform-4rrr's global model (drive states last) at random states: the split's error and the
    general path's (the same model with the drive states put first, a permutation that expm commutes
    with and that the split does not take), both against the exponential in 30 digits."""
    import modelgen

    lib, _ = lti
    model = modelgen.load("platform-4rrr")
    rng = np.random.default_rng(11)
    i, m = model.dof, model.n_drives
    nx = 2 * i + m
    order = np.r_[2 * i:nx, 0:2 * i]                       # drives first
    worst = {"split": 0.0, "general": 0.0}
    for _ in range(3):
        X = np.r_[model.home + rng.uniform(-0.01, 0.01, i), rng.uniform(-0.2, 0.2, i), rng.uniform(-0.3, 0.3, m)]
        Ac, Bc, c = (np.asarray(v, dtype=float) for v in model.global_linearization(X))
        Bc = np.hstack([Bc, c.reshape(-1, 1)])
        A_ref, B_ref = _zoh_exact(Ac, Bc, 1e-3)
        size = np.linalg.norm(np.hstack([A_ref, B_ref]))
        st, A, Bd = lib.zoh(Ac, Bc, 1e-3)
        assert st == 0
        worst["split"] = max(worst["split"], max(np.max(np.abs(A - A_ref)), np.max(np.abs(Bd - B_ref))) / size)
        st, Ap, Bp = lib.zoh(Ac[np.ix_(order, order)], Bc[order], 1e-3)
        assert st == 0
        back = np.argsort(order)
        A2, B2 = Ap[np.ix_(back, back)], Bp[back]
        worst["general"] = max(worst["general"], max(np.max(np.abs(A2 - A_ref)), np.max(np.abs(B2 - B_ref))) / size)
    # measured 0.41 eps ||[A B]|| with the split, 0.82 eps by the general path (degree 13, one squaring)
    eps = np.finfo(float).eps
    assert worst["split"] <= ZOH_DRIVES_RTOL
    assert worst["general"] <= ZOH_K * eps * 2                 # one squaring (||Z Ts||_1 about 10)


def test_zoh_of_input_columns_too_large_to_scale_down_whole(lti):
    """A column the power-of-two scaling cannot take below the target (1e301 over ||Ac Ts|| = 2e-3)
    leaves the others' scaling as it was: each column is scaled and unscaled by the same power."""
    lib, _ = lti
    Ac = np.array([[0.0, 1e-3], [0.0, -1e-3]])
    Bc = np.array([[0.0, 1.0], [1e301, 1.0]])
    st, A, Bd = lib.zoh(Ac, Bc, 1.0)
    assert st == 0
    A_ref, B_ref = _zoh_exact(Ac, Bc, 1.0)
    eps = np.finfo(float).eps
    for j in range(2):                       # relative to each column's own size (they differ by 1e301)
        assert np.max(np.abs(Bd[:, j] - B_ref[:, j])) <= ZOH_DRIVES_RTOL * np.max(np.abs(B_ref[:, j])), (j, Bd, B_ref)
    assert np.max(np.abs(A - A_ref)) <= 2 * eps


def test_zoh_of_drive_states_beside_the_split(lti):
    """Just outside the split's conditions (a pole below 1 / Ts, mechanics faster than half the pole,
    a drive row with an off-diagonal entry) the general path answers, as accurately."""
    lib, _ = lti
    rng = np.random.default_rng(7)
    slow = _drive_model(rng, 6, 2, 1, 0.9, 0.1)
    fast = _drive_model(rng, 6, 2, 1, 2.0, 1.2)
    coupled = _drive_model(rng, 6, 2, 1, 9.7, 0.2)
    coupled[0][6, 7] = 0.5
    for Ac, Bc in (slow, fast, coupled):
        st, A, Bd = lib.zoh(Ac, Bc, 1.0)
        assert st == 0
        A_ref, B_ref = _zoh_reference(Ac, Bc, 1.0)
        size = np.linalg.norm(np.hstack([A_ref, B_ref]))
        bound = _zoh_bound(Ac, 1.0, size)
        assert max(np.max(np.abs(A - A_ref)), np.max(np.abs(Bd - B_ref))) <= bound


def test_zoh_refuses_what_it_cannot_do(lti):
    lib, _ = lti
    # one infinity or NaN anywhere in Ac (7 x 7: four-entry blocks and a tail) or Bc is found
    rng = np.random.default_rng(5)
    Ac0, Bc0 = rng.normal(size=(7, 7)) * 0.1, rng.normal(size=(7, 3))
    for which, shape in (("A", Ac0.shape), ("B", Bc0.shape)):
        for k in range(int(np.prod(shape))):
            for bad in (np.inf, -np.inf, np.nan):
                Ac, Bc = Ac0.copy(), Bc0.copy()
                (Ac if which == "A" else Bc).flat[k] = bad
                assert lib.status_name(lib.zoh(Ac, Bc, 0.1)[0]) == "GPCGEN_ERR_MODEL_NONFINITE", (which, k, bad)
    assert lib.status_name(lib.zoh(Ac0, Bc0, 0.1)[0]) == "GPCGEN_OK"
    assert lib.status_name(lib.zoh(np.full((2, 2), np.nan), np.ones((2, 1)), 0.1)[0]) == "GPCGEN_ERR_MODEL_NONFINITE"
    assert lib.status_name(lib.zoh(np.eye(2) * 1e300, np.ones((2, 1)), 1.0)[0]) == "GPCGEN_ERR_MODEL_NONFINITE"
    assert lib.status_name(lib.zoh(np.eye(2), np.ones((2, 1)), -1.0)[0]) == "GPCGEN_ERR_MODEL_NONFINITE"


# ---------------------------------------------------------------------------------------------
# one GPC step against lstsq; the first Kalman iteration against the DARE
# ---------------------------------------------------------------------------------------------


def _stacked_reference(A, B, C, X, W, N, Nu, N0, Qy, Qu, incremental, u_prev):
    """The stacked system [Qy G; Qu] z = [Qy (w - f); 0] element by element, and its lstsq solution."""
    nx, nu, ny = A.shape[0], B.shape[1], C.shape[0]
    Ap = lambda i: np.linalg.matrix_power(A, i)  # noqa: E731
    xs, uh = X[:nx], (X[nx:] if incremental else np.zeros(nu))
    f = np.zeros((N, ny))
    G = np.zeros((N * ny, Nu * nu))
    for i in range(N):  # output y(k+1+i)
        x = Ap(i + 1) @ xs + sum(Ap(t) @ B @ uh for t in range(i + 1))
        f[i] = C @ x
        for j in range(Nu):  # decision block j: u(k+j) or du(k+j)
            if incremental:
                # du(k+j) acts on every input from k+j on
                blk = sum(C @ Ap(i - t) @ B for t in range(j, i + 1)) if j <= i else 0.0
            else:
                # u(k+j) for j < Nu-1; the last one is held to the end of the horizon
                last = range(j, i + 1) if j == Nu - 1 else ([j] if j <= i else [])
                blk = sum((C @ Ap(i - t) @ B for t in last), np.zeros((ny, nu)))
            G[i * ny:(i + 1) * ny, j * nu:(j + 1) * nu] = blk
    rows = slice(N0 * ny, N * ny)
    QyB = np.kron(np.eye(N - N0), Qy)
    M = np.vstack([QyB @ G[rows], np.kron(np.eye(Nu), Qu)])
    b = np.concatenate([QyB @ (W - f).reshape(-1)[rows], np.zeros(Nu * nu)])
    z, *_ = np.linalg.lstsq(M, b, rcond=None)
    cost = float(np.sum((M @ z - b) ** 2))
    return z, cost, np.linalg.cond(M), float(np.linalg.norm(b))


@pytest.mark.parametrize("incremental", [False, True])
@pytest.mark.parametrize("key", ["rand0", "rand1", "rand2"])
def test_first_move_is_the_least_squares_solution(lti, key, incremental):
    """Predictor structure: the first sample controls with x0 itself; non-diagonal weights, N0 > 0, Nu < N."""
    lib, specs = lti
    spec = specs[key]
    rng = np.random.default_rng(10 * int(key[-1]) + incremental)
    A, B = np.array(spec.linearization(np.zeros(spec.nx))[0]), np.array(spec.linearization(np.zeros(spec.nx))[1])
    C = spec.C
    nu, ny = spec.nu, spec.ny
    N, Nu, N0 = 8, 3, 1 if incremental else 0
    Qy = np.eye(ny) + 0.3 * np.tril(rng.normal(size=(ny, ny)), -1)
    Qu = 0.2 * np.eye(nu) + 0.05 * np.triu(rng.normal(size=(nu, nu)), 1)
    nxp = spec.nx + (nu if incremental else 0)
    x0 = rng.normal(size=nxp)
    u0 = rng.normal(size=nu)
    W = rng.normal(size=(N, ny))
    # process noise on X only: a random walk on more inputs than outputs would not be detectable
    Sq = np.diag(np.r_[np.full(spec.nx, 0.1), np.zeros(nxp - spec.nx)])
    settings = loop_model.LoopSettings.make(spec, N=N, Nu=Nu, N0=N0, incremental=incremental, Ts=0.1, observer="predictor",
                                       Qy=Qy, Qu=Qu, Sq=Sq, Sr=0.1 * np.eye(ny), x0=x0, u0=u0)
    loop = binding.CLoop(lib, spec, settings)
    u = loop.step(rng.normal(size=ny), W)
    z, cost, cond, bnorm = _stacked_reference(A, B, C, x0, W, N, Nu, N0, Qy, Qu, incremental, u0)
    tol = GPC_RTOL * cond * np.linalg.norm(z)
    np.testing.assert_allclose(loop.move, z[:nu], rtol=0, atol=tol)
    np.testing.assert_allclose(u, (u0 + z[:nu]) if incremental else z[:nu], rtol=0, atol=tol + 1e-15 * np.abs(u0).max())
    assert abs(loop.stats()["cost"] - cost) <= GPC_RTOL * cond * bnorm ** 2
    np.testing.assert_array_equal(loop.estimate, x0)


@pytest.mark.parametrize("key", ["rand1", "rand2"])
def test_first_kalman_iteration_reaches_the_dare(lti, key):
    """Rectangular, rank-deficient Sq and a rectangular Sr with a noise input G: P against the DARE."""
    lib, specs = lti
    spec = specs[key]
    rng = np.random.default_rng(3)
    nx, ny = spec.nx, spec.ny
    A = np.array(spec.linearization(np.zeros(nx))[0])
    A = A * 0.9 / np.max(np.abs(np.linalg.eigvals(A)))  # the rand models may be unstable: use a stable copy
    spec = loop_model.lti_model(f"test_kalman_{key}", A, np.array(spec.linearization(np.zeros(nx))[1]), spec.C, "discrete",
                           lib.path.parent / "lti")
    lib = binding.CLibrary(loopbuild.build_library([spec], lib.path.parent))
    G = rng.normal(size=(nx, nx - 1))
    Sq = rng.normal(size=(nx - 1, nx - 2)) @ np.diag([1.0] * (nx - 3) + [0.0]) @ rng.normal(size=(nx - 2, nx + 1))
    Sr = 0.1 * rng.normal(size=(ny, ny + 2))
    settings = loop_model.LoopSettings.make(spec, N=3, Nu=1, Ts=0.1, Qy=1.0, Qu=0.1, G=G, Sq=Sq, Sr=Sr, kalman_sweeps=0,
                                       kalman_tol=1e-13, kalman_max_iter=100000)
    loop = binding.CLoop(lib, spec, settings)
    loop.step(np.zeros(ny), np.zeros((3, ny)))
    C = spec.C
    Q = G @ Sq @ Sq.T @ G.T
    R = Sr @ Sr.T
    P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)
    kfg = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    np.testing.assert_allclose(loop.filter_gain, kfg, rtol=0, atol=KALMAN_RTOL * np.abs(kfg).max())
    S = loop.covariance_factor
    np.testing.assert_array_equal(np.triu(S, 1), 0.0)
    assert np.all(np.diag(S) >= 0)
    Sigma = P - kfg @ C @ P
    np.testing.assert_allclose(S @ S.T, Sigma, rtol=0, atol=KALMAN_RTOL * np.abs(Sigma).max())


# ---------------------------------------------------------------------------------------------
# whole closed-loop runs of the scenario files
# ---------------------------------------------------------------------------------------------


def _ctypes_run(lib, spec, sc, run, kalman_sweeps):
    """The run's plant (``LTIPlant``, as the reference) closed with the C loop through ctypes."""
    settings = next(c for c in sc.controllers if c.name == run.controller)
    case = next(c for c in sc.cases if c.name == run.case)
    loop = binding.CLoop(lib, spec, lti_c.scenario_settings(sc, spec, settings, run.observer, kalman_sweeps))
    p = sc.plant
    A, B, C = discretise_system(p.system.form, p.system.A, p.system.B, p.system.C, sc.Ts)
    plant = LTIPlant(A, B, C, sc.Ts, x0=p.x0, measurement_noise=p.measurement_noise, seed=p.seed,
                     disturbances=[StepDisturbance(d.at, d.time, d.value) for d in case.disturbances])
    W = lti_c.scenario_reference(sc, settings.N)
    us, xs, dus = [], [], []
    applied = None
    for k in range(sc.samples):
        y = plant.step(applied)
        u = loop.step(y, W[k + 1:k + 1 + settings.N] if sc.preview else W[k])
        us.append(u)
        xs.append(loop.estimate)
        dus.append(loop.move if settings.incremental else u - (us[-2] if len(us) > 1 else 0.0))
        applied = u
    return np.array(us), np.array(xs), np.array(dus)


@pytest.mark.parametrize("kalman_sweeps", [0, 1])
@pytest.mark.parametrize("name", SCENARIOS)
def test_closed_loop_matches_reference(lti, reference_runs, name, kalman_sweeps):
    """Every controller x observer x case: u, du and X_hat at every sample.

    ``kalman_sweeps = 1`` keeps iterating the filter warm-started every sample; on a fixed model
    that moves the gain by about the iteration's tolerance, well inside the loop tolerance.
    """
    lib, specs = lti
    sc = load_scenario(scenario_path(name))
    worst = {}
    for run in reference_runs[name].runs:
        u, xhat, du = _ctypes_run(lib, specs[name], sc, run, kalman_sweeps)
        for label, c, r in (("u", u, run.log.u), ("xhat", xhat, run.log.xhat), ("du", du, run.log.du)):
            assert c.shape == r.shape
            ok = _close(c, r)
            assert ok.all(), (run.name, label, np.argwhere(~ok)[:3], _worst(c, r))
            worst[(run.name, label)] = _worst(c, r)
    assert max(worst.values()) < LOOP_RTOL


@pytest.mark.parametrize("name", SCENARIOS)
def test_harness_reproduces_the_python_backend(build, reference_runs, name, tmp_path):
    """The C harness (generated LTI plant, noise table, disturbances) writes the Python backend's logs."""
    sc = load_scenario(scenario_path(name))
    result = run_scenario(sc, tmp_path / "out", figures=False, backend="c", build_dir=build)
    ref = reference_runs[name]
    assert [r.name for r in result.runs] == [r.name for r in ref.runs]
    for c, r in zip(result.runs, ref.runs):
        for label in ("y", "u", "du", "xhat", "w"):
            a, b = getattr(c.log, label), getattr(r.log, label)
            assert _close(a, b).all(), (c.name, label, _worst(a, b))
        np.testing.assert_array_equal(c.log.t, r.log.t)
        assert (tmp_path / "out" / f"{c.name}.csv").read_text().splitlines()[0] == ",".join(r.log.columns())
    assert (tmp_path / "out" / "summary.json").is_file()


@pytest.mark.parametrize("name", SCENARIOS)
def test_numpy_twin_matches_reference(lti, reference_runs, name):
    """:class:`ReferenceLoop` (the yardstick on robot models) is the reference loop on LTI models.

    Closed with the same ``LTIPlant``: a replay of the logged outputs would not do, since the
    controller alone (without the plant) can be unstable (the MIMO plant's zero at s = +0.5).
    """
    _, specs = lti
    sc = load_scenario(scenario_path(name))
    spec = specs[name]
    for run in reference_runs[name].runs[1:3]:  # absolute corrector-predictor, incremental predictor
        settings = next(c for c in sc.controllers if c.name == run.controller)
        case = next(c for c in sc.cases if c.name == run.case)
        twin = ReferenceLoop(spec, lti_c.scenario_settings(sc, spec, settings, run.observer, 0))
        p = sc.plant
        A, B, C = discretise_system(p.system.form, p.system.A, p.system.B, p.system.C, sc.Ts)
        plant = LTIPlant(A, B, C, sc.Ts, x0=p.x0, measurement_noise=p.measurement_noise, seed=p.seed,
                         disturbances=[StepDisturbance(d.at, d.time, d.value) for d in case.disturbances])
        W = lti_c.scenario_reference(sc, settings.N)
        us, xs = [], []
        applied = None
        for k in range(sc.samples):
            y = plant.step(applied)
            applied = twin.step(y, W[k + 1:k + 1 + settings.N] if sc.preview else W[k])
            us.append(applied)
            xs.append(twin.xhat)
        assert _close(np.array(us), run.log.u).all(), (run.name, _worst(np.array(us), run.log.u))
        assert _close(np.array(xs), run.log.xhat).all(), run.name


def test_scalar_kernels_match_reference(build, reference_runs):
    """The portable scalar kernels (-DGPCGEN_NO_SIMD) give the same closed loops as the SSE2 ones."""
    sc = load_scenario(scenario_path("mimo-offset"))
    spec = lti_c.scenario_model(sc, build / "lti")
    lib = binding.CLibrary(loopbuild.build_library([spec], build, extra=["-DGPCGEN_NO_SIMD"]))
    for run in reference_runs["mimo-offset"].runs[::3]:
        u, xhat, _ = _ctypes_run(lib, spec, sc, run, 1)
        assert _close(u, run.log.u).all(), (run.name, _worst(u, run.log.u))
        assert _close(xhat, run.log.xhat).all(), run.name
