"""Householder QR with a positive diagonal, and triangular solves.

The dense kernels the square-root controllers are built on: the QR solution of the GPC criterion
(paper 000, eqs 12-15) and the orthogonal triangularisation of the square-root Kalman pre-array
(paper 000, eqs 25-26). They are written the way the C loop computes them -- one Householder
reflector per column, applied column block by column block, then back or forward substitution --
so that the compiled loop can be checked against them to rounding.

Conventions
-----------
Reflectors follow LAPACK's ``dlarfg``: for a column ``x = [alpha; x_r]`` the reflector is
``H = I - tau v v^T`` with ``v = [1; x_r / (alpha - beta)]``, ``beta = -sign(alpha) ||x||`` and
``tau = (beta - alpha) / beta``, so that ``H x = beta e_1`` without cancellation. When ``beta < 0``
the row is negated afterwards (an exact operation), so the triangular factor always has a
non-negative diagonal: ``R[k, k] = ||x||``. A column that is already zero below the diagonal gets
``tau = 0`` (no reflection) and only the sign correction. With a non-negative diagonal the factor
of a matrix with full column rank is unique, which is what makes two implementations comparable.

Write ``Q^T = D H_k ... H_1`` with ``D = diag(sign)``, ``k = min(m, n)``.

Entry points
------------
``householder_qr(A) -> (Q, R)``
    economy factorisation of a copy of ``A``; for tests and for code that wants ``Q``.
``householder_triangularise(M, rhs=None) -> R``
    in place: ``M <- Q^T M = [R; 0]`` and ``rhs <- Q^T rhs``; returns ``R`` (a view of ``M``).
    This is the operation of paper 000 eq 13/14 and the one the Kalman pre-array needs.
``householder_factor(M, tau, sign)`` and ``householder_apply_qt(M, tau, sign, b)``
    the same split into factorisation (compact LAPACK storage: ``R`` on and above the diagonal,
    the essential parts of the reflectors below it) and application of ``Q^T`` to later
    right-hand sides, for a matrix that is factorised once and used for many right-hand sides.
``solve_upper_triangular(R, b)``, ``solve_lower_triangular(L, b)``
    back and forward substitution.
``rank_deficient_columns(R, scale, rtol=None)``
    the columns whose diagonal element is negligible against ``scale``.

All errors are :class:`LinalgError` (a ``ValueError``) and name the argument at fault.
"""

from __future__ import annotations

import numpy as np

from modelgen.errors import GpcgenError

__all__ = [
    "LinalgError",
    "SingularMatrixError",
    "householder_qr",
    "householder_triangularise",
    "householder_factor",
    "householder_apply_qt",
    "solve_upper_triangular",
    "solve_lower_triangular",
    "rank_deficient_columns",
    "RANK_RTOL",
]


class LinalgError(GpcgenError, ValueError):
    """A dense linear-algebra routine got an argument it cannot use (the message names it)."""


class SingularMatrixError(LinalgError):
    """A triangular system has a zero on its diagonal."""


# ---------------------------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------------------------


def _as_matrix(name: str, A) -> np.ndarray:
    A = np.asarray(A, dtype=float)
    if A.ndim != 2:
        raise LinalgError(f"{name}: expected a 2-D array, got an array of shape {A.shape}")
    if not np.all(np.isfinite(A)):
        bad = np.count_nonzero(~np.isfinite(A))
        raise LinalgError(f"{name}: expected finite entries, got {bad} non-finite")
    return A


def _check_work(name: str, M) -> None:
    if not isinstance(M, np.ndarray) or M.dtype != np.float64 or M.ndim != 2:
        got = f"{type(M).__name__} of dtype {getattr(M, 'dtype', None)}, ndim {getattr(M, 'ndim', None)}"
        raise LinalgError(f"{name}: expected a 2-D float64 numpy array (worked on in place), got {got}")
    if not M.flags.writeable:
        raise LinalgError(f"{name}: expected a writeable array (worked on in place), got a read-only one")
    if not np.all(np.isfinite(M)):
        bad = np.count_nonzero(~np.isfinite(M))
        raise LinalgError(f"{name}: expected finite entries, got {bad} non-finite")


