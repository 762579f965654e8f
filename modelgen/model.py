"""The robot model: every CasADi Function the rest of gpcgen uses, built from a robot description.

:func:`load` is the public entry point. Each Function carries the robot's prefix in its name
(``<prefix>_<quantity>``, the prefix being the robot name with ``-`` replaced by ``_``) and has
named inputs and outputs, so that the generated C exports only prefixed symbols.

State and input conventions (docs/conventions.md sections 2, 4 and 5):

- mechanical state ``X = [x; x']`` (2i), input the joint torques ``tau`` (m, Nm) or the generalised
  force ``F`` (i);
- global state ``Xg = [x; x'; M_k]`` (2i + m), input the compensated drive voltages ``u_r`` (m, V);
  the terminal voltage is ``v = u_r + k_e ratio theta'`` (:attr:`RobotModel.back_emf`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from modelgen import description as _description
from modelgen.description import RobotDescription
from modelgen.derivation import coordinate_names, derive
from modelgen.discretize import zoh_function
from modelgen.equations import equations as _equations
from modelgen.errors import GpcgenError
from modelgen.linearize import FORMS

#: RK4 substeps of :attr:`RobotModel.plant_step` (mechanical plant) per call.
PLANT_SUBSTEPS = 4
#: RK4 substeps of :attr:`RobotModel.plant_step_drives`. The electrical poles ``R_a / L`` of small
#: maxon motors reach 1e4 1/s; at a 1 ms sample 32 substeps keep ``h R_a / L`` near 0.3, well inside
#: RK4's stability region (2.78) and accurate to a few 1e-7 per step.
PLANT_DRIVE_SUBSTEPS = 32

#: Function names in the order they are generated, with what they compute.
FUNCTION_NAMES = (
    "inverse_kinematics", "constraint_jacobian", "null_space", "mass_matrix", "forward_dynamics",
    "state_function", "input_matrix", "input_map", "gravity_force", "exact_linearization",
    "global_linearization", "global_dynamics", "back_emf", "energy",
    "plant_step", "plant_step_drives", "discretize", "discretize_global", "regressor",
)


#: Smallest admissible ratio of the extreme singular values of ``R^T T`` at a pose.
ACTUATION_RCOND = 1e-6


class PoseError(GpcgenError, ValueError):
    """A platform pose the robot cannot take (an arm cannot reach, or a singular configuration)."""


def c_prefix(name: str) -> str:
    """C identifier prefix of a robot name (``fivebar-redundant`` -> ``fivebar_redundant``)."""
    return name.replace("-", "_")


@dataclass
class RobotModel:
    """Symbolic model of one robot, as named CasADi Functions.

    Attributes
    ----------
    name : str
        Robot name from the description.
    prefix : str
        C prefix of every Function and generated symbol.
    dof : int
        Degrees of freedom i (2 or 3).
    n_drives : int
        Number of driven arms m.
    coordinates : dict
        Names of the entries of ``s``, ``x``, ``X``, ``Xg``, ``tau``, ``u_r`` and the regressor's ``theta``.
    description : RobotDescription
        The loaded robot file.
    form : str
        Exact-linearisation form, ``"difference"`` (paper) or ``"half-velocity"``.
    functions : dict[str, casadi.Function]
        All Functions by quantity name; each is also an attribute (``model.mass_matrix``).
    plant_rhs : dict[str, casadi.Function]
        The right-hand sides the plants integrate, by plant: ``"plant_step"``: ``(X, tau) -> X'``,
        ``"plant_step_drives"``: ``(Xg, v) -> Xg'``; with the drives' Coulomb friction as ``sgn(w)``,
        where the model's Functions have its smooth form (:mod:`modelgen.friction`). Not generated.
    """

    name: str
    prefix: str
    dof: int
    n_drives: int
    coordinates: dict
    description: RobotDescription
    form: str
    functions: dict = field(repr=False)
    plant_rhs: dict = field(default_factory=dict, repr=False)

    def __getattr__(self, item):
        functions = self.__dict__.get("functions", {})
        if item in functions:
            return functions[item]
        raise AttributeError(item)

    def equations(self, name=None, symbols=None, format: str = "text", **options):  # noqa: A002
        """The model's equations in the robot's own symbols (:func:`modelgen.equations.equations`).

        Parameters
        ----------
        name : str or list of str or None
            Quantities of :data:`modelgen.equations.QUANTITIES` (``"mass_matrix"``, ...); None for the
            building blocks :data:`modelgen.equations.DEFAULT_WHAT`.
        symbols : str or list of str or None
            Parameters to keep symbolic (``"mass,length"``, ``"m_1p"``, ``"all"``).
        format : {"text", "markdown", "latex", "python", "structured"}
            A printed form (str), or the structured form (:class:`modelgen.equations.Equations`).
        **options
            ``max_lines``, ``standalone`` of the printed forms.
        """
        return _equations(self.description, name, symbols=symbols, format=format, form=self.form,
                          **options)

    @property
    def nx(self) -> int:
        """Mechanical state dimension 2i."""
        return 2 * self.dof

    @property
    def nxg(self) -> int:
        """Global state dimension 2i + m."""
        return 2 * self.dof + self.n_drives

    @property
    def home(self) -> np.ndarray:
        """Home pose (i), from the description."""
        return np.array(self.description.home, dtype=float)

    def check_pose(self, x) -> np.ndarray:
        """Return the physical coordinates of pose ``x``; raise :class:`PoseError` if unreachable.

        A pose is refused when an arm cannot reach its attachment point, when an arm is stretched
        or folded (``|sin(theta_d - theta_p)|`` below 1e-6, a singularity of the inverse
        kinematics), or when the drives lose control of a platform direction: the input map
        ``R^T T`` (i x m) has a smallest-to-largest singular value ratio below
        :data:`ACTUATION_RCOND` (a singularity of the closed chain, for example distal links in
        line at a point platform).
        """
        x = np.asarray(x, dtype=float).ravel()
        if x.shape != (self.dof,) or not np.all(np.isfinite(x)):
            raise PoseError(f"pose: expected {self.dof} finite numbers "
                            f"({', '.join(self.coordinates['x'])}), got {_fmt(x)}")
        desc = self.description
        for a, arm in enumerate(desc.arms):
            reach = _description.arm_reach(desc, a, tuple(x))
            lp, ld = arm.proximal.length, arm.distal.length
            lo, hi = abs(lp - ld), lp + ld
            if not (lo < reach < hi):
                raise PoseError(
                    f"pose {_fmt(x)}: arm {a + 1} cannot reach its attachment point "
                    f"(distance {reach:.6g} m, reachable range ({lo:.6g}, {hi:.6g}) m)")
        s = np.array(self.inverse_kinematics(x)).ravel()
        for a, arm in enumerate(desc.arms):
            if abs(math.sin(s[2 * a + 1] - s[2 * a])) < 1e-6:
                raise PoseError(f"pose {_fmt(x)}: arm {a + 1} is stretched or folded (singular)")
        sv = np.linalg.svd(np.array(self.input_map(x)), compute_uv=False)
        if not np.all(np.isfinite(sv)) or sv[-1] < ACTUATION_RCOND * sv[0]:
            raise PoseError(
                f"pose {_fmt(x)}: singular configuration of the closed chain: the drives cannot "
                f"move the platform in every direction (singular values of R^T T "
                f"{', '.join(f'{v:.3g}' for v in sv)})")
        return s


def _fmt(x) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in np.ravel(x)) + ")"


def _function(prefix, quantity, inputs, outputs, in_names, out_names):
    """A named Function with dense outputs, so that C callers read plain column-major arrays."""
    outputs = [ca.densify(o) for o in outputs]
    return ca.Function(f"{prefix}_{quantity}", inputs, outputs, in_names, out_names, {"cse": True})


def build(desc: RobotDescription, form: str = "difference") -> RobotModel:
    """Derive every Function of a robot description (paper 001, eqs 1-25); see :func:`_build`.

    A value that passes the file's checks but overflows the derivation (a gear ratio of 1e300,
    squared for the reflected rotor inertia) is refused as a :class:`RobotFileError` naming the
    model, not raised as Python's OverflowError.
    """
    try:
        return _build(desc, form)
    except (OverflowError, ZeroDivisionError, FloatingPointError) as exc:
        file = str(desc.path) if desc.path is not None else "<string>"
        raise _description.RobotFileError(file, "(model)", f"a value is too large or too small for double "
                                          f"precision: deriving the model failed ({exc})") from None


def _build(desc: RobotDescription, form: str = "difference") -> RobotModel:
    """Derive every Function of a robot description (paper 001, eqs 1-25).

    Parameters
    ----------
    desc : RobotDescription
        A loaded robot file.
    form : {"difference", "half-velocity"}
        Exact-linearisation form (:mod:`modelgen.linearize`); the paper's is the default.
    """
    if form not in FORMS:
        raise ValueError(f"form: expected one of {FORMS}, got {form!r}")
    p = c_prefix(desc.name)
    i = desc.dof
    m = len(desc.driven)
    der = derive(desc, form)
    fn = {name: _function(p, name, list(spec.inputs), list(spec.outputs), list(spec.in_names),
                          list(spec.out_names)) for name, spec in der.specs.items()}

    # Nonlinear plants: fixed-substep RK4, the dynamics called as functions (not inlined); the
    # drives' Coulomb friction with its sign (see _rk4 for the discontinuity).
    X, xd, Xg, Mk, dp = der.X, der.proj.xd, der.Xg, der.Mk, der.drives
    dyn = ca.Function(f"{p}_plant_rhs", [X, der.tau], [ca.vertcat(xd, der.xdd_plant)], ["X", "tau"], ["Xdot"])
    v_term = ca.SX.sym("v", m)
    dyn_g = ca.Function(f"{p}_plant_drives_rhs", [Xg, v_term],
                        [ca.vertcat(xd, der.xdd_g_plant, -dp.pole @ Mk + dp.gain @ (v_term - der.ue))],
                        ["Xg", "v"], ["Xg_dot"])
    fn["plant_step"] = _rk4(f"{p}_plant_step", dyn, 2 * i, m, PLANT_SUBSTEPS, ["X", "tau", "Ts"],
                            ["X_next"])
    fn["plant_step_drives"] = _rk4(f"{p}_plant_step_drives", dyn_g, 2 * i + m, m,
                                   PLANT_DRIVE_SUBSTEPS, ["Xg", "v", "Ts"], ["Xg_next"])
    fn["discretize"] = zoh_function(f"{p}_discretize", 2 * i, i)
    fn["discretize_global"] = zoh_function(f"{p}_discretize_global", 2 * i + m, m, affine=True)
    fn = {name: fn[name] for name in FUNCTION_NAMES}
    coords = coordinate_names(desc)
    model = RobotModel(name=desc.name, prefix=p, dof=i, n_drives=m, coordinates=coords,
                       description=desc, form=form, functions=fn,
                       plant_rhs={"plant_step": dyn, "plant_step_drives": dyn_g})
    file = str(desc.path) if desc.path is not None else "<string>"
    try:
        model.check_pose(desc.home)
    except PoseError as exc:   # the loader checks reach; singularities need the model
        raise _description.RobotFileError(file, "workspace.home", str(exc)) from None
    _check_finite_at_home(model, file)
    return model


def _check_finite_at_home(model: RobotModel, file: str) -> None:
    """Refuse a model whose dynamics are not finite at rest at home (a value too large or too small).

    A number that passes every check of the file (a mass of 1e308) can still overflow in the
    model's products; the model would then give NaN in every run and in its generated code.
    """
    i, m = model.dof, model.n_drives
    X = np.concatenate([model.home, np.zeros(i)])
    Xg = np.concatenate([X, np.zeros(m)])
    s = np.array(model.inverse_kinematics(model.home), dtype=float).ravel()
    for quantity, args in (("mass_matrix", (s,)), ("exact_linearization", (X,)),
                           ("global_linearization", (Xg,)), ("input_map", (model.home,))):
        out = model.functions[quantity](*args)
        values = [np.array(v, dtype=float) for v in (out if isinstance(out, (tuple, list)) else [out])]
        if not all(np.all(np.isfinite(v)) for v in values):
            raise _description.RobotFileError(
                file, "(model)", f"the model's {quantity} is not finite at rest at the home pose: a mass, "
                "inertia, length or drive value is too large or too small for double precision")


def _rk4(name, rhs, nx, nu, substeps, in_names, out_names):
    """``name(X, u, Ts) -> X_next``: ``substeps`` classical RK4 steps of ``rhs`` with ``u`` held.

    The drives' Coulomb friction makes ``rhs`` discontinuous where a joint speed ``w`` changes sign
    (``sgn(w)``, :mod:`modelgen.friction`). The integrator does not locate the switch: each stage
    evaluates the sign where it lands, so a substep in which a speed changes sign is accurate to
    first order only (an error of about ``h c / J`` in that speed, ``h = Ts / substeps``, ``J`` the
    joint's effective inertia), and the substeps on either side keep their fourth order. A joint
    held by its Coulomb friction (a load below ``c``) does not stick exactly: its speed chatters
    about zero from substep to substep within ``h |G| c`` (``G = T^T R Mr^-1 R^T T``, the joints'
    inverse inertia; 0.4 of it measured on a five-bar), so the robot creeps at most at that speed,
    the discrete form of stiction (``tests/test_friction.py``). Without friction ``rhs`` is smooth
    and nothing of this applies.
    """
    X0 = ca.MX.sym(in_names[0], nx)
    u = ca.MX.sym(in_names[1], nu)
    Ts = ca.MX.sym(in_names[2])
    Xs = ca.MX.sym("Xs", nx)
    hs = ca.MX.sym("h")
    k1 = rhs(Xs, u)
    k2 = rhs(Xs + hs / 2 * k1, u)
    k3 = rhs(Xs + hs / 2 * k2, u)
    k4 = rhs(Xs + hs * k3, u)
    one = ca.Function(f"{name}_substep", [Xs, u, hs], [Xs + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    Xk = X0
    h = Ts / substeps
    for _ in range(substeps):
        Xk = one(Xk, u, h)
    return ca.Function(name, [X0, u, Ts], [Xk], in_names, out_names)


def load(name_or_path, form: str = "difference") -> RobotModel:
    """Load a shipped robot by name, or a robot file by path, and build its model.

    Raises :class:`modelgen.description.RobotFileError` for a bad file.
    """
    return build(_description.load_description(name_or_path), form=form)
