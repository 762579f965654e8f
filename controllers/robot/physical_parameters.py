"""One physically consistent set of physical parameters with the identified base parameters.

The base parameters ``theta_b = K theta`` do not fix ``theta``; :func:`consistent_parameters` takes
the one closest to the robot file's own ``theta_0`` in the scaled norm ``||D^-1 (theta - theta_0)||``
(``D`` the magnitudes of ``theta_0``, or of the parameters of the same unit where ``theta_0`` is zero)
subject to ``K theta = theta_b`` for the identified base parameters. A link's ``my`` is written as
its ``com_offset = my / m`` (``docs/robot-format.md``), so every base parameter is written as identified.

It is the least-norm solution ``theta = theta_0 + D (C D)^+ (d - C theta_0)``; parameters without
effect (a proximal link's mass on its fixed joint) keep the file's values.

Physical consistency is **imposed by a constrained solve**: a friction coefficient identified
negative (zero friction within the noise) is written as 0; when the closest solution has a body that
is not consistent, the solve minimises the same distance subject to ``m >= FLOOR m_0`` and
``Io - (mx^2 + my^2) / m >= FLOOR I_c0`` for every body (``m_0``, ``I_c0`` the file's mass and inertia
about the centre of mass; a rotor's inertia ``>= 0``) by Gauss-Newton on a quadratic penalty of the
violated conditions in the null space of the equality constraints, the penalty raised to ``1e12``.
When no consistent solution meets the base parameters, :class:`ConsistencyError` names the bodies
that stay inconsistent; :func:`with_parameters` checks the result again, naming every parameter that
breaks consistency with its value. The friction is written at the joint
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


#: A consistent body keeps at least this fraction of the robot file's mass and of its inertia about the
#: centre of mass; a rotor's inertia is not negative.
FLOOR = 1e-2
#: Penalty weights of the constrained solve, increasing (relative to the unit-scaled distance).
PENALTIES = tuple(10.0 ** k for k in range(2, 13, 2))


def _margins(table, theta, bodies, theta0):
    """Per consistency condition: ``(g(theta) - floor, gradient of g, body)`` (module docstring)."""
    v = {q.name: j for j, q in enumerate(table)}
    out = []
    for tag, idx in bodies.items():
        if tag.startswith("rotor"):
            j = idx[0]
            grad = np.zeros(len(table))
            grad[j] = 1.0
            out.append((theta[j], grad, tag))
            continue
        jm = v[f"m_{tag}"]
        grad = np.zeros(len(table))
        grad[jm] = 1.0
        out.append((theta[jm] - FLOOR * theta0[jm], grad, tag))
        if f"Io_{tag}" not in v or not theta[jm] > 0:      # the inertia's condition once the mass is positive
            continue
        jx, jy, jo = v[f"mx_{tag}"], v[f"my_{tag}"], v[f"Io_{tag}"]
        m, mx, my, Io = theta[jm], theta[jx], theta[jy], theta[jo]
        m0 = theta0[jm]
        ic0 = theta0[jo] - (theta0[jx] ** 2 + theta0[jy] ** 2) / m0
        mm = m
        grad = np.zeros(len(table))
        grad[[jm, jx, jy, jo]] = [(mx * mx + my * my) / mm**2, -2 * mx / mm, -2 * my / mm, 1.0]
        out.append((Io - (mx * mx + my * my) / mm - FLOOR * max(ic0, 0.0), grad, tag))
    return out


def _constrained(C, d, theta0, D, table, bodies):
    """The closest ``theta`` (scaled norm) with ``C theta = d`` and every consistency margin >= 0:
    Gauss-Newton on a quadratic penalty of the violated margins, in the null space of ``C``, with the
    penalty weight raised through :data:`PENALTIES`. Returns ``theta`` and the bodies whose condition is
    active (held at its floor) at the end."""
    CD = C * D
    u_p = np.linalg.pinv(CD) @ (d - C @ theta0)
    _, sv, Vt = np.linalg.svd(CD)
    rank = int(np.sum(sv > 1e-12 * sv[0]))
    N = Vt[rank:].T                                     # orthonormal null space of C D
    z = np.zeros(N.shape[1])
    for rho in PENALTIES:
        for _ in range(30):
            theta = theta0 + D * (u_p + N @ z)
            viol = [(g, grad) for g, grad, _ in _margins(table, theta, bodies, theta0) if g < 0]
            if not viol:
                break
            J = np.array([(grad * D) @ N for _, grad in viol])
            r = -np.array([g for g, _ in viol])
            if not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
                break                                   # a body driven to no mass: no consistent step
            dz = np.linalg.lstsq(np.eye(N.shape[1]) + rho * J.T @ J, -(N.T @ u_p + z) + rho * J.T @ r,
                                 rcond=None)[0]
            z = z + dz
            if np.linalg.norm(dz) <= 1e-14 * max(1.0, np.linalg.norm(z)):
                break
    theta = theta0 + D * (u_p + N @ z)
    margins = _margins(table, theta, bodies, theta0)
    active = sorted({tag for g, _, tag in margins if g < 1e-9 * max(abs(g), 1.0) + 1e-12})
    return theta, active, margins


def consistent_parameters(desc, base, theta_b) -> tuple[np.ndarray, dict]:
    """``theta`` (p,) closest to the file's with ``K theta = theta_b`` and every body consistent (module
    docstring).

    Returns
    -------
    theta : numpy.ndarray
    notes : dict
        ``clipped`` (indices into ``base.base``): friction coefficients identified negative, written as 0; ``constrained``: the bodies
        whose consistency condition holds the solution at its floor.

    Raises
    ------
    ConsistencyError
        No consistent solution meets the base parameters (the bodies still inconsistent named).
    """
    table = parameters(desc)
    names = [q.name for q in table]
    theta0 = np.array([q.value for q in table], dtype=float)
    theta_b = np.asarray(theta_b, dtype=float)
    D = _scales(table)
    K = np.asarray(base.K, dtype=float)
    pinned, clipped = [], []
    for r in range(K.shape[0]):
        single = np.nonzero(K[r])[0]
        if single.size == 1 and names[single[0]].startswith(("fv_", "fc_")) and theta_b[r] < 0:
            clipped.append(r)
            pinned.append(int(single[0]))
    rows = [r for r in range(K.shape[0]) if r not in clipped]
    E = np.zeros((len(pinned), len(table)))
    E[np.arange(len(pinned)), pinned] = 1.0
    C = np.vstack([K[rows], E])
    d = np.concatenate([theta_b[rows], np.zeros(len(pinned))])
    theta, active, margins = _constrained(C, d, theta0, D, table, _bodies(table))
    theta[pinned] = 0.0                                 # exactly, not their rounding
    miss = np.abs(K[rows] @ theta - theta_b[rows])
    bad = _inconsistent(table, theta, _bodies(table))
    if bad or np.any(miss > 1e-8 * np.maximum(np.abs(K[rows]) @ np.abs(theta), 1e-300)):
        worst = [base.base[rows[j]].name for j in np.argsort(-miss)[:3]]
        raise ConsistencyError("the identified base parameters have no physically consistent solution near the "
                               f"robot file's parameters: bodies {', '.join(bad) or 'none'} stay inconsistent "
                               f"while {', '.join(worst)} are met")
    return theta, {"clipped": clipped, "constrained": active}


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
            m, com, inertia = body(t, f"arm {k}'s {part} link", v[f"m_{t}"], v[f"mx_{t}"], v[f"my_{t}"], v[f"Io_{t}"])
            links.append(dataclasses.replace(link, mass=m, com=com[0], com_offset=com[1], inertia=inertia))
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
