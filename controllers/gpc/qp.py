"""Dual active-set solver for box-constrained least squares on a triangular factor.

The constrained GPC step (see :class:`controllers.gpc.controller.GPC`) is the quadratic programme::

    minimise    J(x) = ||R x - c||^2
    subject to  lo <= A x <= hi                      (row by row; infinite sides are no bound)

with ``R`` the upper triangular factor of the stacked criterion matrix that the unconstrained law
already computes (paper 000, eqs 12-15: ``[Qy G; Qu] = Q [R; 0]``), so ``H = 2 R^T R`` is never
formed. With ``v = R x - c`` and the unconstrained minimiser ``x_u = R^-1 c`` the problem is the
least-distance programme of DAQP (Arnstroem, Bemporad and Axehill, 2022)::

    minimise 1/2 ||v||^2  subject to  lo - A x_u <= M v <= hi - A x_u,   M = A R^-1,

which is solved by the dual active-set method of Goldfarb and Idnani (1983) with ``H = I``: the
iteration starts at the unconstrained minimiser ``v = 0`` (or at the equality-constrained minimiser
of a warm-start working set made dual feasible), adds the most violated constraint (violation
measured as a distance in ``v``, i.e. divided by ``||M_i||``), takes partial steps that drop a
constraint whose multiplier would change sign, and stops when no constraint is violated. The
matrix ``N`` (n x q) of active normals is kept as ``N = Q T``, ``Q`` with ``q`` orthonormal columns
and ``T`` upper triangular with a positive diagonal, updated and never refactorised: a normal
enters by classical Gram-Schmidt, done twice when the first pass keeps less than half of the
normal's squared norm (the second pass removes what the first's rounding left along ``Q``, so
the new column is orthogonal to rounding for every normal above :data:`DEPENDENT_RTOL`), a normal
leaves by Givens rotations of ``T``'s rows and ``Q``'s columns.
An iteration so costs ``O(n q)``, where a full orthogonal factor of ``R^n`` would cost ``O(n^2)``.
Every addition and every removal counts as one iteration.

Dependent sides. A side chosen as violated whose normal depends on the active ones (its
component orthogonal to them below :data:`DEPENDENT_RTOL`: the primal step ``z = 0``) is
``n_p = N r``, and no step changes ``b_p - r^T b_W`` (``b_W`` the active sides' bounds). That is
estimated as the side's violation less the ``r``-weighted violations of the active sides (their
own rounding shows through in a dependent side, above its tolerance when its terms are small, and
cancels there) and compared with :data:`PRIMAL_RTOL` times the magnitude of its terms plus the
``|r|``-weighted magnitudes of the active sides'. Met, the side is left out of the choice until
the working set changes: it binds together with them, as an amplitude and a rate bound of one
input that meet do. Violated, a partial step in the dual space drops the active side that limits
it (the smallest ``lam_j / r_j`` over ``r_j > 0``) and the iteration goes on as for an
independent side; with no ``r_j > 0`` no step can make it hold, the one ``INFEASIBLE`` outcome.

Memory proportional to what is active: :func:`solve_rows` reads the rows through an object
(``times``: ``A x``; ``ldrow``: one least-distance row ``M_i = R^-T a_i``; ``solve``: ``R^-1 b``)
and stores none of them: a least-distance row is made when its side is chosen or enters from the
warm start, ``M v`` for the choice is ``A (R^-1 v)``, and the magnitude of ``M_i v`` that
:data:`PRIMAL_RTOL` scales is ``||M_i|| ||v||``. The norm ``||M_i||`` is made the first time in a
solve that a side of row ``i`` misses its bound by more than the tolerance without that term (a
lower bound of the tolerance): only violated sides are compared, each divided by its norm, so a
row that is never violated never costs a triangular solve. A side within the tolerance with
``||M_i|| ||v||`` that misses by more than the one without it is measured again with ``|M_i| |v|``,
entry by entry (its row made again at each choice while it stays there, not kept): the magnitude
of the terms themselves, far below ``||M_i|| ||v||`` when ``v``'s large entries sit where
``M_i``'s are small. The slacks' targets at a large soft weight are such entries, and a soft row's
slack entry is ``1 / rho``. The working set holds at most ``max_active`` sides (the compiled
loop's ``gpcgen_dims.qp_cap``); a side that would enter a full set ends the solve with
:attr:`QPStatus.CAP`. :func:`solve_box_ls` is the same on dense arrays.

Multipliers are reported for ``J`` itself: ``grad J(x) + A^T mu = 0`` at the solution, ``mu_i >= 0``
when the upper side of row ``i`` is active, ``mu_i <= 0`` when its lower side is, ``0`` otherwise.

Errors are :class:`QPError` (a :class:`controllers.gpc.controller.GPCError`, hence a ``ValueError``); the
message names the argument at fault.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from controllers.numerics.arrays import real_array
from controllers.gpc.checks import GPCError

__all__ = ["QPError", "QPStatus", "QPResult", "DenseRows", "ldp_matrix", "solve_box_ls", "solve_rows", "PRIMAL_RTOL",
           "DEPENDENT_RTOL"]


class QPError(GPCError):
    """A constrained least-squares argument cannot be used; the message names it."""


class QPStatus(enum.Enum):
    """Outcome of :func:`solve_box_ls`."""

    #: every constraint holds to :data:`PRIMAL_RTOL` and the multipliers are dual feasible
    OPTIMAL = "optimal"
    #: the iteration cap was reached; the iterate is dual feasible but may violate constraints
    MAX_ITER = "max_iter"
    #: a violated constraint that no step can satisfy: the constraints have no common point
    INFEASIBLE = "infeasible"
    #: a violated constraint would enter a working set at its cap (``max_active``); the iterate is
    #: dual feasible but may violate constraints
    CAP = "cap"


#: A side is violated when it misses its bound by more than this times the magnitude of the terms
#: compared (``|b_i| + |A_i x_u|`` and ``|M_i| |v|``, bounded by ``||M_i|| ||v||`` where that
#: decides): rounding in forming ``M v`` is ``eps`` times that magnitude,
#: amplified by the conditioning of the active normals; 1e-11 leaves four orders of magnitude above
#: ``eps`` for that and keeps a constraint that the solution meets to rounding from re-entering.
PRIMAL_RTOL = 1e-11

#: A normal is linearly dependent on the active ones when its component orthogonal to them is below
#: this times its norm (the component is then rounding, ``eps`` times the conditioning).
DEPENDENT_RTOL = 1e-12

#: ``in_set`` of a row whose violated side is dependent on the working set and met to the
#: tolerance of the sides it depends on: left out of the choice until the working set changes.
_MET = 2


@dataclass(frozen=True)
class QPResult:
    """Solution of :func:`solve_box_ls`.

    Attributes
    ----------
    x : ndarray, shape (n,)
        The minimiser (the last iterate unless ``status`` is ``OPTIMAL``).
    active : ndarray of int8, shape (m,)
        ``+1`` upper side of row ``i`` in the final working set, ``-1`` lower side, ``0`` inactive.
    multipliers : ndarray, shape (m,)
        ``mu`` with ``grad J(x) + A^T mu = 0``, signed as in the module docstring.
    iterations : int
        Constraint additions plus removals.
    status : QPStatus
    """

    x: np.ndarray
    active: np.ndarray
    multipliers: np.ndarray
    iterations: int
    status: QPStatus


def ldp_matrix(R: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``M = A R^-1`` by forward substitution with ``R^T`` (``R^T M^T = A^T``), shape (m, n).

    Parameters
    ----------
    R : ndarray, shape (n, n)
        Upper triangular with a non-zero diagonal (only the upper triangle is read).
    A : ndarray, shape (m, n)
    """
    n = R.shape[0]
    Mt = np.array(A, dtype=float).T.copy()  # (n, m), solved in place row by row
    for i in range(n):
        if i > 0:
            Mt[i] -= R[:i, i] @ Mt[:i]
        Mt[i] /= R[i, i]
    return Mt.T.copy()


