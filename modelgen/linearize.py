"""Exact linearisation ``f(X) = A_c(X) X`` (paper 001, eqs 13-20; docs/conventions.md section 4).

``f = [x'; f2(x, x')]`` with ``f2 = 0`` at ``x' = 0``, so the position columns of ``A_c`` are zero
(eq 19) and the upper half is ``[0, I]`` (eq 18). Two factorisations of the velocity block are offered:

``"difference"`` (the paper's, eqs 16-17, the default)
    column j is ``[f2(x, v^(j)) - f2(x, v^(j+1))] / v_j`` with ``v^(j) = (0, .., 0, v_j, .., v_i)``
    (velocities zeroed from the first to the last, as the paper orders them); the sum over j
    telescopes to ``f2(x, v) - f2(x, 0) = f2(X)``. Since ``f2`` is quadratic in the velocity, the
    quotient equals the derivative ``df2/dv_j`` at the midpoint ``v^(j+1) + v_j e_j / 2`` exactly
    (mean value along a line, exact for a quadratic), and that is how the column is computed: the
    paper's quotient without its division, so no digits are lost to cancellation at small ``v_j``
    and no branch is needed where ``v_j = 0`` (the quotient's limit is the same expression).
``"half-velocity"``
    ``A22 = df2/dv (x, v/2)``: for ``f2`` quadratic in ``v`` and zero at ``v = 0`` this is the ray
    integral of the Jacobian, so ``A22 v = f2`` exactly; smooth, and independent of the velocity order.

Both take the derivative of the generalised velocity force ``q`` from
``dq`` of :class:`modelgen.projection.ProjectedModel`, which is built from the structural relations, not
from the expression of ``q`` the state function uses; ``A_c X = f`` therefore checks one against the
other. One solve with ``Mr`` serves all columns. A force that is already written as a matrix times
the velocity, ``D(X) x'`` (the drives' smooth friction, :func:`modelgen.friction.damping_matrix`),
adds its matrix ``D`` to the columns before that solve: ``A22 = Mr^-1 (Q + D)`` with ``Q x' = q``, so
``A22 x' = Mr^-1 (q + D x')`` stays exact in both forms.
"""

from __future__ import annotations

import casadi as ca

from modelgen.projection import ProjectedModel

FORMS = ("difference", "half-velocity")


def velocity_block(proj: ProjectedModel, form: str = "difference", damping=None):
    """The velocity block ``A22(x, xd)`` (i x i) with ``A22 xd = f2(x, xd)``.

    ``damping``: None, or an i x i SX matrix ``D(X)`` of a velocity force ``D x'`` in ``f2``
    (friction), added to the columns of ``q`` before the solve with ``Mr``.
    """
    if form not in FORMS:
        raise ValueError(f"form: expected one of {FORMS}, got {form!r}")
    x, v = proj.x, proj.xd
    i = v.numel()
    cols = []
    for j in range(i):
        e_j = ca.DM.zeros(i, 1)
        e_j[j] = 1.0
        if form == "half-velocity":
            at = v / 2
        else:   # the midpoint of the paper's quotient (eq 17): v^(j+1) + v_j e_j / 2
            at = ca.vertcat(ca.SX.zeros(j, 1), v[j] / 2, v[j + 1:])
        cols.append(proj.dq(x, at, e_j))       # dq/dv_j at `at`: Mr df2/dv_j there
    Q = ca.horzcat(*cols)
    return ca.solve(proj.Mr, Q if damping is None else Q + damping)


def state_matrix(proj: ProjectedModel, A22):
    """Assemble ``A_c = [[0, I], [0, A22]]`` (eq 18), 2i x 2i."""
    i = proj.x.numel()
    top = ca.horzcat(ca.SX.zeros(i, i), ca.SX.eye(i))
    bottom = ca.horzcat(ca.SX.zeros(i, i), A22)
    return ca.vertcat(top, bottom)
