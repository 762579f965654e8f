"""What ``gpcgen inspect`` shows of a built model: sizes and the numeric matrices at a pose."""

from __future__ import annotations

from typing import Any

import numpy as np

from .description import Link, RobotDescription
from .geometry import arm_reach
from .model import FUNCTION_NAMES, RobotModel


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
    gives, ``ratio * eta * k_t * max_current`` (paper 001, eqs 22-25).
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
    return {"length": link.length, "mass": link.mass, "com": link.com, "inertia": link.inertia}
