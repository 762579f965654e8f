"""The regressor of the projected dynamics: ``Y(x, x', x'') theta = R^T T tau`` (docs/conventions.md section 11).

The reduced equations of motion (paper 001, eqs 7-9, with the drives' friction of
:mod:`modelgen.friction`), ``Mr x'' - q(x, x') - R^T g_r - F_f = R^T T tau``, are linear in the
inertial parameters of the bodies once these are written about each body's own frame, and in the
friction coefficients. ``theta`` (:func:`parameters`) holds, in this order:

* per arm ``k`` (from 1), its proximal link ``p`` and its distal link ``d``: the mass ``m_kp``
  (kg), the first moments ``mx_kp``, ``my_kp`` (kg m: the mass times the centre of mass in the
  link's frame) and the inertia about the frame's origin ``Io_kp`` (kg m^2, ``I + m |c|^2``); a
  link's frame has its origin at the link's proximal joint (the base joint, the elbow) and its x axis
  along the link, so the file's ``com`` and ``com_offset`` give ``mx = m com`` and ``my = m com_offset``;
* then, for a driven arm, the reflected rotor inertia ``Jm_k = ratio^2 J_rotor`` (kg m^2 at the
  joint) and the joint-side friction coefficients ``fv_k = b`` (Nm s/rad) and ``fc_k = c`` (Nm);
* last the platform: ``m_platform`` (kg) and, for a rigid platform (dof 3), ``mx_platform``,
  ``my_platform`` (kg m, the centre of mass in the platform frame) and ``Io_platform`` (kg m^2 about
  the platform's pose point ``(x, y)``). A point platform (dof 2) has its mass alone.

Derivation: the same Lagrange equations (:func:`modelgen.lagrange.physical_model`) and projection
(:func:`modelgen.projection.project`) as the model, on bodies whose parameters are SX symbols. A
body with origin ``o``, angle ``a`` and parameters ``(m, mx, my, Io)`` has the kinetic energy
``T = 1/2 m |o'|^2 + o' . (Rot(a) h)' + 1/2 Io a'^2`` (``h = (mx, my)``) and the potential
``V = -g . (m o + Rot(a) h)``, linear in them. The Lagrangian's bodies are masses at a point with an
inertia about it; three of them,

``(m - mx - my, Io - mx - my)`` at ``o``,  ``(mx, 0)`` at ``o + Rot(a) e_x``,  ``(my, 0)`` at ``o + Rot(a) e_y``,

have exactly that Lagrangian (the second and third bodies' ``1/2 mx a'^2``, ``1/2 my a'^2`` of their
offsets cancel against the first body's inertia, their ``1/2 mx |o'|^2``, ``1/2 my |o'|^2`` against
its mass), so the physical model built from them is linear in the symbols and ``Y`` is CasADi's
Jacobian of the left-hand side with respect to ``theta``, in which no symbol remains. A rotor is a
fourth kind of body, an inertia ``Jm_k`` turning with the proximal angle.

The Coulomb column is ``R^T T e_k sgn(w_k)``, the sign of the plant and of measured data; the
model's smooth ``tanh(w / v_s)`` differs from it below a few ``v_s``. For a robot with as many
drives as degrees of freedom, ``tau = (R^T T)^-1 Y theta``; a redundant robot's motion fixes only
the generalised force of its torques, which is why ``Y`` is written for ``R^T T tau``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from modelgen.description import RobotDescription
from modelgen.friction import joint_coefficients
from modelgen.kinematics import PlanarPoint, column
from modelgen.lagrange import physical_model
from modelgen.projection import project

__all__ = ["RegressorParameter", "parameters", "parameter_names", "parameter_values", "regressor"]


@dataclass(frozen=True)
class RegressorParameter:
    """One entry of ``theta``.

    Attributes
    ----------
    name : str
        ``m_1p``, ``mx_1p``, ``my_1p``, ``Io_1p``, ..., ``Jm_1``, ``fv_1``, ``fc_1``, ..., ``m_platform``.
    unit : str
        kg, kg m, kg m^2, Nm s/rad or Nm.
    value : float
        Its value for the robot file.
    meaning : str
        What it is, in words.
    """

    name: str
    unit: str
    value: float
    meaning: str


def _body(tag: str, what: str, mass, com, inertia) -> list[RegressorParameter]:
    """The four parameters of a body from its mass, centre of mass (2, body frame) and inertia about it."""
    cx, cy = com
    return [RegressorParameter(f"m_{tag}", "kg", mass, f"mass of {what}"),
            RegressorParameter(f"mx_{tag}", "kg m", mass * cx, f"first moment of {what} along its frame's x"),
            RegressorParameter(f"my_{tag}", "kg m", mass * cy, f"first moment of {what} along its frame's y"),
            RegressorParameter(f"Io_{tag}", "kg m^2", inertia + mass * (cx * cx + cy * cy),
                               f"inertia of {what} about its frame's origin")]


def parameters(desc: RobotDescription) -> tuple[RegressorParameter, ...]:
    """``theta`` of a robot, in the regressor's column order (module docstring), with the file's values."""
    out: list[RegressorParameter] = []
    for k, arm in enumerate(desc.arms, 1):
        for tag, part, link in (("p", "proximal", arm.proximal), ("d", "distal", arm.distal)):
            out += _body(f"{k}{tag}", f"arm {k}'s {part} link", link.mass, (link.com, link.com_offset),
                            link.inertia)
        if arm.drive is not None:
            b, c, _ = joint_coefficients(arm.drive)
            out += [RegressorParameter(f"Jm_{k}", "kg m^2", arm.drive.gear_ratio ** 2 * arm.drive.rotor_inertia,
                                       f"arm {k}'s rotor inertia reflected to the joint"),
                    RegressorParameter(f"fv_{k}", "Nm s/rad", b, f"viscous friction at arm {k}'s driven joint"),
                    RegressorParameter(f"fc_{k}", "Nm", c, f"Coulomb friction at arm {k}'s driven joint")]
    p = desc.platform
    if desc.dof == 3:
        out += _body("platform", "the platform", p.mass, p.com, p.inertia)
    else:
        out.append(RegressorParameter("m_platform", "kg", p.mass, "mass of the (point) platform"))
    return tuple(out)


def parameter_names(desc: RobotDescription) -> tuple[str, ...]:
    """The names of ``theta``'s entries, in order."""
    return tuple(p.name for p in parameters(desc))


