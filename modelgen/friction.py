"""Drive friction: the robot file's keys, the joint-side coefficients, the plant's and the model's forms.

A drive's table may give viscous and Coulomb friction at the motor shaft and at the driven joint
(``docs/robot-format.md`` section 2, ``docs/conventions.md`` section 3). Both act on the arm's
proximal angle ``theta_p`` (the joint the drive moves): with the joint speed ``w = theta_p'``
(rad/s) and the motor speed ``ratio * w``, the friction torque at the joint is

``tau_f = -(b w + c sgn(w))``,  ``b = b_joint + ratio^2 b_motor``,  ``c = c_joint + ratio c_motor``

(Nm; ``b`` in Nm s/rad, ``c`` in Nm). The motor's friction is reflected through the gear as the
rotor inertia is, by the ratio alone: the efficiency acts on the motor's electromagnetic torque
(``docs/conventions.md`` section 5), and the friction is what the shaft's motion costs, like its
inertia. The generalised force of the friction torques is ``F_f = R^T T tau_f`` (paper 001, eq 9,
with ``tau_f`` beside the drive torques).

Two forms of the sign:

* **the plant** (``plant_step``, ``plant_step_drives``: the robot's physics) uses ``sgn(w)`` itself,
  0 at ``w = 0`` (:func:`generalised_force` with ``smooth=False``);
* **the model** (``forward_dynamics``, ``state_function``, ``exact_linearization``, the global
  model), which the controllers linearise and discretise, uses the smooth ``tanh(w / v_s)`` with the
  drive's ``coulomb_smoothing`` ``v_s`` (rad/s at the joint): it is within 0.5 % of the sign for
  ``|w| > 3 v_s`` and has the finite slope ``c / v_s`` at rest instead of the jump.

The smooth form keeps the exact linearisation ``f(X) = A_c(X) X`` exact (paper 001, eqs 13-20):
``tau_f = -(b + c phi(w)) w`` with ``phi(w) = tanh(w / v_s) / w``, an even function, finite at
``w = 0`` (its limit ``1 / v_s``), so the friction's part of ``A22`` is the matrix
``Mr^-1 D(X)``, ``D = -R^T T diag(b + c phi(w)) T^T R`` (:func:`damping_matrix`), with
``D x' = F_f`` exactly. ``phi`` is evaluated as ``tanh(z) / (z v_s)`` with ``z = w / v_s``, and by
its Taylor series ``(1 - z^2/3 + 2 z^4/15) / v_s`` for ``|z| <`` :data:`SERIES_BELOW`, where the
series' first omitted term, ``17 z^6 / 315 < 6e-20``, is far below the rounding of either branch;
so no branch divides by zero, and the two agree to rounding where they meet.

With every coefficient zero (the default) the model's expressions, and hence its generated code,
are exactly those of a robot without friction: :func:`has_friction` is false and nothing is added.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

__all__ = ["KEYS", "DEFAULT_SMOOTHING", "SERIES_BELOW", "read_friction", "joint_coefficients",
           "has_friction", "without_friction", "smooth_ratio", "joint_torque", "damping_matrix",
           "generalised_force"]

#: The friction keys of a drive table, with their units (``docs/robot-format.md`` section 2).
KEYS = {
    "motor_viscous_friction": "Nm s/rad at the motor shaft",
    "motor_coulomb_friction": "Nm at the motor shaft",
    "joint_viscous_friction": "Nm s/rad at the driven joint",
    "joint_coulomb_friction": "Nm at the driven joint",
    "coulomb_smoothing": "rad/s at the driven joint",
}
#: Default ``coulomb_smoothing`` ``v_s`` (rad/s at the joint) of the model's ``tanh(w / v_s)``.
DEFAULT_SMOOTHING = 0.01
#: ``|w / v_s|`` below which ``phi`` is its Taylor series (see the module docstring).
SERIES_BELOW = 1e-3


def read_friction(t) -> dict:
    """The friction keys of one drive table, checked: coefficients ``>= 0``, ``coulomb_smoothing > 0``.

    Parameters
    ----------
    t : modelgen.tomltable.TomlTable
        The ``[drives.<key>]`` table (its keys declared by the caller, :data:`KEYS` among the optional ones).

    Returns
    -------
    dict of str to float
        The fields of :class:`modelgen.description.Drive` by name; a missing key gives 0 (and
        :data:`DEFAULT_SMOOTHING` for the smoothing). A wrong type or sign is refused by the table in
        one line naming the key.
    """
    out = {name: t.number(name, default=0.0, nonnegative=True) for name in KEYS if name != "coulomb_smoothing"}
    out["coulomb_smoothing"] = t.number("coulomb_smoothing", default=DEFAULT_SMOOTHING, positive=True)
    return out


def joint_coefficients(drive) -> tuple[float, float, float]:
    """``(b, c, v_s)`` of a drive at its joint: Nm s/rad, Nm, rad/s (module docstring)."""
    ratio = drive.gear_ratio
    b = drive.joint_viscous_friction + ratio**2 * drive.motor_viscous_friction
    c = drive.joint_coulomb_friction + ratio * drive.motor_coulomb_friction
    return b, c, drive.coulomb_smoothing


def has_friction(desc) -> bool:
    """True when a driven arm's drive has a non-zero friction coefficient."""
    return any(getattr(j.drive, name) != 0.0 for j in desc.driven_joints for name in KEYS
               if name != "coulomb_smoothing")


