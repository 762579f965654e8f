"""Sines and cosines of inverse-trigonometric angles written as algebra, for the generated C.

A robot's inverse kinematics makes its passive joint angles from ``atan2`` and ``acos``
(:func:`modelgen.kinematics.inverse_kinematics`), and the dynamics then take the sine and cosine of
those angles, of their sums and of their differences. Each is a library call in the generated C
(``atan2``, ``acos``, ``sin``, ``cos``), the most expensive operations of a model evaluation and,
on a microcontroller without a double-precision unit, far more so. The identities

- ``cos(atan2(y, x)) = x / r``, ``sin(atan2(y, x)) = y / r`` with ``r = sqrt(x^2 + y^2)``;
- ``cos(acos(z)) = z``, ``sin(acos(z)) = sqrt((1 - z)(1 + z))`` (``acos`` has its range in
  ``[0, pi]``, where the sine is not negative), and the mirror ones of ``asin``;
- the sum and difference formulas, and ``cos(-a) = cos(a)``, ``sin(-a) = -sin(a)``,

hold wherever the left sides are defined, and give the same value up to rounding (near an arm's
stretched or folded pose, where the ``acos`` argument nears 1 in magnitude, ``sqrt((1 - z)(1 + z))``
keeps the sine to an ulp where ``sin(acos(z))`` does not). Where the left sides are not defined
the right sides may be:

- out of an ``acos``'s domain (``|z| > 1``: an arm that cannot reach its attachment point) the
  sine's square root is NaN as the ``acos`` is, but ``cos(acos(z)) = z`` is finite. An arm angle
  of the inverse kinematics is ``atan2(...) -+ acos(z)``, whose sine and cosine both take the
  square root, so every quantity of an unreachable pose stays NaN (``tests/test_trig_algebra.py``
  compares where the two forms are NaN);
- at ``x = y = 0`` the ``atan2`` form is 0/0 where ``atan2`` gives 0, and below
  ``|x|, |y| ~ 1e-154`` the square of ``r`` underflows. The inverse kinematics meets the first only
  where its own ``acos`` divides by a zero distance, and its lengths are of a robot's size.

:func:`algebraic_angles` replays a Function's instructions and applies these identities where a
``sin`` or ``cos`` takes such an angle; every other operation is kept as it is. The angles
themselves stay where they are used as values. (An arm's elbow sign times its elbow angle needs
no rule of its own: CasADi makes ``-1 * b`` a negation and ``1 * b`` the node ``b`` itself.) It is
applied only to the SX Functions written to C (:func:`modelgen.codegen.render_functions`); an MX
Function, such as the plant's integrator steps ``plant_step`` and ``plant_step_drives``, is written
as it is, with the trigonometric form of the SX Functions it calls. The Python model keeps the
trigonometric form, so that the tests comparing the generated C with the Python model check the
identities too.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["algebraic_angles", "angle_calls"]

#: The inverse-trigonometric operations whose angles have algebraic sines and cosines.
_ANGLE_OPS = {ca.OP_ATAN2, ca.OP_ACOS, ca.OP_ASIN}


def _has_angle_trig(f: ca.Function) -> bool:
    """True when some sin or cos of ``f`` takes an atan2, acos or asin (or their sums)."""
    ops = [f.instruction_id(k) for k in range(f.n_instructions())]
    return any(op in _ANGLE_OPS for op in ops) and any(op in (ca.OP_SIN, ca.OP_COS) for op in ops)


class _Angles:
    """The angles met during a replay, by node, and their (cos, sin) pairs made on demand."""

    def __init__(self):
        self.recipe: dict[int, tuple] = {}
        self.pairs: dict[int, tuple] = {}

    def note(self, value: ca.SX, op: int, args: list[ca.SX]) -> None:
        """Record ``value = op(args)`` when it is an angle whose pair needs no trigonometry."""
        keys = [a.element_hash() for a in args]
        if op in _ANGLE_OPS:
            self.recipe[value.element_hash()] = (op, *args)
        elif op in (ca.OP_ADD, ca.OP_SUB) and all(k in self.recipe for k in keys):
            self.recipe[value.element_hash()] = (op, *args)
        elif op == ca.OP_NEG and keys[0] in self.recipe:
            self.recipe[value.element_hash()] = (op, *args)

    def pair(self, angle: ca.SX):
        """(cos, sin) of a recorded angle, or None when it is not one."""
        key = angle.element_hash()
        if key not in self.recipe:
            return None
        if key not in self.pairs:
            op, *args = self.recipe[key]
            if op == ca.OP_ATAN2:
                y, x = args
                r = ca.sqrt(x * x + y * y)
                pair = (x / r, y / r)
            elif op == ca.OP_ACOS:
                z = args[0]
                pair = (z, ca.sqrt((1 - z) * (1 + z)))
            elif op == ca.OP_ASIN:
                z = args[0]
                pair = (ca.sqrt((1 - z) * (1 + z)), z)
            elif op == ca.OP_NEG:
                c, s = self.pair(args[0])
                pair = (c, -s)
            else:
                (ca_, sa), (cb, sb) = self.pair(args[0]), self.pair(args[1])
                if op == ca.OP_ADD:
                    pair = (ca_ * cb - sa * sb, sa * cb + ca_ * sb)
                else:
                    pair = (ca_ * cb + sa * sb, sa * cb - ca_ * sb)
            self.pairs[key] = pair
        return self.pairs[key]


def algebraic_angles(f: ca.Function) -> ca.Function:
    """``f`` with the sines and cosines of its inverse-trigonometric angles made algebraic.

    Parameters
    ----------
    f : casadi.Function
        An SX Function. One with no such sine or cosine is returned as it is (its generated code
        does not change).

    Returns
    -------
    casadi.Function
        The same name, inputs, outputs and sparsity, with common subexpressions merged.

    Raises
    ------
    TypeError
        ``f`` is not an SX Function, or has an operation of more than two operands.
    """
    if not f.is_a("SXFunction"):
        raise TypeError(f"f: expected an SX Function, got {f.class_name()} {f.name()!r}")
    if not _has_angle_trig(f):
        return f
    ins = f.sx_in()
    outs = [ca.SX(f.sparsity_out(i)) for i in range(f.n_out())]
    work: dict[int, ca.SX] = {}
    made: list[ca.SX] = []     # every node of the replay stays alive: a freed node's address (its
    angles = _Angles()         # element_hash) could be taken by a later one
    for k in range(f.n_instructions()):
        op, i_in, i_out = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            work[i_out[0]] = ins[i_in[0]].nz[i_in[1]]
        elif op == ca.OP_OUTPUT:
            outs[i_out[0]].nz[i_out[1]] = work[i_in[0]]
        elif op == ca.OP_CONST:
            work[i_out[0]] = ca.SX(f.instruction_constant(k))
        else:
            args = [work[i] for i in i_in]
            pair = angles.pair(args[0]) if op in (ca.OP_SIN, ca.OP_COS) else None
            if pair is not None:
                value = pair[0] if op == ca.OP_COS else pair[1]
            elif len(args) == 1:
                value = ca.SX.unary(op, args[0])
            elif len(args) == 2:
                value = ca.SX.binary(op, args[0], args[1])
            else:
                raise TypeError(f"f: operation {op} of {f.name()!r} takes {len(args)} operands")
            angles.note(value, op, args)
            made.append(value)
            work[i_out[0]] = value
    return ca.Function(f.name(), ins, outs, f.name_in(), f.name_out(), {"cse": True})


def angle_calls(f: ca.Function) -> dict[str, int]:
    """How many sin, cos, atan2, acos and asin operations ``f`` evaluates, by name."""
    names = {ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_ATAN2: "atan2", ca.OP_ACOS: "acos", ca.OP_ASIN: "asin"}
    count = dict.fromkeys(names.values(), 0)
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in names:
            count[names[op]] += 1
    return count
