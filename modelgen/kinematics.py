"""Kinematics of a planar parallel robot with two-link arms (paper 001, eqs 1 and 3-5).

Coordinates follow ``docs/conventions.md`` section 2:

- physical ``s`` (n = 2 * arms + dof): per arm the absolute proximal and distal link angles
  (rad, from the world x axis, counter-clockwise), then the platform ``x, y`` (m) and, for a
  3-DOF platform, ``phi`` (rad);
- independent ``x`` (i = dof): the platform pose.

Everything here builds CasADi SX expressions; the numbers come from a
:class:`modelgen.description.RobotDescription`. A description whose numbers are SX symbols (a
parametric model, :mod:`modelgen.parameters`) gives the same expressions with those symbols in
place of the numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.description import RobotDescription


#: Options of the helper Functions the derivation calls on expressions (``M_of_s``, ``q``, ...): a
#: parameter kept symbolic is a free variable of them, and stays one in their results.
FREE = {"allow_free": True}


def column(values):
    """A column (len(values) x 1) of numbers or SX parameters.

    Numbers give the ``DM`` they always gave (so a numeric model's expressions, and its generated
    code, are unchanged); a parameter kept symbolic (:mod:`modelgen.parameters`) makes it ``SX``.
    """
    values = list(values)
    if all(isinstance(v, (int, float)) for v in values):
        return ca.DM(values)
    return ca.vertcat(*values)


def is_structurally_zero(value) -> bool:
    """True for the number zero; False for any other number or any SX parameter."""
    return isinstance(value, (int, float)) and value == 0.0


def rotation(phi):
    """Planar rotation matrix ``[[cos, -sin], [sin, cos]]`` (2 x 2) of an SX angle."""
    c, s = ca.cos(phi), ca.sin(phi)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


@dataclass(frozen=True)
class PlanarPoint:
    """A point of a planar mechanism, ``origin + sum_k Rot(angle_k) offset_k`` (2 x 1, m).

    ``origin`` (2 x 1) moves by translation only (an arm's base, the platform's ``(x, y)``); each
    term turns a constant offset (2 x 1: the description's numbers, or its parameters) by an
    absolute angle (an SX scalar, one of the physical coordinates). Kept as terms, the dot products
    of the point's velocity are known in closed form: ``(Rot(a) v) . (Rot(b) w) = cos(b - a) v.w -
    sin(b - a) (v_1 w_2 - v_2 w_1)``, where the position alone would leave them as sums of products
    of sines and cosines (:func:`modelgen.lagrange.physical_model`).
    """

    origin: object
    terms: tuple = ()

    def turned(self, angle, offset) -> "PlanarPoint":
        """This point moved by ``Rot(angle) offset``."""
        return PlanarPoint(self.origin, self.terms + ((angle, offset),))

    def position(self):
        """The point (2 x 1 SX)."""
        p = self.origin
        for angle, offset in self.terms:
            p = p + rotation(angle) @ offset
        return p


def unit(angle):
    """Unit vector (2 x 1) at an absolute angle."""
    return ca.vertcat(ca.cos(angle), ca.sin(angle))


def attachment_point(desc: RobotDescription, arm_index: int, x):
    """World position (2 x 1, m) of arm ``arm_index``'s platform joint at platform pose ``x``.

    For a point platform (dof 2) it is ``x`` itself; for a rigid platform (dof 3)
    ``(x, y) + Rot(phi) attach``.
    """
    p = x[0:2]
    if desc.dof == 3:
        p = p + rotation(x[2]) @ column(desc.arms[arm_index].attach)
    return p


def constraints(desc: RobotDescription, s):
    """Structural relations ``f(s) = 0`` (eq 1), r = 2 * arms of them.

    Per arm: base + l_p e(theta_p) + l_d e(theta_d) - attachment point = 0.
    """
    n_arms = len(desc.arms)
    x = s[2 * n_arms:]
    rows = []
    for a, arm in enumerate(desc.arms):
        tip = (column(arm.base) + arm.proximal.length * unit(s[2 * a])
               + arm.distal.length * unit(s[2 * a + 1]))
        rows.append(tip - attachment_point(desc, a, x))
    return ca.vertcat(*rows)


def inverse_kinematics(desc: RobotDescription, x):
    """Closed-form inverse kinematics ``s(x)`` (eq 4) of every two-link arm.

    With ``d = P - base``, ``D = |d|``, ``alpha = atan2(d)`` and the elbow angle
    ``beta = acos((l_p^2 + D^2 - l_d^2) / (2 l_p D))`` in ``(0, pi)``, the proximal angle is
    ``alpha - elbow * beta``; this makes ``sin(theta_d - theta_p)`` have the sign of ``elbow``
    (``docs/robot-format.md`` section 2). The distal angle points from the elbow to ``P``.

    The expression is real only where every arm reaches its attachment point; outside it the
    ``acos`` argument leaves [-1, 1] and the result is NaN, which callers check
    (:func:`modelgen.model.RobotModel.check_pose`).
    """
    angles = []
    for a, arm in enumerate(desc.arms):
        lp, ld = arm.proximal.length, arm.distal.length
        p = attachment_point(desc, a, x)
        d = p - column(arm.base)
        dist2 = ca.dot(d, d)
        dist = ca.sqrt(dist2)
        alpha = ca.atan2(d[1], d[0])
        beta = ca.acos((lp**2 + dist2 - ld**2) / (2 * lp * dist))
        theta_p = alpha - arm.elbow * beta
        elbow_pt = column(arm.base) + lp * unit(theta_p)
        e = p - elbow_pt
        theta_d = ca.atan2(e[1], e[0])
        angles += [theta_p, theta_d]
    return ca.vertcat(*angles, x)


def null_space_blocks(desc: RobotDescription, s):
    """Null-space matrix ``R = ds/dx`` (eqs 3, 5) from the per-arm 2 x 2 blocks of ``Phi``.

    ``Phi = [Phi_theta, Phi_x]`` with ``Phi_theta`` block diagonal (each arm's two angles enter only
    its own two relations), so ``R = [-Phi_theta^-1 Phi_x; I]`` in closed form, arm by arm:
    ``Phi_theta`` block ``[[-l_p s_p, -l_d s_d], [l_p c_p, l_d c_d]]`` has determinant
    ``l_p l_d sin(theta_d - theta_p)``, which vanishes exactly at the arm's singular
    (stretched or folded) poses.

    Returns the n x i SX matrix as a function of the physical coordinates ``s``.
    """
    n_arms = len(desc.arms)
    phi = ca.jacobian(constraints(desc, s), s)
    blocks = [-inv @ phi[2 * a:2 * a + 2, 2 * n_arms:] for a, inv in enumerate(angle_block_inverses(desc, s))]
    return ca.vertcat(*blocks, ca.SX.eye(desc.dof))


def angle_block_inverses(desc: RobotDescription, s) -> list:
    """The inverses of the arms' 2 x 2 blocks of ``Phi_theta`` (:func:`null_space_blocks`), arm by arm.

    Arm ``a``'s block ``[[-l_p s_p, -l_d s_d], [l_p c_p, l_d c_d]]`` is the derivative of its two
    relations by its angles ``s[2a], s[2a + 1]``; its inverse is
    ``[[l_d c_d, l_d s_d], [-l_p c_p, -l_p s_p]] / (l_p l_d sin(theta_d - theta_p))``.
    Returns one 2 x 2 SX matrix per arm, of the physical coordinates ``s``.
    """
    inverses = []
    for a, arm in enumerate(desc.arms):
        lp, ld = arm.proximal.length, arm.distal.length
        tp, td = s[2 * a], s[2 * a + 1]
        det = lp * ld * ca.sin(td - tp)
        inverses.append(ca.vertcat(
            ca.horzcat(ld * ca.cos(td), ld * ca.sin(td)),
            ca.horzcat(-lp * ca.cos(tp), -lp * ca.sin(tp)),
        ) / det)
    return inverses


def _along(link):
    """A link's centre of mass from its proximal joint in the link's own frame: ``com`` along the
    line, ``com_offset`` across it (2 x 1)."""
    return column([link.com, link.com_offset])


def body_points(desc: RobotDescription, s):
    """Centres of mass and angles of every rigid body, for the kinetic and potential energy.

    Returns a list of ``(mass, inertia, com, angle or None)`` in physical coordinates ``s``, ``com``
    a :class:`PlanarPoint`: per arm the proximal and distal links, then the platform (its angle is
    ``phi`` for dof 3, None for a point mass). A driven arm's proximal inertia includes the
    drive's rotor inertia reflected through the gear, ``ratio^2 J_rotor`` (docs/conventions.md section 3).
    """
    n_arms = len(desc.arms)
    bodies = []
    for a, arm in enumerate(desc.arms):
        tp, td = s[2 * a], s[2 * a + 1]
        base = PlanarPoint(column(arm.base))
        inertia_p = arm.proximal.inertia
        if arm.drive is not None:
            inertia_p += arm.drive.gear_ratio**2 * arm.drive.rotor_inertia
        bodies.append((arm.proximal.mass, inertia_p, base.turned(tp, _along(arm.proximal)), tp))
        elbow = base.turned(tp, column([arm.proximal.length, 0.0]))
        bodies.append((arm.distal.mass, arm.distal.inertia, elbow.turned(td, _along(arm.distal)), td))
    x = s[2 * n_arms:]
    if desc.dof == 3:
        com = PlanarPoint(x[0:2]).turned(x[2], column(desc.platform.com))
        bodies.append((desc.platform.mass, desc.platform.inertia, com, x[2]))
    else:
        bodies.append((desc.platform.mass, 0.0, PlanarPoint(x[0:2]), None))
    return bodies
