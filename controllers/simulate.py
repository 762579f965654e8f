"""Closed-loop simulation of an LTI plant with GPC and a square-root Kalman observer.

Three components with one shape, each set up once and then stepped once per sample ``k``; every
``step`` takes what happened over the previous interval ``[k-1, k)`` and returns what sample
``k`` needs, so the loop is causal by construction::

    y(k)      = plant.step(u(k-1))                # None at k = 0
    X_hat(k)  = observer.step(y(k), v(k-1))       # v = u (absolute) or du (incremental)
    move(k)   = controller.step(X_hat(k), w, u(k-1))

* :class:`LTIPlant`: discrete LTI plant (a continuous one is discretised with a zero-order hold
  by :func:`modelgen.discretize.discretize`), constant input and output step disturbances, seeded
  white measurement noise.
* the observer: :class:`controllers.kalman.PredictorObserver` (eq 28) or
  :class:`controllers.kalman.CorrectorPredictorObserver` (eqs 29-30), on the controller's model
  (augmented, eq 5, for the incremental algorithm).
* :class:`GPCController`: :class:`controllers.gpc.GPC`, absolute or incremental, returning the
  applied input, its increment and the observer's input.

The controller's model is separate from the plant's, so plant/model mismatch is a matter of
passing different matrices. :func:`simulate` runs the loop and returns a :class:`SimulationLog`
(``t, w, y, u, du, xhat``), which writes itself as CSV.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.arrays import finite_matrix, finite_vector
from controllers.gpc import GPC
from controllers.kalman import CorrectorPredictorObserver, PredictorObserver, steady_state

__all__ = [
    "SimulationError",
    "LTIPlant",
    "StepDisturbance",
    "GPCController",
    "Move",
    "SimulationLog",
    "simulate",
    "discretise_system",
    "augmented_noise",
    "make_observer",
    "kalman_design",
    "OBSERVER_CLASSES",
]

#: Observer structure names (as in scenario files) and their classes.
OBSERVER_CLASSES = {"predictor": PredictorObserver, "corrector-predictor": CorrectorPredictorObserver}


class SimulationError(ValueError):
    """A simulation argument with the wrong shape or value (the message names it)."""


def _matrix(name: str, value, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    return finite_matrix(name, value, rows, cols, error=SimulationError)


def _vector(name: str, value, size: int) -> np.ndarray:
    return finite_vector(name, value, size, error=SimulationError)


def discretise_system(form: str, A, B, C, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The discrete ``(A, B, C)`` of a continuous (zero-order hold over ``Ts``) or discrete system.

    Parameters
    ----------
    form : {"continuous", "discrete"}
    A, B, C : array_like
        ``(nx, nx), (nx, nu), (ny, nx)``; continuous: ``X' = A X + B u`` (1/s), discrete: used as is.
    Ts : float
        Sampling period (s).
    """
    if form == "continuous":
        from modelgen.discretize import discretize

        Ad, Bd = discretize(A, B, Ts)
        return Ad, Bd, np.array(C, dtype=float)
    if form == "discrete":
        return np.array(A, dtype=float), np.array(B, dtype=float), np.array(C, dtype=float)
    raise SimulationError(f"form: expected 'continuous' or 'discrete', got {form!r}")


# ---------------------------------------------------------------------------------------------
# plant
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepDisturbance:
    """A constant disturbance switched on at ``time`` (s): added to ``u`` or to ``y``."""

    at: str  # "input" or "output"
    time: float
    value: np.ndarray


