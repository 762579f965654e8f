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
  :func:`controllers.estimation.kalman.steady_state`);
* case 3 -- nothing known: ``C`` and ``D`` are absorbed in a residual model ``F_r`` identified in a
  second stage (an AR model of ``F r``), and ``Am = A F_r F``, ``Bm = B F_r`` in innovations form
  with ``C = 1``.

Prediction (eqs 15-17): with ``z = x(t+1|t)`` for ``v(t) = 0``,
``y(t+i|t) = H Phi^(i-1) z + sum_j g_(i-j) v(t+j-1)``, i.e. ``y = G v + f`` over ``t+N1 .. t+N2``,
with the step-response coefficients ``g_m = H Phi^(m-1) Lambda`` of the ``u``-to-``y`` model and
``v(t+j) = 0`` beyond the control horizon ``Nu``. Control law (eqs 18-20):
``v = (G^T Gy G + lam I)^-1 G^T Gy (y_ref - f)``, computed by Householder QR of the stacked
square-root system (:mod:`controllers.numerics.linalg`, never forming ``G^T G``), applied in receding horizon
(first move only). Note the weights: paper 002 writes the *quadratic* penalty ``Gu = lam I`` (eq 18),
so the square-root factor in the QR is ``sqrt(lam)`` (paper 000's ``Qu`` is already a square root).

Reference (eqs 21-22): ``y_ref(t) = y(t)``, ``y_ref(t+i) = alpha y_ref(t+i-1) + (1-alpha) w``.
Input amplitude limits are enforced through it, the paper's way ("calculating the reference signal
such that the limits on u are never violated"): see :class:`Supervisor`.

Adaptation: stage one estimates ``A`` and ``B`` (:class:`controllers.adaptive.estimators.ProcessIdentifier`)
on ``F D``-filtered data, stage two (case 3) the residual model
(:class:`controllers.adaptive.estimators.ResidualModel`). A commissioning period of open-loop random
excitation can precede closing the loop (paper's mismatch example).

The classical GPC baseline (Clarke, Mohtadi & Tuffs 1987) lives in :mod:`controllers.adaptive.classical_gpc`;
the building blocks both share in :mod:`controllers.adaptive.siso_prediction`, the controller's settings in
:mod:`controllers.adaptive.mapc_settings`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.adaptive.rls import StableRegionProjection
from controllers.adaptive.estimators import FilteredData, ProcessIdentifier, ResidualModel
from controllers.estimation.kalman import sqrt_update, steady_state
from controllers.adaptive.mapc_settings import Adaptation, Commissioning, DisturbanceModel, Supervisor
from controllers.numerics.polynomial import ONE, Polynomial
from controllers.adaptive.siso_prediction import (
    CanonicalModel,
    _RESIDUAL_KEYS,
    MAPCError,
    _finite,
    _horizons,
    _int,
    _poly,
    _rekey,
    _setpoint,
    _weight_root,
    canonical_realisation,
    control_gain,
    prediction_matrices,
    reference_trajectory,
    step_response,
)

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
]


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

    # read-only copies of the controller's state, the same shape as the observers' in controllers.estimation.kalman
    @property
    def state(self) -> np.ndarray:
        """The one-step state prediction ``x(t|t-1)`` for the next sample, shape (N,)."""
        return self._x.copy()

    @property
    def gain(self) -> np.ndarray | None:
        """Current ``C*`` of eq 20, shape (Nu, Ny) (``None`` while singular)."""
        return None if self._Kc is None else self._Kc.copy()
