"""Mixed-type Lagrange equations in physical coordinates (paper 001, eq 2).

``M(s) s'' = g(s, s') + T u + Phi^T lambda`` with ``g = g0 + g_r``: ``g0`` the velocity-product
(Coriolis and centripetal) terms, ``g_r`` gravity (paper eq 8). Both are derived from the kinetic
energy ``T = 1/2 s'^T M(s) s'`` and the potential energy of the bodies of
:func:`modelgen.kinematics.body_points`:

``g0 = dT/ds - (dM/dt) s'``,  ``g_r = sum_b m_b J_b^T gravity``.

A body's share of ``M`` is ``m_b J_b^T J_b + I_b J_a^T J_a`` (``J_b`` the Jacobian of its centre of
mass, ``J_a`` of its angle). The centres are planar points (:class:`modelgen.kinematics.PlanarPoint`),
sums of offsets turned by the absolute angles, so the entries of ``J_b^T J_b`` are written in closed
form (:func:`point_gram`): a link's own angle gives the constant ``|v|^2``, two angles
``cos(b - a) v.w - sin(b - a) (v x w)``. Formed from the position's Jacobian instead, the same
entries are sums of products of sines and cosines (``l^2 (sin^2 + cos^2)``), which CasADi does
not reduce, and which cost operations in every function built on ``M`` and its derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.description import RobotDescription
from modelgen.kinematics import PlanarPoint, body_points, column, is_structurally_zero, rotation


@dataclass(frozen=True)
class PhysicalModel:
    """SX expressions of the physical-coordinate model, in the symbols ``s`` (n) and ``sd`` (n).

    Attributes
    ----------
    s, sd : casadi.SX
        Physical coordinates (n x 1) and their velocities.
    M : casadi.SX
        Mass matrix (n x n), symmetric positive definite.
    g0 : casadi.SX
        Velocity-product forces (n x 1), quadratic in ``sd``.
    g_r : casadi.SX
        Gravity forces (n x 1), zero for a robot with zero gravity.
    T : casadi.DM
        Input matrix (n x m) of the joint torques: a one at each driven arm's proximal angle.
    kinetic, potential : casadi.SX
        Energies (J), for the energy and power balance checks.
    """

    s: ca.SX
    sd: ca.SX
    M: ca.SX
    g0: ca.SX
    g_r: ca.SX
    T: ca.DM
    kinetic: ca.SX
    potential: ca.SX


def physical_model(desc: RobotDescription, bodies=None) -> PhysicalModel:
    """Build ``M``, ``g0``, ``g_r`` and ``T`` of eq 2 for a robot description.

    Parameters
    ----------
    desc : RobotDescription
    bodies : callable ``(desc, s) -> list of (mass, inertia, com (2 x 1), angle or None)``, optional
        The rigid bodies whose energies make the Lagrangian, as :func:`modelgen.kinematics.body_points`
        gives them (the default); the regressor (:mod:`modelgen.regressor`) passes bodies whose masses
        and inertias are symbolic parameters.
    """
    n = 2 * len(desc.arms) + desc.dof
    s = ca.SX.sym("s", n)
    sd = ca.SX.sym("sd", n)
    gravity = column(desc.gravity)

    M = ca.SX.zeros(n, n)
    g_r = ca.SX.zeros(n, 1)
    potential = 0
    for mass, inertia, point, angle in (body_points if bodies is None else bodies)(desc, s):
        com = point.position()
        Jp = ca.jacobian(com, s)
        M += mass * point_gram(point, s)
        if angle is not None and not is_structurally_zero(inertia):
            Ja = ca.jacobian(angle, s)
            M += inertia * (Ja.T @ Ja)
        g_r += mass * (Jp.T @ gravity)
        potential -= mass * ca.dot(gravity, com)

    kinetic = 0.5 * ca.dot(sd, M @ sd)
    Md_sd = ca.jacobian(M @ sd, s) @ sd          # (dM/dt) s'
    g0 = ca.gradient(kinetic, s) - Md_sd

    T = ca.DM.zeros(n, len(desc.driven))
    for col, index in enumerate(desc.driven_joint_indices):
        T[index, col] = 1.0
    return PhysicalModel(s=s, sd=sd, M=M, g0=g0, g_r=g_r, T=T,
                         kinetic=kinetic, potential=potential)


#: d Rot(a) / da = Rot(a) QUARTER: the quarter turn.
QUARTER = ca.DM([[0.0, -1.0], [1.0, 0.0]])


def point_gram(point: PlanarPoint, s):
    """``J^T J`` (n x n) of a planar point's Jacobian ``J = d point / d s``, in closed form.

    With ``point = origin + sum_g Rot(a_g) v_g`` (the terms of one angle summed into one offset),
    ``J = J_o + sum_g Rot(a_g) QUARTER v_g J_g`` (``J_o``, ``J_g`` the Jacobians of the origin and of
    the angle ``a_g``), and ``(Rot(a) Q v) . (Rot(b) Q w) = v^T Rot(b - a) w``.
    """
    groups: list = []                          # [angle, summed offset]
    for angle, offset in point.terms:
        for group in groups:
            if ca.is_equal(group[0], angle):
                group[1] = group[1] + offset
                break
        else:
            groups.append([angle, offset])
    Jo = ca.jacobian(point.origin, s)
    gram = Jo.T @ Jo
    Ja = [ca.jacobian(angle, s) for angle, _ in groups]
    for (angle, v), J_g in zip(groups, Ja):
        cross = Jo.T @ (rotation(angle) @ (QUARTER @ v)) @ J_g
        gram += cross + cross.T
    for g, (a, v) in enumerate(groups):
        gram += ca.dot(v, v) * (Ja[g].T @ Ja[g])
        for h in range(g + 1, len(groups)):    # each pair once, and its mirror entry the same
            b, w = groups[h]
            pair = (ca.cos(b - a) * ca.dot(v, w) - ca.sin(b - a) * (v[0] * w[1] - v[1] * w[0])) * (Ja[g].T @ Ja[h])
            gram += pair + pair.T
    return gram