def _check_rhs(name: str, b, m: int) -> None:
    if not isinstance(b, np.ndarray) or b.dtype != np.float64 or b.ndim not in (1, 2):
        got = f"{type(b).__name__} of dtype {getattr(b, 'dtype', None)}, ndim {getattr(b, 'ndim', None)}"
        raise LinalgError(f"{name}: expected a 1-D or 2-D float64 numpy array (worked on in place), got {got}")
    if b.shape[0] != m:
        raise LinalgError(f"{name}: expected {m} rows (the rows of the factorised matrix), got shape {b.shape}")
    if not b.flags.writeable:
        raise LinalgError(f"{name}: expected a writeable array (worked on in place), got a read-only one")
    if not np.all(np.isfinite(b)):
        bad = np.count_nonzero(~np.isfinite(b))
        raise LinalgError(f"{name}: expected finite entries, got {bad} non-finite")


def _check_factors(M, tau, sign) -> int:
    _check_work("M", M)
    k = min(M.shape)
    for name, arr in (("tau", tau), ("sign", sign)):
        if not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.shape != (k,):
            got = getattr(arr, "shape", type(arr).__name__)
            raise LinalgError(f"{name}: expected a float64 array of shape ({k},) = (min(m, n),), got {got}")
        if not arr.flags.writeable:
            raise LinalgError(f"{name}: expected a writeable array, got a read-only one")
    return k


# ---------------------------------------------------------------------------------------------
# kernels (no checks)
# ---------------------------------------------------------------------------------------------


def _norm2(x: np.ndarray) -> float:
    """Euclidean norm, scaled by the largest magnitude so that it neither overflows nor underflows."""
    if x.size == 0:
        return 0.0
    scale = float(np.max(np.abs(x)))
    if scale == 0.0:
        return 0.0
    y = x / scale
    return scale * float(np.sqrt(np.dot(y, y)))


def _factor(M: np.ndarray, tau: np.ndarray, sign: np.ndarray) -> None:
    m, n = M.shape
    for k in range(min(m, n)):
        alpha = float(M[k, k])
        xnorm = _norm2(M[k + 1 :, k])
        if xnorm == 0.0:
            # Already triangular in this column: no reflection (H = I).
            tau[k] = 0.0
            beta = alpha
        else:
            beta = -float(np.copysign(np.hypot(alpha, xnorm), alpha))
            tau[k] = (beta - alpha) / beta
            M[k + 1 :, k] /= alpha - beta  # essential part of v, v[0] = 1 implicit
            if k + 1 < n:
                v = M[k:, k].copy()
                v[0] = 1.0
                Y = M[k:, k + 1 :]
                Y -= np.outer(tau[k] * v, v @ Y)
        M[k, k] = beta
        if beta < 0.0:
            # Negate row k (exact): D H_k keeps the diagonal non-negative. Later reflectors act on
            # rows k+1.. only, so the sign correction commutes with them.
            sign[k] = -1.0
            M[k, k:] = -M[k, k:]
        else:
            sign[k] = 1.0


def _apply_qt(M: np.ndarray, tau: np.ndarray, sign: np.ndarray, b: np.ndarray) -> None:
    k_max = tau.shape[0]
    col = b.ndim == 1
    for k in range(k_max):
        if tau[k] == 0.0:
            continue
        v = M[k:, k].copy()
        v[0] = 1.0
        if col:
            b[k:] -= (tau[k] * float(v @ b[k:])) * v
        else:
            Y = b[k:]
            Y -= np.outer(tau[k] * v, v @ Y)
    b[:k_max] *= sign[:, None] if not col else sign


# ---------------------------------------------------------------------------------------------
# public routines
# ---------------------------------------------------------------------------------------------


def householder_factor(M: np.ndarray, tau: np.ndarray, sign: np.ndarray) -> None:
    """Householder QR of ``M`` in place, in compact storage, with a non-negative diagonal.

    Parameters
    ----------
    M : ndarray, float64, shape (m, n), writeable
        Overwritten: on and above the diagonal the factor ``R`` (``min(m, n) x n``, upper
        triangular or trapezoidal, ``R[k, k] >= 0``), below the diagonal the essential parts of the
        reflectors ``v_k`` (their first element, 1, is implicit).
    tau : ndarray, float64, shape (min(m, n),), writeable
        Overwritten with the reflector coefficients; ``tau[k] = 0`` means no reflection.
    sign : ndarray, float64, shape (min(m, n),), writeable
        Overwritten with ``+1`` or ``-1``: the row sign correction, ``Q^T = diag(sign) H_k..H_1``.

    Raises
    ------
    LinalgError
        Wrong type, shape or dtype, a read-only array, or non-finite entries in ``M``.

    See Also
    --------
    householder_apply_qt : apply the stored ``Q^T`` to a right-hand side.
    """
    _check_factors(M, tau, sign)
    _factor(M, tau, sign)


