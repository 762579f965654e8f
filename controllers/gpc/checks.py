"""Argument checks and errors of the state-space GPC (:mod:`controllers.gpc.controller`).

Every bad argument raises :class:`GPCError` (a ``ValueError``) whose message names the argument,
the expected and the actual; a stacked matrix without full column rank raises
:class:`GPCRankError`. Kept apart from the controller so that the modules it is built from
(:mod:`controllers.gpc.prediction`, :mod:`controllers.gpc.bounds`, :mod:`controllers.gpc.qp`) share them.
"""

from __future__ import annotations

import operator

import numpy as np

from controllers.numerics.arrays import real_array
from modelgen.errors import GpcgenError

__all__ = ["GPCError", "GPCRankError", "MAX_STACK_BYTES", "stack_bytes", "check_size"]


class GPCError(GpcgenError, ValueError):
    """A GPC argument cannot be used; the message names the argument, the expected and the actual."""


class GPCRankError(GPCError):
    """The stacked matrix ``[Qy G; Qu]`` has no full column rank: the criterion does not fix ``u``."""


# ---------------------------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------------------------


def _finite_array(name: str, value) -> np.ndarray:
    arr = real_array(name, value, GPCError)  # a copy: the caller's array is never aliased
    if not np.all(np.isfinite(arr)):
        bad = np.count_nonzero(~np.isfinite(arr))
        raise GPCError(f"{name}: expected finite numbers, got {bad} non-finite entr{'y' if bad == 1 else 'ies'}")
    return arr


def _matrix(name: str, value, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    arr = _finite_array(name, value)
    want = f"({'rows' if rows is None else rows}, {'cols' if cols is None else cols})"
    if arr.ndim != 2:
        raise GPCError(f"{name}: expected a 2-D array of shape {want}, got shape {arr.shape}")
    if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
        raise GPCError(f"{name}: expected shape {want}, got {arr.shape}")
    if arr.size == 0:
        raise GPCError(f"{name}: expected a non-empty matrix, got shape {arr.shape}")
    return arr


def _vector(name: str, value, n: int, what: str) -> np.ndarray:
    arr = _finite_array(name, value)
    if arr.shape != (n,):
        raise GPCError(f"{name}: expected shape ({n},) ({what}), got {arr.shape}")
    return arr


#: What a horizon or a count takes, said in its refusals.
_INTEGER_RULE = "a Python or numpy integer; a bool is no integer and a float is refused even when integral"


def _integer(name: str, value) -> int:
    """A horizon or a count: an ``int`` or a numpy integer (anything with ``__index__``), never a bool or a float."""
    if isinstance(value, (bool, np.bool_)):
        raise GPCError(f"{name}: expected an integer, got the boolean {bool(value)!r} ({_INTEGER_RULE})")
    if isinstance(value, np.ndarray) and value.dtype.kind == "b":
        raise GPCError(f"{name}: expected an integer, got a numpy array of booleans ({_INTEGER_RULE})")
    try:
        return operator.index(value)
    except TypeError:
        raise GPCError(f"{name}: expected an integer, got {value!r} of type {type(value).__name__} "
                       f"({_INTEGER_RULE})") from None


def _model(A, B, C, dims: tuple[int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check ``A (nx, nx)``, ``B (nx, nu)``, ``C (ny, nx)``; with ``dims`` the sizes are imposed."""
    nx, nu, ny = dims if dims is not None else (None, None, None)
    A = _matrix("A", A, nx, nx)
    nx = A.shape[0]
    if A.shape[1] != nx:
        raise GPCError(f"A: expected a square matrix (nx, nx), got shape {A.shape}")
    B = _matrix("B", B, nx, nu)
    C = _matrix("C", C, ny, nx)
    return A, B, C


def _weight(name: str, value, n: int, what: str) -> np.ndarray:
    """Per-step square-root weight as an ``(n, n)`` matrix from a scalar, an ``(n,)`` vector or a matrix."""
    arr = _finite_array(name, value)
    if arr.ndim in (0, 1):
        if arr.ndim == 1 and arr.shape != (n,):
            raise GPCError(
                f"{name}: expected a scalar, a vector of shape ({n},) (one per {what}) or a matrix of "
                f"shape ({n}, {n}), got shape {arr.shape}"
            )
        if np.any(arr < 0.0):
            raise GPCError(f"{name}: expected non-negative weights, got {arr.tolist()}")
        return np.diag(np.broadcast_to(arr, (n,))).astype(float)
    if arr.shape != (n, n):
        raise GPCError(
            f"{name}: expected a square matrix of shape ({n}, {n}) (the per-step square-root factor, one "
            f"row and column per {what}), a vector of shape ({n},) or a scalar, got shape {arr.shape}"
        )
    return arr


#: The most memory the GPC's stacked matrices may take (bytes), estimated before any is allocated.
MAX_STACK_BYTES = 1024**3


def _interior_point(name: str, value) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(t, lambda)`` or ``(t, lambda, shift)``: 1-D arrays of one length with finite positive entries
    (an interior point) and whether the next solve takes it a stage on (False when left out)."""
    try:
        parts = tuple(value)
        if len(parts) not in (2, 3):
            raise ValueError
        t, lam = (np.array(a, dtype=float) for a in parts[:2])
        shift = parts[2] if len(parts) == 3 else False
    except (TypeError, ValueError):
        raise GPCError(f"{name}: expected None, (t, lambda) or (t, lambda, shift), got {value!r}") from None
    if not isinstance(shift, (bool, np.bool_)):
        raise GPCError(f"{name}: shift: expected True or False, got {shift!r}")
    if t.ndim != 1 or t.shape != lam.shape or not (np.all(t > 0) and np.all(lam > 0)) \
            or not (np.all(np.isfinite(t)) and np.all(np.isfinite(lam))):
        raise GPCError(f"{name}: expected two 1-D arrays of one length with finite positive entries, "
                       f"got shapes {t.shape} and {lam.shape}")
    return t, lam, bool(shift)


def stack_bytes(N: int, Nu: int, nxp: int, nu: int, ny: int) -> int:
    """Bytes of the GPC's stacked arrays: ``[Qy G; Qu]`` (``(N ny + Nu nu) x Nu nu``), ``F`` and the Markov blocks."""
    return 8 * ((N * ny + Nu * nu) * Nu * nu + N * ny * nxp + N * ny * nu)


def check_size(N: int, Nu: int, nxp: int, nu: int, ny: int, error=GPCError) -> None:
    """Refuse horizons whose stacked arrays would exceed :data:`MAX_STACK_BYTES` (instead of hanging)."""
    need = stack_bytes(N, Nu, nxp, nu, ny)
    if need > MAX_STACK_BYTES:
        raise error(f"N: horizons N = {N}, Nu = {Nu} need {need / 1024**3:.3g} GiB for the stacked criterion, "
                    f"more than the {MAX_STACK_BYTES / 1024**3:g} GiB allowed; shorten the horizons")