def _givens(a: float, b: float) -> tuple[float, float, float]:
    """``(c, s, r)`` with ``[c s; -s c] [a; b] = [r; 0]``."""
    if b == 0.0:
        return 1.0, 0.0, a
    r = float(np.hypot(a, b))
    return a / r, b / r, r


class _Working:
    """Factorisation ``N = Q T`` of the active normals ``N`` (n x q), updated by Gram-Schmidt and rotations."""

    def __init__(self, n: int, cap: int | None = None) -> None:
        self.n = n
        cap = n if cap is None else cap
        self.Q = np.zeros((n, cap))
        self.T = np.zeros((cap, cap))
        self.q = 0
        self.rows: list[int] = []  # constraint row index of each active normal
        self.sides: list[int] = []  # +1 upper, -1 lower
        self.lam = np.zeros(cap)  # GI multipliers (>= 0) of the active normals

    def project(self, nvec: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(d, z, ||z||)``: ``d = Q^T n`` (q entries) and ``z = n - Q d``, by classical Gram-Schmidt.

        A second pass (which removes what the first's rounding left along ``Q`` and adds it to
        ``d``) follows when the first kept less than half of ``||n||^2``: above that the first
        pass's ``z`` is orthogonal to ``Q`` to rounding (the criterion of Daniel, Gragg, Kaufman and
        Stewart, 1976, with ``1 / sqrt(2)``).
        """
        Q1 = self.Q[:, : self.q]
        z = np.array(nvec, dtype=float)
        d = np.zeros(self.q)
        before = after = float(z @ z)
        for k in range(2 if self.q else 0):
            if k == 1 and after > 0.5 * before:
                break
            e = Q1.T @ z
            z -= Q1 @ e
            d += e
            after = float(z @ z)
        return d, z, float(np.linalg.norm(z))

    def add(self, d: np.ndarray, z: np.ndarray, zn: float, row: int, side: int, lam: float) -> None:
        """Append a normal whose :meth:`project` is ``(d, z, zn)``, ``zn > 0``."""
        q = self.q
        self.Q[:, q] = z / zn
        self.T[:q, q] = d
        self.T[q, q] = zn
        self.lam[q] = lam
        self.rows.append(row)
        self.sides.append(side)
        self.q = q + 1

    def drop(self, k: int) -> None:
        """Remove active normal ``k`` and restore the triangle by rotations of rows ``k..q-1``."""
        T, Q, q = self.T, self.Q, self.q
        T[:, k : q - 1] = T[:, k + 1 : q]
        T[:, q - 1] = 0.0
        self.lam[k : q - 1] = self.lam[k + 1 : q]
        self.lam[q - 1] = 0.0
        del self.rows[k]
        del self.sides[k]
        for j in range(k, q - 1):
            c, s, r = _givens(T[j, j], T[j + 1, j])
            if s != 0.0:
                tj = T[j, j + 1 : q - 1].copy()
                T[j, j + 1 : q - 1] = c * tj + s * T[j + 1, j + 1 : q - 1]
                T[j + 1, j + 1 : q - 1] = -s * tj + c * T[j + 1, j + 1 : q - 1]
                qj = Q[:, j].copy()
                Q[:, j] = c * qj + s * Q[:, j + 1]
                Q[:, j + 1] = -s * qj + c * Q[:, j + 1]
            T[j, j], T[j + 1, j] = r, 0.0
        self.q = q - 1

    def solve_T(self, d1: np.ndarray) -> np.ndarray:
        """``T^-1 d1`` by back substitution (``q`` entries)."""
        q, T = self.q, self.T
        r = d1[:q].copy()
        for i in range(q - 1, -1, -1):
            if i + 1 < q:
                r[i] -= T[i, i + 1 : q] @ r[i + 1 : q]
            r[i] /= T[i, i]
        return r

    def solve_Tt(self, b: np.ndarray) -> np.ndarray:
        """``T^-T b`` by forward substitution (``q`` entries)."""
        q, T = self.q, self.T
        y = b[:q].copy()
        for i in range(q):
            if i > 0:
                y[i] -= T[:i, i] @ y[:i]
            y[i] /= T[i, i]
        return y


def _vector(name: str, value, n: int, allow_inf: bool) -> np.ndarray:
    arr = real_array(name, value, QPError)
    if arr.shape != (n,):
        raise QPError(f"{name}: expected shape ({n},), got {arr.shape}")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if np.any(bad):
        raise QPError(f"{name}: expected {'no NaN' if allow_inf else 'finite numbers'}, got {int(np.sum(bad))} bad entries")
    return arr


def _checked(R, c, A, lo, hi, M, working, max_iter):
    """The arguments of :func:`solve_box_ls` as float arrays (``M`` computed if None), or :class:`QPError`."""
    R = np.asarray(R, dtype=float)
    if R.ndim != 2 or R.shape[0] != R.shape[1] or not np.all(np.isfinite(R)):
        raise QPError(f"R: expected a finite square matrix, got shape {R.shape}")
    n = R.shape[0]
    if np.any(np.diagonal(R) == 0.0):
        raise QPError(f"R: expected a non-zero diagonal, got zeros at {np.flatnonzero(np.diagonal(R) == 0.0).tolist()}")
    c = _vector("c", c, n, allow_inf=False)
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[1] != n or not np.all(np.isfinite(A)):
        raise QPError(f"A: expected a finite matrix with {n} columns, got shape {A.shape}")
    m = A.shape[0]
    lo = _vector("lo", lo, m, allow_inf=True)
    hi = _vector("hi", hi, m, allow_inf=True)
    if np.any(lo > hi):
        bad = np.flatnonzero(lo > hi)
        raise QPError(f"lo, hi: expected lo <= hi, got lo > hi in rows {bad.tolist()}")
    if M is None:
        M = ldp_matrix(R, A)
    else:
        M = np.asarray(M, dtype=float)
        if M.shape != (m, n):
            raise QPError(f"M: expected shape ({m}, {n}) (A R^-1), got {M.shape}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 0:
        raise QPError(f"max_iter: expected a non-negative integer, got {max_iter!r}")
    if working is not None:
        working = np.asarray(working)
        if working.shape != (m,) or not np.all(np.isin(working, (-1, 0, 1))):
            raise QPError(f"working: expected shape ({m},) with entries -1, 0, +1, got {working!r}")
    return R, c, A, lo, hi, M, working


def _warm_start(n: int, working, lo: np.ndarray, hi: np.ndarray, normal, bound, max_iter: int, cap: int,
                norms: np.ndarray):
    """The working set, dual point ``v`` and iterations after the warm start of :func:`solve_box_ls`.

    ``normal(row, side)`` and ``bound(row, side)`` give a side's one-sided form ``n^T v >= b``.
    Without ``working``: the empty set at ``v = 0``. Otherwise the finite, independent sides of
    ``working`` are added (at most ``cap``), then the most negative multiplier is dropped until the set is dual
    feasible; at the cap the empty set again (the solver starts cold and stops there). The norms of
    the normals made go into ``norms``.
    """
    W = _Working(n, cap)
    v = np.zeros(n)
    iterations = 0
    if working is None:
        return W, v, iterations
    for row in np.flatnonzero(working):
        side = int(working[row])
        if not np.isfinite(lo[row] if side < 0 else hi[row]) or W.q >= min(n, cap):
            continue
        nv = normal(row, side)
        d, z, zn = W.project(nv)
        nn = float(np.linalg.norm(nv))
        norms[row] = nn if nn > 0.0 else 1.0
        if zn <= DEPENDENT_RTOL * nn:
            continue
        W.add(d, z, zn, int(row), side, 0.0)
    while W.q:
        bW = np.array([bound(r, s) for r, s in zip(W.rows, W.sides)])
        y = W.solve_Tt(bW)
        lam = W.solve_T(y)
        k = int(np.argmin(lam))
        if lam[k] >= 0.0:
            W.lam[: W.q] = lam
            v = W.Q[:, : W.q] @ y
            break
        if iterations >= max_iter:  # the cap inside the warm start: start cold, and stop there
            W = _Working(n, cap)
            break
        W.drop(k)
        iterations += 1
    return W, v, iterations


class DenseRows:
    """Constraint rows given as dense arrays, as :func:`solve_rows` reads them.

    Parameters
    ----------
    R : ndarray, shape (n, n)
        Upper triangular with a non-zero diagonal.
    A : ndarray, shape (m, n)
    M : ndarray, shape (m, n)
        ``A R^-1`` (:func:`ldp_matrix`).
    """

    def __init__(self, R: np.ndarray, A: np.ndarray, M: np.ndarray) -> None:
        self.R, self.A, self.M = R, A, M
        self.n, self.m = R.shape[0], A.shape[0]

    def times(self, x: np.ndarray) -> np.ndarray:
        """``A x``."""
        return self.A @ x

    def ldrow(self, i: int) -> np.ndarray:
        """The least-distance row ``M_i = R^-T a_i``."""
        return self.M[i].copy()

    def ldrows(self, idx: np.ndarray) -> np.ndarray:
        """The least-distance rows ``M_i`` of the rows ``idx``, shape (len(idx), n)."""
        return self.M[idx]

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``R^-1 b``."""
        return _back(self.R, b)


