"""An independent model of a planar parallel robot, written from the robot description's raw numbers.

Nothing here calls ``modelgen.kinematics``, ``modelgen.lagrange``, ``modelgen.projection`` or the
description's attachment-point helper: the geometry is written out arm by arm (law of cosines, a
rotation matrix spelled out), the energies body by body, and CasADi is used only for automatic
differentiation of these expressions. It is the reference the tests hold the derived model to.

Coordinates as in the project: physical ``s`` = per arm (theta_p, theta_d), then the pose; the
pose ``x`` = (x, y[, phi]).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _rot(phi):
    c, s = ca.cos(phi), ca.sin(phi)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def _e(angle):
    return ca.vertcat(ca.cos(angle), ca.sin(angle))


def joint_point(desc, a, pose):
    """World position (2 x 1 SX) of arm ``a``'s platform joint: ``(x, y) + Rot(phi) attach``."""
    p = pose[0:2]
    if desc.dof == 3:
        ax, ay = desc.arms[a].attach
        p = p + _rot(pose[2]) @ ca.vertcat(ax, ay)
    return p


def law_of_cosines_ik(desc, pose):
    """Physical coordinates ``s`` (SX) of pose ``pose`` by the law of cosines, arm by arm.

    ``theta_d - theta_p = elbow * acos((r^2 - l1^2 - l2^2) / (2 l1 l2))`` and
    ``theta_p = atan2(d) - atan2(l2 sin q, l1 + l2 cos q)``: a construction different from the
    project's (which goes through the angle at the base).
    """
    angles = []
    for a, arm in enumerate(desc.arms):
        l1, l2 = arm.proximal.length, arm.distal.length
        d = joint_point(desc, a, pose) - ca.vertcat(*arm.base)
        r2 = d[0] ** 2 + d[1] ** 2
        q = arm.elbow * ca.acos((r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2))
        tp = ca.atan2(d[1], d[0]) - ca.atan2(l2 * ca.sin(q), l1 + l2 * ca.cos(q))
        angles += [tp, tp + q]
    return ca.vertcat(*angles, pose)


def closure_residual(desc, s):
    """``base + l1 e(theta_p) + l2 e(theta_d) - joint point`` of every arm (2 * arms SX)."""
    n = 2 * len(desc.arms)
    pose = s[n:]
    rows = []
    for a, arm in enumerate(desc.arms):
        tip = ca.vertcat(*arm.base) + arm.proximal.length * _e(s[2 * a]) + arm.distal.length * _e(s[2 * a + 1])
        rows.append(tip - joint_point(desc, a, pose))
    return ca.vertcat(*rows)


def energies(desc, s, sd, offsets=None):
    """Kinetic and potential energy (J) of every body in physical coordinates, written link by link.

    Centre-of-mass velocities are the time derivatives of the positions written here (by CasADi's
    ``jtimes``); a driven arm's rotor spins at ``ratio * theta_p'``. A link's ``com_offset`` and
    ``offsets`` (for the regressor's tests: ``{(arm index from 0, "p" or "d"): metres}``, added to it)
    move its centre of mass off the link's line, counter-clockwise perpendicular to the link.
    """
    offsets = offsets or {}
    g = ca.vertcat(*desc.gravity)
    kinetic, potential = 0, 0

    def body(mass, inertia, pos, omega):
        v = ca.jtimes(pos, s, sd)
        return 0.5 * mass * ca.dot(v, v) + 0.5 * inertia * omega**2, -mass * ca.dot(g, pos)

    for a, arm in enumerate(desc.arms):
        P, D = arm.proximal, arm.distal
        base = ca.vertcat(*arm.base)
        tp, td = s[2 * a], s[2 * a + 1]
        k, v = body(P.mass, P.inertia,
                    base + P.com * _e(tp) + (P.com_offset + offsets.get((a, "p"), 0.0)) * _e(tp + np.pi / 2), sd[2 * a])
        kinetic, potential = kinetic + k, potential + v
        k, v = body(D.mass, D.inertia, base + P.length * _e(tp) + D.com * _e(td)
                    + (D.com_offset + offsets.get((a, "d"), 0.0)) * _e(td + np.pi / 2), sd[2 * a + 1])
        kinetic, potential = kinetic + k, potential + v
        if arm.drive is not None:
            kinetic = kinetic + 0.5 * arm.drive.rotor_inertia * (arm.drive.gear_ratio * sd[2 * a]) ** 2
    n = 2 * len(desc.arms)
    pose, w = s[n:], sd[n:]
    if desc.dof == 3:
        cx, cy = desc.platform.com
        k, v = body(desc.platform.mass, desc.platform.inertia, pose[0:2] + _rot(pose[2]) @ ca.vertcat(cx, cy), w[2])
    else:
        k, v = body(desc.platform.mass, 0.0, pose[0:2], 0.0)
    return kinetic + k, potential + v


