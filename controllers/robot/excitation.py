"""The excitation trajectory of identification: a periodic finite Fourier series of the platform pose.

Per pose coordinate ``j`` (x, y[, phi]), with the fundamental ``w_f = 2 pi / period`` and ``L`` harmonics,

``x_j(t) = c_j + sum_l [ a_jl sin(l w_f t) + b_jl (cos(l w_f t) - 1) ]``,  ``l = 1 .. L``,

so that ``x(0) = c`` (the robot's home pose), and with ``sum_l l a_jl = 0`` and ``sum_l l^2 b_jl = 0``
(:func:`rest_projection`) the platform is at rest with zero acceleration at ``t = 0`` and at every
multiple of the period: the closed loop starts from rest at home without a jump in the reference.

The coefficients are chosen (:func:`design_excitation`) to make the base regressor well conditioned:
the cost is the 2-norm condition number of ``W_b``, the base regressor (``modelgen.base_parameters``)
stacked at :data:`DESIGN_POINTS` points of one period, its columns scaled to unit norm (so that the
number does not depend on the parameters' units). The search is bounded and seeded:

1. :data:`RANDOM_CANDIDATES` coefficient sets drawn uniformly with ``|a_jl|, |b_jl| <= r_j / l``
   (``r_j`` the box half-width of :data:`BOX`), projected to rest at ``t = 0``;
2. each is scaled by one factor ``s`` to the largest size that meets the limits below (the box and the
   speed limit by their ratios, the drives and the poses by bisection below that); the best
   feasible one starts a (1+1) evolution strategy of :data:`REFINE_STEPS` steps (Gaussian steps in the
   coefficients, the step grown by 1.5 on success and shrunk by 0.9 on failure), each candidate
   projected, clipped to the bounds and scaled the same way.

The limits, checked at :data:`CHECK_POINTS` points of one period (the box and the speed limit with
the factor ``cos(pi L / CHECK_POINTS)``, room for a trigonometric polynomial of degree ``L`` to rise
between its samples; ``tests/test_excitation.py`` checks the limits at 1001 points):

* the pose within the box ``|x_j - c_j| <= r_j`` and reachable and non-singular
  (:meth:`modelgen.model.RobotModel.check_pose`);
* the platform speed ``|x_j'| <= VELOCITY_LIMIT[j]`` (m/s, m/s, rad/s);
* the drives: the nominal inverse dynamics ``Y theta_0 = R^T T tau`` of the controllers' robot file,
  with the least-norm torques of a redundant robot (``tau = (R^T T)^+ F``), give currents
  ``i = tau / (ratio eta k_t)`` within :data:`DRIVE_MARGIN` of ``max_current`` and terminal voltages
  ``R_a i + k_e ratio w`` (the inductance's ``L i'`` left out: ``L / R_a`` is 0.1 ms) within
  :data:`DRIVE_MARGIN` of ``max_voltage``, leaving the rest to the closed loop's corrections and the
  plant's mismatch. A drive without ``max_current`` or ``max_voltage`` has no such limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.robot.trajectory import TrajectoryError

__all__ = ["FourierTrajectory", "ExcitationDesign", "design_excitation", "rest_projection", "PERIOD", "HARMONICS",
           "BOX", "VELOCITY_LIMIT", "DRIVE_MARGIN", "DESIGN_POINTS", "CHECK_POINTS", "RANDOM_CANDIDATES",
           "REFINE_STEPS", "DEFAULT_SEED"]

#: Period (s) of the excitation.
PERIOD = 4.0
#: Harmonics of the fundamental ``1 / PERIOD``: the highest is ``HARMONICS / PERIOD`` = 1.25 Hz.
HARMONICS = 5
#: Box half-widths ``r_j`` around the home pose (m, m, rad).
BOX = (0.05, 0.05, 0.15)
#: Platform speed limits (m/s, m/s, rad/s).
VELOCITY_LIMIT = (0.25, 0.25, 0.75)
#: The nominal currents and voltages may use this fraction of the drives' limits.
DRIVE_MARGIN = 0.5
#: Points of one period at which the condition number is evaluated.
DESIGN_POINTS = 200
#: Points of one period at which the limits are checked.
CHECK_POINTS = 400
#: Random coefficient sets of the search's first stage.
RANDOM_CANDIDATES = 60
#: Steps of the (1+1) evolution strategy after it.
REFINE_STEPS = 300
#: Seed of the search.
DEFAULT_SEED = 0


def rest_projection(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients ``(dof, L)`` projected orthogonally onto ``sum_l l a_l = 0``, ``sum_l l^2 b_l = 0`` (rest at 0)."""
    ell = np.arange(1, a.shape[1] + 1, dtype=float)
    a = a - np.outer(a @ ell / (ell @ ell), ell)
    b = b - np.outer(b @ ell**2 / (ell**2 @ ell**2), ell**2)
    return a, b