def solve_box_ls(R, c, A, lo, hi, *, M=None, working=None, max_iter=1000, max_active=None) -> QPResult:
    """Minimise ``||R x - c||^2`` subject to ``lo <= A x <= hi`` by the dual active-set method.

    Parameters
    ----------
    R : array_like, shape (n, n)
        Upper triangular factor with a non-zero diagonal (only the upper triangle is read).
    c : array_like, shape (n,)
    A : array_like, shape (m, n)
        Constraint rows.
    lo, hi : array_like, shape (m,)
        Bounds; ``-inf`` / ``+inf`` mean no bound on that side; ``lo <= hi`` row by row.
    M : array_like, shape (m, n), optional
        ``A R^-1`` if the caller has it (:func:`ldp_matrix`), else computed here.
    working : array_like of int, shape (m,), optional
        Warm-start working set, ``+1`` / ``-1`` / ``0`` per row (the ``active`` of an earlier
        result). Sides that are infinite or whose normal depends on earlier ones are skipped;
        then the most negative multiplier is dropped, one at a time (each drop is an iteration),
        until the set is dual feasible; if the cap is reached there, the solver starts cold and
        stops at the unconstrained minimiser (status ``MAX_ITER`` if that violates a bound).
        ``None``: start from the unconstrained minimiser.
    max_iter : int, default 1000
        Cap on additions plus removals.
    max_active : int, optional
        The most sides in the working set (None: ``n``); a side that would enter a full set ends
        the solve with status ``CAP``.

    Returns
    -------
    QPResult

    Raises
    ------
    QPError
        Shapes that do not fit, NaN or non-finite entries where they are not allowed, ``lo > hi``,
        a zero on the diagonal of ``R``, a negative ``max_iter``, a bad ``working`` entry or
        ``max_active``.
    """
    R, c, A, lo, hi, M, working = _checked(R, c, A, lo, hi, M, working, max_iter)
    return solve_rows(DenseRows(R, A, M), c, lo, hi, working=working, max_iter=max_iter,
                      max_active=_cap(max_active, R.shape[0]))


