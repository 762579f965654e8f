"""The one closed loop: any controller of :mod:`controllers.engine.control` against any plant of
:mod:`controllers.engine.plants`.

One call per sample ``k``, causal by construction::

    y(k) = plant.step(u(k-1))          # None at k = 0
    u(k) = controller.step(y(k), w)    # w: w(k+1..k+N) with preview, else w(k)

The log (:class:`controllers.engine.log.SimulationLog`) keeps ``t, w, y, u``, what the controller
reports (``du``, the estimate, the cost), the plant's true state and, when asked, the time of
every control step. A run that takes longer than a few seconds reports its progress.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from controllers.numerics.arrays import finite_matrix, finite_vector
from controllers.engine import stop
from controllers.engine.log import SimulationLog
from controllers.engine.plants import SimulationError
from modelgen.errors import GpcgenError

__all__ = ["simulate", "reference_table", "Progress", "StepFailure", "PROGRESS_AFTER_S"]

#: A run reports progress once it has been running this long (s); shorter runs stay quiet.
PROGRESS_AFTER_S = 2.0


class StepFailure(SimulationError):
    """A controller's step raised one of the project's errors; ``sample`` says where, ``cause`` what."""

    def __init__(self, label: str, sample: int, cause: Exception):
        self.label, self.sample, self.cause = label, sample, cause
        super().__init__(f"{label}: sample {sample}: {cause}")


class Progress:
    """Progress lines about every 10 % of a run, once it has run for ``after`` seconds; called once
    a sample, it also raises a stop that a signal requested (:mod:`controllers.engine.stop`).

    Parameters
    ----------
    echo : callable ``str -> None`` or None
        Where the lines go (None: nowhere).
    label : str
        What runs (a controller's name).
    total : int
        Number of samples.
    after : float, optional
        Seconds of quiet before the first line (default :data:`PROGRESS_AFTER_S`, read at creation).
    """

    def __init__(self, echo: Callable[[str], None] | None, label: str, total: int, after: float | None = None):
        self.echo, self.label, self.total = echo, label, int(total)
        self.after = PROGRESS_AFTER_S if after is None else float(after)
        self.start = time.perf_counter()
        self.every = max(1, self.total // 10)

    def __call__(self, k: int) -> None:
        """Report after sample ``k`` (0-based) when it closes a tenth of the run and the run is slow."""
        stop.check()
        if self.echo is None or (k + 1) % self.every and k + 1 != self.total:
            return
        if time.perf_counter() - self.start < self.after:
            return
        self.echo(f"{self.label}: {100 * (k + 1) // self.total:3d} % ({k + 1}/{self.total} samples)")


def reference_table(reference, rows: int) -> np.ndarray:
    """The setpoints ``w(0 .. rows-1)`` as a ``(rows, nw)`` table, from a table or a callable ``k -> w(k)``.

    ``nw`` is the controller's: the plant's outputs for a GPC, the pose for a PID that measures
    its joints.
    """
    if callable(reference):
        first = np.ravel(np.asarray(reference(0), dtype=float))
        return np.array([finite_vector("reference", reference(k), first.size, error=SimulationError)
                         for k in range(rows)])
    W = finite_matrix("reference", reference, error=SimulationError)
    if W.shape[0] < rows:
        raise SimulationError(f"reference: expected at least {rows} rows (samples + horizon), got {W.shape[0]}")
    return W[:rows]


def simulate(plant, controller, reference, samples: int, preview: bool = True, progress=None, label: str = "run",
             timing: bool = False, divergence: float | None = None) -> SimulationLog:
    """Run the closed loop for ``samples`` samples.

    Parameters
    ----------
    plant : a plant of :mod:`controllers.engine.plants`
    controller : a controller of :mod:`controllers.engine.control`
        ``controller.horizon`` (N, or 0 for a controller of the current setpoint) decides the
        reference it gets.
    reference : callable ``k -> w(k)`` (ny,), or array_like (samples + N, ny)
        Setpoint at sample ``k``.
    samples : int
        Number of samples ``k = 0 .. samples-1``.
    preview : bool, optional
        Give a controller with a horizon the reference over it, ``w(k+1..k+N)`` (default);
        otherwise the current setpoint ``w(k)`` held over the horizon.
    progress : callable ``str -> None``, optional
        Receives a progress line about every 10 % once the run has taken a few seconds.
    label : str
        Names the run in the progress lines.
    timing : bool
        Measure the time of every ``controller.step`` (``log.step_time``, s).
    divergence : float, optional
        Stop the run when a measurement is not finite or exceeds this magnitude; the rest of
        the log is NaN (a loop that has gone unstable).

    Returns
    -------
    SimulationLog
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise SimulationError(f"samples: expected an integer >= 1, got {samples!r}")
    N = int(controller.horizon)
    W = reference_table(reference, samples + N)
    report = Progress(progress, label, samples)
    ys, us, dus, xs, costs, states, times = [], [], [], [], [], [], []
    applied = None
    stopped = samples
    for k in range(samples):
        y = plant.step(applied)
        if divergence is not None and (not np.all(np.isfinite(y)) or np.max(np.abs(y)) > divergence):
            stopped = k
            break
        w = W[k + 1: k + 1 + N] if (N and preview) else W[k]
        t0 = time.perf_counter() if timing else 0.0
        try:
            u = controller.step(y, w)
        except GpcgenError as exc:
            raise StepFailure(label, k, exc) from exc
        if timing:
            times.append(time.perf_counter() - t0)
        info = controller.info()
        ys.append(np.array(y, dtype=float))
        us.append(np.array(u, dtype=float))
        dus.append(np.array(info["du"], dtype=float))
        xs.append(np.array(info["xhat"], dtype=float))
        costs.append(info["cost"])
        states.append(plant.state)
        applied = u
        report(k)
    log = _log(plant, W, samples, ys, us, dus, xs, costs, states, times if timing else None)
    if stopped < samples:
        log = _diverged(log, stopped)
    return log


def _stack(rows, n: int, width: int) -> np.ndarray:
    return np.array(rows, dtype=float).reshape(n, width) if n else np.zeros((0, width))


def _log(plant, W, samples, ys, us, dus, xs, costs, states, times) -> SimulationLog:
    n = len(ys)
    nu = us[0].size if n else plant.nu
    nxh = xs[0].size if n else 0
    nx = states[0].size if n else 0
    pad = samples - n
    cols = {"y": _stack(ys, n, plant.ny), "u": _stack(us, n, nu), "du": _stack(dus, n, nu),
            "xhat": _stack(xs, n, nxh), "x": _stack(states, n, nx)}
    if pad:
        cols = {k: np.vstack([v, np.full((pad, v.shape[1]), np.nan)]) for k, v in cols.items()}
    cost = np.concatenate([np.array(costs, dtype=float), np.full(pad, np.nan)])
    step_time = None if times is None else np.concatenate([np.array(times, dtype=float), np.full(pad, np.nan)])
    return SimulationLog(t=np.arange(samples) * plant.Ts, w=W[:samples].copy(), y=cols["y"], u=cols["u"],
                         du=cols["du"], xhat=cols["xhat"], cost=cost, x=cols["x"], step_time=step_time)


def _diverged(log: SimulationLog, k: int) -> SimulationLog:
    """The log with every signal from sample ``k`` on set to NaN (the run stopped there)."""
    def cut(a):
        if a is None:
            return None
        a = np.array(a, dtype=float)
        a[k:] = math.nan
        return a

    return SimulationLog(t=log.t, w=log.w, y=cut(log.y), u=cut(log.u), du=cut(log.du), xhat=cut(log.xhat),
                         cost=cut(log.cost), x=cut(log.x), step_time=cut(log.step_time))