@dataclass(frozen=True)
class FourierTrajectory:
    """A periodic pose trajectory (module docstring); the interface of :class:`controllers.robot.trajectory.SCurve`.

    Attributes
    ----------
    center : numpy.ndarray
        ``c`` (dof,), m and rad: the pose at ``t = 0`` and at every multiple of the period.
    period : float
        Seconds.
    a, b : numpy.ndarray
        ``(dof, L)`` sine and cosine coefficients (m, rad), at rest at ``t = 0``.
    """

    center: np.ndarray
    period: float
    a: np.ndarray
    b: np.ndarray

    t_start = 0.0

    @property
    def dof(self) -> int:
        return int(np.size(self.center))

    @property
    def t_end(self) -> float:
        """The motion never ends: 0, so that any scenario duration holds it."""
        return 0.0

    def evaluate(self, t):
        """Pose, velocity and acceleration at times ``t`` (n,): three ``(n, dof)`` arrays (m, m/s, m/s^2; rad)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = 2.0 * math.pi / self.period
        ell = np.arange(1, self.a.shape[1] + 1, dtype=float)
        arg = np.outer(t, ell * w)                      # (n, L)
        s, c = np.sin(arg), np.cos(arg)
        pose = self.center + s @ self.a.T + (c - 1.0) @ self.b.T
        vel = (c * (ell * w)) @ self.a.T - (s * (ell * w)) @ self.b.T
        acc = -(s * (ell * w) ** 2) @ self.a.T - (c * (ell * w) ** 2) @ self.b.T
        return pose, vel, acc

    def pose(self, t) -> np.ndarray:
        return self.evaluate(t)[0]

    def path_length(self, points: int = 20001) -> float:
        """Length (m) of one period's path in the plane (trapezoidal rule on the speed)."""
        t = np.linspace(0.0, self.period, points)
        v = self.evaluate(t)[1][:, :2]
        speed = np.hypot(v[:, 0], v[:, 1])
        return float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t)))

    def sample(self, Ts: float, samples: int, horizon: int = 0) -> np.ndarray:
        """``w(k) = pose(k Ts)`` for ``k = 0 .. samples + horizon - 1`` ((samples + horizon, dof))."""
        return self.pose(np.arange(samples + horizon) * Ts)

    def check(self, model, Ts: float, samples: int, horizon: int = 0) -> np.ndarray:
        """The sampled reference, every pose checked against ``model`` (one period's worth: it repeats).

        Raises
        ------
        TrajectoryError
            The first sample whose pose the robot cannot take, with its time and the reason.
        """
        from modelgen.model import PoseError

        if model.dof != self.dof:
            raise TrajectoryError(f"the robot {model.name} has {model.dof} DOF, the excitation {self.dof}")
        W = self.sample(Ts, samples, horizon)
        for k in range(min(W.shape[0], int(math.ceil(self.period / Ts)) + 1)):
            try:
                model.check_pose(W[k])
            except PoseError as exc:
                raise TrajectoryError(f"the excitation leaves the workspace of {model.name} at t = {k * Ts:.6g} s "
                                      f"(sample {k}): {exc}") from None
        return W

    def as_dict(self) -> dict:
        return {"period": self.period, "harmonics": int(self.a.shape[1]), "center": self.center.tolist(),
                "a": self.a.tolist(), "b": self.b.tolist()}


@dataclass(frozen=True)
class ExcitationDesign:
    """The chosen trajectory and how it was chosen.

    Attributes
    ----------
    trajectory : FourierTrajectory
    condition : float
        Condition number of the column-scaled stacked base regressor over one period.
    feasible : int
        Candidates that met the limits (of ``evaluated``).
    evaluated : int
    seed : int
    peaks : dict
        The largest ``|x_j - c_j|``, ``|x_j'|``, current fraction and voltage fraction of the limits.
    """

    trajectory: FourierTrajectory
    condition: float
    feasible: int
    evaluated: int
    seed: int
    peaks: dict

    def lines(self) -> list[str]:
        """Two lines for the command line: the condition number and what the limits allow."""
        p = self.peaks
        return [f"excitation: Fourier series, period {self.trajectory.period:g} s, {self.trajectory.a.shape[1]} "
                f"harmonics, seed {self.seed}; condition number of the column-scaled base regressor "
                f"{self.condition:.4g} ({self.feasible} of {self.evaluated} candidates within the limits)",
                f"  peaks: excursion {', '.join(f'{v:.4g}' for v in p['excursion'])} (box "
                f"{', '.join(f'{v:g}' for v in p['box'])}), speed {', '.join(f'{v:.4g}' for v in p['speed'])} "
                f"(limits {', '.join(f'{v:g}' for v in p['speed_limit'])}), nominal current {p['current']:.3g} "
                f"and voltage {p['voltage']:.3g} of the drives' limits (at most {DRIVE_MARGIN:g})"]


