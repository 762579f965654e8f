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

Physical consistency (a body's mass positive, its inertia about the centre of mass
``Io - (mx^2 + my^2) / m`` and a rotor's inertia not negative, a friction coefficient not negative) is
reached by a **constrained solve on an active set of bodies**: a friction coefficient identified
negative (zero friction within the noise) is written as 0; a body whose solution is inconsistent
keeps the robot file's centre of mass and inertia about it (two or three linear constraints on its
``m, mx, my, Io``, its mass left free; its mass too if that is not enough; a rotor keeps its inertia),
and the solve is repeated with the other parameters taking up the base parameters, until every body
is consistent. When the base parameters can
no longer be met, :class:`ConsistencyError` says which; :func:`with_parameters` checks the result
again, naming every parameter that breaks consistency with its value. The friction is written at the joint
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


def _bodies(table) -> dict:
    """Body tag -> the indices of its parameters (``m, mx, my, Io``; a rotor ``Jm_k`` is a body of its own)."""
    out: dict = {}
    for j, p in enumerate(table):
        kind, _, tag = p.name.partition("_")
        if kind in ("m", "mx", "my", "Io", "Jm"):
            out.setdefault(tag if kind != "Jm" else f"rotor {tag}", []).append(j)
    return out


def _inconsistent(table, theta, bodies) -> list[str]:
    """The bodies of ``theta`` that break physical consistency (module docstring)."""
    v = {p.name: float(x) for p, x in zip(table, theta)}
    bad = []
    for tag, idx in bodies.items():
        if tag.startswith("rotor"):
            if theta[idx[0]] < 0:
                bad.append(tag)
            continue
        m = v[f"m_{tag}"]
        mx, my = v.get(f"mx_{tag}", 0.0), v.get(f"my_{tag}", 0.0)
        if not m > 0 or v.get(f"Io_{tag}", m) * m < mx * mx + my * my:
            bad.append(tag)
    return bad


def _row(p: int, entries: dict) -> np.ndarray:
    out = np.zeros(p)
    for j, c in entries.items():
        out[j] += c
    return out


def _keep_rows(table, theta0, bodies, tag, count: int) -> list:
    """Constraints ``(row, value)`` that keep body ``tag`` at the file's centre of mass and inertia about
    it, its mass free (``count`` 1), or its mass too (``count`` 2); a rotor keeps its inertia."""
    p = len(table)
    idx = {table[j].name.partition("_")[0]: j for j in bodies[tag]}
    if tag.startswith("rotor"):
        return [(_row(p, {idx["Jm"]: 1.0}), theta0[idx["Jm"]])]
    m0 = theta0[idx["m"]]
    if count > 1 or "mx" not in idx:
        return [(_row(p, {j: 1.0}), theta0[j]) for j in idx.values()]
    cx, cy = theta0[idx["mx"]] / m0, theta0[idx["my"]] / m0
    ic = theta0[idx["Io"]] - m0 * (cx * cx + cy * cy)
    return [(_row(p, {idx["mx"]: 1.0, idx["m"]: -cx}), 0.0), (_row(p, {idx["my"]: 1.0, idx["m"]: -cy}), 0.0),
            (_row(p, {idx["Io"]: 1.0, idx["m"]: -(cx * cx + cy * cy)}), ic)]


def consistent_parameters(desc, base, theta_b) -> tuple[np.ndarray, dict]:
    """``theta`` (p,) closest to the file's with ``K theta = theta_b``, link ``my = 0`` and every body
    consistent (module docstring).

    Returns
    -------
    theta : numpy.ndarray
    notes : dict
        ``unwritable``: base parameters (indices into ``base.base``) of link ``my`` alone, left out;
        ``clipped``: friction coefficients identified negative, written as 0; ``kept``: the bodies kept
        at the robot file's centre of mass and inertia about it.

    Raises
    ------
    ConsistencyError
        With the inconsistent bodies kept so, the base parameters cannot be met.
    """
    table = parameters(desc)
    p = len(table)
    names = [q.name for q in table]
    theta0 = np.array([q.value for q in table], dtype=float)
    theta_b = np.asarray(theta_b, dtype=float)
    D = _scales(table)
    my = _link_my(table)
    K = np.asarray(base.K, dtype=float)
    unwritable = [r for r in range(K.shape[0]) if set(np.nonzero(K[r])[0]) <= set(my)]
    fixed = [(_row(p, {j: 1.0}), 0.0) for j in my]
    clipped = []
    for r in range(K.shape[0]):
        single = np.nonzero(K[r])[0]
        if single.size == 1 and names[single[0]].startswith(("fv_", "fc_")) and theta_b[r] < 0:
            clipped.append(r)
            fixed.append((_row(p, {int(single[0]): 1.0}), 0.0))
    bodies = _bodies(table)
    kept: dict = {}
    rows = [r for r in range(K.shape[0]) if r not in unwritable and r not in clipped]
    for _ in range(2 * len(bodies) + 1):
        extra = fixed + [c for tag, n in kept.items() for c in _keep_rows(table, theta0, bodies, tag, n)]
        C = np.vstack([K[rows]] + [a for a, _ in extra])
        d = np.concatenate([theta_b[rows], [v for _, v in extra]])
        theta = theta0 + D * (np.linalg.pinv(C * D) @ (d - C @ theta0))
        for a, v in extra:                  # a pinned parameter exactly, not its rounding
            if np.count_nonzero(a) == 1:
                theta[int(np.nonzero(a)[0][0])] = v
        miss = np.abs(K[rows] @ theta - theta_b[rows])
        if np.any(miss > 1e-9 * np.maximum(np.abs(K[rows]) @ np.abs(theta), 1e-300)):
            worst = [base.base[rows[j]].name for j in np.argsort(-miss)[:3] if miss[j] > 0]
            raise ConsistencyError(f"the identified base parameters have no physically consistent solution near "
                                   f"the robot file's parameters: with {', '.join(kept)} kept at the file's centre "
                                   f"of mass and inertia (their solution was inconsistent) {', '.join(worst)} "
                                   f"cannot be met")
        bad = _inconsistent(table, theta, bodies)
        if not bad:
            return theta, {"unwritable": unwritable, "clipped": clipped, "kept": list(kept)}
        for tag in bad:                     # first its centre of mass and inertia, then its mass too
            kept[tag] = kept.get(tag, 0) + 1
    raise ConsistencyError("the identified base parameters have no physically consistent solution near the robot "
                           f"file's parameters (bodies {', '.join(kept)} inconsistent)")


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
