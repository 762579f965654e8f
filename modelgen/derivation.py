"""The symbolic derivation of a robot model: every SX expression the model's Functions are made of.

:func:`derive` runs the chain of paper 001 (eqs 1-25) on a description, kinematics and structural
relations (:mod:`modelgen.kinematics`), the mixed-type Lagrange equations (:mod:`modelgen.lagrange`),
the null-space projection (:mod:`modelgen.projection`), the exact linearisation
(:mod:`modelgen.linearize`) and the drives (:mod:`modelgen.drives`), and returns the expressions with
the inputs and outputs of each generated Function (:data:`SX_FUNCTIONS`).
:func:`modelgen.model.build` turns them into CasADi Functions and generated code; the symbolic
inspection (:mod:`modelgen.equations`) prints them. The same derivation runs on a description whose
numbers are SX symbols (:mod:`modelgen.parameters`), which gives the parametric model.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.description import RobotDescription
from modelgen.drives import DriveParameters, drive_parameters
from modelgen.friction import damping_matrix, generalised_force, has_friction
from modelgen.kinematics import FREE, constraints
from modelgen.lagrange import PhysicalModel, physical_model
from modelgen.linearize import state_matrix, velocity_block
from modelgen.projection import ProjectedModel, project
from modelgen.regressor import parameter_names, regressor

#: The Functions built from SX expressions, in the order they are generated.
SX_FUNCTIONS = (
    "inverse_kinematics", "constraint_jacobian", "null_space", "mass_matrix", "forward_dynamics",
    "state_function", "input_matrix", "input_map", "gravity_force", "exact_linearization",
    "global_linearization", "global_dynamics", "back_emf", "energy", "regressor",
)


@dataclass(frozen=True)
class FunctionSpec:
    """The inputs and outputs of one Function: SX symbols (column vectors) and expressions.

    Attributes
    ----------
    inputs : tuple of casadi.SX
        Column-vector symbols, in the Function's argument order.
    outputs : tuple of casadi.SX
        Expressions of the inputs (and of the parameters kept symbolic).
    in_names, out_names : tuple of str
        The Function's argument and result names (``"x"``, ``"Ac"``, ...).
    """

    inputs: tuple
    outputs: tuple
    in_names: tuple
    out_names: tuple


@dataclass(frozen=True)
class Derivation:
    """Every expression of a robot's model (docs/conventions.md sections 3-5).

    Attributes
    ----------
    phys : PhysicalModel
        ``M(s)``, ``g0``, ``g_r``, ``T`` in the physical coordinates ``s`` (n).
    proj : ProjectedModel
        ``s(x)``, ``R(x)``, ``Mr``, ``q``, ``R^T T``, ``R^T g_r`` in the pose ``x`` (i).
    drives : DriveParameters
        The drives' constants (m x m diagonals).
    X, tau, Mk, Xg, u_r : casadi.SX
        Mechanical state (2i), joint torques (m, Nm), motor torques (m, Nm), global state (2i + m)
        and compensated voltages (m, V).
    xdd, xdd_g, ue : casadi.SX
        Platform acceleration of the mechanical (i) and of the global model (i), back-EMF voltage (m).
    xdd_plant, xdd_g_plant : casadi.SX
        The same accelerations with the plant's Coulomb friction ``sgn(w)`` in place of the model's
        smooth form (:mod:`modelgen.friction`); the same expressions as ``xdd``, ``xdd_g`` without friction.
    specs : dict of str to FunctionSpec
        The inputs and outputs of every Function of :data:`SX_FUNCTIONS`.
    """

    phys: PhysicalModel
    proj: ProjectedModel
    drives: DriveParameters
    X: ca.SX
    tau: ca.SX
    Mk: ca.SX
    Xg: ca.SX
    u_r: ca.SX
    xdd: ca.SX
    xdd_g: ca.SX
    ue: ca.SX
    specs: dict
    xdd_plant: ca.SX
    xdd_g_plant: ca.SX


def derive(desc: RobotDescription, form: str = "difference") -> Derivation:
    """Derive every SX expression of a description's model (paper 001, eqs 1-25).

    Parameters
    ----------
    desc : RobotDescription
        A robot description; its numbers may be SX symbols (a parametric model).
    form : {"difference", "half-velocity"}
        Exact-linearisation form (:mod:`modelgen.linearize`).
    """
    i = desc.dof
    m = len(desc.driven)
    phys = physical_model(desc)
    proj = project(desc, phys)
    x, xd = proj.x, proj.xd
    X = ca.vertcat(x, xd)
    spec = {}

    def add(name, inputs, outputs, in_names, out_names):
        spec[name] = FunctionSpec(tuple(inputs), tuple(outputs), tuple(in_names), tuple(out_names))

    s_sym = phys.s
    add("inverse_kinematics", [x], [proj.s], ["x"], ["s"])
    phi = ca.jacobian(constraints(desc, s_sym), s_sym)
    add("constraint_jacobian", [s_sym], [phi], ["s"], ["Phi"])
    add("null_space", [x], [proj.R], ["x"], ["R"])
    add("mass_matrix", [s_sym], [phys.M], ["s"], ["M"])

    # The drives' friction (docs/conventions.md section 3): the model's smooth form as D(X) x', the
    # plant's with the sign; nothing at all without friction, so that the expressions are unchanged.
    friction = has_friction(desc)
    D = damping_matrix(desc, proj.RtT, xd) if friction else None

    def velocity_force(plant: bool = False):     # q (+ F_f), called afresh as before friction was
        if not friction:
            return proj.q(x, xd)
        return proj.q(x, xd) + (generalised_force(desc, proj.RtT, xd, smooth=False) if plant else D @ xd)

    f2 = ca.solve(proj.Mr, velocity_force()) if friction else proj.velocity_terms(xd)
    tau = ca.SX.sym("tau", m)
    xdd = ca.solve(proj.Mr, velocity_force() + proj.Fg + proj.RtT @ tau)
    xdd_plant = ca.solve(proj.Mr, velocity_force(True) + proj.Fg + proj.RtT @ tau) if friction else xdd
    add("forward_dynamics", [x, xd, tau], [xdd], ["x", "xd", "tau"], ["xdd"])
    Bc = ca.vertcat(ca.SX.zeros(i, i), ca.inv(proj.Mr) if i <= 3 else ca.solve(proj.Mr, ca.SX.eye(i)))
    add("state_function", [X], [ca.vertcat(xd, f2)], ["X"], ["f"])
    add("input_matrix", [X], [Bc], ["X"], ["Bc"])
    add("input_map", [x], [proj.RtT], ["x"], ["RtT"])
    add("gravity_force", [x], [proj.Fg], ["x"], ["Fg"])

    A22 = velocity_block(proj, form, damping=D)
    Ac = state_matrix(proj, A22)
    add("exact_linearization", [X], [Ac, Bc], ["X"], ["Ac", "Bc"])

    # Global model with drives (eqs 22-25).
    dp = drive_parameters(desc)
    Mk = ca.SX.sym("Mk", m)
    Xg = ca.vertcat(x, xd, Mk)
    u_r = ca.SX.sym("u_r", m)
    Minv_RtTN = ca.solve(proj.Mr, proj.RtT @ dp.torque_ratio)
    Ag = ca.vertcat(
        ca.horzcat(ca.SX.zeros(i, i), ca.SX.eye(i), ca.SX.zeros(i, m)),
        ca.horzcat(ca.SX.zeros(i, i), A22, Minv_RtTN),
        ca.horzcat(ca.SX.zeros(m, 2 * i), -dp.pole),
    )
    Bg = ca.vertcat(ca.SX.zeros(2 * i, m), dp.gain)
    cg = ca.vertcat(ca.SX.zeros(i, 1), ca.solve(proj.Mr, proj.Fg), ca.SX.zeros(m, 1))
    add("global_linearization", [Xg], [Ag, Bg, cg], ["Xg"], ["Ac", "Bc", "c"])
    xdd_g = ca.solve(proj.Mr, velocity_force() + proj.Fg + proj.RtT @ (dp.torque_ratio @ Mk))
    xdd_g_plant = (ca.solve(proj.Mr, velocity_force(True) + proj.Fg + proj.RtT @ (dp.torque_ratio @ Mk))
                   if friction else xdd_g)
    Xg_dot = ca.vertcat(xd, xdd_g, -dp.pole @ Mk + dp.gain @ u_r)
    add("global_dynamics", [Xg, u_r], [Xg_dot], ["Xg", "u_r"], ["Xg_dot"])
    theta_driven = phys.T.T @ (proj.R @ xd)
    ue = dp.back_emf @ theta_driven
    add("back_emf", [Xg], [ue], ["Xg"], ["ue"])

    kinetic = 0.5 * ca.dot(xd, proj.Mr @ xd)
    potential_of = ca.Function("V_of", [s_sym], [phys.potential], FREE)
    add("energy", [X], [kinetic, potential_of(proj.s)], ["X"], ["kinetic", "potential"])
    # The regressor Y(x, x', x'') of Y theta = R^T T tau, from the same Lagrangian (docs/conventions.md
    # section 11); its own pose symbols, as its bodies are another physical model.
    xr, xdr, xddr, Y = regressor(desc)
    add("regressor", [xr, xdr, xddr], [Y], ["x", "xd", "xdd"], ["Y"])
    return Derivation(phys=phys, proj=proj, drives=dp, X=X, tau=tau, Mk=Mk, Xg=Xg, u_r=u_r,
                      xdd=xdd, xdd_g=xdd_g, ue=ue, specs=spec, xdd_plant=xdd_plant, xdd_g_plant=xdd_g_plant)


def coordinate_names(desc: RobotDescription) -> dict:
    """Names of the entries of ``s``, ``x``, ``X``, ``tau``, ``u_r`` and ``Xg`` (docs/conventions.md section 2),
    and of the regressor's parameters ``theta`` (section 11)."""
    coords = {
        "s": list(desc.coordinates_s),
        "x": list(desc.coordinates_x),
        "X": list(desc.coordinates_x) + [c + "_dot" for c in desc.coordinates_x],
        "tau": [f"tau{a + 1}" for a in desc.driven],
        "u_r": [f"u_r{a + 1}" for a in desc.driven],
    }
    coords["Xg"] = coords["X"] + [f"Mk{a + 1}" for a in desc.driven]
    coords["theta"] = list(parameter_names(desc))
    return coords
