"""The multistep adaptive predictive controller (MAPC) of paper 002 (Sripada & Fisher, 1999).

Process and disturbance (eqs 1-2)::

    A(z^-1) y(t) = B(z^-1) u(t-k) + r(t),        F r(t) = (C / D) e(t),   F = Delta by default

with ``A = 1 + a1 z^-1 + ...`` monic, ``B = b1 z^-1 + ...`` strictly proper (``b0 = 0``) and ``k``
extra samples of delay. Multiplying by ``F D`` gives the model the controller works with,

    Am y(t) = Bm v(t - k) + C e(t),   Am = A D F,  Bm = B D,  v = F u   (v = Delta u for F = Delta),

realised in observable canonical form with the delay in the state (eqs 3-4, dimension
``n + k``). What is known about the disturbance selects one of the paper's three cases:

* case 1 -- ``C`` and ``D`` known: the realisation is already in innovations form, the Kalman
  predictor gain is the column ``Gamma = [c_i - a_i]`` (eqs 3-6);
* case 2 -- ``C`` unknown: process noise ``w`` (covariance ``Rw``, entering every state, paper's
  ``Gamma = I``) and measurement noise ``v`` (``Rv``) replace it, and the full Kalman filter gives the
  gain, time-varying (eqs 9-12) or steady state (eqs 13-14, by the square-root iteration of
  :func:`controllers.kalman.steady_state`);
* case 3 -- nothing known: ``C`` and ``D`` are absorbed in a residual model ``F_r`` identified in a
  second stage (an AR model of ``F r``), and ``Am = A F_r F``, ``Bm = B F_r`` in innovations form
  with ``C = 1``.

Prediction (eqs 15-17): with ``z = x(t+1|t)`` for ``v(t) = 0``,
``y(t+i|t) = H Phi^(i-1) z + sum_j g_(i-j) v(t+j-1)``, i.e. ``y = G v + f`` over ``t+N1 .. t+N2``,
with the step-response coefficients ``g_m = H Phi^(m-1) Lambda`` of the ``u``-to-``y`` model and
``v(t+j) = 0`` beyond the control horizon ``Nu``. Control law (eqs 18-20):
``v = (G^T Gy G + lam I)^-1 G^T Gy (y_ref - f)``, computed by Householder QR of the stacked
square-root system (:mod:`controllers.linalg`, never forming ``G^T G``), applied in receding horizon
(first move only). Note the weights: paper 002 writes the *quadratic* penalty ``Gu = lam I`` (eq 18),
so the square-root factor in the QR is ``sqrt(lam)`` (paper 000's ``Qu`` is already a square root).

Reference (eqs 21-22): ``y_ref(t) = y(t)``, ``y_ref(t+i) = alpha y_ref(t+i-1) + (1-alpha) w``.
Input amplitude limits are enforced through it, the paper's way ("calculating the reference signal
such that the limits on u are never violated"): see :class:`Supervisor`.

Adaptation: stage one estimates ``A`` and ``B`` (:class:`controllers.identification.ProcessIdentifier`)
on ``F D``-filtered data, stage two (case 3) the residual model
(:class:`controllers.identification.ResidualModel`). A commissioning period of open-loop random
excitation can precede closing the loop (paper's mismatch example).

The classical GPC baseline (Clarke, Mohtadi & Tuffs 1987) lives in :mod:`controllers.classical_gpc`;
``controllers.mapc.ClassicalGPC`` and ``controllers.mapc.classical_gpc_gain`` are the same objects.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .identification import (
    FilteredData,
    ProcessIdentifier,
    ResidualModel,
    StableRegionProjection,
)
from .kalman import sqrt_update, steady_state
from .linalg import householder_triangularise, rank_deficient_columns, solve_upper_triangular
from .polynomial import DELTA, ONE, ROOT_MARGIN, Polynomial, PolynomialError, as_polynomial
from modelgen.errors import GpcgenError

__all__ = [
    "MAPCError",
    "step_response",
    "CanonicalModel",
    "canonical_realisation",
    "prediction_matrices",
    "reference_trajectory",
    "control_gain",
    "DisturbanceModel",
    "Adaptation",
    "Commissioning",
    "Supervisor",
    "StepInfo",
    "MAPC",
    "ClassicalGPC",
    "classical_gpc_gain",
]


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
    ``Qy^T Qy = Gy`` is triangularised by Householder QR (:func:`controllers.linalg.householder_triangularise`)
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
# settings
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DisturbanceModel:
    """Prior information about the residual ``F r = (C / D) e`` (eq 2): the paper's three cases.

    Attributes
    ----------
    case : int
        1: ``C`` and ``D`` known, innovations form (eqs 3-6). 2: ``C`` unknown, process and
        measurement noise covariances ``Rw``, ``Rv`` and the Kalman filter (eqs 7-14); ``D`` may be
        known. 3: nothing known, residual AR model of order ``residual_order`` identified in a
        second stage.
    C, D, F : array_like
        Monic polynomials; ``C`` (case 1) and ``D`` (cases 1-2) must be stable, ``F`` (default
        ``Delta``) may have roots on the unit circle.
    Rw : float, array_like (N,) or (N, N)
        Case 2: process-noise covariance on the state (paper: ``Gamma = I``, a scalar means ``Rw I``).
    Rv : float
        Case 2: measurement-noise variance, ``> 0``.
    P0 : float
        Case 2: initial filtered covariance ``Sigma(-1|-1) = P0 I`` (so ``P(0|-1) = Phi Sigma Phi^T
        + Rw``), default 0.
    kalman : {"steady", "time-varying"}
        Case 2: steady-state gain (eqs 13-14, square-root iteration; recomputed, warm-started,
        whenever an adaptive model changes) or the time-varying Riccati recursion (eqs 11-12, one
        square-root update per sample).
    kalman_sweeps : int
        Case 2 with ``kalman = "steady"``: the most square-root sweeps of the steady-state
        iteration per sample after the controller is built (default 50). The gain at construction
        iterates up to :func:`controllers.kalman.steady_state`'s own limit (10000 sweeps); after
        that, whenever an adaptive model changes, or the previous sample's iteration stopped at the
        cap, the iteration continues from the previous sample's factor ``S`` for at most
        ``kalman_sweeps`` sweeps (paper 000's iteration "spread in time"). A sample whose gain
        comes from an iteration that stopped at the cap is counted in
        :attr:`MAPC.kalman_unconverged_samples` and flagged in :attr:`StepInfo.kalman_converged`.
    residual_order : int
        Case 3: number of AR parameters of ``F_r`` (paper's load example: 10).
    residual_P0, residual_forgetting : float
        Case 3: RLS settings of stage two (paper: ``P(0) = I``, initial parameters zero); in cases
        1 and 2 they must keep their defaults (1.0), like the other settings of another case.
    """

    case: int = 1
    C: Sequence[float] = (1.0,)
    D: Sequence[float] = (1.0,)
    F: Sequence[float] = (1.0, -1.0)
    Rw: float | Sequence[float] | None = None
    Rv: float | None = None
    P0: float = 0.0
    kalman: str = "steady"
    kalman_sweeps: int = 50
    residual_order: int = 0
    residual_P0: float = 1.0
    residual_forgetting: float = 1.0

    def validate(self) -> tuple[Polynomial, Polynomial, Polynomial]:
        """Check the settings against the case; return ``(C, D, F)`` as polynomials."""
        if self.case not in (1, 2, 3) or isinstance(self.case, bool):
            raise MAPCError(f"case: expected 1, 2 or 3 (paper 002's cases of prior information), got {self.case!r}")
        C = _poly(self.C, "C")
        D = _poly(self.D, "D")
        F = _poly(self.F, "F")
        for name, p in (("C", C), ("D", D), ("F", F)):
            if not p.is_monic:
                raise MAPCError(f"{name}: must be monic (first coefficient 1), got {p!r}")
        if not D.is_stable():
            raise MAPCError(
                f"D: must be stable (all roots |z| < 1), got {D!r} with root moduli "
                f"{np.round(np.abs(D.roots()), 6).tolist()}"
            )
        if not C.is_stable():
            raise MAPCError(
                f"C: must be stable (all roots |z| < 1) for the innovations-form predictor, got {C!r} "
                f"with root moduli {np.round(np.abs(C.roots()), 6).tolist()}"
            )
        if F.spectral_radius() > 1.0 + ROOT_MARGIN:
            raise MAPCError(f"F: roots must lie on or inside the unit circle, got {F!r}")
        if self.case != 2:
            for name in ("Rw", "Rv"):
                if getattr(self, name) is not None:
                    raise MAPCError(f"{name}: only used in case 2 (noise covariances), got it with case {self.case}")
            if self.P0 != 0.0 or self.kalman != "steady":
                raise MAPCError(f"P0, kalman: only used in case 2, got them with case {self.case}")
            if self.kalman_sweeps != DisturbanceModel.kalman_sweeps:
                raise MAPCError(
                    f"kalman_sweeps: only used in case 2 with kalman = 'steady', got {self.kalman_sweeps!r} "
                    f"with case {self.case}"
                )
        else:
            if self.Rw is None or self.Rv is None:
                raise MAPCError("Rw, Rv: case 2 needs both noise covariances")
            if C != ONE:
                raise MAPCError(f"C: case 2 models C by the noise covariances, got C = {C!r}; use case 1")
            rv = _finite(self.Rv, "Rv")
            if rv <= 0.0:
                raise MAPCError(f"Rv: expected a positive measurement-noise variance, got {rv}")
            if _finite(self.P0, "P0") < 0.0:
                raise MAPCError(f"P0: expected a non-negative initial covariance, got {self.P0}")
            if self.kalman not in ("steady", "time-varying"):
                raise MAPCError(f"kalman: expected 'steady' or 'time-varying', got {self.kalman!r}")
            _int(self.kalman_sweeps, "kalman_sweeps", minimum=1)
            if self.kalman != "steady" and self.kalman_sweeps != DisturbanceModel.kalman_sweeps:
                raise MAPCError(
                    f"kalman_sweeps: only used with kalman = 'steady', got {self.kalman_sweeps!r} "
                    f"with kalman = {self.kalman!r}"
                )
        if self.case == 3:
            if isinstance(self.residual_order, bool) or not isinstance(self.residual_order, (int, np.integer)) or self.residual_order < 1:
                raise MAPCError(f"residual_order: case 3 needs a positive integer, got {self.residual_order!r}")
            if C != ONE or D != ONE:
                raise MAPCError(f"C, D: case 3 assumes no prior information (C = D = 1), got C = {C!r}, D = {D!r}")
        else:
            if self.residual_order != 0:
                raise MAPCError(f"residual_order: only used in case 3, got {self.residual_order} with case {self.case}")
            for name in ("residual_P0", "residual_forgetting"):
                value = getattr(self, name)
                if value != getattr(DisturbanceModel, name):
                    raise MAPCError(
                        f"{name}: only used in case 3 (stage-two RLS), got {value!r} with case {self.case}"
                    )
        return C, D, F


@dataclass(frozen=True)
class Adaptation:
    """Stage-one estimation of ``A`` and ``B`` (paper: "2A and 2B parameters were estimated").

    Attributes
    ----------
    na, nb : int
        Numbers of ``A`` and ``B`` parameters.
    theta0 : sequence of float, optional
        ``[a1 .. a_na, b1 .. b_nb]``; default the controller's ``A`` and ``B``.
    P0 : float
        Initial covariance ``P0 I`` (paper: ``P(0) = I``).
    forgetting : float
        Forgetting factor in ``(0, 1]``.
    stable_radius : float, optional
        If given, the ``A`` estimate is projected onto ``{roots |z| <= stable_radius}``
        (:class:`~controllers.identification.StableRegionProjection`).
    data_filter : {"FD", "none"}
        Data the estimator sees: ``"FD"`` (default) filters ``y`` and ``u`` by ``F D`` (differenced
        data for ``F = Delta``, and the paper's "data are filtered by D" when ``D`` is known);
        ``"none"`` uses the raw signals (then ``r`` must have no offset or drift, or it biases the
        estimate).
    robustness : mapping
        Further ILS measures of :class:`~controllers.identification.Robustness`
        (``normalise``, ``dead_zone``, ``trace_max``, ``reset_below``, ``reset_every``, ``reset_to``).
    """

    na: int
    nb: int
    theta0: Sequence[float] | None = None
    P0: float = 1.0
    forgetting: float = 1.0
    stable_radius: float | None = None
    data_filter: str = "FD"
    robustness: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class Commissioning:
    """Open-loop random excitation for the first ``samples`` samples, then the loop is closed.

    Attributes
    ----------
    samples : int
    amplitude : float
        ``prbs``: ``+-amplitude``; ``uniform``: uniform in ``[-amplitude, amplitude]``;
        ``gaussian``: standard deviation.
    signal : {"prbs", "uniform", "gaussian"}
        A new independent value every sample.
    seed : int
        Seed of the excitation's random generator.
    """

    samples: int
    amplitude: float = 1.0
    signal: str = "prbs"
    seed: int = 0


# ------------------------------------------------------------------------------------------------
# supervisory system
# ------------------------------------------------------------------------------------------------


class Supervisor:
    """Reference trajectory (eqs 21-22) and input amplitude limits enforced through it.

    The move is linear in the reference, ``v(t) = k^T (y_ref - f)``. When the move from the nominal
    lag ``alpha`` would take ``u`` outside ``[u_min, u_max]``, the supervisor computes a smoother
    reference: it raises the lag to the smallest ``alpha' in (alpha, 1]`` found by bisection (40
    halvings) for which the input stays within the limits. If even ``alpha' = 1`` (reference held
    at ``y(t)``) violates them, the reference is blended towards the free response,
    ``y_ref = f + beta (y_ref(alpha'=1) - f)``, with the largest ``beta in [0, 1]`` that meets the
    limit. The input the controller applies is then exactly the input computed for the adjusted
    reference; every activation is recorded.

    Parameters
    ----------
    alpha : float
        Nominal lag in ``[0, 1]``.
    u_min, u_max : float
        Input amplitude limits (``-inf``/``inf`` for none).
    """

    def __init__(self, alpha: float = 0.0, u_min: float = -np.inf, u_max: float = np.inf) -> None:
        self.alpha = _alpha(alpha)
        u_min = float(u_min)
        u_max = float(u_max)
        if np.isnan(u_min) or np.isnan(u_max) or not u_min < u_max:
            raise MAPCError(f"u_limits: expected u_min < u_max, got ({u_min}, {u_max})")
        self.u_min = u_min
        self.u_max = u_max

    def feasible(self, u: float) -> bool:
        return self.u_min <= u <= self.u_max

    def choose(self, y: float, w, f: np.ndarray, k: np.ndarray, N1: int, N2: int, u_free: float):
        """Return ``(v, y_ref, alpha_used, beta, limited)`` for the move ``v(t)``.

        ``u(t) = u_free + v`` (``u_free = -sum_i f_i u(t-i)``, ``u(t-1)`` for ``F = Delta``).
        """

        def move(alpha: float) -> tuple[float, np.ndarray]:
            yref = reference_trajectory(y, w, alpha, N2)[N1 - 1 :]
            return float(k @ (yref - f)), yref

        v, yref = move(self.alpha)
        if self.feasible(u_free + v):
            return v, yref, self.alpha, 1.0, False
        if not self.feasible(u_free):
            raise MAPCError(
                f"u: the previous input {u_free} is already outside the limits [{self.u_min}, {self.u_max}]"
            )
        v1, yref1 = move(1.0)
        if self.feasible(u_free + v1):
            lo, hi = self.alpha, 1.0
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if self.feasible(u_free + move(mid)[0]):
                    hi = mid
                else:
                    lo = mid
            v, yref = move(hi)
            return v, yref, hi, 1.0, True
        target = min(max(u_free + v1, self.u_min), self.u_max)
        beta = (target - u_free) / v1
        return target - u_free, f + beta * (yref1 - f), 1.0, beta, True


# ------------------------------------------------------------------------------------------------
# the controller
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepInfo:
    """What one :meth:`MAPC.step` computed (for logging and tests).

    Attributes
    ----------
    t : int
        Sample index.
    innovation : float
        ``e(t) = y(t) - H x(t|t-1)``.
    kalman_gain : numpy.ndarray, shape (N,)
        Predictor gain ``K(t)`` used: ``x(t+1|t) = Phi x(t|t-1) + Lam v(t) + K(t) e(t)`` (eq 9).
    f : numpy.ndarray, shape (Ny,)
        Free response ``f(t+N1) .. f(t+N2)``.
    yref : numpy.ndarray, shape (Ny,)
        Reference trajectory used.
    v : float
        Applied move ``v(t) = F u(t)`` (``Delta u(t)`` for ``F = Delta``).
    u : float
        Applied input.
    limited : bool
        The supervisor adjusted the reference to meet the input limits.
    alpha : float
        Lag used; ``beta`` the blend factor (1 unless even ``alpha = 1`` was infeasible).
    commissioning : bool
        Open-loop excitation sample.
    singular : bool
        The adaptive model gave a singular control problem; the move was set to zero.
    theta : numpy.ndarray or None
        Stage-one estimate after this sample (adaptive only).
    kalman_converged : bool or None
        Case 2 with the steady-state gain: whether the iteration that gave the gain used met its
        stopping test (``False``: stopped at ``kalman_sweeps``); ``None`` otherwise.
    kalman_sweeps : int
        Square-root sweeps of the steady-state iteration done in this sample (0 when the gain was
        reused unchanged, or not case 2 with the steady-state gain).
    """

    t: int
    innovation: float
    kalman_gain: np.ndarray
    f: np.ndarray
    yref: np.ndarray
    v: float
    u: float
    limited: bool
    alpha: float
    beta: float
    commissioning: bool
    singular: bool
    theta: np.ndarray | None
    kalman_converged: bool | None = None
    kalman_sweeps: int = 0


class MAPC:
    """Multistep adaptive predictive controller (paper 002), one uniform :meth:`step`.

    Parameters
    ----------
    A, B : Polynomial or array_like
        Process model of eq 1 (fixed, or the initial estimate when adaptive): ``A`` monic, ``B``
        strictly proper (``b0 = 0``).
    delay : int
        Extra pure delay ``k`` (added as leading zeros of ``B``).
    N1, N2, Nu : int
        Horizons, ``1 <= N1 <= N2``, ``1 <= Nu <= N2 - N1 + 1``.
    lam : float
        Move weight, ``Gu = lam I`` (quadratic, eq 18).
    Gy : float or array_like
        Output weight (quadratic): scalar, diagonal (Ny,) or matrix (Ny, Ny).
    alpha : float
        Reference lag of eqs 21-22.
    disturbance : DisturbanceModel
        Prior information (case 1, 2, 3); default case 1 with ``C = D = 1``, ``F = Delta``.
    adaptation : Adaptation, optional
        Estimate ``A`` and ``B`` on line (stage one); ``None`` keeps them fixed.
    u_limits : (float, float), optional
        Input amplitude limits, enforced by the :class:`Supervisor`.
    commissioning : Commissioning, optional
        Open-loop random excitation before the loop is closed.
    u0 : float
        Input applied before the first sample (the plant is taken at rest: past ``y = 0``).

    Notes
    -----
    Per sample ``t`` :meth:`step` does: (1) stage-one update with ``y(t)`` and ``u(t-1)``, stage-two
    update with the residual; (2) rebuild the realisation when the polynomials changed; (3) the
    Kalman correction with the innovation ``e(t)``; (4) the prediction ``f``, ``G``; (5) the move
    for the reference of the supervisor (or the excitation while commissioning); (6) the state
    prediction ``x(t+1|t) = Phi x(t|t-1) + K e(t) + Lam v(t)``.

    Counters: ``limit_samples`` (supervisor active), ``singular_samples`` (adaptive model gave a
    singular control problem), ``kalman_unconverged_samples`` (case 2, steady-state gain: the gain
    used came from an iteration stopped at ``DisturbanceModel.kalman_sweeps``).
    """

    def __init__(
        self,
        A,
        B,
        *,
        delay: int = 0,
        N1: int = 1,
        N2: int,
        Nu: int = 1,
        lam: float = 0.0,
        Gy=1.0,
        alpha: float = 0.0,
        disturbance: DisturbanceModel | None = None,
        adaptation: Adaptation | None = None,
        u_limits: tuple[float, float] | None = None,
        commissioning: Commissioning | None = None,
        u0: float = 0.0,
    ) -> None:
        self.N1, self.N2, self.Nu = _horizons(N1, N2, Nu)
        self.Ny = self.N2 - self.N1 + 1
        self.lam = _finite(lam, "lam")
        if self.lam < 0.0:
            raise MAPCError(f"lam: expected a non-negative move weight, got {self.lam}")
        self.Gy = Gy
        _weight_root(Gy, self.Ny)
        self.delay = _int(delay, "delay", minimum=0)
        A = _poly(A, "A")
        B = _poly(B, "B")
        if not A.is_monic:
            raise MAPCError(f"A: must be monic (a0 = 1), got {A!r}")
        if B.coefficients[0] != 0.0:
            raise MAPCError(f"B: must be strictly proper (b0 = 0; a delay is carried by leading zeros), got {B!r}")
        self.disturbance = disturbance if disturbance is not None else DisturbanceModel()
        if not isinstance(self.disturbance, DisturbanceModel):
            raise MAPCError(f"disturbance: expected a DisturbanceModel, got {type(self.disturbance).__name__}")
        self.C, self.D, self.F = self.disturbance.validate()
        self.supervisor = Supervisor(alpha, *(u_limits if u_limits is not None else (-np.inf, np.inf)))
        self.u0 = _finite(u0, "u0")
        if not self.supervisor.feasible(self.u0):
            raise MAPCError(f"u0: {self.u0} is outside the input limits {u_limits}")

        # identification
        self.adaptation = adaptation
        self.identifier: ProcessIdentifier | None = None
        if adaptation is not None:
            self.identifier = self._make_identifier(adaptation, A, B)
            A, B = self.identifier.A, self.identifier.B
            self._na, self._nb = adaptation.na, adaptation.nb
        else:
            self._na, self._nb = A.degree, max(B.degree, 1)
        self.A, self.B = A, B
        self.residual_model: ResidualModel | None = None
        self._data: FilteredData | None = None
        if self.disturbance.case == 3:
            d = self.disturbance
            try:
                self.residual_model = ResidualModel(d.residual_order, P0=d.residual_P0, forgetting=d.residual_forgetting)
            except ValueError as exc:
                raise MAPCError(_rekey(str(exc), _RESIDUAL_KEYS)) from None
            # stage two sees F r = A F y - B F u(t-k), with the latest A and B (a posteriori)
            self._data = FilteredData(self.F, depth=max(self._na, self._nb + self.delay) + 1)
        nr = self.disturbance.residual_order
        self.n_states = max(
            self._na + nr + self.D.degree + self.F.degree,
            self._nb + self.delay + nr + self.D.degree,
            self.C.degree,
            1,
        )
        first = self.delay + (B.leading_zeros if adaptation is None else 1)
        if first > self.N2:
            raise MAPCError(
                f"delay: the first output a move affects is t+{first} (delay {self.delay}, B = {B!r}), "
                f"beyond the output horizon N2 = {self.N2}"
            )

        # commissioning
        self.commissioning = commissioning
        self._rng = None
        if commissioning is not None:
            _int(commissioning.samples, "commissioning.samples", minimum=0)
            if commissioning.signal not in ("prbs", "uniform", "gaussian"):
                raise MAPCError(
                    f"commissioning.signal: expected 'prbs', 'uniform' or 'gaussian', got {commissioning.signal!r}"
                )
            if _finite(commissioning.amplitude, "commissioning.amplitude") < 0.0:
                raise MAPCError(f"commissioning.amplitude: expected >= 0, got {commissioning.amplitude}")
            self._rng = np.random.default_rng(commissioning.seed)

        # state
        self.t = 0
        self._u_hist = np.full(max(self.F.degree, 1), self.u0)  # u(t-1), u(t-2), ...
        self._x = np.zeros(self.n_states)  # x(t|t-1)
        self._S = np.sqrt(_finite(self.disturbance.P0, "P0")) * np.eye(self.n_states)
        self.model: CanonicalModel | None = None
        self._gain_state = None
        self._gain_converged: bool | None = None
        self._sweeps = 0
        self._rebuild(force=True)
        if commissioning is None or commissioning.samples == 0:
            if self._Kc is None:
                raise MAPCError(self._singular_reason)
        self.last: StepInfo | None = None
        self.limit_samples = 0
        self.singular_samples = 0
        self.kalman_unconverged_samples = 0

    # -- model assembly -------------------------------------------------------------------------

    def _make_identifier(self, ad: Adaptation, A: Polynomial, B: Polynomial) -> ProcessIdentifier:
        if not isinstance(ad, Adaptation):
            raise MAPCError(f"adaptation: expected an Adaptation, got {type(ad).__name__}")
        na = _int(ad.na, "adaptation.na", minimum=0)
        nb = _int(ad.nb, "adaptation.nb", minimum=1)
        theta0 = ad.theta0
        if theta0 is None:
            if A.degree > na or B.degree > nb:
                raise MAPCError(
                    f"adaptation: A (degree {A.degree}) and B (degree {B.degree}) do not fit na = {na}, nb = {nb}"
                )
            theta0 = np.concatenate([A.padded(na)[1:], B.padded(nb)[1:]])
        robustness = dict(ad.robustness)
        if ad.stable_radius is not None:
            if "projection" in robustness:
                raise MAPCError("adaptation: give stable_radius or a projection in robustness, not both")
            robustness["projection"] = StableRegionProjection(slice(0, na), ad.stable_radius)
        if ad.data_filter not in ("FD", "none"):
            raise MAPCError(f"adaptation.data_filter: expected 'FD' or 'none', got {ad.data_filter!r}")
        try:
            return ProcessIdentifier(
                na,
                nb,
                self.delay,
                data_filter=self.F * self.D if ad.data_filter == "FD" else ONE,
                theta0=theta0,
                forgetting=ad.forgetting,
                P0=ad.P0,
                **robustness,
            )
        except ValueError as exc:
            raise MAPCError(f"adaptation: {exc}") from None

    def _polynomials(self) -> tuple[Polynomial, Polynomial, Polynomial]:
        """``(Am, Bd, C)`` of the current estimates and the disturbance case."""
        A, B = self.A, self.B
        if self.disturbance.case == 3:
            Fr = self.residual_model.Fr
            return A * Fr * self.F, (B * Fr).shift(self.delay), ONE
        return A * self.D * self.F, (B * self.D).shift(self.delay), self.C

    def _rebuild(self, force: bool = False) -> None:
        Am, Bd, C = self._polynomials()
        d = self.disturbance
        steady = d.case == 2 and d.kalman == "steady"
        if not force and self.model is not None and Am == self.model.Am and Bd == self.model.Bd:
            if steady and not self._gain_converged:  # same model: carry on with the iteration
                self._steady_gain(d.kalman_sweeps)
            return
        self.model = canonical_realisation(Am, Bd, C, n_states=self.n_states)
        self.G, self.Fx = prediction_matrices(self.model, self.N1, self.N2, self.Nu)
        try:
            self._Kc = control_gain(self.G, self.lam, self.Gy)
            self._singular_reason = ""
        except MAPCError as exc:
            self._Kc = None
            self._singular_reason = str(exc)
        if steady:
            self._steady_gain(None if force else d.kalman_sweeps)

    def _steady_gain(self, sweeps: int | None) -> None:
        """Steady-state gain of the current model, warm started from the last factor ``S``.

        ``sweeps``: the cap on the square-root sweeps (``None``: :func:`steady_state`'s default).
        """
        d = self.disturbance
        Sq = _weight_root(d.Rw, self.n_states, "Rw").T  # Rw = Sq Sq^T
        kw = {} if sweeps is None else {"max_iter": sweeps}
        gain = steady_state(self.model.Phi, self.model.H[None, :], Sq, np.sqrt(d.Rv), S0=self._gain_state, **kw)
        self._K = np.asarray(gain.predictor_gain).reshape(-1)
        self._gain_state = gain.S
        self._gain_converged = bool(gain.converged)
        self._sweeps += int(gain.iterations)

    # -- one sample -------------------------------------------------------------------------------

    def step(self, y: float, w) -> float:
        """Take the measurement ``y(t)`` and the setpoint ``w`` (scalar, or ``w(t+1..t+N2)``); return ``u(t)``."""
        y = _finite(y, "y")
        wv = _setpoint(w, self.N2)
        u_prev = float(self._u_hist[0])
        d = self.disturbance
        self._sweeps = 0

        # (1) identification
        if self.identifier is not None:
            self.identifier.update(y, u_prev)
            self.A, self.B = self.identifier.A, self.identifier.B
        if self.residual_model is not None:
            self._data.push(y, u_prev)
            self.residual_model.update(self._data.equation_error(self.A, self.B.shift(self.delay)))
        # (2) realisation
        if self.identifier is not None or self.residual_model is not None or self._gain_converged is False:
            self._rebuild()
        m = self.model
        # (3) Kalman correction
        e = y - float(m.H @ self._x)
        if d.case == 2:
            if d.kalman == "time-varying":
                Sq = _weight_root(d.Rw, self.n_states, "Rw").T
                self._S, _, kfg = sqrt_update(m.Phi, m.H[None, :], None, Sq, np.sqrt(d.Rv), self._S)
                K = m.Phi @ np.asarray(kfg).reshape(-1)
            else:
                K = self._K
                if not self._gain_converged:
                    self.kalman_unconverged_samples += 1
        else:
            K = m.Gam
        z = m.Phi @ self._x + K * e
        # (4) prediction
        f = self.Fx @ z
        # (5) move
        u_free = -float(self.F.coefficients[1:] @ self._u_hist[: self.F.degree]) if self.F.degree else 0.0
        commissioning = self.commissioning is not None and self.t < self.commissioning.samples
        limited, alpha_used, beta, singular = False, self.supervisor.alpha, 1.0, False
        if commissioning:
            u = float(np.clip(self._excitation(), self.supervisor.u_min, self.supervisor.u_max))
            v = u - u_free
            yref = reference_trajectory(y, wv, self.supervisor.alpha, self.N2)[self.N1 - 1 :]
        elif self._Kc is None:
            if self.identifier is None and self.residual_model is None:
                raise MAPCError(self._singular_reason)
            singular = True
            self.singular_samples += 1
            v = 0.0
            u = u_free
            yref = reference_trajectory(y, wv, self.supervisor.alpha, self.N2)[self.N1 - 1 :]
        else:
            v, yref, alpha_used, beta, limited = self.supervisor.choose(y, wv, f, self._Kc[0], self.N1, self.N2, u_free)
            u = u_free + v
            if limited:
                u = min(max(u, self.supervisor.u_min), self.supervisor.u_max)
                self.limit_samples += 1
        # (6) state prediction
        self._x = z + m.Lam * v
        self._u_hist = np.roll(self._u_hist, 1)
        self._u_hist[0] = u
        self.last = StepInfo(
            t=self.t,
            innovation=e,
            kalman_gain=np.array(K, dtype=float),
            f=f,
            yref=yref,
            v=v,
            u=u,
            limited=limited,
            alpha=alpha_used,
            beta=beta,
            commissioning=commissioning,
            singular=singular,
            theta=None if self.identifier is None else self.identifier.theta.copy(),
            kalman_converged=self._gain_converged,
            kalman_sweeps=self._sweeps,
        )
        self.t += 1
        return u

    def _excitation(self) -> float:
        c = self.commissioning
        if c.signal == "prbs":
            return c.amplitude * (1.0 if self._rng.random() < 0.5 else -1.0)
        if c.signal == "uniform":
            return c.amplitude * (2.0 * self._rng.random() - 1.0)
        return c.amplitude * float(self._rng.standard_normal())

    @property
    def state(self) -> np.ndarray:
        """The one-step state prediction ``x(t|t-1)`` for the next sample, shape (N,)."""
        return self._x.copy()

    @property
    def gain(self) -> np.ndarray | None:
        """Current ``C*`` of eq 20, shape (Nu, Ny) (``None`` while singular)."""
        return None if self._Kc is None else self._Kc.copy()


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


def __getattr__(name: str):
    # The classical GPC baseline is defined in its own module, which imports the shared pieces
    # (reference trajectory, helpers) from this one; exposing it lazily avoids an import cycle.
    if name in ("ClassicalGPC", "classical_gpc_gain"):
        from . import classical_gpc

        return getattr(classical_gpc, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
