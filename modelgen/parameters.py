"""The parameters of a robot description, and a description with some of them kept symbolic.

Every number of a robot file that enters the model has a parameter name (:func:`parameter_table`):

=========  ========================================================  ===========
group      names (arm ``k`` from 1, link ``p`` proximal, ``d`` distal)  unit
=========  ========================================================  ===========
mass       ``m_kp``, ``m_kd``, ``m_platform``                          kg
inertia    ``I_kp``, ``I_kd``, ``I_platform`` (rigid platform)         kg m^2
length     ``l_kp``, ``l_kd``                                          m
com        ``lc_kp``, ``lc_kd`` (along), ``lo_kp``, ``lo_kd`` (across);  m
           ``xc_platform``, ``yc_platform``
base       ``bx_k``, ``by_k``                                          m
attach     ``ax_k``, ``ay_k`` (rigid platform)                         m
gravity    ``g_x``, ``g_y``                                            m/s^2
drive      per driven arm: ``Ra_k``, ``L_k``, ``kt_k``, ``ke_k``,       ohm, H, Nm/A,
           ``ratio_k``, ``eta_k``, ``Jr_k``                            V s/rad, -, -, kg m^2
=========  ========================================================  ===========

A drive's parameters are per driven arm (two arms with the same drive key get two sets), so that
``ratio_1`` reads as the gear of arm 1. :func:`symbolic_description` replaces the chosen numbers of a
description by SX symbols of these names (:func:`with_values` by any values); the model's derivation (:mod:`modelgen.derivation`) then
gives expressions in them. The numeric model and its generated code never see these symbols.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca

from modelgen.description import Link, RobotDescription
from modelgen.errors import GpcgenError

__all__ = ["GROUPS", "EquationError", "Parameter", "parameter_table", "resolve_symbols",
           "symbolic_description", "with_values"]

#: The parameter groups, as ``--symbols`` takes them (besides single names and ``all``).
GROUPS = ("mass", "inertia", "length", "com", "base", "attach", "gravity", "drive")

# drive parameter name -> (Drive attribute, unit)
_DRIVE_FIELDS = (("Ra", "resistance", "ohm"), ("L", "inductance", "H"), ("kt", "torque_constant", "Nm/A"),
                 ("ke", "speed_constant", "V s/rad"), ("ratio", "gear_ratio", ""),
                 ("eta", "efficiency", ""), ("Jr", "rotor_inertia", "kg m^2"))


class EquationError(GpcgenError, ValueError):
    """A request of the symbolic inspection that names an unknown quantity, parameter or option."""


@dataclass(frozen=True)
class Parameter:
    """One number of a robot description that enters the model.

    Attributes
    ----------
    name : str
        The symbol's name (``m_1p``, ``l_2d``, ``Ra_1``).
    group : str
        One of :data:`GROUPS`.
    key : str
        Where it is in the robot file (``arm[1].proximal.mass``, ``drives.re25.resistance``).
    unit : str
        SI unit, empty for a pure number.
    value : float
        The file's value.
    """

    name: str
    group: str
    key: str
    unit: str
    value: float


def parameter_table(desc: RobotDescription) -> list[Parameter]:
    """Every parameter of ``desc`` in a fixed order: per arm its links, base, attach and drive, then
    the platform and gravity."""
    out: list[Parameter] = []
    add = lambda *a: out.append(Parameter(*a))  # noqa: E731
    for k, arm in enumerate(desc.arms, 1):
        for tag, part, link in (("p", "proximal", arm.proximal), ("d", "distal", arm.distal)):
            where = f"arm[{k}].{part}"
            add(f"m_{k}{tag}", "mass", f"{where}.mass", "kg", link.mass)
            add(f"I_{k}{tag}", "inertia", f"{where}.inertia", "kg m^2", link.inertia)
            add(f"l_{k}{tag}", "length", f"{where}.length", "m", link.length)
            add(f"lc_{k}{tag}", "com", f"{where}.com", "m", link.com)
            add(f"lo_{k}{tag}", "com", f"{where}.com_offset", "m", link.com_offset)
        add(f"bx_{k}", "base", f"arm[{k}].base[0]", "m", arm.base[0])
        add(f"by_{k}", "base", f"arm[{k}].base[1]", "m", arm.base[1])
        if desc.dof == 3:
            add(f"ax_{k}", "attach", f"arm[{k}].attach[0]", "m", arm.attach[0])
            add(f"ay_{k}", "attach", f"arm[{k}].attach[1]", "m", arm.attach[1])
        if arm.drive is not None:
            for prefix, attr, unit in _DRIVE_FIELDS:
                add(f"{prefix}_{k}", "drive", f"drives.{arm.drive.name}.{attr} (arm[{k}])", unit,
                    getattr(arm.drive, attr))
    add("m_platform", "mass", "platform.mass", "kg", desc.platform.mass)
    if desc.dof == 3:
        add("I_platform", "inertia", "platform.inertia", "kg m^2", desc.platform.inertia)
        add("xc_platform", "com", "platform.com[0]", "m", desc.platform.com[0])
        add("yc_platform", "com", "platform.com[1]", "m", desc.platform.com[1])
    add("g_x", "gravity", "gravity[0]", "m/s^2", desc.gravity[0])
    add("g_y", "gravity", "gravity[1]", "m/s^2", desc.gravity[1])
    return out


def resolve_symbols(desc: RobotDescription, spec) -> tuple[str, ...]:
    """The parameter names that ``spec`` asks to keep symbolic, in :func:`parameter_table` order.

    Parameters
    ----------
    desc : RobotDescription
    spec : str or iterable of str or None
        Comma-separated (or a list of) group names of :data:`GROUPS`, parameter names, or ``all``;
        None or empty for none.

    Raises
    ------
    EquationError
        For a name that is neither a group nor a parameter of this robot; the one-line message lists
        the valid ones.
    """
    if spec is None:
        return ()
    items = [p.strip() for p in (spec.split(",") if isinstance(spec, str) else spec)]
    items = [p for p in items if p]
    table = parameter_table(desc)
    names = [p.name for p in table]
    chosen: set[str] = set()
    for item in items:
        if item == "all":
            chosen.update(names)
        elif item in GROUPS:
            chosen.update(p.name for p in table if p.group == item)
        elif item in names:
            chosen.add(item)
        else:
            raise EquationError(f"--symbols: unknown parameter or group {item!r} for robot {desc.name!r}; valid: "
                                f"all, groups {', '.join(GROUPS)}, parameters {', '.join(names)}")
    return tuple(n for n in names if n in chosen)


def symbolic_description(desc: RobotDescription, names) -> tuple[RobotDescription, dict]:
    """A copy of ``desc`` with the parameters ``names`` replaced by SX symbols of those names.

    Returns
    -------
    RobotDescription
        For the derivation only (:func:`modelgen.derivation.derive`): its numbers are floats or
        ``casadi.SX`` scalars, and it must not be checked, built or written.
    dict of str to casadi.SX
        The symbols by name, in :func:`parameter_table` order.
    """
    names = set(names)
    symbols = {p.name: ca.SX.sym(p.name) for p in parameter_table(desc) if p.name in names}
    return with_values(desc, symbols), symbols


def with_values(desc: RobotDescription, values: dict) -> RobotDescription:
    """A copy of ``desc`` with the parameters named in ``values`` set to those values.

    Parameters
    ----------
    desc : RobotDescription
    values : dict of str to float or casadi.SX
        Parameter names of :func:`parameter_table` and their new values (numbers, or SX symbols as
        :func:`symbolic_description` gives them), in the parameters' units.

    Raises
    ------
    EquationError
        For a name that is not a parameter of this robot.
    """
    known = {p.name for p in parameter_table(desc)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise EquationError(f"unknown parameter(s) {', '.join(unknown)} for robot {desc.name!r}; valid: "
                            f"{', '.join(p.name for p in parameter_table(desc))}")

    def val(name, number):
        return values.get(name, number)

    def link(link_: Link, k: int, tag: str) -> Link:
        return Link(length=val(f"l_{k}{tag}", link_.length), mass=val(f"m_{k}{tag}", link_.mass),
                    com=val(f"lc_{k}{tag}", link_.com), inertia=val(f"I_{k}{tag}", link_.inertia),
                    com_offset=val(f"lo_{k}{tag}", link_.com_offset))

    arms = []
    for k, arm in enumerate(desc.arms, 1):
        drive = arm.drive
        if drive is not None:
            drive = dataclasses.replace(drive, **{attr: val(f"{prefix}_{k}", getattr(drive, attr))
                                                  for prefix, attr, _ in _DRIVE_FIELDS})
        attach = (val(f"ax_{k}", arm.attach[0]), val(f"ay_{k}", arm.attach[1])) if desc.dof == 3 else arm.attach
        arms.append(dataclasses.replace(
            arm, base=(val(f"bx_{k}", arm.base[0]), val(f"by_{k}", arm.base[1])), attach=attach,
            proximal=link(arm.proximal, k, "p"), distal=link(arm.distal, k, "d"), drive=drive))
    platform = desc.platform
    if desc.dof == 3:
        platform = dataclasses.replace(platform, mass=val("m_platform", platform.mass),
                                       inertia=val("I_platform", platform.inertia),
                                       com=(val("xc_platform", platform.com[0]), val("yc_platform", platform.com[1])))
    else:
        platform = dataclasses.replace(platform, mass=val("m_platform", platform.mass))
    gravity = (val("g_x", desc.gravity[0]), val("g_y", desc.gravity[1]))
    return dataclasses.replace(desc, arms=tuple(arms), platform=platform, gravity=gravity)