class LTIPlant:
    """Discrete LTI plant ``X(k+1) = A X(k) + B (u(k) + d_u(k))``, ``y(k) = C X(k) + d_y(k) + v(k)``.

    Parameters
    ----------
    A, B, C : array_like, shapes (nx, nx), (nx, nu), (ny, nx)
        Discrete plant (see :func:`discretise_system` for a continuous one).
    Ts : float
        Sampling period (s); sample ``k`` is at ``t = k Ts``.
    x0 : array_like, shape (nx,), optional
        Initial state, default zero.
    measurement_noise : float or array_like (ny,), optional
        Standard deviation of the white Gaussian measurement noise ``v`` per output.
    seed : int, optional
        Seed of the noise generator (``numpy.random.default_rng``); the same seed gives the same
        noise sequence.
    disturbances : sequence of StepDisturbance, optional
        Input disturbances ``d_u`` (nu entries) enter with the input over the whole sample
        interval starting at the first sample ``k Ts >= time``; output disturbances ``d_y`` (ny
        entries) are added to the measurement from that sample on.

    Notes
    -----
    ``step(u)`` with ``u = u(k-1)`` advances the state over ``[k-1, k)`` and returns ``y(k)``; the
    first call takes ``u = None`` and returns ``y(0)``.
    """

    def __init__(self, A, B, C, Ts: float, x0=None, measurement_noise=0.0, seed: int = 0, disturbances=()):
        self.A = _matrix("A", A)
        nx = self.A.shape[0]
        if self.A.shape != (nx, nx):
            raise SimulationError(f"A: expected a square matrix, got shape {self.A.shape}")
        self.B = _matrix("B", B, rows=nx)
        self.C = _matrix("C", C, cols=nx)
        self.nx, self.nu, self.ny = nx, self.B.shape[1], self.C.shape[0]
        if not (np.isfinite(Ts) and Ts > 0):
            raise SimulationError(f"Ts: expected a positive sampling period, got {Ts!r}")
        self.Ts = float(Ts)
        self.x = np.zeros(nx) if x0 is None else _vector("x0", x0, nx)
        try:
            noise = np.broadcast_to(np.asarray(measurement_noise, dtype=float), (self.ny,))
        except ValueError:
            raise SimulationError(
                f"measurement_noise: expected a number or {self.ny} standard deviations, got shape "
                f"{np.shape(measurement_noise)}"
            ) from None
        if np.any(noise < 0) or not np.all(np.isfinite(noise)):
            raise SimulationError(f"measurement_noise: expected standard deviations >= 0, got {noise.tolist()}")
        self.noise = noise.copy()
        self._rng = np.random.default_rng(seed)
        self.disturbances = tuple(disturbances)
        for d in self.disturbances:
            size = self.nu if d.at == "input" else self.ny if d.at == "output" else None
            if size is None:
                raise SimulationError(f"disturbances: expected at='input' or 'output', got {d.at!r}")
            _vector(f"disturbances ({d.at} at {d.time:g} s)", d.value, size)
        self.k = -1  # no sample measured yet

    def _active(self, at: str, k: int) -> np.ndarray:
        size = self.nu if at == "input" else self.ny
        total = np.zeros(size)
        t = k * self.Ts
        for d in self.disturbances:
            if d.at == at and t >= d.time - 1e-9 * self.Ts:
                total = total + d.value
        return total

    def input_disturbance(self, k: int) -> np.ndarray:
        """``d_u(k)``, the input disturbance over ``[k, k+1)``."""
        return self._active("input", k)

    def output_disturbance(self, k: int) -> np.ndarray:
        """``d_y(k)``, the output disturbance at sample ``k``."""
        return self._active("output", k)

    def step(self, u=None) -> np.ndarray:
        """Apply ``u(k-1)`` over ``[k-1, k)`` (``None`` on the first call) and return ``y(k)``."""
        if self.k < 0:
            if u is not None:
                raise SimulationError("u: expected None on the first step (it measures y(0)), got an input")
        else:
            if u is None:
                raise SimulationError("u: expected u(k-1), the input applied since the last step; None only on the first")
            u = _vector("u", u, self.nu)
            self.x = self.A @ self.x + self.B @ (u + self.input_disturbance(self.k))
        self.k += 1
        v = self.noise * self._rng.standard_normal(self.ny)
        return self.C @ self.x + self.output_disturbance(self.k) + v


# ---------------------------------------------------------------------------------------------
# controller
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Move:
    """What the controller decided at sample ``k``."""

    u: np.ndarray  # (nu,) input applied at k
    du: np.ndarray  # (nu,) u(k) - u(k-1)
    observer_input: np.ndarray  # (nu,) input of the observer's model: u (absolute) or du (incremental)
    cost: float  # optimal criterion value (eq 14)