def without_friction(desc):
    """A copy of a description with every drive's friction coefficients zero (the smoothing kept)."""
    zero = {name: 0.0 for name in KEYS if name != "coulomb_smoothing"}
    drives = {key: dataclasses.replace(d, **zero) for key, d in desc.drives.items()}
    arms = tuple(arm if arm.drive is None else dataclasses.replace(arm, drive=dataclasses.replace(arm.drive, **zero))
                 for arm in desc.arms)
    return dataclasses.replace(desc, arms=arms, drives=drives)


def smooth_ratio(w, v_s):
    """``phi(w) = tanh(w / v_s) / w`` (1 / (rad/s)), finite and even, ``1 / v_s`` at ``w = 0`` (SX)."""
    z = w / v_s
    series = (1 - z**2 / 3 + 2 * z**4 / 15) / v_s
    return ca.if_else(ca.fabs(z) < SERIES_BELOW, series, ca.tanh(z) / (z * v_s))


def joint_torque(desc, w, smooth: bool = True) -> np.ndarray:
    """The friction torques ``tau_f`` (m, Nm) of the driven joints at joint speeds ``w`` (m, rad/s), numeric.

    ``smooth``: the model's ``tanh(w / v_s)`` (True) or the plant's ``sgn(w)`` (False).
    """
    w = np.asarray(w, dtype=float).ravel()
    coeff = np.array([joint_coefficients(j.drive) for j in desc.driven_joints], dtype=float).reshape(-1, 3)
    b, c, v_s = coeff.T
    shape = np.tanh(w / v_s) if smooth else np.sign(w)
    return -(b * w + c * shape)


def _columns(desc):
    """``b, c, v_s`` of the driven joints as columns (m x 1; DM, or SX with a symbolic gear ratio)."""
    coeff = [joint_coefficients(j.drive) for j in desc.driven_joints]
    return [ca.vertcat(*[x[k] for x in coeff]) for k in range(3)]


def damping_matrix(desc, RtT, xd):
    """``D(X) = -R^T T diag(b + c phi(w)) T^T R`` (i x i, SX) with ``D x' = F_f``, the smooth form.

    Parameters
    ----------
    desc : RobotDescription
    RtT : casadi.SX
        The input map ``R^T T`` (i x m) at the pose.
    xd : casadi.SX
        The platform velocity (i); the joint speeds are ``w = T^T R x' = (R^T T)^T x'``.
    """
    b, c, v_s = _columns(desc)
    w = RtT.T @ xd
    gain = ca.vertcat(*[b[k] + c[k] * smooth_ratio(w[k], v_s[k]) for k in range(w.numel())])
    return -RtT @ ca.diag(gain) @ RtT.T


def generalised_force(desc, RtT, xd, smooth: bool):
    """``F_f = R^T T tau_f`` (i, SX): the generalised force of the friction torques.

    ``smooth=True`` gives ``D(X) x'`` of :func:`damping_matrix` (the model), ``False`` the plant's
    ``-R^T T (b w + c sgn(w))``.
    """
    if smooth:
        return damping_matrix(desc, RtT, xd) @ xd
    b, c, _ = _columns(desc)
    w = RtT.T @ xd
    return -RtT @ (b * w + c * ca.sign(w))
