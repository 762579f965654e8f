"""The numpy twin of one sample of the compiled loop (``gpcgen_step``), on the reference controllers.

:class:`ReferenceLoop` runs the sequence of ``controllers/clib/gpcgen.h`` with the numpy reference
implementations: the model Functions evaluated by CasADi, the zero-order hold of
:func:`modelgen.discretize.discretize`, the square-root Kalman iteration of
:func:`controllers.estimation.kalman.steady_state` (``kalman_sweeps`` warm-started updates per sample,
paper 000 Fig 5 note, from the initial factor ``S_init`` made at construction and reset), the GPC of
:class:`controllers.gpc.controller.GPC` (:meth:`~controllers.gpc.controller.GPC.update` with the model of the sample,
:meth:`~controllers.gpc.controller.GPC.solve` for the move) and the observer equations 28-30. It is the
yardstick the compiled loop is compared with on state-dependent (robot) models; on LTI models it
coincides with the loop of :mod:`controllers.engine.simulate`.

One sample ``k`` (``step(y(k), w)``), as the C loop orders it (``gpcgen.h``): steps 1-3 and the
GPC factorisation are prepared at the end of the previous sample, at the prior it computed, so
that a sample whose input drives the estimate where the model fails is itself the one that fails:

1. model at the prior estimate ``X(k|k-1)`` (its first ``nx`` entries): ``Ac, Bc [, c]``,
   ``T`` and ``F0`` (the input map and force offset of a mechanical robot model);
2. ``A, Bd, e`` = ZOH of ``[Ac, Bc, c + Bc F0]`` over ``Ts``, ``B = Bd T`` (or ``Bd``);
3. Kalman on the prediction model (augmented, eq 5, for the incremental algorithm);
4. ``X(k|k) = X(k|k-1) + kfg (y(k) - C X(k|k-1))`` (eq 29);
5. GPC on the estimate used for control (eq 28: ``X(k|k-1)``, eqs 29-30: ``X(k|k)``); the
   affine term ``e`` adds the free response ``f_e`` of ``x_{i+1} = A x_i + e`` from zero, passed
   to :meth:`~controllers.gpc.controller.GPC.solve` as the reference ``w - f_e`` (the same criterion);
6. ``u(k)`` (eq 16 for the incremental algorithm) plus the output offset ``v0(X_hat)``;
7. ``X(k+1|k) = A_p X(k|k) + B_p v + [e; 0]``, ``v = u`` or ``du``.

Construction and :meth:`ReferenceLoop.reset` make the preparation at ``x0`` as ``gpcgen_create``
does: the model there, the initial factor ``S_init`` (the setting ``S0``, or the iteration from
``S = 0`` to convergence), then the ``kalman_sweeps`` updates from it, the gain and the GPC, so
that every sample, the first included, makes the same sweeps.

A failed sample raises :class:`LoopStepError` with the status name the C loop returns, and
leaves the object unchanged; so does a failed preparation at construction or reset.
"""

from __future__ import annotations

import numpy as np

from controllers.loop.model import LoopSettings, ModelSpec, step_arguments
from controllers.gpc.controller import GPC, GPCError, GPCRankError
from controllers.estimation.kalman import KalmanError, steady_state
from modelgen.errors import GpcgenError

__all__ = ["LoopStepError", "ReferenceLoop", "discrete_model", "check_estimable", "output_map"]


class LoopStepError(GpcgenError, ValueError):
    """A sample of :class:`ReferenceLoop` failed; ``status`` is the name of the C status code."""

    def __init__(self, status: str, message: str):
        self.status = status
        super().__init__(f"{status}: {message}")


def _evaluate(f, x) -> list[np.ndarray]:
    out = f(x)
    if not isinstance(out, (list, tuple)):
        out = [out]
    return [np.array(o, dtype=float) for o in out]


