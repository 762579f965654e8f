"""The prediction problem of the state-space GPC, shared by the controller and its solvers.

:class:`controllers.gpc.controller.GPC` validates its arguments, builds the problem objects of this
module and owns them; the solver modules (:mod:`controllers.gpc.bounds`, :mod:`controllers.gpc.riccati`,
:mod:`controllers.gpc.ipm`) take them as arguments and read their public attributes:

* :class:`PredictionProblem`: what is fixed at construction, the dimensions, horizons, the
  algorithm, the square-root weights of the criterion (eqs 9-11), the solver and the layout of the
  bounds;
* :class:`ModelArrays`: everything that depends on the model ``(A, B, C)`` (paper 000, eq 3), the
  prediction model (eq 5), the prediction matrices ``F``, ``G`` (eqs 7-8), the factorised stack
  ``[Qy G; Qu]`` (eqs 12-14), the model-dependent constraint rows, and the stage model of the
  Riccati recursion. Rebuilt by :meth:`~controllers.gpc.controller.GPC.update`;
* :class:`WarmStart`: what a solve leaves for the next one (the active set, the interior point).

Row ``j`` (0-based) of a horizon array is step ``k+1+j`` for outputs and step ``k+j`` for inputs
(docs/conventions.md section 7).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from controllers.gpc.bounds import Constraints

__all__ = ["PredictionProblem", "ModelArrays", "WarmStart"]


@dataclass(frozen=True)
class PredictionProblem:
    """The constant part of the GPC problem (paper 000, eqs 3-11), fixed at construction.

    Built by :class:`controllers.gpc.controller.GPC` from its validated arguments; the solver
    modules read it, nothing changes it.

    Attributes
    ----------
    nx, nu, ny : int
        States, inputs and outputs of the original model ``X(k+1) = A X(k) + B u(k)``,
        ``y(k) = C X(k)`` (eq 3).
    N, Nu, N0 : int
        Prediction horizon (``N >= 1``), control horizon (``1 <= Nu <= N``) and initial
        insensitivity steps (``0 <= N0 < N``): the criterion covers the outputs of steps
        ``k+N0+1..k+N`` and the decisions of steps ``k..k+Nu-1`` (eq 9).
    incremental : bool
        Incremental algorithm (eqs 4-6, 16: decision ``du``, augmented state ``[X; u(k-1)]``)
        rather than the absolute one (decision ``u``, the last input held after ``Nu``).
    Qy : ndarray, shape (ny, ny), read-only
        Per-step square-root output weight: the criterion has ``||Qy (y_hat - w)||^2`` per step
        (eqs 9-11), units of the criterion's square root per unit of ``y``.
    Qu : ndarray, shape (nu, nu), read-only
        Per-step square-root weight of the decision variable (``u`` or ``du``): ``Qu = lambda``
        penalises ``lambda^2 u^2``.
    solver : str
        ``"condensed"`` (QR of the stack ``[Qy G; Qu]``, eqs 12-15) or ``"riccati"`` (the
        stage-wise recursion, :mod:`controllers.gpc.riccati`); ``"auto"`` is resolved before.
    constraints : Constraints or None
        The layout of the input, rate and soft output bounds (:class:`controllers.gpc.bounds.Constraints`);
        None when no bound is finite.
    """

    nx: int
    nu: int
    ny: int
    N: int
    Nu: int
    N0: int
    incremental: bool
    Qy: np.ndarray
    Qu: np.ndarray
    solver: str
    constraints: "Constraints | None" = None

    @property
    def nx_pred(self) -> int:
        """Length of the prediction state: ``nx`` (absolute) or ``nx + nu`` (incremental, eq 5)."""
        return self.nx + (self.nu if self.incremental else 0)

    @property
    def n_out_rows(self) -> int:
        """Output rows of the criterion, ``(N - N0) ny``: the first rows of the stack (eq 12)."""
        return (self.N - self.N0) * self.ny


@dataclass
class WarmStart:
    """What one solve leaves for the next (the controller owns one; the bounded solvers update it).

    Attributes
    ----------
    working : ndarray, shape (m_con,), int8, or None
        The dual active-set solver's final working set (``+1`` upper, ``-1`` lower, ``0`` none, per
        constraint row of :class:`controllers.gpc.bounds.Constraints`); None: the next solve
        starts cold.
    shift : bool
        Whether the next solve starts from ``working`` a step on (``Constraints.ahead``; the choice
        of :func:`controllers.gpc.bounds.shift_predicts`) or as it is.
    interior : tuple (ndarray, ndarray, bool), or None
        The interior-point method's inequality slacks ``t`` and multipliers ``lambda`` (one entry
        per finite bound side, :mod:`controllers.gpc.ipm`) and whether the next solve takes them a
        stage on; None: cold start.
    """

    working: "np.ndarray | None" = None
    shift: bool = False
    interior: "tuple[np.ndarray, np.ndarray, bool] | None" = None


class ModelArrays:
    """Everything that depends on the model: prediction model, F, G and the factorised stack.

    The controller keeps two instances; :meth:`controllers.gpc.controller.GPC.update` fills the
    spare one and swaps only on success, so a failed update leaves the controller as it was, and
    nothing is allocated per update apart from small temporaries.

    Parameters
    ----------
    nxp, nu, ny : int
        Prediction state length ``nx_pred`` (``nx``, or ``nx + nu`` for the incremental
        algorithm), inputs, outputs.
    N, Nu : int
        Prediction and control horizons.
    m : int
        Rows of the stacked matrix ``[Qy G; Qu]``: ``(N - N0) ny + Nu nu``.
    full : bool, default True
        Allocate the condensed matrices ``F``, ``H``, ``G``, ``M`` (solver ``"condensed"``); for the
        solver ``"riccati"`` they are allocated on demand by :func:`controllers.gpc.riccati.condensed`.

    Attributes
    ----------
    A, B, C : ndarray, shapes (nxp, nxp), (nxp, nu), (ny, nxp)
        The prediction model: ``A, B, C`` (absolute) or ``A_g, B_g, C_g`` of eq 5 (incremental).
    F : ndarray, shape (N*ny, nxp), or None
        Free-response matrix, ``f = F X`` (eq 8).
    H : ndarray, shape (N, ny, nu), or None
        Markov parameters ``C_p A_p^i B_p``, ``i = 0..N-1`` (eq 7).
    G : ndarray, shape (N*ny, Nu*nu), or None
        Forced-response matrix over the decision variable (eq 8), move blocking included; its
        upper blocks stay zero.
    M : ndarray, shape (m, Nu*nu), or None
        The stack ``[Qy G; Qu]`` of eq 12 over the criterion rows, then its compact Householder
        factors (eqs 13-14): ``R`` in the upper triangle, the reflectors below.
    tau, sign : ndarray, shape (Nu*nu,)
        The reflectors' scalars and the signs that make the diagonal of ``R`` positive
        (:func:`controllers.numerics.linalg.householder_factor`).
    con_A : ndarray, shape (m_con, Nu*nu + ns), or None
        Constraint rows over ``[z; s]`` (:class:`controllers.gpc.bounds.Constraints`), the
        model-dependent soft output rows filled in; None without bounds.
    con_rows : controllers.gpc.bounds.BoundRows or None
        The rows as the active set reads them: ``con_A``, ``R_ext`` and the norms of the
        least-distance rows ``con_A R_ext^-1`` (:mod:`controllers.gpc.qp`), which are never stored.
    R_ext : ndarray, shape (Nu*nu + ns, Nu*nu + ns), or None
        ``blockdiag(R, diag(rho))``: the factor ``R`` of the stack and the slacks' weights.
    Fz : ndarray, shape ((N - N0)*nz, nxp), or None
        Free response of the constrained outputs ``z`` over the criterion steps.
    Gz : ndarray, shape ((N - N0)*nz, Nu*nu), or None
        Forced response of ``z`` over the decision variable, criterion steps only.
    Cz : ndarray, shape (nz, nx), or None
        The soft rows' ``Cz`` of this model when :meth:`controllers.gpc.controller.GPC.update` was given
        one; None: the constructor's.
    condensed : bool
        ``F``, ``G`` (and ``M``) are filled: always for ``"condensed"``, on demand for ``"riccati"``.
    stage : tuple or None
        Solver ``"riccati"``: ``(model, L, factors)``, the stage model, the criterion's stage rows
        and their backward recursion (:func:`controllers.gpc.riccati.build`).
    """

    def __init__(self, nxp: int, nu: int, ny: int, N: int, Nu: int, m: int, full: bool = True) -> None:
        self.A = np.zeros((nxp, nxp))
        self.B = np.zeros((nxp, nu))
        self.C = np.zeros((ny, nxp))
        # solver "riccati" (full = False): allocated on demand by controllers.gpc.riccati.condensed
        self.F = np.zeros((N * ny, nxp)) if full else None
        self.H = np.zeros((N, ny, nu)) if full else None  # Markov parameters C_p A_p^i B_p
        self.G = np.zeros((N * ny, Nu * nu)) if full else None  # upper blocks stay zero for ever
        self.M = np.zeros((m, Nu * nu)) if full else None  # [Qy G; Qu], then its compact QR factors
        self.tau = np.zeros(Nu * nu)
        self.sign = np.zeros(Nu * nu)
        self.con_A = None  # constraint rows over [z; s] (model-dependent soft rows), (m, n + ns)
        self.con_rows = None  # con_A, R_ext and the norms of the least-distance rows
        self.R_ext = None  # blockdiag(R, diag(rho)), (n + ns, n + ns)
        self.Fz = None  # ((N - N0)*nz, nx_pred): free response of z over the criterion steps
        self.Cz = None  # (nz, nx): the soft rows' Cz given to this model's update (None: the constructor's)
        self.Gz = None  # ((N - N0)*nz, Nu*nu)
        self.condensed = False  # F, G (and M) filled: always for "condensed", on demand for "riccati"
        self.stage = None  # solver "riccati": the stage model and factors (controllers.gpc.riccati.build)
