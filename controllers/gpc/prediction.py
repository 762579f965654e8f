"""Prediction matrices of the state-space GPC, ``y_hat = F X + G u`` (paper 000, eqs 7-8).

The Markov parameters ``C A^i B`` and the free-response rows ``C A^(i+1)``, and the forced-response
matrix over the decision variable with the move blocking of the absolute algorithm (the last
input held) or the truncated increments of the incremental one; shared by the criterion of
:mod:`controllers.gpc.controller` and the output bounds of :mod:`controllers.gpc.bounds`.
"""

from __future__ import annotations

import numpy as np

from controllers.gpc.checks import GPCError, GPCRankError, _integer, _model
from controllers.numerics.linalg import RANK_RTOL, householder_factor, rank_deficient_columns

__all__ = ["prediction_matrices"]


# ---------------------------------------------------------------------------------------------
# prediction (eqs 7-8)
# ---------------------------------------------------------------------------------------------


def _markov(A: np.ndarray, B: np.ndarray, C: np.ndarray, N: int, F: np.ndarray, H: np.ndarray) -> None:
    """Fill ``F`` (N*ny, nx) with ``C A^(i+1)`` and ``H`` (N, ny, nu) with ``C A^i B``, i = 0..N-1."""
    ny = C.shape[0]
    T = C.copy()  # C A^i
    for i in range(N):
        H[i] = T @ B
        T = T @ A
        F[i * ny : (i + 1) * ny] = T


def _forced(H: np.ndarray, G: np.ndarray, N: int, Nu: int, last_held: bool) -> None:
    """Fill ``G`` (N*ny, Nu*nu) from the Markov parameters ``H`` (N, ny, nu), move blocking included.

    Incremental: increments after Nu are zero, so G is the first Nu column blocks of the full
    lower-triangular G. Absolute (``last_held``): u(k+Nu-1) is held to the end of the horizon, so
    its column block is the sum of the remaining ones, i.e. the step response S_i = H_0 + ... + H_i.
    """
    ny, nu = H.shape[1], H.shape[2]
    S = np.zeros((ny, nu))
    for i in range(N):
        if last_held and i >= Nu - 1:
            S = S + H[i - (Nu - 1)]
        for j in range(min(i + 1, Nu)):
            block = S if (last_held and j == Nu - 1) else H[i - j]
            G[i * ny : (i + 1) * ny, j * nu : (j + 1) * nu] = block


def prediction_matrices(A, B, C, N) -> tuple[np.ndarray, np.ndarray]:
    """Prediction matrices of ``y_hat = F X + G u`` over ``k+1..k+N`` (paper 000, eqs 7-8).

    Parameters
    ----------
    A : array_like, shape (nx, nx)
    B : array_like, shape (nx, nu)
    C : array_like, shape (ny, nx)
    N : int
        Prediction horizon, ``N >= 1``.

    Returns
    -------
    F : ndarray, shape (N*ny, nx)
        Block row ``i`` (step ``k+1+i``) is ``C A^(i+1)``.
    G : ndarray, shape (N*ny, N*nu)
        Lower block triangular; block ``(i, j)`` is ``C A^(i-j) B`` for ``i >= j`` (the effect of
        ``u(k+j)`` on ``y(k+1+i)``), zero above the diagonal. No move blocking: every input of the
        horizon is its own column block.

    Raises
    ------
    GPCError
        Shapes that do not fit, non-finite entries, ``N < 1``.
    """
    A, B, C = _model(A, B, C)
    N = _integer("N", N)
    if N < 1:
        raise GPCError(f"N: expected a prediction horizon >= 1, got {N}")
    nx, nu, ny = A.shape[0], B.shape[1], C.shape[0]
    F = np.empty((N * ny, nx))
    H = np.empty((N, ny, nu))
    _markov(A, B, C, N, F, H)
    G = np.zeros((N * ny, N * nu))
    for i in range(N):
        for j in range(i + 1):
            G[i * ny : (i + 1) * ny, j * nu : (j + 1) * nu] = H[i - j]
    return F, G


def factor_condensed(p, arrays) -> None:
    """The condensed criterion of a model already in ``arrays`` (``A``, ``B``, ``C`` of the prediction
    model): ``F``, the Markov parameters, ``G`` (eq 8) and the Householder factors of ``[Qy G; Qu]``
    (eqs 12-14) in ``arrays.M``, ``tau``, ``sign``.

    Raises
    ------
    GPCRankError
        ``[Qy G; Qu]`` has no full column rank.
    """
    nu, ny = p.nu, p.ny
    N, Nu, N0 = p.N, p.Nu, p.N0
    arrays.condensed = True
    # eqs 7-8: F and the Markov parameters H_i = C_p A_p^i B_p
    _markov(arrays.A, arrays.B, arrays.C, N, arrays.F, arrays.H)
    # G over the decision variable, move blocking included
    G = arrays.G
    _forced(arrays.H, G, N, Nu, not p.incremental)
    # stacked matrix [Qy G; Qu] of eq 12, criterion rows only (steps k+N0+1..k+N)
    M = arrays.M
    for i in range(N0, N):
        r = (i - N0) * ny
        M[r : r + ny, :] = p.Qy @ G[i * ny : (i + 1) * ny, :]
    M[p.n_out_rows :, :] = 0.0
    for j in range(Nu):
        r = p.n_out_rows + j * nu
        M[r : r + nu, j * nu : (j + 1) * nu] = p.Qu
    scale = float(np.max(np.sqrt(np.sum(M * M, axis=0))))
    householder_factor(M, arrays.tau, arrays.sign)  # eqs 13-14
    n = Nu * nu
    if scale == 0.0:
        bad = np.arange(n)
    else:
        bad = rank_deficient_columns(M[:n, :], scale, RANK_RTOL)
    if bad.size:
        names = ", ".join(f"{'du' if p.incremental else 'u'}(k+{c // nu})[{c % nu}]" for c in bad)
        diag = np.abs(np.diagonal(M[:n, :]))[bad]
        raise GPCRankError(
            f"[Qy G; Qu]: expected full column rank {n} (Nu*nu), got negligible pivots for {names} "
            f"(|R_jj| = {np.array2string(diag, precision=3)} <= {RANK_RTOL:g} * {scale:.3g}): the "
            f"outputs of steps k+{N0 + 1}..k+{N} do not determine them and Qu does not penalise "
            f"them; give those inputs a weight Qu > 0, or change N0, Nu or the outputs C"
        )
