"""The GPC criterion written stage-wise and solved by a backward square-root Riccati recursion.

The same criterion as :class:`controllers.gpc.controller.GPC` (paper 000, eqs 3-11; docs/solvers.md
section 1) without the condensed prediction matrices: the work grows like ``N`` instead of
``N^3``. It is the solver behind ``GPC(..., solver="riccati")`` and the Newton systems of the
interior-point method of :mod:`controllers.gpc.ipm`.

Stage-wise form
---------------
The state of stage ``j`` (``j = 0..N``, sample ``k+j``) is ``xs_j = [x(k+j); u(k+j-1); s]`` with
``n = nx + nu + ns`` entries: the original model's state, the input of the step before, and the
``ns`` slack variables of the soft output bounds (constant over the horizon, ``ns = 0`` without
them). The decision ``v_j`` (``nu``) exists for ``j < Nu`` only::

    xs_{j+1} = Ad xs_j + Bs v_j      (j < Nu)        xs_{j+1} = At xs_j      (j >= Nu)

with ``Bs = [B; I; 0]`` and ``At = blockdiag([[A, B], [0, I]], I)``: after the control horizon
the input is held (the absolute algorithm's move blocking, the incremental algorithm's zero
increments). Incremental algorithm: ``v_j = du(k+j)`` and ``Ad = At`` (this is eq 5's
``A_g``); absolute: ``v_j = u(k+j)`` and ``Ad = blockdiag([[A, 0], [0, 0]], I)``. The criterion
(eq 9) is a sum of stage terms ``||L_j [v_j; xs_j] - e_j||^2``: the rows ``[Qu, 0]`` (target 0)
for ``j < Nu`` and ``[0, Qy C_s]`` (target ``Qy w(k+j)``, ``C_s = [C, 0, 0]``) for
``N0 < j <= N``; more rows (the interior-point method's weighted constraints) append to them.

Recursion
---------
The cost to go from stage ``j`` is ``||P_j xs - p_j||^2`` plus a constant. From ``P_N = L_N``
backwards, the stage array (columns ``[v_j | xs_j]``)::

    [ L_j            ]            [ Rvv  Rvx ]
    [ P_{j+1} [Bs Ad]]  = Q_j     [  0   P_j ]

is triangularised by an orthogonal ``Q_j`` (Householder QR, diagonal made positive), exactly as
the square-root Kalman filter triangularises its pre-array: no ``P^T P``, nothing that can lose
definiteness, is formed. ``Q_j^T [e_j; p_{j+1}] = [c_j; p_j]`` carries the targets; the optimal
decision of stage ``j`` is ``v_j = Rvv^-1 (c_j - Rvx xs_j)``. Stages without a decision have no
``Rvv``: their cost folds into ``P_j``. The slacks are the free part of the initial state
``xs_0 = [X; u(k-1); s]``: minimising ``||P_0 xs_0 - p_0||^2`` over ``s`` (a least-squares
problem of ``ns`` unknowns, the Schur complement of the slack block) ends the backward pass, and
the forward pass simulates the stages with the decisions.

The matrices ``Q_j, Rvv, Rvx, P_j`` depend on the model and the rows only (:func:`factor`); a
new reference costs one backward pass over vectors and one forward pass (:func:`solve`), ``O(N
n^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.gpc.checks import GPCError, GPCRankError
from controllers.numerics.linalg import RANK_RTOL
from controllers.gpc.prediction import _forced, _markov

__all__ = ["StageModel", "Factors", "stage_model", "criterion_rows", "criterion_targets", "criterion", "factor",
           "solve", "GPC_SOLVERS", "resolve_solver", "model_times", "prefer_riccati", "CROSSOVER"]


@dataclass(frozen=True)
class StageModel:
    """The stage dynamics of :func:`stage_model`: ``Ad (n, n)``, ``At (n, n)``, ``Bs (n, nu)``, ``Cs (ny, n)``."""

    Ad: np.ndarray
    At: np.ndarray
    Bs: np.ndarray
    Cs: np.ndarray
    nx: int
    nu: int
    ns: int
    N: int
    Nu: int


def stage_model(A: np.ndarray, B: np.ndarray, C: np.ndarray, N: int, Nu: int, incremental: bool,
                ns: int = 0) -> StageModel:
    """Stage matrices over ``xs = [x; u(k+j-1); s]`` of the original model ``(A, B, C)``.

    Parameters
    ----------
    A, B, C : ndarray, shapes (nx, nx), (nx, nu), (ny, nx)
        The original (non-augmented) model of eq 3.
    N, Nu : int
        Prediction and control horizons.
    incremental : bool
        Incremental algorithm (decision ``du``, eqs 4-6) or absolute (decision ``u``).
    ns : int
        Number of slack variables carried as constant states.
    """
    nx, nu = B.shape
    n = nx + nu + ns
    At = np.zeros((n, n))
    At[:nx, :nx] = A
    At[:nx, nx : nx + nu] = B
    At[nx : nx + nu, nx : nx + nu] = np.eye(nu)
    At[nx + nu :, nx + nu :] = np.eye(ns)
    if incremental:
        Ad = At
    else:
        Ad = np.zeros((n, n))
        Ad[:nx, :nx] = A
        Ad[nx + nu :, nx + nu :] = np.eye(ns)
    Bs = np.zeros((n, nu))
    Bs[:nx] = B
    Bs[nx : nx + nu] = np.eye(nu)
    Cs = np.zeros((C.shape[0], n))
    Cs[:, :nx] = C
    return StageModel(Ad=Ad, At=At, Bs=Bs, Cs=Cs, nx=nx, nu=nu, ns=ns, N=N, Nu=Nu)


def criterion_rows(model: StageModel, Qy: np.ndarray, Qu: np.ndarray, N0: int) -> list:
    """The stage rows ``L_j`` of the criterion (eq 9): ``[Qu, 0]`` for ``j < Nu``, ``[0, Qy C_s]`` for ``N0 < j <= N``."""
    N, Nu, nu = model.N, model.Nu, model.nu
    n = model.Ad.shape[0]
    out = Qy @ model.Cs
    L = []
    for j in range(N + 1):
        blocks = []
        if j < Nu:
            blocks.append(np.hstack([Qu, np.zeros((nu, n))]))
        if j > N0:
            blocks.append(out if j >= Nu else np.hstack([np.zeros((out.shape[0], nu)), out]))
        width = n + (nu if j < Nu else 0)
        L.append(np.vstack(blocks) if blocks else np.zeros((0, width)))
    return L


def criterion_targets(model: StageModel, Qy: np.ndarray, W: np.ndarray, N0: int) -> list:
    """The targets ``e_j`` of :func:`criterion_rows` for the reference ``W`` (N, ny), row ``j-1`` at stage ``j``."""
    N, Nu, nu = model.N, model.Nu, model.nu
    e = []
    for j in range(N + 1):
        parts = []
        if j < Nu:
            parts.append(np.zeros(nu))
        if j > N0:
            parts.append(Qy @ W[j - 1])
        e.append(np.concatenate(parts) if parts else np.zeros(0))
    return e


def criterion(model: StageModel, Qy: np.ndarray, Qu: np.ndarray, N0: int, W: np.ndarray, v: np.ndarray,
              xs: np.ndarray) -> tuple[float, np.ndarray]:
    """The criterion ``J`` (eq 9) at decisions ``v`` (Nu, nu) and stage states ``xs``, and the outputs (N, ny)."""
    y = xs[1:] @ model.Cs.T
    r = (y[N0:] - W[N0:]) @ Qy.T
    q = v @ Qu.T
    return float(np.sum(r * r) + np.sum(q * q)), y


@dataclass
class Factors:
    """The backward recursion's matrices: ``Q_j`` (None where no QR was needed), ``Rvv_j``, ``Rvx_j``, ``P_0``."""

    model: StageModel
    Q: list
    Rvv: list
    Rvx: list
    P0: np.ndarray


