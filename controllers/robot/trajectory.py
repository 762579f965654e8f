"""Reference trajectories of the platform: an S-shaped path with quintic time scaling, and preview.

The experiment of paper 001 (section 4, Fig 7) moves the platform of the redundant robot along an
"S-shaped" trajectory. :class:`SCurve` is that path in the robot's plane:

``p(sigma) = c + [a (2 sigma - 1), b sin(2 pi sigma)]``,  ``sigma in [0, 1]``,

from ``c - [a, 0]`` through ``c`` to ``c + [a, 0]`` (one full sine period across, an "S" lying on its
side), with the orientation ``phi`` held at a constant value. The path parameter follows the quintic
time scaling

``sigma(t) = 10 tau^3 - 15 tau^4 + 6 tau^5``,  ``tau = (t - t_start) / duration`` clipped to [0, 1],

so velocity and acceleration are zero at both ends; before ``t_start`` the platform waits at the
start pose and after the end it holds the end pose.

:meth:`SCurve.sample` returns the reference for ``samples`` samples plus the prediction horizon
(preview: GPC sees ``w(k+1..k+N)``). :meth:`SCurve.check` refuses a path that leaves the workspace
or passes a singular pose (:meth:`modelgen.model.RobotModel.check_pose`) with the first bad time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from modelgen.errors import GpcgenError

__all__ = ["TrajectoryError", "SCurve", "quintic"]


class TrajectoryError(GpcgenError, ValueError):
    """A trajectory that cannot be used: bad parameters, or a pose the robot cannot take."""


def quintic(tau):
    """Quintic time scaling ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` and its first two derivatives.

    Parameters
    ----------
    tau : array_like
        Normalised time, clipped to [0, 1].

    Returns
    -------
    s, ds, dds : ndarray
        ``s``, ``ds/dtau`` and ``d^2 s / dtau^2`` (zero derivatives at both ends).
    """
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    s = t**3 * (10.0 - 15.0 * t + 6.0 * t**2)
    ds = 30.0 * t**2 * (1.0 - t) ** 2
    dds = 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t)
    return s, ds, dds


def _number(name: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TrajectoryError(f"{name}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise TrajectoryError(f"{name}: expected a finite number, got {value}")
    if positive and not value > 0:
        raise TrajectoryError(f"{name}: expected a positive number, got {value:g}")
    return value


@dataclass(frozen=True)
class SCurve:
    """S-shaped platform path with quintic time scaling (see the module docstring).

    Attributes
    ----------
    center : tuple of float
        ``c`` (m), the middle of the path.
    half_width : float
        ``a`` (m), half the extent along x (positive).
    amplitude : float
        ``b`` (m), the sine's amplitude along y (either sign).
    phi : float or None
        Constant orientation (rad) for a 3-DOF platform; None for a 2-DOF (point) platform.
    t_start : float
        Time (s) at which the motion starts (>= 0).
    duration : float
        Duration (s) of the motion (positive).
    """

    center: tuple
    half_width: float
    amplitude: float
    phi: float | None
    t_start: float
    duration: float

    def __post_init__(self):
        c = self.center
        if not isinstance(c, (tuple, list)) or len(c) != 2:
            raise TrajectoryError(f"center: expected two numbers (m), got {c!r}")
        object.__setattr__(self, "center", (_number("center[0]", c[0]), _number("center[1]", c[1])))
        object.__setattr__(self, "half_width", _number("half_width", self.half_width, positive=True))
        object.__setattr__(self, "amplitude", _number("amplitude", self.amplitude))
        if self.phi is not None:
            object.__setattr__(self, "phi", _number("phi", self.phi))
        object.__setattr__(self, "duration", _number("duration", self.duration, positive=True))
        t0 = _number("t_start", self.t_start)
        if t0 < 0:
            raise TrajectoryError(f"t_start: expected a time >= 0 s, got {t0:g}")
        object.__setattr__(self, "t_start", t0)

    @property
    def dof(self) -> int:
        """Pose size: 2 (x, y) or 3 (x, y, phi)."""
        return 2 if self.phi is None else 3

    @property
    def t_end(self) -> float:
        """Time (s) at which the platform arrives at the end pose."""
        return self.t_start + self.duration

    def _path(self, sigma):
        a, b = self.half_width, self.amplitude
        sigma = np.asarray(sigma, dtype=float)
        px = self.center[0] + a * (2.0 * sigma - 1.0)
        py = self.center[1] + b * np.sin(2.0 * math.pi * sigma)
        dpx = np.full_like(sigma, 2.0 * a)
        dpy = 2.0 * math.pi * b * np.cos(2.0 * math.pi * sigma)
        ddpy = -((2.0 * math.pi) ** 2) * b * np.sin(2.0 * math.pi * sigma)
        return (px, py), (dpx, dpy), (np.zeros_like(sigma), ddpy)

    def evaluate(self, t):
        """Pose, velocity and acceleration at times ``t``.

        Parameters
        ----------
        t : array_like, shape (n,)
            Times (s).

        Returns
        -------
        pose, velocity, acceleration : ndarray, shape (n, dof)
            In m, m/s, m/s^2 (and rad, rad/s, rad/s^2 for ``phi``, constant so zero rates).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = (t - self.t_start) / self.duration
        s, ds, dds = quintic(tau)
        inside = (tau > 0) & (tau < 1)
        sd = np.where(inside, ds / self.duration, 0.0)
        sdd = np.where(inside, dds / self.duration**2, 0.0)
        (px, py), (dpx, dpy), (ddpx, ddpy) = self._path(s)
        pose = [px, py]
        vel = [dpx * sd, dpy * sd]
        acc = [ddpx * sd**2 + dpx * sdd, ddpy * sd**2 + dpy * sdd]
        if self.phi is not None:
            pose.append(np.full_like(t, self.phi))
            vel.append(np.zeros_like(t))
            acc.append(np.zeros_like(t))
        return np.stack(pose, axis=1), np.stack(vel, axis=1), np.stack(acc, axis=1)

    def pose(self, t) -> np.ndarray:
        """Pose at times ``t`` (n, dof)."""
        return self.evaluate(t)[0]

    def path_length(self, points: int = 20001) -> float:
        """Length (m) of the path in the plane, by the trapezoidal rule on ``|dp/dsigma|``."""
        sigma = np.linspace(0.0, 1.0, points)
        _, (dpx, dpy), _ = self._path(sigma)
        speed = np.hypot(dpx, dpy)
        return float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(sigma)))

    def sample(self, Ts: float, samples: int, horizon: int = 0) -> np.ndarray:
        """The reference ``w(k) = pose(k Ts)`` for ``k = 0 .. samples + horizon - 1``.

        Row ``k`` is the setpoint of sample ``k``; with preview, GPC at sample ``k`` reads rows
        ``k+1 .. k+N``, so ``horizon = N`` rows are added past the last sample.

        Returns
        -------
        ndarray, shape (samples + horizon, dof)
        """
        Ts = _number("Ts", Ts, positive=True)
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
            raise TrajectoryError(f"samples: expected a positive integer, got {samples!r}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 0:
            raise TrajectoryError(f"horizon: expected an integer >= 0, got {horizon!r}")
        return self.pose(np.arange(samples + horizon) * Ts)

    def check(self, model, Ts: float, samples: int, horizon: int = 0) -> np.ndarray:
        """Check every sampled pose against ``model``; return the sampled reference.

        Raises
        ------
        TrajectoryError
            The first sample whose pose the robot cannot take (out of reach or singular), with its
            time and the reason from :meth:`modelgen.model.RobotModel.check_pose`.
        """
        from modelgen.model import PoseError

        if model.dof != self.dof:
            raise TrajectoryError(f"phi: the robot {model.name} has {model.dof} DOF, the path "
                                  f"{self.dof} coordinates (give phi for a 3-DOF platform only)")
        W = self.sample(Ts, samples, horizon)
        for k, x in enumerate(W):
            try:
                model.check_pose(x)
            except PoseError as exc:
                raise TrajectoryError(
                    f"trajectory leaves the workspace of {model.name} at t = {k * Ts:.6g} s "
                    f"(sample {k}): {exc}") from None
        return W
