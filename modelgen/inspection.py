"""What ``gpcgen inspect`` shows of a built model: sizes and the numeric matrices at a pose."""

from __future__ import annotations

from typing import Any

import numpy as np

from modelgen import friction
from modelgen.description import Link, RobotDescription
from modelgen.geometry import arm_reach
from modelgen.model import FUNCTION_NAMES, RobotModel, build


def parse_pose(text: str, dof: int) -> np.ndarray:
    """Parse ``"x,y[,phi]"`` into a pose of ``dof`` numbers; ValueError names what is wrong."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"--at: expected {dof} comma-separated numbers, got {text!r}") from None
    if len(values) != dof:
        raise ValueError(f"--at: expected {dof} numbers for a {dof}-DOF robot, got {len(values)} ({text!r})")
    return np.array(values)


def _matrix(value) -> list:
    return np.asarray(value, dtype=float).tolist()


def model_info(model: RobotModel, pose=None) -> dict:
    """Dimensions, expression sizes, work sizes and the matrices ``M, R, Ac, Bc`` at a pose.

    Parameters
    ----------
    model : RobotModel
        A built model.
    pose : array_like, shape (dof,), optional
        Platform pose (m, m[, rad]); the home pose by default. Raises
        :class:`modelgen.model.PoseError` when unreachable. The matrices are evaluated at zero
        velocity and, for the global model, zero motor torque.
    """
    x = model.home if pose is None else np.asarray(pose, dtype=float)
    s = model.check_pose(x)
    X = np.concatenate([x, np.zeros(model.dof)])
    Xg = np.concatenate([X, np.zeros(model.n_drives)])
    Ac, Bc = model.exact_linearization(X)
    Ag, Bg, cg = model.global_linearization(Xg)
    functions = {}
    for quantity in FUNCTION_NAMES:
        f = model.functions[quantity]
        entry = {"symbol": f.name(), "sz_w": int(f.sz_w()), "sz_iw": int(f.sz_iw())}
        if f.is_a("SXFunction"):
            entry["instructions"] = int(f.n_instructions())
        functions[quantity] = entry
    return {
        "model": {
            "dof": model.dof, "n_drives": model.n_drives, "nx": model.nx, "nxg": model.nxg,
            "n_physical": len(s), "linearization_form": model.form,
            "coordinates": model.coordinates,
        },
        "functions": functions,
        "at": {
            "pose": x.tolist(),
            "s": s.tolist(),
            "M": _matrix(model.mass_matrix(s)),
            "R": _matrix(model.null_space(x)),
            "RtT": _matrix(model.input_map(x)),
            "Ac": _matrix(Ac),
            "Bc": _matrix(Bc),
            "global_Ac": _matrix(Ag),
            "global_Bc": _matrix(Bg),
            "global_c": np.asarray(cg, dtype=float).ravel().tolist(),
        },
    }


def inspect_lines(desc: RobotDescription, as_json: bool = False, with_model: bool = True, pose=None) -> list[str]:
    """What ``gpcgen inspect`` prints: the description and, ``with_model``, the model at ``pose`` (home
    by default), as text lines or as one JSON document."""
    import json

    info = describe(desc)
    part = model_info(build(desc), pose) if with_model else None
    if as_json:
        return [json.dumps(info if part is None else {**info, **part}, indent=2)]
    return description_lines(info) + (model_lines(part) if part is not None else [])


def describe(desc: RobotDescription) -> dict[str, Any]:
    """Everything ``gpcgen inspect`` shows, as a JSON-serialisable dict (SI units throughout).

    Keys: ``name, summary, schema, file, sha256, dof, n_arms, n_drives, driven_arms, gravity,
    coordinates {s, x}, platform, arms, drives, home``. Arms are numbered from 1, as ``arm[k]`` in
    the messages and ``th{k}p`` in the coordinates (``driven_arms`` lists such numbers). Each arm
    has its ``number``, its two coordinate names, base, attach, elbow, links, drive key, and
    ``reach_home`` (base-to-attachment distance at home) with ``reach_range``
    ``(|l1 - l2|, l1 + l2)``. Each drive has its datasheet values plus the derived
    ``reflected_rotor_inertia = ratio^2 J`` (added to the proximal link, docs/conventions.md section 3),
    ``electrical_time_constant = L / R`` and, when ``max_current`` is given, the joint torque it
    gives, ``ratio * eta * k_t * max_current`` (paper 001, eqs 22-25); a drive with friction also its
    five friction keys and the totals at the joint, ``joint_viscous_friction_total = b`` and
    ``joint_coulomb_friction_total = c`` (:mod:`modelgen.friction`).
    """
    arms = []
    for i, arm in enumerate(desc.arms):
        l1, l2 = arm.proximal.length, arm.distal.length
        arms.append({
            "number": i + 1,
            "coordinates": [f"th{i + 1}p", f"th{i + 1}d"],
            "base": list(arm.base),
            "attach": list(arm.attach),
            "elbow": arm.elbow,
            "proximal": _link_dict(arm.proximal),
            "distal": _link_dict(arm.distal),
            "drive": arm.drive.name if arm.drive is not None else None,
            "reach_home": arm_reach(desc, i, desc.home),
            "reach_range": [abs(l1 - l2), l1 + l2],
        })
    drives = {}
    for key, d in desc.drives.items():
        entry = {
            "resistance": d.resistance,
            "inductance": d.inductance,
            "torque_constant": d.torque_constant,
            "speed_constant": d.speed_constant,
            "rotor_inertia": d.rotor_inertia,
            "gear_ratio": d.gear_ratio,
            "efficiency": d.efficiency,
            "max_voltage": d.max_voltage,
            "max_current": d.max_current,
            "reflected_rotor_inertia": d.gear_ratio ** 2 * d.rotor_inertia,
            "electrical_time_constant": d.inductance / d.resistance,
            "joint_torque_at_max_current": (d.gear_ratio * d.efficiency * d.torque_constant
                                            * d.max_current if d.max_current is not None else None),
            "arms": [i + 1 for i, arm in enumerate(desc.arms)
                     if arm.drive is not None and arm.drive.name == key],
        }
        if any(getattr(d, name) != 0.0 for name in friction.KEYS if name != "coulomb_smoothing"):
            b, c, _ = friction.joint_coefficients(d)
            entry.update({name: getattr(d, name) for name in friction.KEYS},
                         joint_viscous_friction_total=b, joint_coulomb_friction_total=c)
        drives[key] = entry
    platform = {"mass": desc.platform.mass}
    if desc.dof == 3:
        platform.update(inertia=desc.platform.inertia, com=list(desc.platform.com))
    return {
        "name": desc.name,
        "summary": desc.summary,
        "schema": desc.schema,
        "file": str(desc.path) if desc.path is not None else None,
        "sha256": desc.sha256,
        "dof": desc.dof,
        "n_arms": desc.n_arms,
        "n_drives": desc.n_drives,
        "driven_arms": [i + 1 for i in desc.driven],
        "gravity": list(desc.gravity),
        "coordinates": {"s": list(desc.coordinates_s), "x": list(desc.coordinates_x)},
        "platform": platform,
        "arms": arms,
        "drives": drives,
        "home": list(desc.home),
    }


def _link_dict(link: Link) -> dict[str, float]:
    return {"length": link.length, "mass": link.mass, "com": link.com, "com_offset": link.com_offset,
            "inertia": link.inertia}


# ---- text form (gpcgen inspect) ------------------------------------------------------------


def _matrix_lines(name: str, value, unit: str = "") -> list[str]:
    out: list[str] = []
    arr = np.atleast_2d(np.asarray(value, dtype=float))
    out.append(f"{name} ({arr.shape[0]} x {arr.shape[1]}){' ' + unit if unit else ''}:")
    for row in arr:
        out.append("    " + " ".join(f"{v:11.4g}" for v in row))
    return out


def model_lines(part: dict) -> list[str]:
    """Text form of :func:`model_info` (``gpcgen inspect``), one string a line."""
    out: list[str] = []
    m = part["model"]
    out.append(f"model: nx = {m['nx']} (X = {' '.join(m['coordinates']['X'])}), "
               f"nxg = {m['nxg']} (+ {' '.join(m['coordinates']['Xg'][m['nx']:])}), "
               f"{m['n_physical']} physical coordinates, linearisation '{m['linearization_form']}'")
    out.append("functions (SX instructions, work sizes w / iw):")
    for f in part["functions"].values():
        size = f"{f['instructions']:>6}" if "instructions" in f else "   (MX)"
        out.append(f"    {f['symbol']:<42}{size}   w {f['sz_w']:>5}  iw {f['sz_iw']:>4}")
    at = part["at"]
    out.append(f"at pose {', '.join(f'{v:.6g}' for v in at['pose'])} (zero velocity):")
    out += _matrix_lines("M(s)", at["M"])
    out += _matrix_lines("R(x) = ds/dx", at["R"])
    out += _matrix_lines("R^T T", at["RtT"])
    out += _matrix_lines("Ac", at["Ac"])
    out += _matrix_lines("Bc", at["Bc"])
    return out


_DRIVE_UNITS = {
    "resistance": "ohm", "inductance": "H", "torque_constant": "Nm/A", "speed_constant": "V s/rad",
    "rotor_inertia": "kg m^2", "gear_ratio": "", "efficiency": "", "max_voltage": "V",
    "max_current": "A", "reflected_rotor_inertia": "kg m^2", "electrical_time_constant": "s",
    "joint_torque_at_max_current": "Nm", "motor_viscous_friction": "Nm s/rad", "motor_coulomb_friction": "Nm",
    "joint_viscous_friction": "Nm s/rad", "joint_coulomb_friction": "Nm", "coulomb_smoothing": "rad/s",
    "joint_viscous_friction_total": "Nm s/rad", "joint_coulomb_friction_total": "Nm",
}


def _g(value) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_g(v) for v in value) + "]"
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def description_lines(info: dict) -> list[str]:
    """Text form of :func:`describe` (``gpcgen inspect``), one string a line; keys it does not know
    are shown as JSON."""
    import json

    out: list[str] = []

    shown = {"name", "summary", "schema", "file", "sha256", "dof", "n_arms", "n_drives", "driven_arms",
             "gravity", "coordinates", "platform", "arms", "drives", "home"}
    kind = "point platform" if info["dof"] == 2 else "rigid platform"
    driven = ", ".join(str(k) for k in info["driven_arms"])
    out.append(f"{info['name']}: {info['summary']}")
    out.append(f"  file     {info['file']}")
    out.append(f"  sha256   {info['sha256']}")
    out.append(f"  schema   {info['schema']}")
    out.append(f"  dof      {info['dof']} ({kind}); {info['n_arms']} arms, {info['n_drives']} driven "
               f"(arms {driven})")
    out.append(f"  gravity  {_g(info['gravity'])} m/s^2")
    out.append(f"  s        {' '.join(info['coordinates']['s'])}")
    out.append(f"  x        {' '.join(info['coordinates']['x'])}")
    home = ", ".join(f"{c} = {_g(v)}" for c, v in zip(info["coordinates"]["x"], info["home"]))
    out.append(f"  home     {home}  ({'m' if info['dof'] == 2 else 'm, m, rad'})")
    p = info["platform"]
    extra = f", inertia {_g(p['inertia'])} kg m^2, com {_g(p['com'])} m" if "inertia" in p else ""
    out.append(f"platform: mass {_g(p['mass'])} kg{extra}")
    for arm in info["arms"]:
        drive = arm["drive"] if arm["drive"] is not None else "none (passive)"
        out.append(f"arm {arm['number']} ({', '.join(arm['coordinates'])}): base {_g(arm['base'])} m, "
                   f"attach {_g(arm['attach'])} m, elbow {arm['elbow']:+d}, drive {drive}")
        for part in ("proximal", "distal"):
            link = arm[part]
            out.append(f"    {part:<9}length {_g(link['length'])} m, mass {_g(link['mass'])} kg, "
                       f"com {_g(link['com'])} m, inertia {_g(link['inertia'])} kg m^2")
        lo, hi = arm["reach_range"]
        out.append(f"    reach at home {_g(arm['reach_home'])} m, range ({_g(lo)}, {_g(hi)}) m")
    for key, d in info["drives"].items():
        used = ", ".join(str(k) for k in d["arms"]) or "no arm"
        out.append(f"drive {key} (arms {used}):")
        values = [f"{k} {_g(v)} {_DRIVE_UNITS.get(k, '')}".rstrip()
                  for k, v in d.items() if k != "arms" and v is not None]
        for start in range(0, len(values), 3):
            out.append("    " + ", ".join(values[start:start + 3]))
    for key, value in info.items():
        if key not in shown:
            out.append(f"{key}: {json.dumps(value)}")
    return out
