"""The controllers of the closed-loop engine, all behind one interface.

A controller is set up once; then, once per sample, ``step(y, w) -> u`` takes the measurement
``y(k)`` and the reference and returns the input ``u(k)`` applied over ``[k, k+1)``; ``reset()``
starts it afresh. ``horizon`` says which reference it takes: ``N > 0`` the rows ``w(k+1..k+N)``
(``(N, ny)``, preview) or, without preview, the setpoint ``w(k)`` held over the horizon; ``0``
the setpoint ``w(k)`` alone. After a step, ``info()`` gives what the log keeps besides ``u``:
the increment ``du`` (``u(k) - u(k-1)``, or the incremental GPC's own move), the estimate
``xhat`` the law used and the criterion's ``cost`` (NaN when there is none).

* :class:`ObservedGPC`: :class:`controllers.gpc.controller.GPC` with the steady-state square-root Kalman
  observer (paper 000: eq 28 or eqs 29-30), the LTI loop of the numpy reference;
* :class:`LoopController`: the state-dependent loop of one sample, the numpy twin
  :class:`controllers.loop.reference.ReferenceLoop` or the compiled :class:`controllers.loop.binding.CLoop`;
* :class:`JointPID`: the decentralised PID of :mod:`controllers.robot.pid`, which follows joint
  references from the inverse kinematics of the controllers' model;
* :class:`ScalarController`: a SISO law ``step(y, w) -> float`` (MAPC, classical GPC).

:class:`GPCController` and the observers are the two halves of :class:`ObservedGPC`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.numerics.arrays import finite_vector
from controllers.gpc.controller import GPC
from controllers.estimation.kalman import CorrectorPredictorObserver, PredictorObserver, steady_state
from controllers.engine.plants import SimulationError

__all__ = ["OBSERVER_CLASSES", "Move", "GPCController", "ObservedGPC", "LoopController", "JointPID",
           "ScalarController", "augmented_noise", "make_observer", "kalman_design"]

#: Observer structure names (as in scenario files) and their classes.
OBSERVER_CLASSES = {"predictor": PredictorObserver, "corrector-predictor": CorrectorPredictorObserver}


def _vector(name: str, value, size: int) -> np.ndarray:
    return finite_vector(name, value, size, error=SimulationError)




@dataclass(frozen=True)
class Move:
    """What the controller decided at sample ``k``."""

    u: np.ndarray  # (nu,) input applied at k
    du: np.ndarray  # (nu,) u(k) - u(k-1)
    observer_input: np.ndarray  # (nu,) input of the observer's model: u (absolute) or du (incremental)
    cost: float  # optimal criterion value (eq 14)


class GPCController:
    """A :class:`controllers.gpc.controller.GPC` as a loop component.

    ``step(X_hat, w, u_prev)``: ``X_hat`` the estimate of the prediction state (``X`` or the
    augmented ``X_g``), ``w`` the reference over the horizon (``(N, ny)``, rows ``k+1..k+N``) or a
    setpoint, ``u_prev = u(k-1)`` the input applied at the previous sample (zeros at ``k = 0``).
    The incremental algorithm integrates the increment onto the *applied* ``u(k-1)`` (eq 16).
    """

    def __init__(self, gpc: GPC):
        self.gpc = gpc
        self.N, self.nu, self.ny = gpc.N, gpc.nu, gpc.ny
        self.incremental = gpc.incremental

    def step(self, X_hat, w, u_prev) -> Move:
        u_prev = _vector("u_prev", u_prev, self.nu)
        if self.incremental:
            sol = self.gpc.solve(X_hat, w, u_prev=u_prev)
            du = np.array(sol.move)
            u = np.array(sol.u)
            return Move(u=u, du=du, observer_input=du, cost=sol.cost)
        sol = self.gpc.solve(X_hat, w)
        u = np.array(sol.u)
        return Move(u=u, du=u - u_prev, observer_input=u, cost=sol.cost)


def augmented_noise(state_noise, input_noise) -> np.ndarray:
    """``Sq = diag(state_noise, input_noise)`` for the augmented state ``X_g = [X; u(k-1)]``.

    The ``u(k-1)`` part gets noise of its own: a random walk on the effective input, the
    disturbance model that lets the estimate move away from the applied input (docs/conventions.md section 8).
    """
    return np.diag(np.concatenate([np.ravel(state_noise), np.ravel(input_noise)]).astype(float))


def make_observer(structure: str, A, B, C, gain, x0):
    """Observer of the named structure (``"predictor"``, eq 28; ``"corrector-predictor"``, eqs 29-30)."""
    try:
        cls = OBSERVER_CLASSES[structure]
    except KeyError:
        raise SimulationError(f"structure: expected one of {sorted(OBSERVER_CLASSES)}, got {structure!r}") from None
    return cls(A, B, C, gain, x0)


def kalman_design(gpc: GPC, state_noise, input_noise, measurement_noise, tol: float, max_iter: int):
    """Steady-state square-root Kalman gain on the controller's prediction model.

    Absolute: the model ``(A, B, C)`` with ``Sq = diag(state_noise)``; incremental: the augmented
    ``(A_g, B_g, C_g)`` of eq 5 with ``Sq = diag(state_noise, input_noise)``. Noise enters every
    state (``G = I``); ``Sr = diag(measurement_noise)``.
    """
    Sq = augmented_noise(state_noise, input_noise) if gpc.incremental else np.diag(np.ravel(state_noise))
    Sr = np.diag(np.ravel(measurement_noise))
    return steady_state(gpc.A_pred, gpc.C_pred, Sq, Sr, tol=tol, max_iter=max_iter)


class ObservedGPC:
    """The LTI loop of the numpy reference: a Kalman observer on the GPC's prediction model, then the law.

    ``step(y, w)``: ``X_hat(k) = observer.step(y(k), v(k-1))`` (``v`` the observer's input: ``u``
    absolute, ``du`` incremental; nothing at ``k = 0``), then the GPC move on ``X_hat(k)`` with
    ``u(k-1)`` the input applied before (zeros at ``k = 0``).

    Parameters
    ----------
    gpc : controllers.gpc.controller.GPC
    structure : {"predictor", "corrector-predictor"}
        The observer (paper 000, eq 28 or eqs 29-30), on ``gpc``'s prediction model (augmented,
        eq 5, for the incremental algorithm).
    gain : controllers.estimation.kalman.KalmanGain or array_like (nxp, ny)
        The steady-state filter gain (:func:`kalman_design`).
    x0 : array_like (nxp,), optional
        The prior ``X(0|-1)``; zeros by default.
    """

    def __init__(self, gpc: GPC, structure: str, gain, x0=None):
        self.gpc, self.structure, self.gain = gpc, structure, gain
        self.law = GPCController(gpc)
        self.horizon, self.nu, self.ny = gpc.N, gpc.nu, gpc.ny
        self._x0 = np.zeros(gpc.nx_pred) if x0 is None else np.array(x0, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.observer = make_observer(self.structure, self.gpc.A_pred, self.gpc.B_pred, self.gpc.C_pred, self.gain,
                                      self._x0)
        self._u_prev = np.zeros(self.nu)
        self._obs_in = None
        self._info = None

    def step(self, y, w) -> np.ndarray:
        xhat = self.observer.step(y, self._obs_in)
        move = self.law.step(xhat, w, self._u_prev)
        self._info = {"du": move.du, "xhat": xhat, "cost": move.cost}
        self._obs_in, self._u_prev = move.observer_input, move.u
        return move.u

    def info(self) -> dict:
        return self._info


class LoopController:
    """The state-dependent loop of one sample: :class:`controllers.loop.reference.ReferenceLoop` or a compiled ``CLoop``.

    Both take ``step(y, w)`` with ``w`` the ``(N, ny)`` horizon and keep the estimate and the move;
    this adapter reads them for the log (``du``: the move of the incremental algorithm, else
    ``u(k) - u(k-1)``).
    """

    def __init__(self, loop, settings):
        self.loop = loop
        self.incremental = bool(settings.incremental)
        self.horizon = settings.N
        self.nu = settings.u0.size
        self._u0 = settings.u0.copy()
        self._x0 = settings.x0.copy()
        self._u_prev = np.zeros(self.nu)
        self._info = None

    def reset(self) -> None:
        self.loop.reset(self._x0, self._u0)
        self._u_prev = np.zeros(self.nu)
        self._info = None

    def _estimate(self) -> np.ndarray:
        est = getattr(self.loop, "xhat", None)
        if est is None:
            est = self.loop.estimate
        return np.array(est, dtype=float)

    def step(self, y, w) -> np.ndarray:
        u = np.array(self.loop.step(y, w), dtype=float)
        du = np.array(self.loop.move, dtype=float) if self.incremental else u - self._u_prev
        self._info = {"du": du, "xhat": self._estimate(), "cost": float("nan")}
        self._u_prev = u
        return u

    def info(self) -> dict:
        return self._info


class JointPID:
    """Decentralised PID per drive on the joint angles, references from the model's inverse kinematics.

    ``step(theta, w)``: ``theta`` the measured angles of the driven joints (rad), ``w`` the pose
    setpoint ``w(k)``; the joint references are the driven joints' angles of the controllers'
    model at that pose (``inverse_kinematics``), so the PID follows the nominal kinematics.

    Parameters
    ----------
    pid : controllers.robot.pid.DecentralisedPID
    model : modelgen.model.RobotModel
        The controllers' model.
    """

    horizon = 0

    def __init__(self, pid, model):
        self.pid = pid
        self.model = model
        self.joints = list(model.description.driven_joint_indices)
        self.nu = model.n_drives
        self._u_prev = np.zeros(self.nu)
        self._info = None

    def reference(self, w) -> np.ndarray:
        """The driven joints' angles of the model at the pose ``w`` (rad)."""
        return np.array(self.model.inverse_kinematics(w)).ravel()[self.joints]

    def reset(self) -> None:
        self.pid.reset()
        self._u_prev = np.zeros(self.nu)

    def step(self, theta, w) -> np.ndarray:
        u = np.array(self.pid.step(self.reference(w), theta), dtype=float)
        self._info = {"du": u - self._u_prev, "xhat": np.zeros(0), "cost": float("nan")}
        self._u_prev = u
        return u

    def info(self) -> dict:
        return self._info


class ScalarController:
    """A SISO law with ``step(y, w) -> float`` (MAPC, classical GPC) behind the vector interface.

    ``factory`` builds the law afresh, which is what ``reset`` does (these laws adapt; a reset
    forgets what they learnt).
    """

    horizon = 0
    nu = ny = 1

    def __init__(self, factory):
        self.factory = factory
        self.reset()

    def reset(self) -> None:
        self.law = self.factory()
        self._u_prev = 0.0
        self._info = None

    def step(self, y, w) -> np.ndarray:
        u = float(self.law.step(float(np.ravel(y)[0]), float(np.ravel(w)[0])))
        self._info = {"du": np.array([u - self._u_prev]), "xhat": np.zeros(0), "cost": float("nan")}
        self._u_prev = u
        return np.array([u])

    def info(self) -> dict:
        return self._info
