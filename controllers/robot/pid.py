"""Decentralised PID/PSD control of the drives: one discrete PID per drive on its joint angle.

The paper's baseline (paper 001, section 3, "setSISO"): every drive is a single-input single-output
loop from its terminal voltage to its joint angle; the joint references come from the inverse
kinematics of the platform reference, and the coupling through the closed chain is a disturbance
to each loop. Nothing of the robot model is used in the control law itself.

Discrete law (PSD, backward differences, sample ``Ts``), per drive, error ``e = theta_ref - theta``::

    P(k) = Kp e(k)
    I(k) = I(k-1) + Ki Ts e(k)                            (frozen while the output saturates
                                                          and e pushes further into the limit)
    D(k) = Tf / (Tf + Ts) D(k-1) + Kd / (Tf + Ts) (e(k) - e(k-1))     (first-order filter Tf)
    v(k) = sat(P + I + D, -v_max, v_max)

Anti-windup by conditional integration (the integrator is not updated in a sample where the
unsaturated output exceeds the limit and the error has the sign that drives it further out).
The derivative acts on the error, with the first filter value zero (no derivative kick at
``k = 0``).

Tuning rule (:func:`tune_drive_pid`): per drive the loop is modelled as a rigid joint with the
armature inductance neglected,

``J theta'' + b theta' = K v``,  ``K = ratio eta k_t / R_a``,  ``b = ratio^2 eta k_t k_e / R_a``,

with ``J`` the drive's entry of the joint-space inertia at the home pose (the diagonal of
``J_q = P^T Mr P``, ``P = (T^T R)^+``: the reduced mass matrix ``Mr`` seen from the joint
velocities ``theta' = T^T R x'``, paper 001 eqs 3-7). The PID is placed so that the closed loop
has a triple pole at ``-w0``: ``J s^3 + (b + K Kd) s^2 + K Kp s + K Ki = J (s + w0)^3``, i.e.

``Kp = 3 J w0^2 / K``,  ``Ki = J w0^3 / K``,  ``Kd = (3 J w0 - b) / K``,

and the derivative filter ``Tf = (Kd / Kp) / n_filter``. ``w0`` (rad/s) is the one setting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.numerics.arrays import real_array
from modelgen.errors import GpcgenError

__all__ = ["PIDError", "PIDGains", "DecentralisedPID", "tune_drive_pid", "joint_inertia"]


class PIDError(GpcgenError, ValueError):
    """A PID argument that cannot be used; the message names it, the expected and the actual."""


def _vector(name: str, value, n: int, positive: bool = False, nonnegative: bool = False) -> np.ndarray:
    # the checks have the shape of trajectory._number's, per drive: each module names its own error
    raw = real_array(name, value, PIDError)
    arr = np.broadcast_to(raw, (n,)).copy() if raw.ndim == 0 else raw.ravel()
    if arr.shape != (n,):
        raise PIDError(f"{name}: expected {n} values (one per drive), got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise PIDError(f"{name}: expected finite numbers, got {arr.tolist()}")
    if positive and not np.all(arr > 0):
        raise PIDError(f"{name}: expected positive numbers, got {arr.tolist()}")
    if nonnegative and not np.all(arr >= 0):
        raise PIDError(f"{name}: expected numbers >= 0, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class PIDGains:
    """Gains of the m drive loops (each an array of m entries).

    Attributes
    ----------
    Kp : ndarray (m,)
        Proportional gain (V/rad).
    Ki : ndarray (m,)
        Integral gain (V/(rad s)).
    Kd : ndarray (m,)
        Derivative gain (V s/rad).
    Tf : ndarray (m,)
        Derivative filter time constant (s), positive.
    limit : ndarray (m,)
        Output limit (V), positive: ``|v| <= limit``.
    """

    Kp: np.ndarray
    Ki: np.ndarray
    Kd: np.ndarray
    Tf: np.ndarray
    limit: np.ndarray

    @classmethod
    def make(cls, m: int, *, Kp, Ki, Kd, Tf, limit) -> "PIDGains":
        """Checked gains for ``m`` drives (scalars are repeated)."""
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
            raise PIDError(f"m: expected a positive number of drives, got {m!r}")
        return cls(Kp=_vector("Kp", Kp, m, nonnegative=True), Ki=_vector("Ki", Ki, m, nonnegative=True),
                   Kd=_vector("Kd", Kd, m, nonnegative=True), Tf=_vector("Tf", Tf, m, positive=True),
                   limit=_vector("limit", limit, m, positive=True))

    @property
    def m(self) -> int:
        return self.Kp.shape[0]


def joint_inertia(robot, x) -> np.ndarray:
    """Per-drive inertia (kg m^2, at the joint) at pose ``x``: ``diag(P^T Mr P)``, ``P = (T^T R)^+``.

    ``Mr = R^T M R`` is the reduced mass matrix (paper 001, eq 7) and ``T^T R`` maps the platform
    velocity to the driven joints' velocities, so ``P^T Mr P`` is the kinetic-energy matrix of the
    joint velocities consistent with the closed chain.
    """
    x = np.asarray(x, dtype=float)
    s = np.array(robot.inverse_kinematics(x)).ravel()
    M = np.array(robot.mass_matrix(s))
    R = np.array(robot.null_space(x))
    idx = list(robot.description.driven_joint_indices)
    J = R[idx, :]                              # T^T R: driven proximal angles (m x i)
    P = np.linalg.pinv(J)
    Jq = P.T @ (R.T @ M @ R) @ P
    return np.diag(Jq).copy()


def tune_drive_pid(robot, w0: float, n_filter: float = 10.0, limit=None) -> PIDGains:
    """Gains by the triple-pole rule of the module docstring, at the robot's home pose.

    Parameters
    ----------
    robot : modelgen.model.RobotModel
        The controller's model of the robot (its drives' datasheet values and its inertia).
    w0 : float
        Closed-loop pole (rad/s), positive.
    n_filter : float
        Derivative filter: ``Tf = Td / n_filter`` with ``Td = Kd / Kp``.
    limit : float or array_like, optional
        Output limit (V); default the drives' ``max_voltage``.

    Raises
    ------
    PIDError
        A bad ``w0`` or ``n_filter``, or ``w0`` so low that ``Kd`` would be negative.
    """
    if isinstance(w0, bool) or not isinstance(w0, (int, float)) or not math.isfinite(w0) or not w0 > 0:
        raise PIDError(f"w0: expected a positive pole in rad/s, got {w0!r}")
    if isinstance(n_filter, bool) or not isinstance(n_filter, (int, float)) or not n_filter > 0:
        raise PIDError(f"n_filter: expected a positive number, got {n_filter!r}")
    drives = [j.drive for j in robot.description.driven_joints]
    J = joint_inertia(robot, robot.home)
    K = np.array([d.gear_ratio * d.efficiency * d.torque_constant / d.resistance for d in drives])
    b = np.array([d.gear_ratio**2 * d.efficiency * d.torque_constant * d.speed_constant / d.resistance
                  for d in drives])
    Kp = 3.0 * J * w0**2 / K
    Ki = J * w0**3 / K
    Kd = (3.0 * J * w0 - b) / K
    if np.any(Kd < 0):
        raise PIDError(f"w0: expected a pole above b / (3 J) = {float(np.max(b / (3 * J))):.4g} rad/s "
                       f"(the back-EMF damping alone is faster), got {w0:g}")
    Tf = np.maximum(Kd / Kp / n_filter, 1e-9)
    if limit is None:
        limit = [d.max_voltage for d in drives]
        if any(v is None for v in limit):
            raise PIDError("limit: the robot file gives no max_voltage for every drive; pass limit")
    return PIDGains.make(len(drives), Kp=Kp, Ki=Ki, Kd=Kd, Tf=Tf, limit=limit)


class DecentralisedPID:
    """m independent discrete PID loops (module docstring); ``step(theta_ref, theta) -> v``.

    Parameters
    ----------
    gains : PIDGains
    Ts : float
        Sampling period (s), positive.
    """

    def __init__(self, gains: PIDGains, Ts: float):
        if not isinstance(gains, PIDGains):
            raise PIDError(f"gains: expected a PIDGains, got {type(gains).__name__}")
        if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not math.isfinite(Ts) or not Ts > 0:
            raise PIDError(f"Ts: expected a positive sampling period, got {Ts!r}")
        self.gains, self.Ts = gains, float(Ts)
        self.reset()

    def reset(self) -> None:
        """Zero the integrators and the derivative filters."""
        m = self.gains.m
        self.integral = np.zeros(m)
        self.derivative = np.zeros(m)
        self.e_prev = None
        self.saturated = np.zeros(m, dtype=bool)

    def step(self, theta_ref, theta) -> np.ndarray:
        """One sample: the drive voltages ``v(k)`` (m,) from the joint references and angles (rad)."""
        g, Ts = self.gains, self.Ts
        r = _vector("theta_ref", theta_ref, g.m)
        y = _vector("theta", theta, g.m)
        e = r - y
        if self.e_prev is None:
            de = np.zeros(g.m)
        else:
            de = e - self.e_prev
        D = (g.Tf * self.derivative + g.Kd * de) / (g.Tf + Ts)
        I_new = self.integral + g.Ki * Ts * e
        raw = g.Kp * e + I_new + D
        winding = ((raw > g.limit) & (e > 0)) | ((raw < -g.limit) & (e < 0))
        I = np.where(winding, self.integral, I_new)
        raw = g.Kp * e + I + D
        v = np.clip(raw, -g.limit, g.limit)
        self.integral, self.derivative, self.e_prev = I, D, e
        self.saturated = np.abs(raw) > g.limit
        return v