def parameter_values(desc: RobotDescription) -> np.ndarray:
    """``theta`` of the robot file (p,), in the units of :func:`parameters`."""
    return np.array([p.value for p in parameters(desc)], dtype=float)


def _symbolic_bodies(desc: RobotDescription, theta: dict):
    """``bodies(desc, s)`` for :func:`modelgen.lagrange.physical_model`: every body of the robot as
    the point bodies of the module docstring, their masses and inertias the symbols ``theta``."""

    def frame(tag, origin, angle):
        m, mx, my, Io = (theta[f"{q}_{tag}"] for q in ("m", "mx", "my", "Io"))
        return [(m - mx - my, Io - mx - my, origin, angle),
                (mx, 0.0, origin.turned(angle, column([1.0, 0.0])), angle),
                (my, 0.0, origin.turned(angle, column([0.0, 1.0])), angle)]

    def bodies(desc_, s):
        out = []
        for a, arm in enumerate(desc_.arms):
            k, tp, td = a + 1, s[2 * a], s[2 * a + 1]
            base = PlanarPoint(column(arm.base))
            out += frame(f"{k}p", base, tp)
            out += frame(f"{k}d", base.turned(tp, column([arm.proximal.length, 0.0])), td)
            if arm.drive is not None:
                out.append((0.0, theta[f"Jm_{k}"], base, tp))
        x = s[2 * len(desc_.arms):]
        if desc_.dof == 3:
            out += frame("platform", PlanarPoint(x[0:2]), x[2])
        else:
            out.append((theta["m_platform"], 0.0, PlanarPoint(x[0:2]), None))
        return out

    return bodies


def regressor(desc: RobotDescription):
    """The regressor ``Y`` (i x p) of ``Y theta = R^T T tau`` and its arguments.

    Parameters
    ----------
    desc : RobotDescription
        A robot description; its lengths, bases and attachment points may be SX symbols.

    Returns
    -------
    x, xd, xdd : casadi.SX
        The platform pose (m, m[, rad]), velocity and acceleration (i each).
    Y : casadi.SX
        ``i x p``, ``p = len(parameters(desc))``: column ``j`` is the generalised force (N, Nm) per
        unit of ``theta_j``. Free of ``theta``.
    """
    names = parameter_names(desc)
    theta = {name: ca.SX.sym(name) for name in names}
    phys = physical_model(desc, bodies=_symbolic_bodies(desc, theta))
    proj = project(desc, phys)
    x, xd = proj.x, proj.xd
    xdd = ca.SX.sym("xdd", desc.dof)
    w = proj.RtT.T @ xd                                     # the driven joints' speeds
    fv = ca.vertcat(*[theta[f"fv_{a + 1}"] for a in desc.driven])
    fc = ca.vertcat(*[theta[f"fc_{a + 1}"] for a in desc.driven])
    friction = -proj.RtT @ (fv * w + fc * ca.sign(w))      # F_f, the plant's form
    lhs = proj.Mr @ xdd - proj.q(x, xd) - proj.Fg - friction
    Y = ca.jacobian(lhs, ca.vertcat(*theta.values()))
    return x, xd, xdd, Y
