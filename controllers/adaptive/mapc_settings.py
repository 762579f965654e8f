"""The settings of MAPC (paper 002): the disturbance model, the adaptation, the commissioning and the
supervisor that keeps the estimates usable.

:class:`DisturbanceModel` selects the paper's three cases (eqs 3-14) and the residual model of the
load example; :class:`Adaptation` the recursive estimator of ``A`` and ``B`` with the robustness
measures of improved least squares; :class:`Commissioning` the open-loop excitation before the loop
is closed; :class:`Supervisor` the checks applied to every new estimate. :class:`controllers.adaptive.mapc.MAPC`
takes them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from controllers.numerics.polynomial import ONE, ROOT_MARGIN, Polynomial
from controllers.adaptive.siso_prediction import MAPCError, _alpha, _finite, _int, _poly, reference_trajectory

__all__ = ["DisturbanceModel", "Adaptation", "Commissioning", "Supervisor"]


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
        iterates up to :func:`controllers.estimation.kalman.steady_state`'s own limit (10000 sweeps); after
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
        (:class:`~controllers.adaptive.rls.StableRegionProjection`).
    data_filter : {"FD", "none"}
        Data the estimator sees: ``"FD"`` (default) filters ``y`` and ``u`` by ``F D`` (differenced
        data for ``F = Delta``, and the paper's "data are filtered by D" when ``D`` is known);
        ``"none"`` uses the raw signals (then ``r`` must have no offset or drift, or it biases the
        estimate).
    robustness : mapping
        Further ILS measures of :class:`~controllers.adaptive.rls.Robustness`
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