def householder_apply_qt(M: np.ndarray, tau: np.ndarray, sign: np.ndarray, b: np.ndarray) -> None:
    """Overwrite ``b`` with ``Q^T b`` for a factorisation made by :func:`householder_factor`.

    Parameters
    ----------
    M, tau, sign : ndarray
        The output of :func:`householder_factor` (only the reflectors below the diagonal of ``M``
        are read).
    b : ndarray, float64, shape (m,) or (m, p), writeable
        Right-hand side(s), overwritten with ``Q^T b`` (``m`` entries: the first ``min(m, n)`` are
        the triangular system's right-hand side ``c_1``, the rest the residual part ``c_z``).
    """
    _check_factors(M, tau, sign)
    _check_rhs("b", b, M.shape[0])
    _apply_qt(M, tau, sign, b)


def householder_triangularise(M: np.ndarray, rhs: np.ndarray | None = None) -> np.ndarray:
    """Orthogonal triangularisation in place: ``M <- Q^T M = [R; 0]``, ``rhs <- Q^T rhs``.

    Paper 000, eqs 13-14: the over-determined system ``M u = rhs`` becomes ``[R_1; 0] u =
    [c_1; c_z]``; ``R_1`` is upper triangular with a non-negative diagonal and ``||c_z||`` is the
    norm of the least-squares residual. For the Kalman pre-array ``P`` (eq 26), call it on a copy
    of ``P^T``: the returned ``R`` satisfies ``R^T R = P P^T``, i.e. ``R^T`` is the lower-triangular
    post-array.

    Parameters
    ----------
    M : ndarray, float64, shape (m, n), writeable
        Overwritten with ``Q^T M``: ``R`` on and above the diagonal, exact zeros below.
    rhs : ndarray, float64, shape (m,) or (m, p), writeable, optional
        Overwritten with ``Q^T rhs``.

    Returns
    -------
    R : ndarray, shape (min(m, n), n)
        A view of the first rows of ``M``: upper triangular (trapezoidal if ``m < n``), ``R[k, k]
        >= 0``, strictly positive when the leading ``k + 1`` columns are linearly independent.
    """
    _check_work("M", M)
    if rhs is not None:
        _check_rhs("rhs", rhs, M.shape[0])
    k = min(M.shape)
    tau = np.empty(k)
    sign = np.empty(k)
    _factor(M, tau, sign)
    if rhs is not None:
        _apply_qt(M, tau, sign, rhs)
    for j in range(k):
        M[j + 1 :, j] = 0.0
    return M[:k, :]


def householder_qr(A) -> tuple[np.ndarray, np.ndarray]:
    """Economy Householder QR ``A = Q R`` with a non-negative diagonal of ``R``.

    Parameters
    ----------
    A : array_like, shape (m, n), finite

    Returns
    -------
    Q : ndarray, shape (m, k), ``k = min(m, n)``
        Orthonormal columns, ``Q^T Q = I``.
    R : ndarray, shape (k, n)
        Upper triangular (trapezoidal if ``m < n``) with ``R[j, j] >= 0``.

    Notes
    -----
    ``Q`` is obtained by applying the same ``Q^T`` to the identity (``Q^T I``), so it is exactly the
    transformation :func:`householder_triangularise` applies. ``A`` is not modified.
    """
    W = _as_matrix("A", A).copy()
    m, n = W.shape
    k = min(m, n)
    tau = np.empty(k)
    sign = np.empty(k)
    _factor(W, tau, sign)
    Qt = np.eye(m)
    _apply_qt(W, tau, sign, Qt)
    R = np.triu(W[:k, :])
    return Qt[:k, :].T.copy(), R


def solve_upper_triangular(R, b) -> np.ndarray:
    """Back substitution: solve ``R x = b`` for upper triangular ``R`` (paper 000, eq 15).

    Parameters
    ----------
    R : array_like, shape (n, n)
        Only the upper triangle is read.
    b : array_like, shape (n,) or (n, p)

    Returns
    -------
    x : ndarray, shape of ``b``

    Raises
    ------
    SingularMatrixError
        A diagonal element of ``R`` is exactly zero (use :func:`rank_deficient_columns` to detect
        negligible ones before solving).
    LinalgError
        Shapes that do not fit, or non-finite entries.
    """
    R, x = _check_triangular("R", R, b)
    n = R.shape[0]
    for i in range(n - 1, -1, -1):
        if i + 1 < n:
            x[i] -= R[i, i + 1 :] @ x[i + 1 :]
        x[i] /= R[i, i]
    return x