class ReferenceRobot:
    """Numeric reference quantities of a robot description, from the constructions of this module.

    Methods evaluate at a pose ``x`` (i,) or physical coordinates ``s`` (n,). ``offsets``: link centres
    of mass off the links' lines, as :func:`energies` takes them.
    """

    def __init__(self, desc, offsets=None):
        self.desc = desc
        self.dof = i = desc.dof
        self.n = n = 2 * len(desc.arms) + i
        self.driven = [2 * a for a in desc.driven]
        x = ca.SX.sym("x", i)
        xd = ca.SX.sym("xd", i)
        s = ca.SX.sym("s", n)
        sd = ca.SX.sym("sd", n)
        s_of_x = law_of_cosines_ik(desc, x)
        J = ca.jacobian(s_of_x, x)
        self._ik = ca.Function("ik", [x], [s_of_x, J])
        self._ik_accel = ca.Function("ik_accel", [x, xd], [ca.jtimes(J @ xd, x, xd)])
        kin_s, pot_s = energies(desc, s, sd, offsets)
        # Lagrange's equations in full coordinates: M s'' = Q(s, s') + T tau + Phi^T lambda
        M = ca.hessian(kin_s, sd)[0]
        p = ca.gradient(kin_s, sd)
        Q = ca.gradient(kin_s - pot_s, s) - ca.jacobian(p, s) @ sd
        Phi = ca.jacobian(closure_residual(desc, s), s)
        gamma = ca.jacobian(Phi @ sd, s) @ sd
        self._full = ca.Function("full", [s, sd], [M, Q, Phi, gamma, closure_residual(desc, s)])
        # reduced quantities on the pose: energies of the motion s(x(t))
        sdx = J @ xd
        kin_x = ca.substitute(ca.substitute(kin_s, sd, sdx), s, s_of_x)
        pot_x = ca.substitute(pot_s, s, s_of_x)
        Mr = ca.hessian(kin_x, xd)[0]
        Fg = -ca.gradient(pot_x, x)
        Jdrv = J[self.driven, :]
        self._reduced = ca.Function("reduced", [x], [Mr, Fg, Jdrv.T])

    def s(self, x):
        """Physical coordinates (n,) of pose ``x`` (law of cosines)."""
        return np.array(self._ik(x)[0], dtype=float).ravel()

    def ik_jacobian(self, x):
        """``ds/dx`` (n x i) by automatic differentiation of the law-of-cosines construction."""
        return np.array(self._ik(x)[1], dtype=float)

    def ik_velocity_product(self, x, xd):
        """``(d/dt ds/dx) x'`` (n,): the part of ``s''`` not proportional to ``x''`` (exact, by AD)."""
        return np.array(self._ik_accel(x, xd), dtype=float).ravel()

    def closure(self, s):
        """Closure residual (2 * arms,) of the chain at ``s`` (m)."""
        return np.array(self._full(s, np.zeros(self.n))[4], dtype=float).ravel()

    def full(self, s, sd):
        """``M`` (n x n), ``Q`` (n,), ``Phi`` (r x n) and ``Phi' s'`` (r,) of the full-coordinate DAE."""
        M, Q, Phi, gamma, _ = self._full(s, sd)
        return (np.array(M, dtype=float), np.array(Q, dtype=float).ravel(), np.array(Phi, dtype=float),
                np.array(gamma, dtype=float).ravel())

    def dae_acceleration(self, s, sd, tau):
        """``s''`` (n,) of ``[[M, Phi^T], [Phi, 0]] [s''; -lambda] = [Q + T tau; -Phi' s']`` (KKT solve)."""
        M, Q, Phi, gamma = self.full(s, sd)
        r = Phi.shape[0]
        f = Q.copy()
        f[self.driven] += tau
        kkt = np.block([[M, Phi.T], [Phi, np.zeros((r, r))]])
        return np.linalg.solve(kkt, np.concatenate([f, -gamma]))[: self.n]

    def reduced(self, x):
        """Reduced mass matrix ``Mr`` (i x i), gravity force ``-dV/dx`` (i) and input map ``(d theta_drv/dx)^T``
        (i x m) at pose ``x``: the Hessian of the kinetic energy in ``x'``, the gradient of the potential, the
        virtual-work map of the driven joint torques."""
        Mr, Fg, T = self._reduced(x)
        return np.array(Mr, dtype=float), np.array(Fg, dtype=float).ravel(), np.array(T, dtype=float)

    def drive_constants(self):
        """Per driven arm: ``(R_a, L, k_t, k_e, ratio, eta)`` from the file."""
        out = []
        for a in self.desc.driven:
            d = self.desc.arms[a].drive
            out.append((d.resistance, d.inductance, d.torque_constant, d.speed_constant, d.gear_ratio, d.efficiency))
        return out


