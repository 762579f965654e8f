"""Null-space projection onto the independent coordinates (paper 001, eqs 3-12).

With ``s = s(x)`` (closed-form inverse kinematics), ``s' = R x'`` and ``s'' = R x'' + R' x'``
(eqs 4-6), multiplying eq 2 by ``R^T`` removes the constraint forces (``R^T Phi^T = 0``, eq 3):

``R^T M R x'' = R^T (g0 - M R' x') + R^T g_r + R^T T u``          (eqs 7-9)

In state form ``X = [x; x']`` (eqs 10-12):

``X' = f(X) + B_c(X) F``,  ``f = [x'; Mr^-1 R^T (g0 - M R' x')]``,  ``B_c = [0; Mr^-1]``,
``F = R^T g_r + R^T T u`` (eq 11), with ``Mr = R^T M R``. ``f`` vanishes at zero velocity, for any
pose, because gravity is carried by ``F`` (the paper's remark after eq 12).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.description import RobotDescription
from modelgen.kinematics import FREE, inverse_kinematics, null_space_blocks
from modelgen.lagrange import PhysicalModel


@dataclass(frozen=True)
class ProjectedModel:
    """SX expressions of the reduced model in the symbols ``x`` (i) and ``xd`` (i).

    Attributes
    ----------
    x, xd : casadi.SX
        Platform pose (m, m[, rad]) and its velocity.
    s : casadi.SX
        Physical coordinates of the pose, ``s(x)`` (n).
    R : casadi.SX
        Null-space matrix ``ds/dx`` (n x i).
    Mr : casadi.SX
        Reduced mass matrix ``R^T M R`` (i x i).
    q : casadi.Function
        ``q(x, v) = R^T (g0(s, R v) - M R'(v) v)``: the generalised velocity-product force (i),
        quadratic in ``v``; a Function so that it can be evaluated at other velocities.
    RtT : casadi.SX
        Input map ``R^T T`` (i x m): joint torques to generalised forces.
    Fg : casadi.SX
        Generalised gravity force ``R^T g_r`` (i).
    """

    x: ca.SX
    xd: ca.SX
    s: ca.SX
    R: ca.SX
    Mr: ca.SX
    q: ca.Function
    RtT: ca.SX
    Fg: ca.SX

    def velocity_terms(self, v):
        """``Mr^-1 q(x, v)``: the lower half of ``f`` at velocity ``v`` (i)."""
        return ca.solve(self.Mr, self.q(self.x, v))


def project(desc: RobotDescription, phys: PhysicalModel) -> ProjectedModel:
    """Project the physical-coordinate model onto the platform pose (eqs 3-11)."""
    i = desc.dof
    x = ca.SX.sym("x", i)
    xd = ca.SX.sym("xd", i)
    s = inverse_kinematics(desc, x)

    s_sym = phys.s
    R_of_s = ca.Function("R_of_s", [s_sym], [null_space_blocks(desc, s_sym)], FREE)
    M_of_s = ca.Function("M_of_s", [s_sym], [phys.M], FREE)
    g0_of = ca.Function("g0_of", [s_sym, phys.sd], [phys.g0], FREE)
    gr_of = ca.Function("gr_of", [s_sym], [phys.g_r], FREE)

    R = R_of_s(s)
    M = M_of_s(s)
    v = ca.SX.sym("v", i)
    Rdot_v = ca.jacobian(R @ v, x) @ v            # R'(x, v) v
    q_expr = R.T @ (g0_of(s, R @ v) - M @ Rdot_v)
    q = ca.Function("q", [x, v], [q_expr], FREE)
    return ProjectedModel(
        x=x, xd=xd, s=s, R=R, Mr=R.T @ M @ R, q=q,
        RtT=R.T @ phys.T, Fg=R.T @ gr_of(s),
    )
