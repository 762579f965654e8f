"""One physically consistent set of physical parameters with the identified base parameters.

The base parameters ``theta_b = K theta`` do not fix ``theta``; :func:`consistent_parameters` takes
the one closest to the robot file's own ``theta_0`` in the scaled norm ``||D^-1 (theta - theta_0)||``
(``D`` the magnitudes of ``theta_0``, or of the parameters of the same unit where ``theta_0`` is zero)
subject to

* ``K theta = theta_b`` for the identified base parameters, and
* ``my = 0`` for every link: the robot format puts a link's centre of mass on the line of its joints
  (``docs/robot-format.md``). A base parameter made of link ``my`` alone (``my_1d``) cannot be written,
  and is left out of the constraints (written as 0, its identified value and deviation reported beside).

It is the least-norm solution ``theta = theta_0 + D (C D)^+ (d - C theta_0)``; parameters without
effect (a proximal link's mass on its fixed joint) keep the file's values.

Physical consistency is **checked, not imposed**: the solution's link and platform masses must be
positive, their inertias about the centre of mass ``Io - (mx^2 + my^2) / m`` not negative, the rotor
inertias and the friction coefficients not negative; otherwise :class:`ConsistencyError` names every
parameter that breaks it, with its value. The friction is written at the joint
(``joint_viscous_friction = fv_k``, ``joint_coulomb_friction = fc_k``, the motor's set to zero: only the sum
reaches the dynamics), the rotor inertia as ``Jm_k / ratio^2``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from modelgen.errors import GpcgenError
from modelgen.regressor import parameters

__all__ = ["ConsistencyError", "consistent_parameters", "with_parameters"]


class ConsistencyError(GpcgenError, ValueError):
    """Identified base parameters whose closest physical parameters are not physically consistent."""


def _scales(table) -> np.ndarray:
    values = np.array([p.value for p in table], dtype=float)
    out = np.abs(values)
    for unit in {p.unit for p in table}:
        same = [j for j, p in enumerate(table) if p.unit == unit]
        nonzero = out[same][out[same] > 0]
        fill = float(np.median(nonzero)) if nonzero.size else 1.0
        for j in same:
            if out[j] == 0:
                out[j] = fill
    return out


def _link_my(table) -> list[int]:
    return [j for j, p in enumerate(table) if p.name.startswith("my_") and p.name != "my_platform"]


def consistent_parameters(desc, base, theta_b) -> tuple[np.ndarray, list[int]]:
    """``theta`` (p,) closest to the file's with ``K theta = theta_b`` and link ``my = 0`` (module docstring).

    Returns
    -------
    theta : numpy.ndarray
    unwritable : list of int
        The base parameters (indices into ``base.base``) made of link ``my`` alone, left out.
    """
    table = parameters(desc)
    theta0 = np.array([p.value for p in table], dtype=float)
    D = _scales(table)
    my = _link_my(table)
    K = np.asarray(base.K, dtype=float)
    unwritable = [r for r in range(K.shape[0]) if set(np.nonzero(K[r])[0]) <= set(my)]
    rows = [r for r in range(K.shape[0]) if r not in unwritable]
    E = np.zeros((len(my), len(table)))
    E[np.arange(len(my)), my] = 1.0
    C = np.vstack([K[rows], E])
    d = np.concatenate([np.asarray(theta_b, dtype=float)[rows], np.zeros(len(my))])
    z = np.linalg.pinv(C * D) @ (d - C @ theta0)
    return theta0 + D * z, unwritable


def with_parameters(desc, theta, name: str | None = None, summary: str | None = None):
    """The description with the physical values of ``theta`` (module docstring), checked.

    Raises
    ------
    ConsistencyError
        A mass not positive, an inertia about the centre of mass, a rotor inertia or a friction
        coefficient negative (each named with its value).
    """
    table = parameters(desc)
    v = {p.name: float(x) for p, x in zip(table, theta)}
    bad = []

    def body(tag, what, m, mx, my, Io):
        if not m > 0:
            bad.append(f"m_{tag} = {m:.4g} kg (the mass of {what} must be positive)")
            return m, (0.0, 0.0), 0.0
        inertia = Io - (mx * mx + my * my) / m
        if inertia < 0:
            bad.append(f"the inertia of {what} about its centre of mass, Io_{tag} - (mx^2 + my^2) / m = "
                       f"{inertia:.4g} kg m^2, is negative")
        return m, (mx / m, my / m), max(inertia, 0.0)

    arms = []
    for k, arm in enumerate(desc.arms, 1):
        links = []
        for tag, part, link in (("p", "proximal", arm.proximal), ("d", "distal", arm.distal)):
            t = f"{k}{tag}"
            m, com, inertia = body(t, f"arm {k}'s {part} link", v[f"m_{t}"], v[f"mx_{t}"], 0.0, v[f"Io_{t}"])
            links.append(dataclasses.replace(link, mass=m, com=com[0], inertia=inertia))
        drive = arm.drive
        if drive is not None:
            Jm, fv, fc = v[f"Jm_{k}"], v[f"fv_{k}"], v[f"fc_{k}"]
            for label, x, unit in (("Jm", Jm, "kg m^2"), ("fv", fv, "Nm s/rad"), ("fc", fc, "Nm")):
                if x < 0:
                    bad.append(f"{label}_{k} = {x:.4g} {unit} (must not be negative)")
            drive = dataclasses.replace(drive, rotor_inertia=max(Jm, 0.0) / drive.gear_ratio**2,
                                        joint_viscous_friction=max(fv, 0.0), joint_coulomb_friction=max(fc, 0.0),
                                        motor_viscous_friction=0.0, motor_coulomb_friction=0.0)
        arms.append(dataclasses.replace(arm, proximal=links[0], distal=links[1], drive=drive))
    p = desc.platform
    if desc.dof == 3:
        m, com, inertia = body("platform", "the platform", v["m_platform"], v["mx_platform"], v["my_platform"],
                               v["Io_platform"])
        platform = dataclasses.replace(p, mass=m, com=com, inertia=inertia)
    else:
        m = v["m_platform"]
        if not m > 0:
            bad.append(f"m_platform = {m:.4g} kg (the mass of the platform must be positive)")
        platform = dataclasses.replace(p, mass=m)
    if bad:
        raise ConsistencyError("the identified base parameters have no physically consistent solution near the "
                               f"robot file's parameters: {'; '.join(bad)}")
    drives = {a.drive.name: a.drive for a in arms if a.drive is not None}
    return dataclasses.replace(desc, arms=tuple(arms), platform=platform, drives=drives,
                               name=desc.name if name is None else name,
                               summary=desc.summary if summary is None else summary)