class _Evaluator:
    """The cost and limits of candidate coefficients on one robot model (module docstring)."""

    def __init__(self, model, base, period: float, harmonics: int):
        from modelgen.regressor import parameter_values

        self.model, self.base = model, base
        self.period, self.L = period, harmonics
        i = model.dof
        self.box = np.array(BOX[:i])
        self.vmax = np.array(VELOCITY_LIMIT[:i])
        self.theta = parameter_values(model.description)
        self.Yd = model.regressor.map(DESIGN_POINTS)
        self.Yc = model.regressor.map(CHECK_POINTS)
        self.Rc = model.input_map.map(CHECK_POINTS)
        drives = [j.drive for j in model.description.driven_joints]
        self.per_amp = np.array([d.gear_ratio * d.efficiency * d.torque_constant for d in drives])
        self.Ra = np.array([d.resistance for d in drives])
        self.ke = np.array([d.speed_constant * d.gear_ratio for d in drives])
        self.imax = np.array([d.max_current or np.inf for d in drives])
        self.vlim = np.array([d.max_voltage or np.inf for d in drives])
        self.t_design = np.arange(DESIGN_POINTS) * period / DESIGN_POINTS
        self.t_check = np.arange(CHECK_POINTS) * period / CHECK_POINTS

    def trajectory(self, a, b) -> FourierTrajectory:
        return FourierTrajectory(center=self.model.home.copy(), period=self.period, a=a, b=b)

    def peaks(self, traj: FourierTrajectory, poses: int = CHECK_POINTS) -> dict | None:
        """The limits' fractions (module docstring); None when one of ``poses`` evenly spread poses
        cannot be taken."""
        from modelgen.model import PoseError

        x, xd, xdd = traj.evaluate(self.t_check)
        try:
            for k in range(0, CHECK_POINTS, max(1, CHECK_POINTS // poses)):
                self.model.check_pose(x[k])
        except PoseError:
            return None
        m, i = self.model.n_drives, self.model.dof
        Y = np.asarray(self.Yc(x.T, xd.T, xdd.T)).reshape(i, CHECK_POINTS, -1)
        F = np.einsum("ikp,p->ki", Y, self.theta)
        RtT = np.asarray(self.Rc(x.T)).reshape(i, CHECK_POINTS, m).transpose(1, 0, 2)
        tau = np.einsum("kmi,ki->km", np.linalg.pinv(RtT), F)
        w = np.einsum("kim,ki->km", RtT, xd)
        current = tau / self.per_amp
        voltage = self.Ra * current + self.ke * w
        exc = np.max(np.abs(x - traj.center), axis=0)
        speed = np.max(np.abs(xd), axis=0)
        return {"excursion": exc.tolist(), "box": self.box.tolist(), "speed": speed.tolist(),
                "speed_limit": self.vmax.tolist(),
                "current": float(np.max(np.abs(current) / self.imax)),
                "voltage": float(np.max(np.abs(voltage) / self.vlim)),
                "ok": bool(np.all(exc <= self.box * (1 + 1e-12)) and np.all(speed <= self.vmax * (1 + 1e-12)))}

    def feasible(self, traj, poses: int = 25) -> bool:
        p = self.peaks(traj, poses)
        return p is not None and p["ok"] and p["current"] <= DRIVE_MARGIN and p["voltage"] <= DRIVE_MARGIN

    def scaled(self, a, b) -> FourierTrajectory | None:
        """The candidate scaled by the largest ``s`` that meets the limits: the box and the speed limit by
        their ratios (both scale with ``s``), the drives and the poses by bisection below that (to 1 %)
        when they fail there; None below ``s = 1e-2``."""
        x, xd, _ = self.trajectory(a, b).evaluate(self.t_check)
        exc = np.max(np.abs(x - self.model.home), axis=0)
        speed = np.max(np.abs(xd), axis=0)
        top = float(min(np.min(self.box / np.maximum(exc, 1e-300)), np.min(self.vmax / np.maximum(speed, 1e-300))))
        top *= math.cos(math.pi * self.L / CHECK_POINTS)     # the peak between the checked points
        if self.feasible(self.trajectory(top * a, top * b)):
            return self.trajectory(top * a, top * b)
        lo, hi = 0.0, top
        for _ in range(7):
            mid = 0.5 * (lo + hi)
            if self.feasible(self.trajectory(mid * a, mid * b)):
                lo = mid
            else:
                hi = mid
        return self.trajectory(lo * a, lo * b) if lo >= 1e-2 * top else None

    def condition(self, traj: FourierTrajectory) -> float:
        x, xd, xdd = traj.evaluate(self.t_design)
        i = self.model.dof
        Y = np.asarray(self.Yd(x.T, xd.T, xdd.T)).reshape(i, DESIGN_POINTS, -1).reshape(i * DESIGN_POINTS, -1)
        return scaled_condition(self.base.base_regressor(Y))


def scaled_condition(Wb) -> float:
    """2-norm condition number of ``Wb`` with its columns scaled to unit norm (inf for a zero column).

    From the eigenvalues of the scaled Gram matrix (its square), which are accurate to about
    ``eps cond^2`` relative: a condition number of 1e7 keeps two digits. (The Gram matrix rather than
    an SVD of the tall matrix: the small symmetric eigenproblem takes 0.05 ms where LAPACK's
    threaded QR of the 1000 x 24 stack took 100 ms on the 2-core machine the figures come from.)
    """
    Wb = np.asarray(Wb, dtype=float)
    norms = np.linalg.norm(Wb, axis=0)
    if np.any(norms == 0):
        return math.inf
    ws = Wb / norms
    ev = np.linalg.eigvalsh(ws.T @ ws)      # squared singular values: exact enough below a condition of 1e7
    return float(math.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else math.inf


def design_excitation(model, seed: int = DEFAULT_SEED, period: float = PERIOD, harmonics: int = HARMONICS,
                      candidates: int = RANDOM_CANDIDATES, refine: int = REFINE_STEPS,
                      progress=None) -> ExcitationDesign:
    """Choose the excitation of ``model`` (module docstring): bounded random search, then a (1+1) strategy.

    Parameters
    ----------
    model : modelgen.model.RobotModel
        The controllers' robot (its workspace, drives and nominal parameters).
    seed : int
        Seed of ``numpy.random.default_rng``: the same seed gives the same trajectory.
    period : float
        Seconds.
    harmonics : int
        ``L``.
    candidates, refine : int
        The two stages' sizes.
    progress : callable of str, optional

    Raises
    ------
    TrajectoryError
        No candidate of the first stage meets the limits (a robot whose workspace or drives the
        box cannot fit).
    """
    from modelgen.base_parameters import base_parameters

    ev = _Evaluator(model, base_parameters(model), period, harmonics)
    rng = np.random.default_rng(seed)
    i = model.dof
    bound = np.outer(ev.box, 1.0 / np.arange(1, harmonics + 1))     # |a_jl|, |b_jl| <= r_j / l

    def candidate(z):
        a, b = rest_projection(z[0] * bound, z[1] * bound)
        traj = ev.scaled(a, b)
        return (math.inf, None) if traj is None else (ev.condition(traj), traj)

    best = (math.inf, None, None)
    feasible = 0
    for n in range(candidates):
        z = rng.uniform(-1.0, 1.0, (2, i, harmonics))
        cond, traj = candidate(z)
        feasible += traj is not None
        if cond < best[0]:
            best = (cond, traj, z)
    if best[1] is None:
        raise TrajectoryError(f"no excitation of {candidates} candidates fits {model.name}'s workspace, speed "
                              f"and drive limits (box {BOX[:i]}, speeds {VELOCITY_LIMIT[:i]})")
    if progress is not None:
        progress(f"excitation: best of {candidates} random candidates: condition number {best[0]:.4g}; refining ...")
    step = 0.2
    for n in range(refine):
        z = np.clip(best[2] + step * rng.standard_normal(best[2].shape), -1.0, 1.0)
        cond, traj = candidate(z)
        feasible += traj is not None
        if cond < best[0]:
            best, step = (cond, traj, z), min(step * 1.5, 1.0)
        else:
            step *= 0.9
    cond, traj, _ = best
    if not ev.feasible(traj, CHECK_POINTS):          # every pose of the period, not the search's spread
        raise TrajectoryError(f"the chosen excitation of {model.name} passes a pose it cannot take between the "
                              f"search's checked points; try another seed")
    return ExcitationDesign(trajectory=traj, condition=cond, feasible=feasible, evaluated=candidates + refine,
                            seed=seed, peaks=ev.peaks(traj))