def output_map(model: ModelSpec, X) -> np.ndarray:
    """The state map ``Cv`` (nu, nx) of ``model``'s output offset at the pose ``X[:np]``.

    Column ``c >= np`` is the offset at ``[X[:np]; e_c]``, the pose's columns are zero, so that
    ``v0(X') = Cv X'`` for every state ``X'`` of that pose when the offset is linear in ``X[np:]``
    at a fixed pose, as a drive's back-EMF ``k_e N theta'(x, x')`` is (the compiled loop's
    ``gpcgen_loop_output_map``, ``gpcgen_settings.z_output_offset``).

    Raises
    ------
    LoopStepError
        ``GPCGEN_ERR_MODEL_NONFINITE`` when the offset is not finite at a probe.
    """
    nx, nu, npose = model.nx, model.nu, model.np
    Cv = np.zeros((nu, nx))
    probe = np.zeros(nx)
    probe[:npose] = np.asarray(X, dtype=float)[:npose]
    for c in range(npose, nx):
        probe[c] = 1.0
        Cv[:, c] = _evaluate(model.output_offset, probe)[0].reshape(nu)
        probe[c] = 0.0
    if not np.all(np.isfinite(Cv)):
        raise LoopStepError("GPCGEN_ERR_MODEL_NONFINITE", "the output offset is not finite")
    return Cv


