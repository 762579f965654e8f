"""Classical GPC of Clarke, Mohtadi & Tuffs (1987): the baseline paper 002 compares MAPC against.

CARIMA model (paper 002's notation: ``B`` strictly proper and carrying the delay)::

    A(z^-1) y(t) = B(z^-1) u(t) + C(z^-1) e(t) / Delta,    B = z^-1 Bt,   Delta = 1 - z^-1.

Predictor with the observer polynomial ``T`` (``T = C`` for the optimal predictor; with ``C``
unknown, ``T`` is a design choice or, as in the paper's comparison, the RELS estimate of ``C``).
With ``At = A Delta`` the two Diophantine identities, for ``j = 1 .. N2``,

    T = E_j At + z^-j F_j,            deg E_j = j - 1,
    E_j Bt = G_j T + z^-j Gamma_j,    deg G_j = j - 1,

give ``y(t+j|t) = G_j Delta u(t+j-1) + Gamma_j Delta u_f(t-1) + F_j y_f(t)`` with the filtered
signals ``y_f = y / T`` and ``Delta u_f = Delta u / T``. The first ``j`` coefficients of ``G_j`` are
the step-response coefficients of ``B / A`` (they do not depend on ``T``); the last two terms are
the free response ``f_j``. ``E_j``, ``F_j`` come from Clarke's recursion
``E_(j+1) = E_j + f_(j,0) z^-j``, ``F_(j+1) = z (F_j - f_(j,0) At)``, ``E_1 = 1``, ``F_1 = z (T - At)``.

The control law minimises ``sum_(j=N1..N2) (y(t+j|t) - w(t+j))^2 + lam sum_(j<Nu) Delta u(t+j)^2``:
``Delta u = (G^T G + lam I)^-1 G^T (w - f)``, first move applied (receding horizon), solved by the
same Householder QR as MAPC (:func:`controllers.adaptive.mapc.control_gain`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.adaptive.estimators import ExtendedLeastSquares
from controllers.adaptive.siso_prediction import (
    MAPCError,
    _alpha,
    _finite,
    _horizons,
    _int,
    _poly,
    _setpoint,
    control_gain,
    reference_trajectory,
)
from controllers.numerics.polynomial import DELTA, ONE, ROOT_MARGIN, Polynomial

__all__ = ["GPCPredictor", "diophantine", "gpc_predictor", "classical_gpc_gain", "ClassicalGPC"]


def diophantine(T, At, N: int) -> tuple[list[Polynomial], list[Polynomial]]:
    """Solve ``T = E_j At + z^-j F_j`` for ``j = 1 .. N`` by Clarke's recursion.

    Parameters
    ----------
    T : Polynomial or array_like
        Monic observer polynomial (``C`` or its estimate, 1 for none).
    At : Polynomial or array_like
        Monic ``A Delta``.
    N : int
        Largest prediction step.

    Returns
    -------
    E, F : list of Polynomial, length N
        ``E[j-1] = E_j`` (degree ``j - 1``: the first ``j`` terms of ``T / At``) and
        ``F[j-1] = F_j``.
    """
    T = _poly(T, "T")
    At = _poly(At, "At")
    if not T.is_monic or not At.is_monic:
        raise MAPCError(f"T, At: must be monic, got T = {T!r}, At = {At!r}")
    N = _int(N, "N", minimum=1)
    E = [ONE]
    F = [_advance(T - At)]
    for _ in range(1, N):
        r = F[-1].coefficients[0]
        j = len(E)
        E.append(E[-1] + Polynomial([r]).shift(j))
        F.append(_advance(F[-1] - r * At))
    return E, F


def _advance(p: Polynomial) -> Polynomial:
    """``z p`` for a polynomial whose ``z^0`` coefficient is zero."""
    c = p.coefficients
    if c[0] != 0.0 and not (abs(c[0]) <= 1e-12 * max(1.0, float(np.max(np.abs(c))))):
        raise MAPCError(f"internal: cannot advance {p!r} (non-zero z^0 coefficient)")
    return Polynomial(c[1:] if c.size > 1 else [0.0])


@dataclass(frozen=True)
class GPCPredictor:
    """The predictor polynomials of Clarke's GPC for ``j = 1 .. N2``.

    Attributes
    ----------
    E, F, Gamma : list of Polynomial
        ``E_j``, ``F_j``, ``Gamma_j`` (index ``j - 1``).
    g : numpy.ndarray, shape (N2,)
        Step-response coefficients ``g_0 .. g_(N2-1)`` of ``Bt / (A Delta)``: ``G_j`` has
        coefficients ``g_0 .. g_(j-1)``.
    T : Polynomial
    """

    E: list
    F: list
    Gamma: list
    g: np.ndarray
    T: Polynomial


def gpc_predictor(A, B, N2: int, T=None) -> GPCPredictor:
    """Predictor polynomials of the CARIMA model for prediction steps ``1 .. N2``.

    Parameters
    ----------
    A : monic polynomial; B : strictly proper polynomial (``b0 = 0``), delay in its leading zeros;
    N2 : int; T : monic stable polynomial, default 1.
    """
    A = _poly(A, "A")
    B = _poly(B, "B")
    T = ONE if T is None else _poly(T, "T")
    if not A.is_monic:
        raise MAPCError(f"A: must be monic (a0 = 1), got {A!r}")
    if B.coefficients[0] != 0.0:
        raise MAPCError(f"B: must be strictly proper (b0 = 0), got {B!r}")
    if not T.is_monic or not T.is_stable():
        raise MAPCError(f"T: must be monic and stable (roots |z| < 1), got {T!r}")
    N2 = _int(N2, "N2", minimum=1)
    At = A * DELTA
    Bt = Polynomial(B.coefficients[1:] if B.degree >= 1 else [0.0])
    E, F = diophantine(T, At, N2)
    Gam = []
    g = None
    for j in range(1, N2 + 1):
        EB = E[j - 1] * Bt
        Gj = Polynomial(EB.series(T, j))
        rest = EB - Gj * T  # = z^-j Gamma_j
        c = rest.padded(max(rest.degree, j))
        head = c[:j]
        if np.any(np.abs(head) > 1e-9 * max(1.0, float(np.max(np.abs(c))))):
            raise MAPCError("internal: second Diophantine identity left low-order terms")
        Gam.append(Polynomial(c[j:] if c.size > j else [0.0]))
        if j == N2:
            g = Gj.padded(N2 - 1)
    return GPCPredictor(E=E, F=F, Gamma=Gam, g=g, T=T)


def _gpc_G(g: np.ndarray, N1: int, N2: int, Nu: int) -> np.ndarray:
    G = np.zeros((N2 - N1 + 1, Nu))
    for r in range(N2 - N1 + 1):
        j = N1 + r
        for m in range(min(Nu, j)):
            G[r, m] = g[j - 1 - m]
    return G


def classical_gpc_gain(A, B, N1: int, N2: int, Nu: int, lam: float, T=None) -> np.ndarray:
    """Receding-horizon gain of Clarke's GPC: the first row of ``(G^T G + lam I)^-1 G^T``.

    ``Delta u(t) = K (w - f)`` with ``w``, ``f`` the setpoint and free response over
    ``t+N1 .. t+N2``. ``G`` (step-response Toeplitz) does not depend on ``T``; ``T`` is accepted
    (and checked) so that a call names the complete predictor design.

    Returns
    -------
    numpy.ndarray, shape (N2 - N1 + 1,)
    """
    N1, N2, Nu = _horizons(N1, N2, Nu)
    pred = gpc_predictor(A, B, N2, T)
    G = _gpc_G(pred.g, N1, N2, Nu)
    return control_gain(G, lam)[0]


class ClassicalGPC:
    """Clarke's GPC with a ``T`` filter, optionally with ``C`` estimated by RELS (``T = C_hat``).

    Parameters
    ----------
    A, B : polynomials
        Process model (known; paper 002's comparison uses the true ``u``-to-``y`` model).
    N1, N2, Nu : int
        Horizons.
    lam : float
        Quadratic move weight.
    alpha : float
        Setpoint lag in ``[0, 1]`` (the reference of eqs 21-22, as for MAPC).
    T : polynomial, optional
        Fixed observer polynomial; default 1. Not allowed together with ``estimate_C``.
    estimate_C : int
        Number of ``C`` parameters estimated by recursive extended least squares (0: none). The
        estimate is kept inside ``|z| <= c_radius`` and used as ``T``.
    c_radius, P0, forgetting : float
        RELS settings (``P0`` times the identity). ``c_radius`` must lie in ``(0, 1 - 1e-6)``
        (``T`` has to be stable; the margin is :data:`controllers.numerics.polynomial.ROOT_MARGIN`), and is
        checked even when ``estimate_C = 0``.
    refilter_window : int
        With ``estimate_C``: how many past samples of ``y`` and ``Delta u`` are kept to re-filter
        ``y_f`` and ``Delta u_f`` when the estimate (hence ``T``) changes (default 100; at least the
        predictor's depth ``2 + deg A + deg B + estimate_C``).
    u0 : float
        Input before the first sample.

    Notes
    -----
    The free response needs ``y_f = y / T`` and ``Delta u_f = Delta u / T`` for the ``T`` in use.
    When RELS changes ``T``, both filtered histories are recomputed with the new ``T`` over the last
    ``W = max(refilter_window, depth)`` samples, starting from the ``deg T`` filtered values just
    before that window. While ``t < W - deg T`` the window reaches back to the plant at rest
    (``y = Delta u = 0`` before sample 0), so the filtered signals are exactly those of the new
    ``T`` applied from the start. Later, the values before the window carry the filters they were
    computed with; their effect on the filtered signals is the impulse response of ``1 / T`` after
    ``W - deg T`` samples, i.e. it decays like ``rho^(W - deg T)`` with ``rho <= c_radius`` the
    largest root modulus of ``T`` (``0.72^98 ~ 1e-14`` for the paper's ``C = 1 - z^-1 + 0.2 z^-2``).
    """

    def __init__(
        self,
        A,
        B,
        *,
        N1: int = 1,
        N2: int,
        Nu: int = 1,
        lam: float = 0.0,
        alpha: float = 0.0,
        T=None,
        estimate_C: int = 0,
        c_radius: float = 0.99,
        P0: float = 1.0,
        forgetting: float = 1.0,
        refilter_window: int = 100,
        u0: float = 0.0,
    ) -> None:
        self.N1, self.N2, self.Nu = _horizons(N1, N2, Nu)
        self.A = _poly(A, "A")
        self.B = _poly(B, "B")
        self.lam = _finite(lam, "lam")
        self.alpha = _alpha(alpha)
        c_radius = _finite(c_radius, "c_radius")
        if not 0.0 < c_radius < 1.0 - ROOT_MARGIN:
            raise MAPCError(
                f"c_radius: expected a root radius in (0, {1.0 - ROOT_MARGIN}) (strictly inside the unit "
                f"circle, so that T = C_hat is stable), got {c_radius}"
            )
        estimate_C = _int(estimate_C, "estimate_C", minimum=0)
        if estimate_C and T is not None:
            raise MAPCError("T: give a fixed T or estimate_C, not both")
        self.els = None
        if estimate_C:
            try:
                self.els = ExtendedLeastSquares(
                    estimate_C, A=self.A, B=self.B, c_radius=c_radius, P0=P0, forgetting=forgetting
                )
            except ValueError as exc:
                raise MAPCError(f"estimate_C: {exc}") from None
        self.T = ONE if T is None else _poly(T, "T")
        self._pred = gpc_predictor(self.A, self.B, self.N2, self.T)
        self.G = _gpc_G(self._pred.g, self.N1, self.N2, self.Nu)
        self.K = control_gain(self.G, self.lam)[0]
        refilter_window = _int(refilter_window, "refilter_window", minimum=1)
        depth = 2 + self.A.degree + self.B.degree + max(self.T.degree, estimate_C)
        if self.els is not None:
            depth = max(depth, refilter_window)
        self.refilter_window = depth if self.els is not None else 0
        self._yf = np.zeros(depth)  # y_f(t), y_f(t-1), ...
        self._duf = np.zeros(depth)  # du_f(t-1), du_f(t-2), ...
        # raw signals over the same window (for re-filtering when T changes)
        self._y = np.zeros(depth)  # y(t), y(t-1), ...
        self._du = np.zeros(depth)  # du(t-1), du(t-2), ...
        self.u_prev = _finite(u0, "u0")
        self.t = 0
        self.f = np.zeros(self.N2 - self.N1 + 1)

    def _filter_step(self, hist: np.ndarray, x: float) -> np.ndarray:
        t = self.T.coefficients
        new = x - (float(t[1:] @ hist[: t.size - 1]) if t.size > 1 else 0.0)
        hist = np.roll(hist, 1)
        hist[0] = new
        return hist

    def _refilter(self) -> None:
        """Recompute ``y_f`` and ``Delta u_f`` over the stored window with the current ``T``.

        Oldest first, ``sum_i T_i s_f(k - i) = s(k)`` for ``k = n .. W-1`` (``n = deg T``) with the
        ``n`` oldest filtered values kept as initial conditions: one banded lower-triangular
        Toeplitz system for both signals.
        """
        t = self.T.coefficients
        n = t.size - 1
        W = self._yf.size
        if n == 0:
            self._yf, self._duf = self._y.copy(), self._du.copy()
            return
        if n >= W:
            return
        raw = np.column_stack([self._y[::-1], self._du[::-1]])
        old = np.column_stack([self._yf[::-1], self._duf[::-1]])
        m = W - n
        L = np.zeros((m, m))
        rhs = raw[n:].copy()
        for i in range(n + 1):
            idx = np.arange(max(i, 0), m)
            L[idx, idx - i] = t[i]
            # terms reaching into the initial conditions (positions n + r - i < n, i.e. r < i)
            r = np.arange(min(i, m))
            rhs[r] -= t[i] * old[n + r - i]
        new = np.vstack([old[:n], np.linalg.solve(L, rhs)])[::-1]
        self._yf, self._duf = new[:, 0].copy(), new[:, 1].copy()

    def step(self, y: float, w) -> float:
        """Take ``y(t)`` and the setpoint; return ``u(t)``."""
        y = _finite(y, "y")
        wv = _setpoint(w, self.N2)
        if self.els is not None:
            self.els.update(y, self.u_prev)
            C = self.els.C
            if C != self.T:
                self.T = C
                self._pred = gpc_predictor(self.A, self.B, self.N2, self.T)
                self._refilter()
        self._y = np.roll(self._y, 1)
        self._y[0] = y
        self._yf = self._filter_step(self._yf, y)
        f = np.empty(self.N2 - self.N1 + 1)
        for r in range(self.N2 - self.N1 + 1):
            j = self.N1 + r
            Fj = self._pred.F[j - 1].coefficients
            Gj = self._pred.Gamma[j - 1].coefficients
            f[r] = float(Fj @ self._yf[: Fj.size]) + float(Gj @ self._duf[: Gj.size])
        self.f = f
        yref = reference_trajectory(y, wv, self.alpha, self.N2)[self.N1 - 1 :]
        du = float(self.K @ (yref - f))
        u = self.u_prev + du
        self._du = np.roll(self._du, 1)
        self._du[0] = du
        self._duf = self._filter_step(self._duf, du)
        self.u_prev = u
        self.t += 1
        return u
