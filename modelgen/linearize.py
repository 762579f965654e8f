"""Exact linearisation ``f(X) = A_c(X) X`` (paper 001, eqs 13-20; docs/conventions.md section 4).

``f = [x'; f2(x, x')]`` with ``f2 = 0`` at ``x' = 0``, so the position columns of ``A_c`` are zero
(eq 19) and the upper half is ``[0, I]`` (eq 18). Two factorisations of the velocity block are offered:

``"difference"`` (the paper's, eqs 16-17, the default)
    column j is ``[f2(x, v^(j)) - f2(x, v^(j+1))] / v_j`` with ``v^(j) = (0, .., 0, v_j, .., v_i)``
    (velocities zeroed from the first to the last, as the paper orders them); the sum over j
    telescopes to ``f2(x, v) - f2(x, 0) = f2(X)``. Where ``|v_j| < threshold`` the quotient would
    lose its digits to cancellation, and the column is instead the partial derivative
    ``df2/dv_j`` at the midpoint ``v^(j+1) + v_j e_j / 2`` (at ``v_j = 0`` the paper's limit). Since
    ``f2`` is quadratic in the velocity, the quotient equals that derivative exactly (mean value
    along a line), so the two branches agree and ``A_c X = f`` holds to rounding relative to
    ``|f|`` even when the only velocities are tiny.
``"half-velocity"``
    ``A22 = df2/dv (x, v/2)``: for ``f2`` quadratic in ``v`` and zero at ``v = 0`` this is the ray
    integral of the Jacobian, so ``A22 v = f2`` exactly; smooth, with no threshold and no
    dependence on the velocity order.

Both are built on the generalised velocity force ``q(x, v)`` of
:class:`modelgen.projection.ProjectedModel`, and one solve with ``Mr`` serves all columns. A force
that is already written as a matrix times the velocity, ``D(X) x'`` (the drives' smooth friction,
:func:`modelgen.friction.damping_matrix`), adds its matrix ``D`` to the columns before that solve:
``A22 = Mr^-1 (Q + D)`` with ``Q x' = q``, so ``A22 x' = Mr^-1 (q + D x')`` stays exact in both forms.
"""

from __future__ import annotations

import casadi as ca

from modelgen.kinematics import FREE
from modelgen.projection import ProjectedModel

FORMS = ("difference", "half-velocity")
DEFAULT_THRESHOLD = 1e-7


def velocity_block(proj: ProjectedModel, form: str = "difference", threshold: float = DEFAULT_THRESHOLD,
                   damping=None):
    """The velocity block ``A22(x, xd)`` (i x i) with ``A22 xd = f2(x, xd)``.

    ``damping``: None, or an i x i SX matrix ``D(X)`` of a velocity force ``D x'`` in ``f2``
    (friction), added to the columns of ``q`` before the solve with ``Mr``.
    """

    def solved(columns):
        return ca.solve(proj.Mr, columns if damping is None else columns + damping)

    if form not in FORMS:
        raise ValueError(f"form: expected one of {FORMS}, got {form!r}")
    x, v = proj.x, proj.xd
    i = v.numel()
    if form == "half-velocity":
        w = ca.SX.sym("w", i)
        dq = ca.Function("dq", [x, w], [ca.jacobian(proj.q(x, w), w)], FREE)
        return solved(dq(x, v / 2))

    # Paper's difference quotients (eq 17); v_prefix[j] = v^(j).
    prefixes = [ca.vertcat(ca.SX.zeros(j, 1), v[j:]) for j in range(i + 1)]
    q_at = [proj.q(x, p) for p in prefixes]
    w = ca.SX.sym("w", i)
    dq_fun = ca.Function("dq", [x, w], [ca.jacobian(proj.q(x, w), w)], FREE)
    cols = []
    for j in range(i):
        quotient = (q_at[j] - q_at[j + 1]) / v[j]
        midpoint = prefixes[j + 1] + ca.vertcat(ca.SX.zeros(j, 1), v[j] / 2, ca.SX.zeros(i - j - 1, 1))
        limit = dq_fun(x, midpoint)[:, j]
        cols.append(ca.if_else(ca.fabs(v[j]) < threshold, limit, quotient))
    return solved(ca.horzcat(*cols))


def state_matrix(proj: ProjectedModel, A22):
    """Assemble ``A_c = [[0, I], [0, A22]]`` (eq 18), 2i x 2i."""
    i = proj.x.numel()
    top = ca.horzcat(ca.SX.zeros(i, i), ca.SX.eye(i))
    bottom = ca.horzcat(ca.SX.zeros(i, i), A22)
    return ca.vertcat(top, bottom)