class ReferenceLoop:
    """numpy twin of the compiled loop on ``model`` with ``settings`` (see the module docstring).

    Parameters
    ----------
    model : ModelSpec
    settings : LoopSettings

    Attributes
    ----------
    xp : ndarray (nxp,)
        The prior estimate of the next sample, ``X(k+1|k)``.
    xhat : ndarray (nxp,)
        The estimate used for control at the last sample.
    S, kfg : ndarray
        Covariance factor and filter gain prepared for the next sample.
    initial_factor : ndarray (nxp, nxp)
        ``S_init`` of the last construction or reset (``gpcgen_initial_factor``).
    kalman_init_iterations : int
        Updates of the iteration from ``S = 0`` that gave it (0 with ``S0``).

    Raises
    ------
    LoopStepError
        The preparation at ``x0`` failed (``GPCGEN_ERR_KALMAN_NOT_CONVERGED``, the model's statuses).
    A, B, e : ndarray
        The discrete model prepared for the next sample (at ``xp``).
    """

    def __init__(self, model: ModelSpec, settings: LoopSettings, check: bool = True):
        self.model = model
        self.s = settings
        self.nx, self.nu, self.ny = model.nx, model.nu, model.ny
        self.nxp = self.nx + (self.nu if settings.incremental else 0)
        self.C = np.array(model.C, dtype=float)
        if check:
            check_estimable(model, settings)
        self.reset(settings.x0, settings.u0)

    def reset(self, x0=None, u0=None) -> None:
        """Start again from ``x0`` and ``u0`` (default zeros): the preparation at ``x0`` again.

        Raises
        ------
        LoopStepError
            The preparation failed; the object is unchanged.
        """
        xp = np.zeros(self.nxp) if x0 is None else np.array(x0, dtype=float)
        prepared = self._prepare(xp, None)  # the model-dependent part of the first sample, at x0
        self.xp = xp
        self.u = np.zeros(self.nu) if u0 is None else np.array(u0, dtype=float)
        self.u_out = np.zeros(self.nu)
        self.xhat = self.xp.copy()
        self.move = np.zeros(self.nu)
        self.cost = 0.0
        self.qp_iterations, self.qp_status = 0, "optimal"
        self._prepared = prepared
        self.kalman_iterations = prepared["iterations"]
        self.kalman_init_iterations = prepared["init_iterations"]
        self.initial_factor = prepared["S_init"]

    # -- the sample ------------------------------------------------------------------------

    def _discrete_model(self, X):
        return discrete_model(self.model, self.s, X)

    def _prepare(self, X, previous):
        """Model, ZOH, GPC factorisation and Kalman sweeps at the prior ``X`` (steps 1-3 and the
        factorisation of step 5), warm-started from ``previous``'s factor; ``previous`` None: the
        preparation at ``x0``, warm-started from ``S_init`` (``S0``, or the iteration from ``S = 0``)."""
        s = self.s
        A, B, e = self._discrete_model(X)
        Cz = self._soft_map(X)
        try:
            # a fresh GPC each time: a failed preparation must leave the prepared one untouched
            gpc = GPC(A, B, self.C, N=s.N, Nu=s.Nu, N0=s.N0, Qy=s.Qy, Qu=s.Qu, incremental=s.incremental,
                      u_min=s.u_min, u_max=s.u_max, du_min=s.du_min, du_max=s.du_max, max_iter=s.qp_max_iter, max_active=s.qp_cap or None,
                      u_out_min=s.u_out_min, u_out_max=s.u_out_max, z_applied=s.z_applied,
                      Cz=Cz, Dz=s.Dz, z_min=s.z_min, z_max=s.z_max,
                      soft_weight=1e6 if s.soft_weight is None else s.soft_weight, solver=s.gpc_solver)
        except GPCRankError as exc:
            raise LoopStepError("GPCGEN_ERR_SINGULAR", str(exc)) from None
        # the working set (solver condensed) or the interior point (solver riccati) of this sample
        # warm-starts the next, here as in the compiled loop (controllers/clib/ipm.c)
        if previous is not None and s.constrained:
            gpc.warm_start = previous["gpc"].warm_start
            gpc.interior_start = previous["gpc"].interior_start
        Ap, Cp = gpc.A_pred, gpc.C_pred
        init_iters = previous["init_iterations"] if previous is not None else 0
        S_init = previous["S_init"] if previous is not None else None
        try:
            if previous is None and s.S0 is None:
                gain = steady_state(Ap, Cp, s.Sq, s.Sr, G=s.G, tol=s.kalman_tol, max_iter=s.kalman_max_iter)
                if not gain.converged:
                    raise LoopStepError("GPCGEN_ERR_KALMAN_NOT_CONVERGED",
                                        f"{gain.iterations} iterations, change {gain.change:.3g}")
                S_init, init_iters = np.array(gain.S), gain.iterations
            elif previous is None:
                S_init = np.array(s.S0, dtype=float)
            if previous is not None and s.kalman_sweeps == 0:
                kfg, S, iters = previous["kfg"], previous["S"], 0
            else:
                warm = S_init if previous is None else previous["S"]
                gain = steady_state(Ap, Cp, s.Sq, s.Sr, G=s.G, S0=warm, tol=s.kalman_tol,
                                    max_iter=max(s.kalman_sweeps, 1))
                # no sweeps: the gain of one update from S_init, the factor stays S_init (gpcgen.h)
                kfg, S, iters = (gain.filter_gain, gain.S, gain.iterations) if s.kalman_sweeps > 0 else \
                    (gain.filter_gain, warm, 0)
        except KalmanError as exc:
            raise LoopStepError("GPCGEN_ERR_SINGULAR", str(exc)) from None
        if not (np.all(np.isfinite(S)) and np.all(np.isfinite(kfg))):
            raise LoopStepError("GPCGEN_ERR_NONFINITE_RESULT", "the covariance factor or the gain is not finite")
        return {"A": A, "B": B, "e": e, "gpc": gpc, "kfg": np.array(kfg), "S": np.array(S), "iterations": iters,
                "S_init": S_init, "init_iterations": init_iters, "Cz": Cz}

    def _soft_map(self, X):
        """The soft rows' ``Cz`` (nz, nx) of a preparation at ``X`` (the settings' with
        ``z_output_offset`` the output offset's map :func:`output_map` added to its first ``nu``
        rows; else the settings' as they are, None for ``C``)."""
        s = self.s
        if not s.z_output_offset:
            return s.Cz
        Cz = (self.C if s.Cz is None else np.asarray(s.Cz, dtype=float)).copy()
        Cz[: self.nu] += output_map(self.model, X)
        return Cz

    A = property(lambda self: self._prepared_part("A"), doc="Discrete ``A`` prepared for the next sample (at the prior).")
    B = property(lambda self: self._prepared_part("B"), doc="Discrete ``B`` prepared for the next sample.")
    e = property(lambda self: self._prepared_part("e"), doc="Affine term ``e`` prepared for the next sample.")
    S = property(lambda self: self._prepared_part("S"), doc="Covariance factor prepared for the next sample.")
    kfg = property(lambda self: self._prepared_part("kfg"), doc="Filter gain prepared for the next measurement.")

    def _prepared_part(self, key: str):
        return None if self._prepared is None else self._prepared[key]

    def step(self, y, w) -> np.ndarray:
        """One sample: ``u(k)`` (with the output offset) from ``y(k)`` and ``w`` (``(N, ny)``).

        Raises
        ------
        LoopStepError
            With the status name the compiled loop returns; the object is unchanged.
        """
        s, nx, nu, ny = self.s, self.nx, self.nu, self.ny
        y, w = step_arguments(y, w, ny, s.N)
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(w))):
            raise LoopStepError("GPCGEN_ERR_NONFINITE_INPUT", "y or w is not finite")
        cur = self._prepared
        A, B, e, gpc, kfg = cur["A"], cur["B"], cur["e"], cur["gpc"], cur["kfg"]
        Ap, Bp, Cp = gpc.A_pred, gpc.B_pred, gpc.C_pred

        # correction (eq 29) and the estimate used for control
        innovation = y - Cp @ self.xp
        xf = self.xp + kfg @ innovation
        xhat = xf if s.observer == "corrector-predictor" else self.xp.copy()

        # free response of the affine term, as a shift of the reference
        fe = np.zeros((s.N, ny))
        x = np.zeros(nx)
        for i in range(s.N):
            x = A @ x + e
            fe[i] = self.C @ x
        rate_abs = s.du_min is not None or s.du_max is not None
        fez = None
        if s.soft:  # the affine term's free response of z, as the C loop simulates it
            Cz = cur["Cz"] if cur["Cz"] is not None else self.C
            fez = np.zeros((s.N, Cz.shape[0]))
            x = np.zeros(nx)
            for i in range(s.N):
                x = A @ x + e
                fez[i] = Cz @ x
        # the output offset at the estimate, before the GPC (the u_out bounds of the step need it)
        v0 = np.zeros(nu)
        if self.model.output_offset is not None:
            v0 = _evaluate(self.model.output_offset, xhat[:nx])[0].reshape(nu)
            if not np.all(np.isfinite(v0)):
                raise LoopStepError("GPCGEN_ERR_MODEL_NONFINITE", "the output offset is not finite")
        # a failed step leaves the solver's start as it was: the compiled loop keeps the start with the
        # step it commits
        kept = gpc.warm_start, gpc.interior_start
        try:
            applied = s.u_out_min is not None or s.u_out_max is not None
            try:
                # u(k-1) = the model input of the last step (the C loop's too)
                sol = gpc.solve(xhat, w - fe, u_prev=self.u if s.incremental or rate_abs else None, z_offset=fez,
                                u_offset=v0 if applied else None)
            except GPCError as exc:  # the bounds cannot be met from this u(k-1)
                raise LoopStepError("GPCGEN_ERR_INFEASIBLE_INPUT", str(exc)) from None
            u = np.array(sol.u)
            move = np.array(sol.move)
            u_out = u + v0
            v = move if s.incremental else u
            ep = np.concatenate([e, np.zeros(self.nxp - nx)])
            xp = Ap @ xf + Bp @ v + ep
            if not all(np.all(np.isfinite(a)) for a in (u_out, xp, xhat)):
                raise LoopStepError("GPCGEN_ERR_NONFINITE_RESULT", "the result is not finite")
            nxt = self._prepare(xp, cur)
        except LoopStepError:
            gpc.warm_start, gpc.interior_start = kept
            raise

        # commit
        self._prepared = nxt
        self.kalman_iterations = nxt["iterations"]
        self.xhat, self.xp = xhat, xp
        self.u, self.u_out, self.move, self.cost = u, u_out, move, sol.cost
        self.qp_iterations, self.qp_status = sol.iterations, sol.status
        return u_out.copy()


