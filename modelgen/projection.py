"""Null-space projection onto the independent coordinates (paper 001, eqs 3-12).

With ``s = s(x)`` (closed-form inverse kinematics), ``s' = R x'`` and ``s'' = R x'' + R' x'``
(eqs 4-6), multiplying eq 2 by ``R^T`` removes the constraint forces (``R^T Phi^T = 0``, eq 3):

``R^T M R x'' = R^T (g0 - M R' x') + R^T g_r + R^T T u``          (eqs 7-9)

In state form ``X = [x; x']`` (eqs 10-12):

``X' = f(X) + B_c(X) F``,  ``f = [x'; Mr^-1 R^T (g0 - M R' x')]``,  ``B_c = [0; Mr^-1]``,
``F = R^T g_r + R^T T u`` (eq 11), with ``Mr = R^T M R``. ``f`` vanishes at zero velocity, for any
pose, because gravity is carried by ``F`` (the paper's remark after eq 12).

The exact linearisation needs the derivative of ``q`` along a velocity at other velocities
(:mod:`modelgen.linearize`). It is built here a second way, from the structural relations rather
than from ``R'``: differentiating ``Phi_s s' = 0`` (eq 3) in time gives
``Phi_theta theta'' + Phi_x x'' + gamma(s, s') = 0`` with ``gamma = (Phi_s)' s'``, the relations'
second derivative along ``s'``, so the angles' part of ``R' x'`` is ``-Phi_theta^-1 gamma(s, R x')``
(the pose's part is zero) and

``q(x, v) = R^T (g0(s, R v) + M [Phi_theta^-1 gamma(s, R v); 0])``.

Its derivative along ``b`` at ``a`` (:attr:`ProjectedModel.dq`) is written with the coefficients
of these two quadratic forms, the Christoffel symbols of ``M`` and the relations' Hessians, which
depend on the pose only; differentiating the expression of ``q`` through ``R'`` instead repeats the
second derivatives of the inverse kinematics for every velocity it is evaluated at.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.description import RobotDescription
from modelgen.kinematics import FREE, angle_block_inverses, constraints, inverse_kinematics, null_space_blocks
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
    dq : casadi.Function
        ``dq(x, a, b) = d/de q(x, a + e b)`` at ``e = 0`` (i): the derivative of ``q`` along ``b``
        (i) at the velocity ``a`` (i), from the relations' second derivatives (module docstring).
        It is linear in ``a`` and in ``b`` and symmetric in them (``q`` is a quadratic form), and
        ``dq(x, v, v) = 2 q(x, v)``.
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
    dq: ca.Function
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
        x=x, xd=xd, s=s, R=R, Mr=_congruence(R, M), q=q, dq=_velocity_force_derivative(desc, phys, x, s, R, M),
        RtT=R.T @ phys.T, Fg=R.T @ gr_of(s),
    )


def _velocity_force_derivative(desc: RobotDescription, phys: PhysicalModel, x, s, R, M) -> ca.Function:
    """``dq(x, a, b)``, the derivative of ``q`` along ``b`` at ``a`` (module docstring), a Function.

    Both velocity forces are quadratic forms whose coefficients depend on ``s`` only, and are
    written with those coefficients, so that every velocity ``dq`` is evaluated at shares them:

    - ``g0 = -Gamma(s', s')`` with the Christoffel symbols of ``M`` (the kinetic energy is
      ``s'^T M s' / 2``, :func:`modelgen.lagrange.physical_model`),
      ``Gamma_kij = (dM_ki/ds_j + dM_kj/ds_i - dM_ij/ds_k) / 2``, derivative ``-2 Gamma(a_s, b_s)``.
      Each partial derivative of an entry of ``M`` is one expression, wherever it appears, so
      that the symbols whose terms cancel (an arm's ``Gamma_p,pd``: ``(S - S) / 2``) are zero in
      the expression too, and only the non-zero ones are written;
    - ``gamma_r = s'^T H_r s'`` with ``H_r`` the Hessian of relation ``r``, derivative ``2 a_s^T H_r b_s``.
    """
    s_sym = phys.s
    n = s_sym.numel()
    a_s, b_s = ca.SX.sym("a_s", n), ca.SX.sym("b_s", n)
    dg0 = [0] * n
    for k, (i, j), symbol in _christoffel(phys.M, s_sym):
        dg0[k] = dg0[k] - 2 * symbol * (a_s[i] * b_s[j] + (a_s[j] * b_s[i] if i != j else 0))
    dg0 = ca.vertcat(*dg0)
    relations = constraints(desc, s_sym)
    dgamma = ca.vertcat(*[2 * ca.bilin(ca.hessian(relations[r], s_sym)[0], a_s, b_s)
                          for r in range(relations.numel())])
    forces = ca.Function("velocity_forces", [s_sym, a_s, b_s], [dg0, dgamma], FREE)
    a, b = ca.SX.sym("a", x.numel()), ca.SX.sym("b", x.numel())
    dg0_x, dgamma_x = forces(s, R @ a, R @ b)
    angles = [inv @ dgamma_x[2 * k:2 * k + 2] for k, inv in enumerate(angle_block_inverses(desc, s))]
    return ca.Function("dq", [x, a, b], [R.T @ (dg0_x + M @ ca.vertcat(*angles, ca.SX.zeros(x.numel(), 1)))],
                       FREE)


def _christoffel(M, s):
    """The non-zero Christoffel symbols of ``M(s)`` (n x n): ``(k, (i, j), Gamma_kij)`` with ``i <= j``.

    ``M`` is symmetric; its entry ``(i, j)`` is read from the upper triangle, so that each partial
    derivative ``dM_ij/ds_k`` is one SX node and ``x - x`` of it is zero by construction.
    """
    n = s.numel()
    pairs = [(i, j) for j in range(n) for i in range(j + 1) if not M[i, j].is_zero()]
    J = ca.jacobian(ca.vertcat(*[M[i, j] for i, j in pairs]), s)
    derivative = {}
    for r, k in zip(*J.sparsity().get_triplet()):
        derivative[(*pairs[r], k)] = J[r, k]

    def d(i, j, k):                              # dM_ij/ds_k, 0 where it is structurally zero
        return derivative.get((min(i, j), max(i, j), k), 0)

    out = []
    for k in range(n):
        for j in range(n):
            for i in range(j + 1):
                terms = (d(k, i, j), d(k, j, i), d(i, j, k))
                if all(isinstance(term, int) for term in terms):
                    continue
                symbol = 0.5 * (terms[0] + terms[1] - terms[2])
                if not (isinstance(symbol, ca.SX) and symbol.is_zero()):
                    out.append((k, (i, j), symbol))
    return out


def _congruence(R, M):
    """``R^T M R`` (i x i) for a symmetric ``M``: each entry above the diagonal computed once and
    mirrored, so that the result is symmetric to the bit and its lower triangle costs nothing."""
    MR = M @ R
    i = R.shape[1]
    out = ca.SX(i, i)
    for c in range(i):
        for r in range(c + 1):
            out[r, c] = ca.dot(R[:, r], MR[:, c])
            out[c, r] = out[r, c]
    return out