class GPCController:
    """A :class:`controllers.gpc.GPC` as a loop component.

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


# ---------------------------------------------------------------------------------------------
# the loop and its log
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimulationLog:
    """One closed-loop run, row ``k`` for sample ``k`` (``t = k Ts``).

    Attributes
    ----------
    t : ndarray (n,)            time (s)
    w : ndarray (n, ny)         setpoint at sample k
    y : ndarray (n, ny)         measured output y(k) (with disturbance and noise)
    u : ndarray (n, nu)         input applied from k to k+1
    du : ndarray (n, nu)        u(k) - u(k-1), u(-1) = 0
    xhat : ndarray (n, nxh)     the estimate the controller used at k
    cost : ndarray (n,)         optimal criterion value at k
    """

    t: np.ndarray
    w: np.ndarray
    y: np.ndarray
    u: np.ndarray
    du: np.ndarray
    xhat: np.ndarray
    cost: np.ndarray

    def columns(self) -> list[str]:
        """CSV column names: ``t, w0.., y0.., u0.., du0.., xhat0..``."""
        names = ["t"]
        for label, arr in (("w", self.w), ("y", self.y), ("u", self.u), ("du", self.du), ("xhat", self.xhat)):
            names += [f"{label}{i}" for i in range(arr.shape[1])]
        return names

    def table(self) -> np.ndarray:
        """The log as one (n, columns) array in :meth:`columns` order."""
        return np.hstack([self.t[:, None], self.w, self.y, self.u, self.du, self.xhat])

    def write_csv(self, path: str | Path) -> Path:
        """Write the log as CSV (full precision, ``%.17g``); returns the path."""
        path = Path(path)
        with path.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(self.columns())
            for row in self.table():
                writer.writerow([f"{x:.17g}" for x in row])
        return path


def simulate(plant: LTIPlant, observer, controller: GPCController, reference, samples: int,
             preview: bool = True) -> SimulationLog:
    """Run the closed loop for ``samples`` samples.

    Parameters
    ----------
    plant : LTIPlant
    observer : PredictorObserver or CorrectorPredictorObserver
        On the controller's prediction model; its input is ``controller.step(...).observer_input``.
    controller : GPCController
    reference : callable ``k -> w(k)`` (ny,), or array_like (samples + N, ny)
        Setpoint at sample ``k``.
    samples : int
        Number of samples ``k = 0 .. samples-1``.
    preview : bool, optional
        Give the controller the reference over the horizon, ``w(k+1..k+N)`` (default); otherwise
        the current setpoint ``w(k)`` held over the horizon.

    Returns
    -------
    SimulationLog
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise SimulationError(f"samples: expected an integer >= 1, got {samples!r}")
    N, ny, nu = controller.N, controller.ny, controller.nu
    if callable(reference):
        W = np.array([_vector("reference", reference(k), ny) for k in range(samples + N)])
    else:
        W = _matrix("reference", reference, rows=samples + N, cols=ny)
    t = np.arange(samples) * plant.Ts
    ys, us, dus, xs, costs = [], [], [], [], []
    u_prev = np.zeros(nu)  # u(-1)
    applied = None  # what the plant got over the previous interval (None before k = 0)
    obs_in = None
    for k in range(samples):
        y = plant.step(applied)
        xhat = observer.step(y, obs_in)
        w = W[k + 1 : k + 1 + N] if preview else W[k]
        move = controller.step(xhat, w, u_prev)
        ys.append(y)
        us.append(move.u)
        dus.append(move.du)
        xs.append(xhat)
        costs.append(move.cost)
        applied, obs_in, u_prev = move.u, move.observer_input, move.u
    return SimulationLog(
        t=t, w=W[:samples].copy(), y=np.array(ys), u=np.array(us), du=np.array(dus), xhat=np.array(xs),
        cost=np.array(costs),
    )


def kalman_design(gpc: GPC, state_noise, input_noise, measurement_noise, tol: float, max_iter: int):
    """Steady-state square-root Kalman gain on the controller's prediction model.

    Absolute: the model ``(A, B, C)`` with ``Sq = diag(state_noise)``; incremental: the augmented
    ``(A_g, B_g, C_g)`` of eq 5 with ``Sq = diag(state_noise, input_noise)``. Noise enters every
    state (``G = I``); ``Sr = diag(measurement_noise)``.
    """
    Sq = augmented_noise(state_noise, input_noise) if gpc.incremental else np.diag(np.ravel(state_noise))
    Sr = np.diag(np.ravel(measurement_noise))
    return steady_state(gpc.A_pred, gpc.C_pred, Sq, Sr, tol=tol, max_iter=max_iter)
