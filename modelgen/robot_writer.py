"""A robot description written back as a robot file (``docs/robot-format.md``) that the loader reads as it was.

:func:`robot_file_text` writes every value of a :class:`modelgen.description.RobotDescription` with
Python's shortest round-trip decimal, so that loading the text gives the same numbers; comment lines
may go before it. Each driven arm gets a drive table of its own (``<drive>-arm<k>``) when
``per_arm_drives`` is set, so that arms that shared a drive can carry different rotor inertias and
friction.
"""

from __future__ import annotations

import json

from modelgen.friction import KEYS as FRICTION_KEYS

__all__ = ["robot_file_text"]

_DRIVE_KEYS = ("resistance", "inductance", "torque_constant", "speed_constant", "rotor_inertia", "gear_ratio",
               "efficiency", "max_voltage", "max_current")


def _num(v) -> str:
    v = float(v)
    return repr(v)


def _vec(v) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _link(link) -> str:
    offset = f", com_offset = {_num(link.com_offset)}" if link.com_offset != 0.0 else ""
    return (f"{{ length = {_num(link.length)}, mass = {_num(link.mass)}, com = {_num(link.com)}, "
            f"inertia = {_num(link.inertia)}{offset} }}")


def robot_file_text(desc, comments=(), per_arm_drives: bool = False) -> str:
    """The TOML text of ``desc``, with ``comments`` (lines, without ``#``) first.

    Parameters
    ----------
    desc : RobotDescription
    comments : sequence of str
    per_arm_drives : bool
        One drive table per driven arm, ``<drive name>-arm<k>``, instead of the file's shared tables.
    """
    out = [f"# {line}".rstrip() for line in comments]
    out += ["", "schema = 1", f"name = {json.dumps(desc.name)}", f"summary = {json.dumps(desc.summary)}",
            f"dof = {desc.dof}", f"gravity = {_vec(desc.gravity)}", "", "[platform]",
            f"mass = {_num(desc.platform.mass)}"]
    if desc.dof == 3:
        out += [f"inertia = {_num(desc.platform.inertia)}", f"com = {_vec(desc.platform.com)}"]
    tables = {}
    for k, arm in enumerate(desc.arms, 1):
        out += ["", "[[arm]]", f"base = {_vec(arm.base)}"]
        if desc.dof == 3:
            out.append(f"attach = {_vec(arm.attach)}")
        out += [f"elbow = {arm.elbow}", f"proximal = {_link(arm.proximal)}", f"distal   = {_link(arm.distal)}"]
        if arm.drive is not None:
            key = f"{arm.drive.name}-arm{k}" if per_arm_drives else arm.drive.name
            tables.setdefault(key, arm.drive)
            out.append(f"drive = {json.dumps(key)}")
    for key, drive in tables.items():
        out += ["", f"[drives.{json.dumps(key)}]"]
        for name in (*_DRIVE_KEYS, *FRICTION_KEYS):
            value = getattr(drive, name)
            if value is not None:
                out.append(f"{name} = {_num(value)}")
    out += ["", "[workspace]", f"home = {_vec(desc.home)}"]
    return "\n".join(out) + "\n"
