"""Prediction matrices of the state-space GPC, ``y_hat = F X + G u`` (paper 000, eqs 7-8).

The Markov parameters ``C A^i B`` and the free-response rows ``C A^(i+1)``, and the forced-response
matrix over the decision variable with the move blocking of the absolute algorithm (the last
input held) or the truncated increments of the incremental one; shared by the criterion of
:mod:`controllers.gpc.controller` and the output bounds of :mod:`controllers.gpc.bounds`.
"""

from __future__ import annotations

import numpy as np

from controllers.gpc.checks import GPCError, _integer, _model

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