def discrete_model(m: ModelSpec, s: LoopSettings, X) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 1-2 of a sample: the model at ``X`` (nxp or nx; its first nx entries), discretised.

    Returns ``A`` (nx, nx), ``B`` (nx, nu) and ``e`` (nx).

    Raises
    ------
    LoopStepError
        ``GPCGEN_ERR_MODEL_NONFINITE``: the model there is not finite or cannot be discretised.
    """
    nx, nf = m.nx, m.nf
    lin = _evaluate(m.linearization, np.asarray(X, dtype=float)[:nx])
    Ac, Bc = lin[0], lin[1].reshape(nx, nf)
    c = lin[2].reshape(nx) if m.affine else np.zeros(nx)
    if m.force_offset is not None:
        c = c + Bc @ _evaluate(m.force_offset, X[: m.np])[0].reshape(nf)
    T = _evaluate(m.input_map, X[: m.np])[0].reshape(nf, m.nu) if m.input_map is not None else None
    values = [Ac, Bc, c] + ([T] if T is not None else [])
    if not all(np.all(np.isfinite(v)) for v in values):
        raise LoopStepError("GPCGEN_ERR_MODEL_NONFINITE", "a model function returned non-finite values")
    if m.time == "continuous":
        from modelgen.discretize import DiscretizationError, discretize

        try:
            A, Bd, e = discretize(Ac, Bc, s.Ts, c=c)
        except DiscretizationError as exc:
            raise LoopStepError("GPCGEN_ERR_MODEL_NONFINITE", str(exc)) from None
    else:
        A, Bd, e = Ac, Bc, c
    B = Bd @ T if T is not None else Bd
    return A, B, e


def check_estimable(model: ModelSpec, settings: LoopSettings) -> None:
    """Refuse settings for which the Kalman iteration at ``x0`` has no steady state.

    The same test and message as :func:`controllers.estimation.kalman.steady_state`
    (:func:`controllers.estimation.estimability.problem`), on the model the preparation at ``x0`` uses: the
    discrete, possibly incremental, prediction model there. Both loops run it when they are created
    (this one, the compiled one through :class:`controllers.loop.binding.CLoop` and the harness's
    configuration), so the two backends refuse the same settings with the same reason. A model that
    cannot be evaluated there is left to the preparation at create, which reports it with its
    status.

    Raises
    ------
    controllers.loop.model.LoopError
        Singular measurement noise, or a mode the filter can neither see nor leave alone.
    """
    from controllers.estimation import estimability
    from controllers.gpc.controller import GPC
    from controllers.loop.model import LoopError

    s = settings
    reason = estimability.measurement_noise_problem(s.Sr)
    if reason is None:
        try:
            with np.errstate(all="ignore"):
                A, B, _ = discrete_model(model, s, s.x0)
                gpc = GPC(A, B, np.asarray(model.C, dtype=float), N=s.N, Nu=s.Nu, N0=s.N0, Qy=s.Qy, Qu=s.Qu,
                          incremental=s.incremental)
        except Exception:  # a model that fails or a size that does not fit: the create's status says so
            return
        reason = estimability.problem(gpc.A_pred, gpc.C_pred, s.G, s.Sq, s.Sr)
    if reason is not None:
        raise LoopError(reason)
