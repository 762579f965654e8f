"""Geometry of a robot description: where an arm's platform joint is, and whether an arm reaches it.

The structural relation of an arm (paper 001, eq 1) joins its base, its two links and its
attachment point on the platform; these functions evaluate its right-hand side at a platform
pose ``x`` (:func:`attachment_point`), the base-to-attachment distance (:func:`arm_reach`), and
whether every arm reaches a pose strictly inside its interval ``(|l1 - l2|, l1 + l2)``. They take a
:class:`modelgen.description.RobotDescription` and read only its numbers.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for the annotations only: description imports this module
    from modelgen.description import RobotDescription

__all__ = ["REACH_RTOL", "attachment_point", "arm_reach"]

#: Relative margin (of ``l1 + l2``) by which a home pose must stay inside an arm's reach interval.
REACH_RTOL = 1e-9


def attachment_point(desc: RobotDescription, arm_index: int, pose) -> tuple[float, float]:
    """World position of an arm's platform joint at a platform pose.

    ``(x, y)`` for a point platform; ``(x, y) + Rot(phi) @ attach`` for a rigid platform: the
    right-hand side of the arm's structural relation (paper 001, eq 1).

    Parameters
    ----------
    desc : RobotDescription
    arm_index : int
        Index of the arm in ``desc.arms``, from 0.
    pose : sequence of float, length dof
        Platform pose ``x``: m, m[, rad].

    Returns
    -------
    tuple of 2 floats
        m.
    """
    arm = desc.arms[_arm_index(desc, arm_index)]
    x = _pose(desc, pose)
    if desc.dof == 2:
        return (x[0], x[1])
    c, s = math.cos(x[2]), math.sin(x[2])
    ax, ay = arm.attach
    return (x[0] + c * ax - s * ay, x[1] + s * ax + c * ay)


def arm_reach(desc: RobotDescription, arm_index: int, pose) -> float:
    """Distance from an arm's base joint to its attachment point at a platform pose, m.

    The arm can take the pose when this lies in ``(|l1 - l2|, l1 + l2)``; at either end the arm
    is folded or stretched (a singular configuration).
    """
    px, py = attachment_point(desc, arm_index, pose)
    bx, by = desc.arms[arm_index].base
    return math.hypot(px - bx, py - by)


def _arm_index(desc: RobotDescription, arm_index) -> int:
    if isinstance(arm_index, bool) or not isinstance(arm_index, int) \
            or not 0 <= arm_index < desc.n_arms:
        raise ValueError(f"arm_index: expected an integer in [0, {desc.n_arms}) for robot "
                         f"{desc.name!r}, got {arm_index!r}")
    return arm_index


def _pose(desc: RobotDescription, pose) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in pose)
    except (TypeError, ValueError):
        raise ValueError(f"pose: expected {desc.dof} numbers ({', '.join(desc.coordinates_x)}), "
                         f"got {pose!r}") from None
    if len(values) != desc.dof:
        raise ValueError(f"pose: expected {desc.dof} numbers ({', '.join(desc.coordinates_x)}), "
                         f"got {len(values)}: {pose!r}")
    return values


def _reach_problem(desc: RobotDescription, pose) -> str | None:
    """None when every arm reaches ``pose`` strictly inside its interval, else the reason."""
    for i, arm in enumerate(desc.arms):
        l1, l2 = arm.proximal.length, arm.distal.length
        lo, hi = abs(l1 - l2), l1 + l2
        margin = REACH_RTOL * hi
        reach = arm_reach(desc, i, pose)
        if not (lo + margin < reach < hi - margin):
            if reach >= hi - margin:
                state = "too far: the arm is stretched" if reach <= hi + margin else "too far"
            else:
                state = "too near: the arm is folded" if reach >= lo - margin else "too near"
            return (f"pose {_fmt(pose)} is out of reach of arm[{i + 1}] ({state}): "
                    f"base-to-attachment distance {reach:.6g} m, reachable only strictly inside "
                    f"(|l1 - l2|, l1 + l2) = ({lo:.6g}, {hi:.6g}) m")
    return None


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


