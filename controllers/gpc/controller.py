"""State-space generalised predictive control, absolute and incremental, solved by Householder QR.

The numpy reference of paper 000, section 3 (and docs/conventions.md section 7); the compiled C loop is
checked against it. The computation is laid out as the C loop does it: the prediction matrices
are built step by step from the Markov parameters, the stacked over-determined system
``[Qy G; Qu] u = [Qy (w - f); 0]`` (eq 12) is triangularised by Householder reflectors with a
positive diagonal (eqs 13-14, :mod:`controllers.numerics.linalg`), and ``R_1 u = c_1`` is solved by back
substitution (eq 15). ``G^T G`` is never formed.

Model and algorithms
--------------------
Discrete model ``X(k+1) = A X(k) + B u(k)``, ``y(k) = C X(k)`` (eq 3), ``nx`` states, ``nu`` inputs,
``ny`` outputs.

* Absolute algorithm: the decision variable is ``u = [u(k); ...; u(k+Nu-1)]``; the inputs after
  the control horizon are held at ``u(k+Nu-1)`` (move blocking). The prediction model is
  ``(A, B, C)`` itself.
* Incremental algorithm (eqs 4-6): the prediction model is the augmented
  ``X_g = [X; u(k-1)]``, ``A_g = [[A, B], [0, I]]``, ``B_g = [B; I]``, ``C_g = [C, 0]``; the decision
  variable is ``du = [du(k); ...; du(k+Nu-1)]``, increments after the control horizon are zero, and
  the applied input is ``u(k) = u(k-1) + du(k)`` (eq 16).

Prediction (eqs 7-8) over ``k+1..k+N``: ``y_hat = F X + G u``, where ``G`` already includes the move
blocking (absolute) or the truncation of increments (incremental). Criterion (eqs 9-11) in
square-root form, with the rows of the initial insensitivity steps ``k+1..k+N0`` left out::

    J = sum_{j=N0+1}^{N} ||Qy (y_hat(k+j) - w(k+j))||^2 + sum_{j=0}^{Nu-1} ||Qu u(k+j)||^2

``Qy`` and ``Qu`` are the per-step *square-root* weights: ``Qu = lambda`` penalises ``lambda^2 u^2``.

Time indices: row ``j`` (0-based) of a horizon array is step ``k+1+j`` for outputs and step ``k+j``
for inputs.

Errors
------
Every bad argument raises :class:`GPCError` (a ``ValueError``) whose message names the argument,
the expected and the actual; a stacked matrix without full column rank raises
:class:`GPCRankError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from controllers.numerics.linalg import householder_apply_qt, solve_upper_triangular
from controllers.gpc import bounds as _bounds
from controllers.gpc.bounds import SLACK_REF, ActiveBounds
from controllers.gpc.checks import (GPCError, GPCRankError, _finite_array, _integer, _interior_point, _matrix, _model,
                                    _vector, _weight, check_size)
from controllers.gpc import prediction as _prediction
from controllers.gpc.prediction import prediction_matrices
from controllers.gpc.problem import ModelArrays, PredictionProblem, WarmStart
from controllers.gpc import ipm as _ipm
from controllers.gpc import riccati as _ric

__all__ = ["GPC", "GPCError", "GPCRankError", "GPCSolution", "ActiveBounds", "prediction_matrices", "SLACK_REF"]


# ---------------------------------------------------------------------------------------------
# controller
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GPCSolution:
    """One solution of the GPC criterion at sample ``k`` (arrays are read-only).

    Attributes
    ----------
    sequence : ndarray, shape (Nu, nu)
        The optimal decision sequence, row ``j`` for step ``k+j``: absolute inputs ``u(k+j)``
        (absolute algorithm) or increments ``du(k+j)`` (incremental algorithm).
    move : ndarray, shape (nu,)
        ``sequence[0]``, the first move (the receding-horizon part that is used).
    u : ndarray, shape (nu,)
        The input to apply at sample ``k``: ``move`` (absolute), or ``u(k-1) + move`` (incremental,
        eq 16; see :meth:`GPC.solve` for which ``u(k-1)``).
    cost : float
        Optimal value of the criterion, ``||c_z||^2`` (eq 14), units of ``(Qy y)^2``.
    predicted : ndarray, shape (N, ny)
        Predicted outputs ``y_hat(k+1..k+N)`` under the optimal sequence, including the ``N0``
        initial-insensitivity rows that the criterion leaves out.
    active : ActiveBounds or None
        Which bounds are in the solver's final working set (``+1`` upper, ``-1`` lower, ``0``
        none); ``None`` for a controller without bounds.
    multipliers : ActiveBounds or None
        Lagrange multipliers of the bounds for the criterion ``J`` (plus the slack penalty):
        ``grad J + A^T mu = 0`` with ``mu >= 0`` on upper and ``mu <= 0`` on lower bounds, in the
        layout of ``active`` (units of ``J`` per unit of the bounded quantity).
    iterations : int
        Active-set changes of the dual active-set solver (:mod:`controllers.gpc.qp`); 0 when the
        unconstrained sequence satisfies every bound.
    slack : ndarray, shape (n_slack,)
        The soft output bounds' slacks ``s >= 0``, one per finite ``z_min`` entry then one per
        finite ``z_max`` entry (output order), in units of ``z``; empty without soft bounds.
    status : str
        ``"optimal"``; ``"max_iter"`` when the iteration cap stopped the solver (then ``move``
        and ``u`` are the last iterate's first move projected onto the hard input and rate
        bounds, and ``sequence`` is that iterate, which may violate bounds); ``"infeasible"``
        when the solver found no point meeting the constraints to rounding, ``"cap"`` when a bound
        would have entered a working set at ``max_active`` (both projected likewise).
        After any solve ``move`` and ``u`` are projected so, which changes an optimal first move
        by no more than the solver's tolerance: ``u`` meets the first step's hard bounds exactly
        (up to the rounding of ``u(k-1) + du``).
    """

    sequence: np.ndarray
    move: np.ndarray
    u: np.ndarray
    cost: float
    predicted: np.ndarray
    active: "ActiveBounds | None" = None
    multipliers: "ActiveBounds | None" = None
    iterations: int = 0
    slack: np.ndarray = field(default_factory=lambda: _readonly(np.zeros((0,))))
    status: str = "optimal"


class GPC:
    """State-space GPC, absolute or incremental, solved by Householder QR (paper 000, eqs 3-16).

    Parameters
    ----------
    A : array_like, shape (nx, nx)
    B : array_like, shape (nx, nu)
    C : array_like, shape (ny, nx)
        The discrete model ``X(k+1) = A X(k) + B u(k)``, ``y(k) = C X(k)`` (eq 3). For the
        incremental algorithm pass the original model; the augmentation (eq 5) is done here.
    N : int
        Prediction horizon, ``N >= 1``.
    Nu : int
        Control horizon, ``1 <= Nu <= N``.
    N0 : int, default 0
        Number of initial insensitivity steps: the output rows of steps ``k+1..k+N0`` are left out
        of the criterion, ``0 <= N0 < N``. The paper uses ``N0 = 0`` (absolute) and ``N0 >= 1``
        (incremental).
    Qy : float, array_like (ny,) or (ny, ny), default 1.0
        Per-step square-root output weight: a scalar ``q`` (``q I``), a non-negative vector
        (``diag``), or a matrix used as the factor itself, ``||Qy e||^2 = e^T Qy^T Qy e``. Repeated
        block-diagonally over the criterion steps ``k+N0+1..k+N``.
    Qu : float, array_like (nu,) or (nu, nu), default 0.0
        Per-step square-root weight of the decision variable (absolute inputs or increments), in
        the same three forms, repeated over the ``Nu`` steps of the control horizon. ``Qu =
        lambda`` means the quadratic penalty ``lambda^2``.
    incremental : bool, default False
        Incremental algorithm (eqs 4-6, 16) instead of the absolute one.
    u_min, u_max : float or array_like (nu,), optional
        Hard bounds on the applied inputs ``u(k+j)``, ``j = 0..Nu-1`` (held after ``Nu``, so the
        whole prediction). Incremental: on ``u(k-1) + du(k) + ... + du(k+j)``, with ``u(k-1)`` the
        ``u(k-1)`` of eq 16 (see :meth:`solve`). ``None`` or ``-inf`` / ``+inf``: no bound.
    du_min, du_max : float or array_like (nu,), optional
        Hard bounds on the increments ``du(k+j) = u(k+j) - u(k+j-1)``, ``j = 0..Nu-1``; with
        ``du_min <= 0 <= du_max``. The absolute algorithm then needs ``u_prev`` in :meth:`solve`.
    u_out_min, u_out_max : float or array_like (nu,), optional
        Hard bounds on the input as applied, ``u(k+j) + v0``, ``v0`` the ``u_offset`` of a
        :meth:`solve` (a drive's back-EMF compensation: the terminal voltage) held over the
        horizon; joined with ``u_min``, ``u_max`` as :func:`controllers.gpc.bounds.offset_bounds` says.
    z_applied : bool, optional
        Incremental, soft bounds: predict ``z`` from the applied ``u_prev``, not the estimate's
        input part ``X[nx:]``, whose input disturbance ``d`` may not act on ``z`` (a drive
        current, ``d`` standing for a model error elsewhere): the response to ``u_prev - X[nx:]``.
    Cz : array_like (nz, nx), optional
        Constrained outputs ``z = Cz X`` of the original state; default ``C``. :meth:`update` may
        give each model its own.
    Dz : array_like (nz, nu), optional
        The input's part of the constrained outputs: ``z(k+j) = Cz X(k+j) + Dz u(k+j-1)``, the
        state of a step with the input held over the sample into it (the input as the hard bounds
        see it: incremental, ``u(k-1)`` of eq 16 plus the increments). Default none.
    z_min, z_max : float or array_like (nz,), optional
        Soft bounds on ``z`` over the criterion steps ``k+N0+1..k+N``:
        ``z_min - s_lo <= z <= z_max + s_hi``, ``s >= 0``.
    soft_weight : float or array_like (nz,), default 1e6
        Exact (linear) penalty per unit of slack, units of the criterion per unit of ``z``, plus a
        quadratic term ``soft_weight / s_ref * s^2`` (:data:`SLACK_REF`). One slack per output and
        bound side, shared by all steps of the horizon: the problem grows by at most ``2 nz``
        variables (one slack per row would add ``2 nz (N - N0)``), and the penalty acts on the
        largest violation over the horizon, which is what a rating limits. The penalty is exact:
        when the hard bounds are feasible and ``soft_weight`` exceeds, for every output and side,
        the sum over the horizon of the hard problem's multipliers, the soft solution is the hard
        one (at ``s = 0`` the quadratic term has no gradient).
    max_iter : int, default 1000
        Cap on the active-set changes of one :meth:`solve`. Measured worst cases on the shipped
        ``platform-4rrr`` global model (incremental, ``Qy = 1e3``, ``Qu = 1e-2``, ``N0 = 1``, a
        5 mm step, 300 samples on the model linearised at home, warm-started): 18 iterations at
        ``N = 10, Nu = 5`` and 134 at ``N = 20, Nu = 19`` with ``|du| <= 8 V``, ``|u| <= 24 V``;
        22 and 164 with ``|du| <= 2 V``, ``|u| <= 6 V`` (up to 42 bounds active at once). The
        count grows with the number of bounds that become active, at most a few times ``Nu nu``.
        With ``solver="riccati"``: the cap on interior-point iterations (:mod:`controllers.gpc.ipm`).
    max_active : int, optional
        The most bounds in the active set (None or 0: the unknowns, ``Nu nu + ns``); a bound that
        would enter a full set ends the solve (status ``"cap"``). The compiled loop's ``qp_cap``.
    solver : {"condensed", "riccati", "auto"}, default "condensed"
        ``"condensed"``: Householder QR of ``[Qy G; Qu]`` (eqs 12-15) and, with bounds, the dual
        active-set method; work ``O((N ny + Nu nu) (Nu nu)^2)`` per model. ``"riccati"``: the
        same criterion stage-wise, backward square-root Riccati recursion and forward pass
        (:mod:`controllers.gpc.riccati`) and, with bounds, the interior-point method of
        :mod:`controllers.gpc.ipm` (warm-started from the previous solve's interior point); work
        ``O(N (nx + 2 nu)^3)``, and accurate where the condensed stack is ill-conditioned.
        ``"auto"``: the one that :func:`controllers.gpc.riccati.prefer_riccati` predicts faster for
        ``N, Nu, nx, nu, ny`` (a measured crossover, docs/solvers.md section 4).

    Attributes
    ----------
    nx, nu, ny : int
        Dimensions of the original model (the prediction state of the incremental algorithm has
        ``nx + nu`` entries, see ``nx_pred``).
    N, Nu, N0 : int
    incremental : bool
    A_pred, B_pred, C_pred : ndarray (read-only copies)
        The prediction model: ``A, B, C`` (absolute) or ``A_g, B_g, C_g`` of eq 5 (incremental);
        shapes ``(nx_pred, nx_pred)``, ``(nx_pred, nu)``, ``(ny, nx_pred)``.
    F : ndarray, shape (N*ny, nx_pred) (read-only copy)
        Free-response matrix, ``f = F X`` (eq 8).
    G : ndarray, shape (N*ny, Nu*nu) (read-only copy)
        Forced-response matrix over the decision variable (eq 8), move blocking included.
    Qy_step, Qu_step : ndarray, shapes (ny, ny), (nu, nu) (read-only)
        The per-step square-root weights as matrices.

    Raises
    ------
    GPCError
        Dimension mismatch, bad horizons, negative or ill-shaped weights, non-finite numbers,
        contradictory bounds (``u_min > u_max``, ``du_min > 0``, ``z_min > z_max``, a lower bound
        of ``+inf``), a non-positive or non-finite ``soft_weight``, ``max_iter < 1``.
    GPCRankError
        ``[Qy G; Qu]`` has no full column rank (for example ``Qu = 0`` and the criterion outputs do
        not depend on some input).

    Notes
    -----
    The stacked matrix ``[Qy G; Qu]`` depends on the model and the weights only, so it is
    factorised here and in :meth:`update`; :meth:`solve` applies the stored ``Q^T`` to the
    right-hand side and back-substitutes. Its rank is checked with
    :func:`controllers.numerics.linalg.rank_deficient_columns` (``|R_jj| <= RANK_RTOL * max column norm``).

    Accuracy: the solution is as good as the least-squares problem allows, an error of order
    ``eps (kappa + kappa^2 rho)`` in the column-scaled norm (``kappa`` the condition number of the
    column-equilibrated stack, ``rho`` the relative residual). For redundant drives with a small
    ``Qu`` (``kappa ~ 1e5``) that is about ``1e-9`` relative: another implementation compared with
    this one needs a tolerance scaled by the conditioning there, or the same operation order.

    Constraints: with any finite bound, :meth:`solve` minimises the same criterion (plus the slack
    penalty) subject to the bounds, as the least-squares problem ``||R_ext x - c_ext||^2`` on the
    factor ``R`` computed here (``R_ext = blockdiag(R, diag(rho))`` for the slacks), by the dual
    active-set method of :mod:`controllers.gpc.qp`. ``G^T G`` is never formed. The least-distance
    rows ``A R_ext^-1`` are made one at a time when the solver asks for them; their norms depend
    on the model only and are computed here and in :meth:`update`. A step whose unconstrained
    sequence meets every bound returns it unchanged.
    """

    def __init__(self, A, B, C, N, Nu, N0=0, Qy=1.0, Qu=0.0, incremental=False, *, u_min=None, u_max=None,
                 du_min=None, du_max=None, Cz=None, z_min=None, z_max=None, soft_weight=1e6,
                 max_iter=1000, solver="condensed", u_out_min=None, u_out_max=None, z_applied=False,
                 Dz=None, max_active=None) -> None:
        A, B, C = _model(A, B, C)
        N = _integer("N", N)
        Nu = _integer("Nu", Nu)
        N0 = _integer("N0", N0)
        if N < 1:
            raise GPCError(f"N: expected a prediction horizon >= 1, got {N}")
        if not 1 <= Nu <= N:
            raise GPCError(f"Nu: expected a control horizon with 1 <= Nu <= N = {N}, got {Nu}")
        if not 0 <= N0 < N:
            raise GPCError(f"N0: expected an initial insensitivity horizon with 0 <= N0 < N = {N}, got {N0}")
        if not isinstance(incremental, (bool, np.bool_)):
            raise GPCError(f"incremental: expected True or False, got {incremental!r}")
        nx, nu, ny = A.shape[0], B.shape[1], C.shape[0]
        Qy = _weight("Qy", Qy, ny, "output")
        Qu = _weight("Qu", Qu, nu, "input")
        Qy.flags.writeable = False
        Qu.flags.writeable = False
        solver = _ric.resolve_solver(solver, N, Nu, nx, nu, ny)
        p = PredictionProblem(nx=nx, nu=nu, ny=ny, N=N, Nu=Nu, N0=N0, incremental=bool(incremental), Qy=Qy,
                              Qu=Qu, solver=solver)

        nxp = p.nx_pred
        if solver == "condensed":
            check_size(N, Nu, nxp, nu, ny)
        m = p.n_out_rows + Nu * nu
        full = solver == "condensed"
        self._active = ModelArrays(nxp, nu, ny, N, Nu, m, full)
        self._spare = ModelArrays(nxp, nu, ny, N, Nu, m, full)
        for arrays in (self._active, self._spare):
            if p.incremental:  # the constant blocks of eq 5
                arrays.A[nx:, nx:] = np.eye(nu)
                arrays.B[nx:, :] = np.eye(nu)
        self._rhs = np.zeros(m)
        con = _bounds.Constraints(p, u_min, u_max, du_min, du_max, Cz, z_min, z_max, soft_weight, max_iter,
                                  u_out_min, u_out_max, Dz, max_active)
        if not isinstance(z_applied, (bool, np.bool_)):
            raise GPCError(f"z_applied: expected True or False, got {z_applied!r}")
        if z_applied and not (con.ns and p.incremental):
            raise GPCError("z_applied: expected soft bounds (z_min or z_max) and the incremental algorithm with it")
        self._z_applied = bool(z_applied)
        self._problem = replace(p, constraints=con if con.any else None)
        self._warm = WarmStart()  # the last bounded solve's working set or interior point
        self._build(self._active, A, B, C)

    # -- properties ----------------------------------------------------------------------------

    nx = property(lambda self: self._problem.nx, doc="Number of states of the original model.")
    nu = property(lambda self: self._problem.nu, doc="Number of inputs.")
    ny = property(lambda self: self._problem.ny, doc="Number of outputs.")
    N = property(lambda self: self._problem.N, doc="Prediction horizon.")
    Nu = property(lambda self: self._problem.Nu, doc="Control horizon.")
    N0 = property(lambda self: self._problem.N0, doc="Initial insensitivity horizon.")
    incremental = property(lambda self: self._problem.incremental, doc="True for the incremental algorithm.")
    nx_pred = property(lambda self: self._problem.nx_pred, doc="Length of the state X that solve() takes.")
    solver = property(lambda self: self._problem.solver, doc='"condensed" or "riccati" (``"auto"`` resolved).')
    Qy_step = property(lambda self: self._problem.Qy, doc="Per-step square-root output weight (ny, ny).")
    Qu_step = property(lambda self: self._problem.Qu, doc="Per-step square-root decision weight (nu, nu).")

    A_pred = property(lambda self: _readonly_copy(self._active.A),
                      doc="Prediction state matrix (nx_pred, nx_pred): ``A`` or ``A_g`` (eq 5).")
    B_pred = property(lambda self: _readonly_copy(self._active.B),
                      doc="Prediction input matrix (nx_pred, nu): ``B`` or ``B_g`` (eq 5).")
    C_pred = property(lambda self: _readonly_copy(self._active.C),
                      doc="Prediction output matrix (ny, nx_pred): ``C`` or ``C_g`` (eq 5).")
    F = property(lambda self: _readonly_copy(_ric.condensed(self._problem, self._active).F),
                 doc="Free-response matrix (N*ny, nx_pred), ``f = F X`` (eq 8).")
    G = property(lambda self: _readonly_copy(_ric.condensed(self._problem, self._active).G),
                 doc="Forced-response matrix (N*ny, Nu*nu) over the decision variable (eq 8).")

    def __repr__(self) -> str:
        p = self._problem
        kind = "incremental" if p.incremental else "absolute"
        return (
            f"GPC({kind}, nx={p.nx}, nu={p.nu}, ny={p.ny}, N={p.N}, Nu={p.Nu}, "
            f"N0={p.N0}, solver={p.solver!r})"
        )

    # -- model -----------------------------------------------------------------------------------

    def update(self, A, B, C, Cz=None) -> None:
        """Replace the model between samples (time-varying or state-dependent models).

        Parameters
        ----------
        A, B, C : array_like
            The new original (non-augmented) model, with the shapes given at construction:
            ``(nx, nx)``, ``(nx, nu)``, ``(ny, nx)``.
        Cz : array_like, shape (nz, nx), optional
            Soft output bounds only: the constrained outputs' ``Cz`` of this model (a map that
            depends on the state, as the back-EMF's on the pose); default the constructor's.

        Raises
        ------
        GPCError
            Other shapes, or non-finite entries.
        GPCRankError
            The new stacked matrix has no full column rank.

        Notes
        -----
        The new prediction matrices and factorisation are built in preallocated spare arrays and
        take effect only if everything succeeds; after an exception the controller is unchanged.
        The result is bit for bit that of a controller constructed with the new model.
        """
        p = self._problem
        A, B, C = _model(A, B, C, (p.nx, p.nu, p.ny))
        if Cz is not None:
            if p.constraints is None or not p.constraints.ns:
                raise GPCError("Cz: expected None without soft output bounds (there is no z to map)")
            Cz = _matrix("Cz", Cz, p.constraints.nz, p.nx)
        self._spare.Cz = Cz
        self._build(self._spare, A, B, C)
        self._active, self._spare = self._spare, self._active

    def _build(self, arrays: ModelArrays, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
        p = self._problem
        nx = p.nx
        # prediction model (eq 3 or eq 5); the constant blocks of eq 5 were set at allocation
        arrays.A[:nx, :nx] = A
        arrays.B[:nx, :] = B
        arrays.C[:, :nx] = C
        if p.incremental:
            arrays.A[:nx, nx:] = B
        if p.solver == "riccati":  # stage-wise: no condensed matrices (F, G on demand)
            _ric.build(p, arrays, A, B, C)
            return
        _prediction.factor_condensed(p, arrays)
        if p.constraints is not None:
            _bounds.build_constraint_rows(p, arrays)

    def reset_warm_start(self) -> None:
        """Forget the working set (or interior point) kept from the last :meth:`solve`; the next one starts cold."""
        self._warm.working, self._warm.shift = None, False
        self._warm.interior = None

    @property
    def warm_start(self) -> tuple[np.ndarray, bool] | None:
        """The last solve's final working set and whether the next :meth:`solve` starts from it a step on.

        ``(working, shift)`` (a copy; None: the next solve starts cold). A step on, move ``j`` and
        output step ``j`` take the sides of the last solve's ``j + 1`` (the last move and output
        step keep their own), since a solve's horizon is the last one's a sample on. The solve
        before chooses: the set it started from, read a step on, missed fewer rows of the set it
        ended at than read as it is (a tie keeps the last choice). Set it to another controller's
        ``warm_start`` with the same bounds and horizons (a loop that builds a controller per sample
        for a changing model carries it over that way); a working set alone is taken as it is.
        """
        w = self._warm
        return None if w.working is None else (w.working.copy(), w.shift)

    @warm_start.setter
    def warm_start(self, value) -> None:
        if value is None:
            self._warm.working, self._warm.shift = None, False
            return
        shift = False
        if isinstance(value, tuple) and len(value) == 2 and isinstance(value[1], (bool, np.bool_)):
            value, shift = value  # (working set, shift); anything else is read as a working set
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            arr = None  # not one array of numbers: refused below
        con = self._problem.constraints
        m = 0 if con is None else con.m
        if arr is None or arr.shape != (m,) or not np.all(np.isin(arr, (-1, 0, 1))):
            raise GPCError(f"warm_start: expected None or shape ({m},) with entries -1, 0, +1, got {value!r}")
        self._warm.working, self._warm.shift = arr.astype(np.int8), bool(shift)

    @property
    def interior_start(self) -> tuple[np.ndarray, np.ndarray, bool] | None:
        """The interior-point method's start for the next :meth:`solve` (``solver="riccati"`` with bounds).

        ``(t, lambda, shift)``: the inequality slacks ``t`` and multipliers ``lambda`` of the last
        solve that iterated, one entry per finite bound side (copies), and whether the next solve
        takes them a stage on (docs/solvers.md section 5); None: the next solve starts cold. Set it
        to another controller's ``interior_start`` with the same bounds and horizons, as for
        :attr:`warm_start`; a pair ``(t, lambda)`` is taken as it is.
        """
        start = self._warm.interior
        return None if start is None else (start[0].copy(), start[1].copy(), start[2])

    @interior_start.setter
    def interior_start(self, value) -> None:
        self._warm.interior = None if value is None else _interior_point("interior_start", value)

    # -- control -------------------------------------------------------------------------------

    def _reference(self, w) -> np.ndarray:
        N, ny = self._problem.N, self._problem.ny
        arr = _finite_array("w", w)
        if arr.shape == (N, ny):
            return arr
        if arr.shape == (ny,):
            return np.broadcast_to(arr, (N, ny))
        if arr.ndim == 0 and ny == 1:
            return np.broadcast_to(arr, (N, 1))
        scalar = " or a scalar (ny = 1)" if ny == 1 else ""
        raise GPCError(
            f"w: expected a reference trajectory of shape ({N}, {ny}) (N, ny: rows k+1..k+N), a "
            f"setpoint of shape ({ny},){scalar}, got shape {arr.shape}"
        )

    def solve(self, X, w, u_prev=None, z_offset=None, u_offset=None) -> GPCSolution:
        """Minimise the criterion at sample ``k`` (paper 000, eqs 8-16).

        Parameters
        ----------
        X : array_like, shape (nx_pred,)
            State (estimate) at sample ``k`` of the prediction model. Absolute: ``X(k)``, ``nx``
            entries. Incremental: the augmented ``X_g(k) = [X(k); u(k-1)]`` (``nx + nu`` entries)
            as the Kalman filter estimates it.
        w : array_like, shape (N, ny), (ny,), or scalar if ny = 1
            Reference: a trajectory over the horizon (row ``j`` for step ``k+1+j``; the first
            ``N0`` rows are outside the criterion and not used, but must be finite), or one
            setpoint for the whole horizon.
        u_prev : array_like, shape (nu,), optional
            The input really applied at sample ``k-1``. Incremental algorithm: optional (see
            Notes). Absolute algorithm: required with rate bounds (``du(k) = u(k) - u_prev``),
            refused otherwise.
        z_offset : array_like, shape (N, nz), optional
            Soft output bounds only: a free response of ``z`` added to the model's (row ``j`` for
            step ``k+1+j``), e.g. that of an affine term of the model, which the model ``(A, B)``
            does not carry. Default zeros.
        u_offset : array_like, shape (nu,), optional
            Bounds on the applied input only (``u_out_min``, ``u_out_max``): the offset ``v0`` that
            makes ``u + v0`` the applied input at this step (the loop's output offset at ``X``),
            held over the horizon. Default zeros.

        Returns
        -------
        GPCSolution

        Raises
        ------
        GPCError
            Shapes that do not fit, non-finite entries, ``u_prev`` given to the absolute
            algorithm without rate bounds (which has no use for it: a silently ignored argument
            hides a wrong loop) or missing with them, or a ``u(k-1)`` outside ``[u_min, u_max]``
            farther than the rate bounds can bring back in one step (no input meets both).

        Notes
        -----
        Which ``u(k-1)`` the incremental algorithm uses where:

        * The prediction always uses ``X`` in full, including its ``u(k-1)`` part. When ``X``
          comes from the filter of docs/conventions.md section 8, that part is the estimated *effective*
          input, i.e. the applied input plus the estimated constant input disturbance: it is what
          drives the plant, and what makes the loop offset-free.
        * The applied input follows eq 16 as a discrete integrator of the increments:
          ``u(k) = u_prev + du(k)`` when ``u_prev`` is given (the input really sent to the plant
          at ``k-1``, e.g. after saturation), else ``u(k) = X[nx:] + du(k)``. Pass ``u_prev``
          whenever the ``u(k-1)`` part of ``X`` is an estimate: adding ``du`` to the estimated
          effective input would feed the disturbance estimate back into the command, and the
          loop would no longer be offset-free. ``X[nx:]`` is right only when it is the applied
          input itself (exact state, or a filter without disturbance model on that part).

        The optimal cost is ``||c_z||^2`` (eq 14). Nothing of the controller changes in a call,
        except, with bounds, the warm start: the solver's final working set is kept and starts
        the next call, a step on or as it is (:attr:`warm_start`; :meth:`reset_warm_start` forgets it). The
        warm start changes the number of iterations, not the solution.

        With bounds, ``cost`` is the criterion ``J`` at the returned sequence (without the slack
        penalty), ``||R_1 z - c_1||^2 + ||c_z||^2``.
        """
        p = self._problem
        nx, nu, ny, N, N0, Nu = p.nx, p.nu, p.ny, p.N, p.N0, p.Nu
        X = _vector("X", X, p.nx_pred, "nx + nu: [X(k); u(k-1)]" if p.incremental else "nx: X(k)")
        W = self._reference(w)
        con = p.constraints
        rate_abs = con is not None and con.has_du and not p.incremental
        if u_prev is not None:
            if not p.incremental and not rate_abs:
                raise GPCError(
                    "u_prev: expected None for the absolute algorithm without rate bounds (its "
                    f"decision variable is the input itself, u(k-1) is not used), got {u_prev!r}"
                )
            u_prev = _vector("u_prev", u_prev, nu, "nu: the input applied at k-1")
        elif rate_abs:
            raise GPCError(
                "u_prev: expected the input applied at k-1 (shape (nu,)): the rate bounds of the "
                "absolute algorithm bound u(k) - u_prev, got None"
            )
        base = u_prev if u_prev is not None else (X[nx:] if p.incremental else None)
        z_offset, u_offset = _bounds.check_offsets(con, N, nu, z_offset, u_offset)
        if con is not None and con.has_uo:
            p = replace(p, constraints=_bounds.offset_bounds(con, np.zeros(nu) if u_offset is None else u_offset))
        if self._z_applied:  # z from u(k-1) as applied: the response of u(k-1) - X[nx:] held
            shift = _bounds.held_input_response(self._problem, self._active, base - X[nx:])
            z_offset = shift if z_offset is None else z_offset + shift
        arrays = self._active
        given = u_prev is not None
        if p.solver == "riccati":  # stage-wise recursion, bounds by the interior-point method
            z, cost, predicted, move_fix, extra = _ipm.solve_stagewise(p, arrays, self._warm, X, W, base, given,
                                                                       z_offset)
        else:
            z, cost, predicted, move_fix, extra = self._solve_condensed(p, arrays, X, W, base, given, z_offset)
        sequence = z.reshape(Nu, nu)
        move = sequence[0].copy() if move_fix is None else move_fix
        u = base + move if p.incremental else move.copy()  # eq 16
        for arr in (sequence, move, u, predicted):
            arr.flags.writeable = False
        return GPCSolution(sequence=sequence, move=move, u=u, cost=cost, predicted=predicted, **extra)

    def _solve_condensed(self, p, arrays, X, W, base, given, z_offset):
        nu, ny, N, N0, Nu, con = p.nu, p.ny, p.N, p.N0, p.Nu, p.constraints
        f = arrays.F @ X  # free response, eq 8
        b = self._rhs
        for i in range(N0, N):  # right-hand side of eq 12: [Qy (w - f); 0]
            r = (i - N0) * ny
            b[r : r + ny] = p.Qy @ (W[i] - f[i * ny : (i + 1) * ny])
        b[p.n_out_rows :] = 0.0
        householder_apply_qt(arrays.M, arrays.tau, arrays.sign, b)  # eq 13: c = Q^T b
        n = Nu * nu
        z = solve_upper_triangular(arrays.M[:n, :], b[:n])  # eq 15: R_1 u = c_1, back substitution
        cz = b[n:]
        cost = float(cz @ cz)  # eq 14: J = c_z^T c_z
        extra, move_fix = {}, None
        if con is not None:
            z_unc = z
            z, move_fix, extra = _bounds.solve_bounded(p, arrays, self._warm, X, b, z, base, given, z_offset)
            if z is not z_unc:  # the solver ran: the criterion at its sequence
                e = np.triu(arrays.M[:n, :]) @ z - b[:n]
                cost = float(e @ e) + cost
        return z, cost, (f + arrays.G @ z).reshape(N, ny), move_fix, extra


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _readonly_copy(a: np.ndarray) -> np.ndarray:
    # A copy, not a view: update() swaps and overwrites the internal arrays.
    c = a.copy()
    c.flags.writeable = False
    return c