def _qr_positive(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reduced Householder QR (LAPACK) with the diagonal of ``R`` made non-negative."""
    Q, R = np.linalg.qr(M, mode="reduced")
    d = np.sign(np.diagonal(R)).copy()
    d[d == 0.0] = 1.0
    R *= d[:, None]
    Q *= d[None, :]
    return Q, R


def factor(model: StageModel, L: list, rank_names=None, check: bool = True) -> Factors:
    """Backward square-root Riccati recursion over the stage rows ``L`` (matrices only).

    Parameters
    ----------
    model : StageModel
    L : list of N + 1 ndarrays
        ``L[j]`` has ``nu + n`` columns ``[v_j | xs_j]`` for ``j < Nu`` and ``n`` columns for
        ``j >= Nu`` (any number of rows, possibly zero).
    rank_names : callable, optional
        ``rank_names(stage, index) -> str`` names a decision entry in the rank error.
    check : bool
        Check the decision blocks' rank (off for rows that only add to a full-rank criterion).

    Returns
    -------
    Factors

    Raises
    ------
    GPCRankError
        A decision block ``Rvv_j`` with a diagonal element at most ``RANK_RTOL`` times the largest
        decision column norm of the stage arrays: the criterion does not fix that decision (the
        condensed stack ``[Qy G; Qu]`` has no full column rank then either).
    """
    N, Nu, nu = model.N, model.Nu, model.nu
    n = model.Ad.shape[0]
    Q, Rvv, Rvx = [None] * N, [None] * Nu, [None] * Nu
    P = L[N]
    scale = 0.0
    for j in range(N - 1, -1, -1):
        if j >= Nu:  # no decision: the stage's cost folds into P
            M = np.vstack([L[j], P @ model.At])
            if M.shape[0] > n:  # keep P at most n rows
                Q[j], P = _qr_positive(M)
            else:
                P = M
            continue
        M = np.vstack([L[j], np.hstack([P @ model.Bs, P @ model.Ad])])
        scale = max(scale, float(np.max(np.sqrt(np.sum(M[:, :nu] ** 2, axis=0)))))
        Q[j], R = _qr_positive(M)
        if R.shape[0] < nu:  # fewer rows than decisions: singular (reported below)
            R = np.vstack([R, np.zeros((nu - R.shape[0], R.shape[1]))])
        Rvv[j], Rvx[j] = R[:nu, :nu], R[:nu, nu:]
        P = R[nu:, nu:]
    bad = [(j, i) for j in range(Nu) for i in range(nu)
           if check and (scale == 0.0 or abs(Rvv[j][i, i]) <= RANK_RTOL * scale)]
    if bad:
        names = ", ".join(rank_names(j, i) if rank_names else f"v(k+{j})[{i}]" for j, i in bad)
        raise GPCRankError(
            f"stage arrays of the Riccati recursion: expected non-singular decision blocks, got "
            f"negligible pivots for {names} (<= {RANK_RTOL:g} * {scale:.3g}): the criterion does not "
            f"determine them; give those inputs a weight Qu > 0, or change N0, Nu or the outputs C"
        )
    return Factors(model=model, Q=Q, Rvv=Rvv, Rvx=Rvx, P0=P)


def solve(f: Factors, e: list, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Backward pass over the targets and forward pass: the optimal decisions and stage states.

    Parameters
    ----------
    f : Factors
        From :func:`factor`.
    e : list of N + 1 ndarrays
        The targets of the stage rows (``e[j]`` has as many entries as ``L[j]`` has rows).
    x0 : ndarray, shape (n - ns,)
        The fixed part ``[X(k); u(k-1)]`` of the initial stage state.

    Returns
    -------
    v : ndarray, shape (Nu, nu)
        Optimal decisions ``v_j``.
    xs : ndarray, shape (N + 1, n)
        Stage states ``xs_0 .. xs_N`` under them (the slacks in the last ``ns`` columns).
    s : ndarray, shape (ns,)
        Optimal slacks.
    """
    m = f.model
    N, Nu, nu, ns = m.N, m.Nu, m.nu, m.ns
    n = m.Ad.shape[0]
    p = e[N]
    c = [None] * Nu
    for j in range(N - 1, -1, -1):
        b = np.concatenate([e[j], p])
        cj = b if f.Q[j] is None else f.Q[j].T @ b  # [c_j; p_j] = Q_j^T [e_j; p_{j+1}]
        if j < Nu:
            c[j], p = cj[:nu], cj[nu:]
        else:
            p = cj
    xs = np.zeros((N + 1, n))
    xs[0, : n - ns] = x0
    s = np.zeros(ns)
    if ns:  # the slack block's Schur complement: min_s ||P0 [x0; s] - p0||
        # by the QR of the slack columns and a back substitution, accurate entry by entry when
        # the slacks' weights are graded (in the interior-point method a slack held at zero has
        # a barrier weight of 1e19 and more beside one of weight 10): the SVD of lstsq gave the
        # small ones the rounding of the large one (docs/solvers.md section 6). lstsq only for a
        # rank-deficient block: the unconstrained criterion has no slack rows (the slacks 0).
        P0 = f.P0
        rhs = p - P0[:, : n - ns] @ x0
        Q, R = np.linalg.qr(P0[:, n - ns :])
        if np.all(np.diagonal(R) != 0.0):
            s = _back(R, Q.T @ rhs)
        else:
            s = np.linalg.lstsq(P0[:, n - ns :], rhs, rcond=None)[0]
        xs[0, n - ns :] = s
    v = np.zeros((Nu, nu))
    for j in range(N):
        if j < Nu:
            v[j] = _back(f.Rvv[j], c[j] - f.Rvx[j] @ xs[j])
            xs[j + 1] = m.Ad @ xs[j] + m.Bs @ v[j]
        else:
            xs[j + 1] = m.At @ xs[j]
    return v, xs, s


def _back(R: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Back substitution ``R x = b`` (eq 15), ``R`` upper triangular and non-singular."""
    x = b.astype(float).copy()
    for i in range(x.shape[0] - 1, -1, -1):
        x[i] = (x[i] - R[i, i + 1 :] @ x[i + 1 :]) / R[i, i]
    return x


# ---------------------------------------------------------------------------------------------
# the GPC's solver "riccati" (controllers.gpc.controller.GPC)
# ---------------------------------------------------------------------------------------------

#: The solver options of the numpy :class:`controllers.gpc.controller.GPC` (its ``solver`` argument).
GPC_SOLVERS = ("condensed", "riccati", "auto")


def resolve_solver(solver, N: int, Nu: int, nx: int, nu: int, ny: int) -> str:
    """``"condensed"`` or ``"riccati"`` for the option ``solver``; ``"auto"`` by :func:`prefer_riccati`."""
    if not isinstance(solver, str) or solver not in GPC_SOLVERS:
        raise GPCError(f"solver: expected one of 'condensed', 'riccati', 'auto', got {solver!r}")
    if solver != "auto":
        return solver
    return "riccati" if prefer_riccati(N, Nu, nx, nu, ny) else "condensed"


def build(p, arrays, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
    """Stage model, criterion rows and their factorisation for the model ``(A, B, C)``, into ``arrays.stage``.

    ``p`` is the :class:`controllers.gpc.problem.PredictionProblem`, ``arrays`` the
    :class:`controllers.gpc.problem.ModelArrays` to fill.
    """
    ns = p.constraints.ns if p.constraints is not None else 0
    model = stage_model(A, B, C, p.N, p.Nu, p.incremental, ns)
    L = criterion_rows(model, p.Qy, p.Qu, p.N0)
    name = "du" if p.incremental else "u"
    arrays.stage = (model, L, factor(model, L, lambda j, i: f"{name}(k+{j})[{i}]"))
    arrays.condensed = False


def condensed(p, arrays):
    """``arrays`` with ``F`` and ``G`` (eq 8) filled, computed on first use for the solver "riccati"."""
    if not arrays.condensed:
        N, Nu, nu, ny = p.N, p.Nu, p.nu, p.ny
        arrays.F = np.zeros((N * ny, p.nx_pred))
        arrays.H = np.zeros((N, ny, nu))
        arrays.G = np.zeros((N * ny, Nu * nu))
        _markov(arrays.A, arrays.B, arrays.C, N, arrays.F, arrays.H)
        _forced(arrays.H, arrays.G, N, Nu, not p.incremental)
        arrays.condensed = True
    return arrays


# ---------------------------------------------------------------------------------------------
# the crossover of solver "auto"
# ---------------------------------------------------------------------------------------------

#: Fitted time models (s) of one sample with a new model (``update`` then ``solve``) in numpy,
#: see :func:`model_times`: coefficients of one run of :mod:`controllers.bench.solvers` (120 sizes,
#: N = 5..80, on two shared cores). The rule picks the faster solver at 110 of the 120 sizes; at the
#: other ten (all near the crossover) the chosen one is at most 1.6 times slower.
CROSSOVER = dict(c0=1.27e-4, c1=5.18e-7, c2=1.57e-5, c3=4.88e-10, r0=1.47e-4, r1=3.11e-5, r2=2.06e-10)


def model_times(N: int, Nu: int, nx: int, nu: int, ny: int, coef: dict | None = None) -> tuple[float, float]:
    """Predicted seconds per sample (update + solve) of the condensed QR and of the recursion.

    ``condensed = c0 + c1 N Nu + c2 Nu nu + c3 flops_qr``: the ``N Nu`` blocks of ``G``, one
    Householder step per column of the stack, and ``flops_qr = 2 n^2 (m - n / 3)`` for its QR
    (``m = N ny + Nu nu`` rows, ``n = Nu nu`` columns). ``riccati = r0 + r1 N + r2 flops_stage``:
    a per-stage overhead and ``flops_stage = N 2 c^2 (r - c / 3)`` for the stage arrays
    (``c = 2 nu + nx`` columns, ``r = c + ny`` rows).
    """
    k = CROSSOVER if coef is None else coef
    n, m = Nu * nu, N * ny + Nu * nu
    flops_qr = 2.0 * n * n * max(m - n / 3.0, 1.0)
    c = 2 * nu + nx
    flops_stage = N * 2.0 * c * c * (c + ny - c / 3.0)
    t_c = k["c0"] + k["c1"] * N * Nu + k["c2"] * n + k["c3"] * flops_qr
    t_r = k["r0"] + k["r1"] * N + k["r2"] * flops_stage
    return t_c, t_r


def prefer_riccati(N: int, Nu: int, nx: int, nu: int, ny: int) -> bool:
    """True where the recursion's predicted time (:func:`model_times`) is below the condensed QR's."""
    t_c, t_r = model_times(N, Nu, nx, nu, ny)
    return t_r < t_c