def _cap(max_active, n: int) -> int:
    if max_active is None:
        return n
    if isinstance(max_active, bool) or not isinstance(max_active, (int, np.integer)) or not 1 <= max_active <= n:
        raise QPError(f"max_active: expected an integer 1 <= max_active <= {n} (the unknowns), got {max_active!r}")
    return int(max_active)


def solve_rows(rows, c: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, working=None, max_iter: int = 1000,
               max_active: int | None = None) -> QPResult:
    """:func:`solve_box_ls` on rows read through ``rows``, none of them stored here (checked arguments).

    ``rows`` has ``n``, ``m``, ``times(x)`` (``A x``), ``ldrow(i)`` (``M_i = R^-T a_i``, made when
    its side is chosen or enters from the warm start), ``ldrows(idx)`` (those rows at once, for
    their norms when a side of each is first violated) and ``solve(b)`` (``R^-1 b``); ``M v`` for
    the choice is ``A (R^-1 v)``. At most
    ``max_active`` sides (None: ``n``) are active at once.
    """
    n, m = rows.n, rows.m
    cap = n if max_active is None else int(max_active)
    xu = rows.solve(c)
    Axu = rows.times(xu)
    # one-sided form n^T v >= b: lower side n = M_i, b = lo_i - A_i x_u; upper n = -M_i, b = A_i x_u - hi_i
    b_lo = lo - Axu
    b_hi = Axu - hi
    mag_lo = np.abs(lo) + np.abs(Axu)
    mag_hi = np.abs(hi) + np.abs(Axu)
    norms = np.full(m, -1.0)  # ||M_i|| (1 for a zero row); negative: not made yet

    def normal(row: int, side: int) -> np.ndarray:
        Mi = rows.ldrow(row)
        return Mi if side < 0 else -Mi

    def bound(row: int, side: int) -> float:
        return float(b_lo[row] if side < 0 else b_hi[row])

    W, v, iterations = _warm_start(n, working, lo, hi, normal, bound, max_iter, cap, norms)

    status = QPStatus.OPTIMAL
    in_set = np.zeros(m, dtype=np.int8)
    for r, s in zip(W.rows, W.sides):
        in_set[r] = s
    while True:
        Mv = rows.times(rows.solve(v))
        vn = float(np.linalg.norm(v))
        raw_lo, raw_hi = b_lo - Mv, b_hi + Mv
        viol_lo = np.where(np.isfinite(lo), raw_lo, -np.inf)
        viol_hi = np.where(np.isfinite(hi), raw_hi, -np.inf)
        # the norms of rows violated beyond the tolerance without ||M_i|| ||v||, a lower bound of it
        new = (norms < 0.0) & (in_set == 0) & ((viol_lo > PRIMAL_RTOL * mag_lo) | (viol_hi > PRIMAL_RTOL * mag_hi))
        if new.any():  # in one batch (the C twin makes them row by row)
            idx = np.flatnonzero(new)
            made = np.linalg.norm(rows.ldrows(idx), axis=1)
            norms[idx] = np.where(made > 0.0, made, 1.0)
        absMv = np.maximum(norms, 0.0) * vn  # ||M_i|| ||v||: the magnitude of M_i v, M never stored
        met_lo = viol_lo <= PRIMAL_RTOL * (mag_lo + absMv)
        met_hi = viol_hi <= PRIMAL_RTOL * (mag_hi + absMv)
        # within that bound but beyond the tolerance without its term: measured with |M_i| |v|
        band = (in_set == 0) & ((met_lo & (viol_lo > PRIMAL_RTOL * mag_lo)) | (met_hi & (viol_hi > PRIMAL_RTOL * mag_hi)))
        if band.any():
            idx = np.flatnonzero(band)
            terms = np.abs(rows.ldrows(idx)) @ np.abs(v)
            met_lo[idx] &= viol_lo[idx] <= PRIMAL_RTOL * (mag_lo[idx] + terms)
            met_hi[idx] &= viol_hi[idx] <= PRIMAL_RTOL * (mag_hi[idx] + terms)
        viol_lo[met_lo | (in_set != 0)] = -np.inf
        viol_hi[met_hi | (in_set != 0)] = -np.inf
        dist_lo, dist_hi = viol_lo / np.abs(norms), viol_hi / np.abs(norms)
        i_lo, i_hi = int(np.argmax(dist_lo)), int(np.argmax(dist_hi))
        if dist_lo[i_lo] == -np.inf and dist_hi[i_hi] == -np.inf:
            break
        if iterations >= max_iter:
            status = QPStatus.MAX_ITER
            break
        p, side = (i_lo, -1) if dist_lo[i_lo] >= dist_hi[i_hi] else (i_hi, 1)
        nv = normal(p, side)
        bp = bound(p, side)
        lam_p = 0.0
        added, fresh = False, True
        while not added:
            d, z, zn = W.project(nv)
            q = W.q
            r = W.solve_T(d)
            dependent = zn <= DEPENDENT_RTOL * np.linalg.norm(nv)
            if dependent and fresh and _met(raw_lo, raw_hi, mag_lo + absMv, mag_hi + absMv, p, side, r, W):
                in_set[p] = _MET  # satisfied to rounding given the working set: not added
                break
            fresh = False
            t1 = np.inf
            if not dependent:
                t1 = (bp - float(nv @ v)) / (zn * zn)
            t2, k = np.inf, -1
            for j in range(q):
                if r[j] > 0.0 and W.lam[j] / r[j] < t2:
                    t2, k = W.lam[j] / r[j], j
            if t1 == np.inf and t2 == np.inf:
                status = QPStatus.INFEASIBLE
                break
            if not t2 < t1 and q >= cap:  # p would enter a full working set
                status = QPStatus.CAP
                break
            if iterations >= max_iter:
                status = QPStatus.MAX_ITER
                break
            iterations += 1
            in_set[in_set == _MET] = 0  # the working set changes: every side is measured again
            if t2 < t1:  # partial step: constraint k leaves the working set
                if not dependent:
                    v = v + t2 * z
                W.lam[:q] -= t2 * r
                lam_p += t2
                in_set[W.rows[k]] = 0
                W.drop(k)
            else:  # full step: p becomes active
                v = v + t1 * z
                W.lam[:q] -= t1 * r
                lam_p += t1
                W.add(d, z, zn, p, side, lam_p)
                in_set[p] = side
                added = True
        if not added and in_set[p] != _MET:
            break

    x = rows.solve(c + v)
    active = np.zeros(m, dtype=np.int8)
    mult = np.zeros(m)
    for j, (row, side) in enumerate(zip(W.rows, W.sides)):
        active[row] = side
        mult[row] = 2.0 * W.lam[j] * side  # J = ||.||^2 is twice the LDP objective
    for arr in (x, active, mult):
        arr.flags.writeable = False
    return QPResult(x=x, active=active, multipliers=mult, iterations=iterations, status=status)