#: A robot written for the tests, unlike the shipped ones: a rigid platform held by three driven arms
#: and a passive fourth, vertical (gravity along -y), a platform centre of mass off its joint centre, a
#: proximal counterweight (com behind the base joint), two drive kinds of which one has every
#: friction key.
TEST_ROBOT = """
schema = 1
name = "test-3rrr-passive"
summary = "test robot: 3 DOF platform, 3 driven arms and a passive one, vertical, with friction"
dof = 3
gravity = [0.0, -9.81]

[platform]
mass = 0.35
inertia = 9.0e-4
com = [0.012, -0.007]

[[arm]]
base = [-0.30, -0.30]
attach = [-0.05, -0.04]
elbow = 1
proximal = { length = 0.25, mass = 0.30, com = -0.02, inertia = 1.6e-3 }
distal   = { length = 0.30, mass = 0.21, com = 0.16, inertia = 1.5e-3 }
drive = "geared"

[[arm]]
base = [0.30, -0.30]
attach = [0.06, -0.05]
elbow = 1
proximal = { length = 0.24, mass = 0.26, com = 0.11, inertia = 1.3e-3 }
distal   = { length = 0.31, mass = 0.25, com = 0.14, inertia = 1.9e-3 }
drive = "direct"

[[arm]]
base = [0.30, 0.30]
attach = [0.05, 0.05]
elbow = 1
proximal = { length = 0.25, mass = 0.27, com = 0.125, inertia = 1.44e-3 }
distal   = { length = 0.30, mass = 0.243, com = 0.15, inertia = 1.84e-3 }
drive = "geared"

[[arm]]
base = [-0.30, 0.30]
attach = [-0.05, 0.05]
elbow = 1
proximal = { length = 0.25, mass = 0.27, com = 0.125, inertia = 1.44e-3 }
distal   = { length = 0.30, mass = 0.243, com = 0.15, inertia = 1.84e-3 }

[drives.geared]
resistance = 2.32
inductance = 0.238e-3
torque_constant = 23.4e-3
speed_constant = 23.405e-3
rotor_inertia = 11.6e-7
gear_ratio = 23.04
efficiency = 0.8
motor_viscous_friction = 3.0e-6
motor_coulomb_friction = 1.2e-3
joint_viscous_friction = 0.004
joint_coulomb_friction = 0.015
coulomb_smoothing = 0.02

[drives.direct]
resistance = 0.6
inductance = 0.1e-3
torque_constant = 0.05
speed_constant = 0.05
rotor_inertia = 2.0e-5
gear_ratio = 1.0

[workspace]
home = [0.01, -0.02, 0.05]
"""


