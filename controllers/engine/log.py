"""The one log type of a closed-loop run: :class:`SimulationLog`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SimulationLog"]


@dataclass(frozen=True)
class SimulationLog:
    """One closed-loop run, row ``k`` for sample ``k`` (``t = k Ts``).

    Attributes
    ----------
    t : ndarray (n,)            time (s)
    w : ndarray (n, ny)         setpoint at sample k
    y : ndarray (n, ny)         measured output y(k) (with disturbance and noise)
    u : ndarray (n, nu)         input applied from k to k+1
    du : ndarray (n, nu)        u(k) - u(k-1), u(-1) = 0 (the increment itself for the incremental GPC)
    xhat : ndarray (n, nxh)     the estimate the controller used at k (no columns for a controller without one)
    cost : ndarray (n,)         optimal criterion value at k (NaN where the controller has none)
    x : ndarray (n, nx) or None the plant's true state at k (never seen by the controller)
    step_time : ndarray (n,) or None
        Seconds the controller's step took at k (measured only when asked for).
    """

    t: np.ndarray
    w: np.ndarray
    y: np.ndarray
    u: np.ndarray
    du: np.ndarray
    xhat: np.ndarray
    cost: np.ndarray
    x: np.ndarray | None = None
    step_time: np.ndarray | None = None

    @property
    def samples(self) -> int:
        return int(self.t.size)

    def columns(self) -> list[str]:
        """CSV column names: ``t, w0.., y0.., u0.., du0.., xhat0..``."""
        names = ["t"]
        for label, arr in (("w", self.w), ("y", self.y), ("u", self.u), ("du", self.du), ("xhat", self.xhat)):
            names += [f"{label}{i}" for i in range(arr.shape[1])]
        return names

    def table(self) -> np.ndarray:
        """The log as one (n, columns) array in :meth:`columns` order."""
        return np.hstack([self.t[:, None], self.w, self.y, self.u, self.du, self.xhat])

    def write_csv(self, path):
        """Write :meth:`columns` / :meth:`table` with :func:`controllers.engine.output.write_csv`; returns the path."""
        from controllers.engine.output import write_csv

        return write_csv(path, self.columns(), self.table())