def _met(raw_lo, raw_hi, tol_lo, tol_hi, p: int, side: int, r: np.ndarray, W: _Working) -> bool:
    """Whether side ``side`` of row ``p``, whose normal is ``N r`` (dependent), is met to rounding.

    ``raw_*`` are the sides' violations ``b - n^T v`` at ``v``, ``tol_*`` the magnitudes the
    choice of the violated side scales :data:`PRIMAL_RTOL` by. No step can change
    ``b_p - r^T b_W`` (``b_W`` the working set's bounds): estimated as the violation of ``p`` less
    the ``r``-weighted violations of the active sides (which cancels the rounding of ``r`` against
    that of ``v``), it is compared with the tolerance of ``p`` plus the ``|r|``-weighted ones of
    the active sides.
    """
    def pick(a_lo, a_hi, row, s):
        return float(a_lo[row] if s < 0 else a_hi[row])

    excess = pick(raw_lo, raw_hi, p, side)
    tol = pick(tol_lo, tol_hi, p, side)
    for rj, row, s in zip(r, W.rows, W.sides):
        excess -= rj * pick(raw_lo, raw_hi, row, s)
        tol += abs(rj) * pick(tol_lo, tol_hi, row, s)
    return excess <= PRIMAL_RTOL * tol


def _back(R: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = R.shape[0]
    x = np.array(b, dtype=float)
    for i in range(n - 1, -1, -1):
        if i + 1 < n:
            x[i] -= R[i, i + 1 :] @ x[i + 1 :]
        x[i] /= R[i, i]
    return x
