"""The SISO predictive building blocks shared by MAPC (paper 002) and the classical GPC baseline.

Step response, the observable canonical realisation with the delay in the state (paper 002,
eqs 3-4), the prediction matrices over ``N1..N2`` (eqs 15-18), the reference trajectory of eq 20
and the control gain of eq 19 solved by orthogonal-triangular decomposition, with the argument
checks both controllers use. :mod:`controllers.adaptive.mapc` and :mod:`controllers.adaptive.classical_gpc` import
from here, never from each other.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from controllers.numerics.linalg import householder_triangularise, rank_deficient_columns, solve_upper_triangular
from controllers.numerics.polynomial import DELTA, ONE, Polynomial, PolynomialError, as_polynomial
from modelgen.errors import GpcgenError

__all__ = ["MAPCError", "step_response", "CanonicalModel", "canonical_realisation", "prediction_matrices",
           "reference_trajectory", "control_gain"]


class MAPCError(GpcgenError, ValueError):
    """A controller setting or a sample is invalid (the message names it)."""


# ------------------------------------------------------------------------------------------------
# step response, realisation, prediction
# ------------------------------------------------------------------------------------------------


def step_response(A, B, n: int) -> np.ndarray:
    """Step-response coefficients of ``A y = B u`` (the ``g_i`` of eq 17).

    Parameters
    ----------
    A : Polynomial or array_like
        Monic denominator ``1 + a1 z^-1 + ...``.
    B : Polynomial or array_like
        Numerator; a delay is carried by its leading zeros.
    n : int
        Number of coefficients.

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``g[j]`` is the output ``j + 1`` samples after a unit step applied at sample 0 to the
        system at rest: for ``A = [1, -0.5]``, ``B = [0, 1]`` it is ``1, 1.5, 1.75, ...``. These
        are the power-series coefficients of ``B / (A Delta)`` from ``z^-1`` on.
    """
    A = _poly(A, "A")
    B = _poly(B, "B")
    if not A.is_monic:
        raise MAPCError(f"A: must be monic (a0 = 1), got {A!r}")
    n = _int(n, "n", minimum=0)
    return B.series(A * DELTA, n + 1)[1:]


@dataclass(frozen=True)
class CanonicalModel:
    """Observable canonical realisation of ``Am y = Bd v + C e`` (eqs 3-4).

    ``x(t+1) = Phi x(t) + Lam v(t) + Gam e(t)``, ``y(t) = H x(t) + e(t)``; ``H = [0 ... 0 1]`` so the
    last state is the noise-free output. ``Phi`` has ones on its sub-diagonal and
    ``[-a_N ... -a_1]`` in its last column; ``Lam = [b_N ... b_1]``, ``Gam = [c_N - a_N ... c_1 - a_1]``.

    Attributes
    ----------
    Phi : numpy.ndarray, shape (N, N)
    Lam : numpy.ndarray, shape (N,)
        Input column (the delay appears as trailing zeros: ``b_1 = ... = b_k = 0``).
    Gam : numpy.ndarray, shape (N,)
        Innovations column; the predictor gain of case 1 and 3.
    H : numpy.ndarray, shape (N,)
    Am, Bd, C : Polynomial
        The polynomials realised (``Bd`` includes the delay).
    """

    Phi: np.ndarray
    Lam: np.ndarray
    Gam: np.ndarray
    H: np.ndarray
    Am: Polynomial
    Bd: Polynomial
    C: Polynomial

    @property
    def n_states(self) -> int:
        return self.Phi.shape[0]


def canonical_realisation(Am, Bd, C=None, n_states: int | None = None) -> CanonicalModel:
    """Observable canonical form of ``Am y = Bd v + C e`` with the delay in the state (eqs 3-4).

    Parameters
    ----------
    Am : Polynomial or array_like
        Monic ``1 + a1 z^-1 + ...``.
    Bd : Polynomial or array_like
        Strictly proper numerator including the delay, ``[0, ..., 0, b_(k+1), ...]``.
    C : Polynomial or array_like, optional
        Monic noise numerator (default 1).
    n_states : int, optional
        State dimension ``N``; default (and minimum) ``max(deg Am, deg Bd, deg C)``. A larger value
        pads with zero coefficients (keeps the dimension fixed while estimates change).

    Returns
    -------
    CanonicalModel
        Its impulse responses are exact: ``H Phi^(i-1) Lam`` is the ``z^-i`` coefficient of
        ``Bd / Am`` and ``H Phi^(i-1) Gam`` that of ``C / Am``, ``i >= 1``.
    """
    Am = _poly(Am, "Am")
    Bd = _poly(Bd, "Bd")
    C = ONE if C is None else _poly(C, "C")
    if not Am.is_monic:
        raise MAPCError(f"Am: must be monic (a0 = 1), got {Am!r}")
    if not C.is_monic:
        raise MAPCError(f"C: must be monic (c0 = 1), got {C!r}")
    if Bd.coefficients[0] != 0.0:
        raise MAPCError(f"Bd: must be strictly proper (b0 = 0, at least one sample delay), got {Bd!r}")
    N = max(Am.degree, Bd.degree, C.degree, 1)
    if n_states is not None:
        n_states = _int(n_states, "n_states", minimum=1)
        if n_states < N:
            raise MAPCError(f"n_states: must be at least max(deg Am, deg Bd, deg C) = {N}, got {n_states}")
        N = n_states
    a = Am.padded(N)
    b = Bd.padded(N)
    c = C.padded(N)
    Phi = np.zeros((N, N))
    Phi[np.arange(1, N), np.arange(N - 1)] = 1.0
    Phi[:, -1] = -a[N:0:-1]
    Lam = b[N:0:-1].copy()
    Gam = (c - a)[N:0:-1].copy()
    H = np.zeros(N)
    H[-1] = 1.0
    for arr in (Phi, Lam, Gam, H):
        arr.setflags(write=False)
    return CanonicalModel(Phi=Phi, Lam=Lam, Gam=Gam, H=H, Am=Am, Bd=Bd, C=C)


def prediction_matrices(model: CanonicalModel, N1: int, N2: int, Nu: int) -> tuple[np.ndarray, np.ndarray]:
    """Step-response matrix ``G`` and free-response map ``Fx`` of eq 17.

    ``y = G v + f`` with ``y = [y(t+N1|t) ... y(t+N2|t)]``, ``v = [v(t) ... v(t+Nu-1)]`` and
    ``f = Fx z``, ``z = Phi x(t|t-1) + K e(t)`` the one-step state prediction for ``v(t) = 0``.

    Returns
    -------
    G : numpy.ndarray, shape (N2 - N1 + 1, Nu)
        ``G[r, j] = g_(N1 + r - j)`` with ``g_m = H Phi^(m-1) Lam`` (zero for ``m < 1``): lower
        triangular Toeplitz in the step-response coefficients.
    Fx : numpy.ndarray, shape (N2 - N1 + 1, N)
        Rows ``H Phi^(i-1)``, ``i = N1 .. N2``.
    """
    N1, N2, Nu = _horizons(N1, N2, Nu)
    Phi, Lam, H = model.Phi, model.Lam, model.H
    rows = np.empty((N2, model.n_states))
    row = H.copy()
    for i in range(N2):
        rows[i] = row  # H Phi^i
        row = row @ Phi
    g = rows @ Lam  # g[m-1] = H Phi^(m-1) Lam
    G = np.zeros((N2 - N1 + 1, Nu))
    for r in range(N2 - N1 + 1):
        i = N1 + r
        for j in range(min(Nu, i)):
            G[r, j] = g[i - j - 1]
    return G, rows[N1 - 1 : N2].copy()


def reference_trajectory(y: float, w, alpha: float, N2: int) -> np.ndarray:
    """First-order-lag reference trajectory of eqs 21-22.

    ``y_ref(t) = y(t)``, ``y_ref(t+i) = alpha y_ref(t+i-1) + (1 - alpha) w(t+i)``, ``i = 1..N2``.

    Parameters
    ----------
    y : float
        Current output ``y(t)``.
    w : float or array_like, shape (N2,)
        Setpoint: a constant ``w_sp(t)`` (paper) or a previewed trajectory ``w(t+1 .. t+N2)``.
    alpha : float
        Lag in ``[0, 1]``; 0 gives ``y_ref = w`` (a step), 1 holds ``y(t)``.
    N2 : int

    Returns
    -------
    numpy.ndarray, shape (N2,)
        ``y_ref(t+1) .. y_ref(t+N2)``.
    """
    N2 = _int(N2, "N2", minimum=1)
    alpha = _alpha(alpha)
    wv = _setpoint(w, N2)
    out = np.empty(N2)
    prev = _finite(y, "y")
    for i in range(N2):
        prev = alpha * prev + (1.0 - alpha) * wv[i]
        out[i] = prev
    return out


def control_gain(G: np.ndarray, lam: float, Gy=1.0) -> np.ndarray:
    """The gain ``C* = (G^T Gy G + lam I)^-1 G^T Gy`` of eqs 19-20, by QR.

    The over-determined square-root system ``[Qy G; sqrt(lam) I] v = [Qy; 0] (y_ref - f)`` with
    ``Qy^T Qy = Gy`` is triangularised by Householder QR (:func:`controllers.numerics.linalg.householder_triangularise`)
    with all ``Ny`` unit right-hand sides at once, then solved by back substitution.

    Parameters
    ----------
    G : array_like, shape (Ny, Nu)
    lam : float
        Quadratic weight on the moves (``Gu = lam I``), ``>= 0``.
    Gy : float, array_like (Ny,) or (Ny, Ny)
        Quadratic output weight: a scalar, a diagonal or a symmetric positive definite matrix.

    Returns
    -------
    numpy.ndarray, shape (Nu, Ny)
        ``v = C* (y_ref - f)``; the receding-horizon law uses row 0.

    Raises
    ------
    MAPCError
        If the stacked system is rank deficient (``lam = 0`` and ``G`` without full column rank,
        e.g. a delay that leaves the first rows of ``G`` zero and too few informative rows).
    """
    G = np.asarray(G, dtype=float)
    if G.ndim != 2 or not np.all(np.isfinite(G)):
        raise MAPCError(f"G: expected a finite 2-D array, got shape {G.shape}")
    Ny, Nu = G.shape
    lam = _finite(lam, "lam")
    if lam < 0.0:
        raise MAPCError(f"lam: expected a non-negative move weight, got {lam}")
    Qy = _weight_root(Gy, Ny)
    M = np.vstack([Qy @ G, np.sqrt(lam) * np.eye(Nu)])
    rhs = np.vstack([Qy, np.zeros((Nu, Ny))])
    scale = float(np.max(np.linalg.norm(M, axis=0))) if M.size else 0.0
    if scale == 0.0:
        raise MAPCError("G: the step-response matrix is zero and lam = 0: no move affects the outputs")
    R = householder_triangularise(M, rhs)
    bad = rank_deficient_columns(R[:Nu, :Nu], scale)
    if bad.size:
        raise MAPCError(
            f"G: with lam = {lam} the control problem is singular (moves {bad.tolist()} do not "
            f"affect the predicted outputs t+N1..t+N2); raise lam, N2, or lower Nu"
        )
    return solve_upper_triangular(R[:Nu, :Nu], rhs[:Nu])


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------


# the stage-two estimator's argument names -> the DisturbanceModel fields that set them
_RESIDUAL_KEYS = {"P0": "residual_P0", "forgetting": "residual_forgetting", "order": "residual_order"}


def _rekey(message: str, keys: Mapping[str, str]) -> str:
    """``"P0: reason"`` -> ``"residual_P0: reason"``: name the setting the user gave, not the inner argument."""
    head, sep, rest = message.partition(": ")
    if sep and head in keys:
        return f"{keys[head]}: {rest}"
    return message


def _poly(p, name: str) -> Polynomial:
    try:
        return as_polynomial(p, name)
    except PolynomialError as exc:
        raise MAPCError(str(exc)) from None


def _finite(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MAPCError(f"{name}: expected a finite number, got {value!r}") from None
    if not np.isfinite(v):
        raise MAPCError(f"{name}: expected a finite number, got {v}")
    return v


def _int(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise MAPCError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _alpha(alpha) -> float:
    a = _finite(alpha, "alpha")
    if not 0.0 <= a <= 1.0:
        raise MAPCError(f"alpha: expected a reference lag in [0, 1], got {a}")
    return a


def _horizons(N1, N2, Nu) -> tuple[int, int, int]:
    N1 = _int(N1, "N1", minimum=1)
    N2 = _int(N2, "N2", minimum=1)
    Nu = _int(Nu, "Nu", minimum=1)
    if N2 < N1:
        raise MAPCError(f"N2: expected N2 >= N1 = {N1}, got N2 = {N2}")
    if Nu > N2 - N1 + 1:
        raise MAPCError(f"Nu: expected Nu <= Ny = N2 - N1 + 1 = {N2 - N1 + 1}, got Nu = {Nu}")
    return N1, N2, Nu


def _setpoint(w, N2: int) -> np.ndarray:
    arr = np.asarray(w, dtype=float)
    if arr.ndim == 0:
        arr = np.full(N2, float(arr))
    if arr.shape != (N2,):
        raise MAPCError(f"w: expected a scalar setpoint or N2 = {N2} future values, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise MAPCError(f"w: setpoint must be finite, got {arr.tolist()}")
    return arr


def _weight_root(W, n: int, name: str = "Gy") -> np.ndarray:
    """Upper-triangular ``Q`` with ``Q^T Q = W`` for a scalar, diagonal (n,) or SPD (n, n) weight."""
    arr = np.asarray(W, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise MAPCError(f"{name}: expected finite entries, got {arr.tolist()}")
    if arr.ndim == 0:
        if arr < 0:
            raise MAPCError(f"{name}: expected a non-negative scalar, got {float(arr)}")
        return np.sqrt(float(arr)) * np.eye(n)
    if arr.shape == (n,):
        if np.any(arr < 0):
            raise MAPCError(f"{name}: expected a non-negative diagonal, got {arr.tolist()}")
        return np.diag(np.sqrt(arr))
    if arr.shape == (n, n):
        if not np.allclose(arr, arr.T):
            raise MAPCError(f"{name}: expected a symmetric matrix")
        try:
            return np.linalg.cholesky(arr).T
        except np.linalg.LinAlgError:
            raise MAPCError(f"{name}: expected a positive definite matrix") from None
    raise MAPCError(f"{name}: expected a scalar, shape ({n},) or ({n}, {n}), got shape {arr.shape}")