# The forward twin of solve_upper_triangular: the same checks and docstring shape on purpose (the
# loops run in opposite directions and read opposite triangles, so one body would need branches).
def solve_lower_triangular(L, b) -> np.ndarray:
    """Forward substitution: solve ``L x = b`` for lower triangular ``L``.

    Parameters
    ----------
    L : array_like, shape (n, n)
        Only the lower triangle is read.
    b : array_like, shape (n,) or (n, p)

    Returns
    -------
    x : ndarray, shape of ``b``

    Raises
    ------
    SingularMatrixError
        A diagonal element of ``L`` is exactly zero.
    LinalgError
        Shapes that do not fit, or non-finite entries.
    """
    L, x = _check_triangular("L", L, b)
    n = L.shape[0]
    for i in range(n):
        if i > 0:
            x[i] -= L[i, :i] @ x[:i]
        x[i] /= L[i, i]
    return x


def _check_triangular(name: str, T, b) -> tuple[np.ndarray, np.ndarray]:
    T = _as_matrix(name, T)
    n = T.shape[0]
    if T.shape != (n, n):
        raise LinalgError(f"{name}: expected a square matrix, got shape {T.shape}")
    x = np.array(b, dtype=float)  # a copy: the solution is computed in it
    if x.ndim not in (1, 2) or x.shape[0] != n:
        raise LinalgError(f"b: expected shape ({n},) or ({n}, p) to match the {n} x {n} matrix, got {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.count_nonzero(~np.isfinite(x))
        raise LinalgError(f"b: expected finite entries, got {bad} non-finite")
    zero = np.flatnonzero(np.diagonal(T) == 0.0)
    if zero.size:
        raise SingularMatrixError(
            f"{name}: expected a non-zero diagonal, got zeros at positions {zero.tolist()}"
        )
    return T, x


#: Default relative threshold of :func:`rank_deficient_columns`. Exact rank deficiency shows up in
#: floating point as ``|R[j, j]| ~ eps * cond(leading columns) * scale``, so a threshold near ``eps``
#: misses it whenever the independent columns are themselves moderately ill-conditioned (on random
#: rank-deficient products, 1 % of the cases exceed ``1e-14``, none ``1e-11``). ``1e-10`` catches
#: them, and a matrix it flags has a solution whose rounding error is amplified by ``1e10`` or more,
#: which is meaningless for a loop that must agree with its compiled twin to ``1e-9``.
RANK_RTOL = 1e-10


def rank_deficient_columns(R, scale: float, rtol: float | None = None) -> np.ndarray:
    """Columns whose diagonal element of the triangular factor is negligible.

    Column ``j`` is rank deficient when ``|R[j, j]| <= rtol * scale``. With ``scale`` the largest
    column norm of the factorised matrix ``A`` this never flags a matrix whose 2-norm condition
    number is below ``1 / rtol`` (``|R[j, j]| >= sigma_min(A)`` and ``scale <= sigma_max(A)``). A
    column that is a combination of the columns before it has ``R[j, j] = 0`` in exact arithmetic
    (QR without pivoting puts the deficiency on the dependent column) and is flagged unless rounding,
    amplified by the conditioning of the earlier columns, lifts it above the threshold.

    Parameters
    ----------
    R : array_like, shape (k, n)
        Triangular factor (only the diagonal is read).
    scale : float
        Reference magnitude, normally ``max_j ||A[:, j]||``; must be finite and positive.
    rtol : float, optional
        Relative threshold, default :data:`RANK_RTOL`.

    Returns
    -------
    ndarray of int
        Indices ``j`` (ascending); columns beyond the diagonal (``n > k``) are always listed.
    """
    R = _as_matrix("R", R)
    if not (np.isfinite(scale) and scale > 0.0):
        raise LinalgError(f"scale: expected a finite positive number, got {scale!r}")
    if rtol is None:
        rtol = RANK_RTOL
    if not (np.isfinite(rtol) and rtol >= 0.0):
        raise LinalgError(f"rtol: expected a finite non-negative number, got {rtol!r}")
    k, n = R.shape
    d = np.abs(np.diagonal(R))
    bad = np.flatnonzero(d <= rtol * scale)
    return np.concatenate([bad, np.arange(k, n)]).astype(int) if n > k else bad
