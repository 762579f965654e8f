"""The plants of the closed-loop engine, all behind one interface.

Every plant is set up once and then stepped once per sample ``k``: ``step(u_prev)`` applies the
input of the previous interval ``u(k-1)`` over ``[k-1, k)`` (``None`` on the first call, which
measures ``y(0)``) and returns the measurement ``y(k)``; ``reset()`` returns it to its initial
state, noise generator included; ``state`` is the true state at the last sample (for the figures of
merit, never seen by a controller); ``Ts``, ``nu`` and ``ny`` give the sampling period and sizes.

* :class:`LTIPlant`: discrete LTI plant (a continuous one is discretised with a zero-order hold
  by :func:`discretise_system`), constant input and output step disturbances, seeded white
  measurement noise;
* :class:`RobotPlant`: a generated nonlinear robot step function ``(X, u, Ts) -> X_next``
  (``plant_step``: joint torques to the mechanical robot, ideal drives; ``plant_step_drives``:
  terminal voltages to the robot with its DC drives), measured through a function of the state
  (the platform pose, or the joint angles a drive's encoder reads) plus a table of noise; the
  drives' Coulomb friction acts in it with its sign, integrated by fixed-substep RK4 without
  locating the switch (``modelgen.model._rk4`` says what that costs at a reversal and at rest);
* :class:`PolynomialPlant`, :class:`LagsPlant`: the plants of paper 002 (``A y = B u + C e``
  with its disturbance filters, and first-order lags in series).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from controllers.numerics.arrays import finite_matrix, finite_vector
from controllers.numerics.polynomial import Polynomial
from modelgen.errors import GpcgenError

__all__ = ["SimulationError", "discretise_system", "StepDisturbance", "LTIPlant", "RobotPlant", "PolynomialPlant",
           "LagsPlant", "selector_output"]


class SimulationError(GpcgenError, ValueError):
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
        self._x0 = self.x.copy()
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
        self._seed = seed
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


    def reset(self) -> None:
        """Back to the initial state and the first noise sample (the same run again)."""
        self.x = self._x0.copy()
        self._rng = np.random.default_rng(self._seed)
        self.k = -1

    @property
    def state(self) -> np.ndarray:
        """The true state ``X(k)`` at the last measured sample (nx,)."""
        return self.x.copy()


def selector_output(C) -> Callable[[np.ndarray], np.ndarray]:
    """``X -> C X`` summed term by term in index order, as the compiled harness computes it.

    The compiled harness forms ``y_j = sum_i C_ji X_i`` in this order; doing the same here keeps the
    two backends' measurements identical to the last bit (a BLAS product may sum in another order).
    """
    C = np.array(C, dtype=float)
    rows = [list(map(float, r)) for r in C]

    def output(X: np.ndarray) -> np.ndarray:
        return np.array([sum(c * X[i] for i, c in enumerate(r)) for r in rows])

    return output


class RobotPlant:
    """A generated nonlinear robot plant ``X(k+1) = f(X(k), u(k) + d_u(k), Ts)``, ``y(k) = h(X(k)) + v(k)``.

    Parameters
    ----------
    step_function : callable ``(X, u, Ts) -> X_next``
        The robot's generated ``plant_step`` (state ``[x; x']``, joint torques in Nm) or
        ``plant_step_drives`` (state ``[x; x'; M_k]``, terminal voltages in V); any CasADi Function.
    X0 : array_like, shape (nx,)
        Initial state (the pose at rest).
    Ts : float
        Sampling period (s).
    nu : int
        Number of inputs (drives).
    output : callable ``X -> y`` (ny,)
        The noise-free measurement (:func:`selector_output` of the pose rows, or the joint angles).
    noise : array_like, shape (samples, ny)
        The measurement noise of every sample, drawn before the run (the same table for every
        backend and controller); the run may not be longer than the table.
    input_disturbances : sequence of (k0, value)
        Constant disturbances added to the input from the interval ``[k0, k0+1)`` on (nu each).
    """

    def __init__(self, step_function, X0, Ts: float, nu: int, output: Callable[[np.ndarray], np.ndarray], noise,
                 input_disturbances=()):
        self.f = step_function
        self._X0 = finite_vector("X0", X0, np.size(X0), error=SimulationError)
        if not (np.isfinite(Ts) and Ts > 0):
            raise SimulationError(f"Ts: expected a positive sampling period, got {Ts!r}")
        self.Ts, self.nu = float(Ts), int(nu)
        self.output = output
        self.noise = np.array(noise, dtype=float)
        if self.noise.ndim != 2:
            raise SimulationError(f"noise: expected a (samples, ny) table, got shape {self.noise.shape}")
        self.ny = self.noise.shape[1]
        self.input_disturbances = [(int(k0), _vector("input_disturbances", v, self.nu)) for k0, v in input_disturbances]
        self.reset()

    def reset(self) -> None:
        """Back to ``X0`` before the first sample."""
        self.X = self._X0.copy()
        self.k = -1

    @property
    def state(self) -> np.ndarray:
        """The true state ``X(k)`` at the last measured sample."""
        return self.X.copy()

    def step(self, u=None) -> np.ndarray:
        """Apply ``u(k-1)`` over ``[k-1, k)`` (``None`` on the first call) and return ``y(k)``."""
        if self.k >= 0:
            if u is None:
                raise SimulationError("u: expected u(k-1), the input applied since the last step; None only on the first")
            up = np.array(u, dtype=float)
            for k0, value in self.input_disturbances:
                if self.k >= k0:
                    up = up + value
            self.X = np.array(self.f(self.X, up, self.Ts), dtype=float).ravel()
        elif u is not None:
            raise SimulationError("u: expected None on the first step (it measures y(0)), got an input")
        self.k += 1
        if self.k >= self.noise.shape[0]:
            raise SimulationError(f"noise: the table has {self.noise.shape[0]} samples, the run asked for sample {self.k}")
        return self.output(self.X) + self.noise[self.k]


class PolynomialPlant:
    """``A D F y = B D F u(t-delay) + C e`` (paper 002, eqs 1-2 multiplied out), at rest before ``t = 0``.

    Parameters
    ----------
    A, B, C, D, F : array_like
        Coefficients in powers of ``z^-1`` (``A``, ``C``, ``D``, ``F`` monic).
    delay : int
        Dead time ``k`` of ``B`` in samples (``B`` is shifted by it).
    e : array_like, shape (samples,)
        The white noise sequence (and any pulses in it), drawn before the run.
    """

    nu = ny = 1

    def __init__(self, A, B, C, D, F, delay: int, e, Ts: float = 1.0):
        A, B, C, D, F = (Polynomial(c) for c in (A, B, C, D, F))
        self.ay = (A * D * F).coefficients
        self.bu = (B * D * F).shift(delay).coefficients
        self.ce = C.coefficients
        self.e = np.array(e, dtype=float)
        self.Ts = float(Ts)
        self.reset()

    def reset(self) -> None:
        n = self.e.size
        self.y = np.zeros(n)
        self.u = np.zeros(n)
        self.t = -1

    @property
    def state(self) -> np.ndarray:
        return np.array([self.y[self.t]]) if self.t >= 0 else np.zeros(1)

    def step(self, u=None) -> np.ndarray:
        """Record ``u(t-1)`` (``None`` first) and return ``y(t)``."""
        if self.t >= 0:
            self.u[self.t] = float(np.ravel(u)[0])
        self.t += 1
        t = self.t
        acc = 0.0
        for j in range(1, min(self.bu.size, t + 1)):
            acc += self.bu[j] * self.u[t - j]
        for j in range(min(self.ce.size, t + 1)):
            acc += self.ce[j] * self.e[t - j]
        for i in range(1, min(self.ay.size, t + 1)):
            acc -= self.ay[i] * self.y[t - i]
        self.y[t] = acc
        return np.array([acc])


class LagsPlant:
    """``gain / prod_i (tau_i s + 1)``: first-order lags in series, exact zero-order hold over ``Ts``.

    Discretised by :func:`discretise_system` and simulated by :class:`LTIPlant` (no noise).
    """

    nu = ny = 1

    def __init__(self, gain: float, time_constants, Ts: float):
        tau = np.asarray(time_constants, dtype=float)
        n = tau.size
        Ac = np.diag(-1.0 / tau)
        for i in range(1, n):
            Ac[i, i - 1] = 1.0 / tau[i]
        Bc = np.zeros((n, 1))
        Bc[0, 0] = gain / tau[0]
        Cc = np.zeros((1, n))
        Cc[0, -1] = 1.0
        self.plant = LTIPlant(*discretise_system("continuous", Ac, Bc, Cc, Ts), Ts)
        self.Ts = float(Ts)

    def reset(self) -> None:
        self.plant.reset()

    @property
    def state(self) -> np.ndarray:
        return self.plant.state

    def step(self, u=None) -> np.ndarray:
        return self.plant.step(None if u is None else np.ravel(np.asarray(u, dtype=float))[:1])
