"""Mixed-type Lagrange equations in physical coordinates (paper 001, eq 2).

``M(s) s'' = g(s, s') + T u + Phi^T lambda`` with ``g = g0 + g_r``: ``g0`` the velocity-product
(Coriolis and centripetal) terms, ``g_r`` gravity (paper eq 8). Both are derived from the kinetic
energy ``T = 1/2 s'^T M(s) s'`` and the potential energy of the bodies of
:func:`modelgen.kinematics.body_points`:

``g0 = dT/ds - (dM/dt) s'``,  ``g_r = sum_b m_b J_b^T gravity``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.description import RobotDescription
from modelgen.kinematics import body_points, column, is_structurally_zero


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
    for mass, inertia, com, angle in (body_points if bodies is None else bodies)(desc, s):
        Jp = ca.jacobian(com, s)
        M += mass * (Jp.T @ Jp)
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