def friction_torque(desc, w, smooth):
    """Friction torques (m, Nm) of the driven joints at joint speeds ``w`` (rad/s), from the drive keys.

    ``-(b w + c shape(w))`` with ``b = b_j + ratio^2 b_m``, ``c = c_j + ratio c_m`` and ``shape`` the
    plant's sign (``smooth=False``) or the model's ``tanh(w / v_s)``, as ``docs/robot-format.md``
    section 3 states them.
    """
    out = []
    for a, wk in zip(desc.driven, np.asarray(w, dtype=float).ravel()):
        d = desc.arms[a].drive
        b = d.joint_viscous_friction + d.gear_ratio ** 2 * d.motor_viscous_friction
        c = d.joint_coulomb_friction + d.gear_ratio * d.motor_coulomb_friction
        shape = np.tanh(wk / d.coulomb_smoothing) if smooth else np.sign(wk)
        out.append(-(b * wk + c * shape))
    return np.array(out)


def with_friction(desc, scale=1.0):
    """``desc`` with every drive given friction (``scale`` times a fixed set of coefficients)."""
    import dataclasses

    keys = dict(motor_viscous_friction=2e-6 * scale, motor_coulomb_friction=1.5e-3 * scale,
                joint_viscous_friction=0.01 * scale, joint_coulomb_friction=0.02 * scale, coulomb_smoothing=0.05)
    drives = {k: dataclasses.replace(d, **keys) for k, d in desc.drives.items()}
    arms = tuple(a if a.drive is None else dataclasses.replace(a, drive=drives[a.drive.name]) for a in desc.arms)
    return dataclasses.replace(desc, arms=arms, drives=drives)


def inverse_dynamics_force(ref, x, xd, xdd, friction=True):
    """The generalised force ``(d theta_drv / dx)^T tau`` (i) of the driven joints' torques that make the
    motion ``(x, x', x'')``, from the full-coordinate DAE solved for the torques.

    ``M s'' - Q - T tau_f = T tau + Phi^T lambda`` at ``s(x)``, ``s' = J x'``, ``s'' = J x'' + J' x'``
    (``J`` the Jacobian of the law-of-cosines inverse kinematics): a consistent linear system in
    ``(tau, lambda)``, solved by least squares (for a redundant robot its minimum-norm solution; every
    solution has the same generalised force, since ``J^T Phi^T = 0``). ``tau_f`` are the plant's friction
    torques (the sign), or none. Returns the force and the torques (m).
    """
    s = ref.s(x)
    J = ref.ik_jacobian(x)
    sd = J @ xd
    sdd = J @ xdd + ref.ik_velocity_product(x, xd)
    M, Q, Phi, _ = ref.full(s, sd)
    m = len(ref.driven)
    T = np.zeros((ref.n, m))
    T[ref.driven, np.arange(m)] = 1.0
    rhs = M @ sdd - Q
    if friction:
        rhs = rhs - T @ friction_torque(ref.desc, sd[ref.driven], smooth=False)
    sol = np.linalg.lstsq(np.hstack([T, Phi.T]), rhs, rcond=None)[0]
    tau = sol[:m]
    return ref.reduced(x)[2] @ tau, tau
