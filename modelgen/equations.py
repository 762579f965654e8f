"""Symbolic model inspection: a robot model's equations in the robot's own symbols.

:func:`equations` derives a quantity of the model (:data:`QUANTITIES`: the arm positions, the
constraints and their Jacobian, ``M(s)``, gravity, ``R(x)``, the projected ``M_r``, the drives, the
exact linearisation ``A_c(X)``, ``B_c``, ...) with :func:`modelgen.derivation.derive`, optionally
with parameters kept symbolic (:mod:`modelgen.parameters`), and returns its structured form
(:class:`Equations`: the named intermediate quantities in definition order and the entries of the
outputs, each with its size in operations) or that form printed as text, Markdown, LaTeX or Python
(:mod:`modelgen.equations_print`). ``gpcgen inspect ROBOT --symbolic`` prints it;
``docs/equations.md`` shows what it looks like. The C code generation never sees any of this.

The free symbols are the coordinate names of ``gpcgen inspect`` (``th1p``, ``x``, ``phi``,
``x_dot``, ``Mk1``, ``tau1``, ``u_r1``) and the names of the parameters kept symbolic (``m_1p``,
``l_2d``, ``Ra_1``). A quantity in the pose ``x`` names the arm angles of the inverse kinematics
(``th1p = ...``), and those built on the null-space projection name the entries of ``R`` (``R_1_1``),
of ``M(s(x))`` (``M_1_1``) and of ``M_r`` (``Mr_1_1``) where they use them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.derivation import SX_FUNCTIONS, coordinate_names, derive
from modelgen.description import RobotDescription
from modelgen.equations_graph import cut
from modelgen.kinematics import FREE, attachment_point, column, constraints, null_space_blocks, unit
from modelgen.parameters import EquationError, resolve_symbols, symbolic_description

__all__ = ["DEFAULT_WHAT", "FORMATS", "QUANTITIES", "Equations", "EquationError", "equations", "quantity",
           "resolve_what"]

#: Quantity name -> what it is. The names that are also model Functions compute exactly those.
QUANTITIES = {
    "positions": "P(s): world positions (m) of each arm's elbow and distal tip, rows elbow 1, tip 1, elbow 2, ...;"
                 " for a rigid platform then its joint points from the pose",
    "inverse_kinematics": "s(x): the arm angles of a platform pose, closed form (docs/conventions.md section 3)",
    "constraints": "f(s): the structural relations f(s) = 0, two per arm (tip minus platform joint, m)",
    "constraint_jacobian": "Phi(s) = df/ds: the constraint Jacobian",
    "mass_matrix": "M(s): the mass matrix in the physical coordinates (kg, kg m, kg m^2)",
    "gravity": "g_r(s): the gravity forces in the physical coordinates (N, Nm)",
    "null_space_blocks": "R(s): the null-space matrix ds/dx from its per-arm blocks, in the physical coordinates",
    "null_space": "R(x) = ds/dx: the null-space matrix at a pose",
    "projected_mass_matrix": "Mr(x) = R^T M R: the mass matrix projected onto the platform pose",
    "input_map": "RtT(x) = R^T T: joint torques to generalised forces",
    "gravity_force": "Fg(x) = R^T g_r: the generalised gravity force",
    "drives": "Mk_dot(Mk, u_r) = -(R_a/L) Mk + (k_t/L) u_r: the DC drives with back-EMF compensation",
    "back_emf": "ue(Xg) = k_e ratio theta': the back-EMF voltage of each drive (V)",
    "state_function": "f(X): the state derivative without input, f = [x'; Mr^-1 q]",
    "input_matrix": "Bc(X) = [0; Mr^-1]: the generalised force to the state derivative",
    "exact_linearization": "Ac(X), Bc(X): the exact linearisation f(X) = Ac(X) X",
    "forward_dynamics": "xdd(x, xd, tau): the platform acceleration under joint torques",
    "global_linearization": "Ac(Xg), Bc, c(Xg): the global model with drives, Xg' = Ac Xg + Bc u_r + c",
    "global_dynamics": "Xg_dot(Xg, u_r): the global model's state derivative",
    "energy": "kinetic(X), potential(X): the energies (J)",
}
#: What ``gpcgen inspect --symbolic`` prints without ``--what``: the model's building blocks.
DEFAULT_WHAT = ("positions", "constraints", "constraint_jacobian", "mass_matrix", "gravity", "null_space",
                "projected_mass_matrix", "drives", "input_matrix", "exact_linearization")
#: The printed forms, and ``structured`` for :class:`Equations` itself.
FORMATS = ("text", "markdown", "latex", "python", "structured")
@dataclass(frozen=True)
class Equations:
    """The structured form of one quantity's equations.

    Attributes
    ----------
    robot, name : str
        The robot and the quantity (a key of :data:`QUANTITIES`).
    summary : str
        What the quantity is.
    function : str or None
        The model Function these outputs are (``model.functions[function]``), or None.
    inputs : tuple of (str, tuple of str)
        The arguments in the function's order, each with its coordinate names.
    parameters : tuple of str
        The parameters kept symbolic (free names besides the coordinates).
    outputs : tuple of (str, int, int)
        Each output's name and shape.
    lines : tuple of modelgen.equations_graph.Line
        The named intermediate quantities, each defined before it is used.
    entries : tuple of modelgen.equations_graph.Entry
        The structurally non-zero entries of the outputs (every other entry is zero).
    operations : int
        The operations of all lines and entries.
    line_depends : dict of str to tuple of str
        The coordinates and parameters each line depends on.
    """

    robot: str
    name: str
    summary: str
    function: str | None
    inputs: tuple
    parameters: tuple
    outputs: tuple
    lines: tuple
    entries: tuple
    operations: int
    line_depends: dict

    @property
    def n_lines(self) -> int:
        """Lines of the readable form: one per intermediate and one per non-zero entry."""
        return len(self.lines) + len(self.entries)

    @property
    def symbols(self) -> tuple:
        """Every free name: the coordinates in argument order, then the parameters."""
        return tuple(n for _, names in self.inputs for n in names) + self.parameters


def resolve_what(what) -> tuple[str, ...]:
    """The quantity names ``what`` asks for (a name, comma-separated names, a list, or None for
    :data:`DEFAULT_WHAT`), in the order given.

    Raises
    ------
    EquationError
        For a name that is not a quantity; the one-line message lists the valid names.
    """
    if what is None:
        return DEFAULT_WHAT
    items = [w.strip() for w in (what.split(",") if isinstance(what, str) else what)]
    items = [w for w in items if w]
    if not items:
        raise EquationError(f"--what: name at least one quantity; valid: {', '.join(QUANTITIES)}")
    for w in items:
        if w not in QUANTITIES:
            raise EquationError(f"--what: unknown quantity {w!r}; valid: {', '.join(QUANTITIES)}")
    return tuple(dict.fromkeys(items))


def quantity(desc: RobotDescription, name: str, symbols=None, form: str = "difference") -> Equations:
    """The structured form of quantity ``name`` of a robot (see :func:`equations`)."""
    return _quantities(desc, resolve_what(name), symbols, form)[0]


def _quantities(desc, names, symbols, form) -> list[Equations]:
    """The structured forms of ``names``, from one derivation."""
    sym_desc, params, derivation = _derived(desc, symbols, form)
    out = []
    for name in names:
        inputs, outputs, definitions = _parts(sym_desc, derivation, name)
        free = [(coord, expr[k]) for _, expr, coords in inputs for k, coord in enumerate(coords)]
        graph = cut(free + list(params.items()), outputs, definitions, reserved=(name,))
        out.append(Equations(
            robot=desc.name, name=name, summary=QUANTITIES[name], function=name if name in SX_FUNCTIONS else None,
            inputs=tuple((arg, tuple(coords)) for arg, _, coords in inputs), parameters=tuple(params),
            outputs=tuple((o, *ca.SX(e).shape) for o, e in outputs), lines=graph.lines, entries=graph.entries,
            operations=graph.operations, line_depends=graph.line_depends))
    return out


def quantity_function(desc: RobotDescription, name: str, symbols=None, form: str = "difference") -> ca.Function:
    """The CasADi Function of quantity ``name``: its arguments, then (with ``symbols``) the vector of
    the parameters kept symbolic in :func:`modelgen.parameters.resolve_symbols` order."""
    sym_desc, params, derivation = _derived(desc, symbols, form)
    inputs, outputs, _ = _parts(sym_desc, derivation, resolve_what(name)[0])
    args = [expr for _, expr, _ in inputs] + ([ca.vertcat(*params.values())] if params else [])
    return ca.Function(name, args, [ca.densify(ca.SX(e)) for _, e in outputs])


def _derived(desc, symbols, form):
    """The description with the parameters ``symbols`` asks for as SX symbols, those symbols by name,
    and its derivation."""
    sym_desc, params = symbolic_description(desc, resolve_symbols(desc, symbols))
    return sym_desc, params, derive(sym_desc, form=form)


def _parts(desc, d, name):
    """``(inputs, outputs, definitions)`` of quantity ``name``: inputs as (argument, SX column,
    coordinate names), outputs as (name, SX), definitions as (name, SX scalar)."""
    coords = coordinate_names(desc)
    i, n_arms = desc.dof, len(desc.arms)
    named = {"s": coords["s"], "x": coords["x"], "X": coords["X"], "Xg": coords["Xg"], "tau": coords["tau"],
             "u_r": coords["u_r"], "xd": coords["X"][i:], "Mk": coords["Xg"][2 * i:]}
    s = d.phys.s
    if name in d.specs:
        spec = d.specs[name]
        inputs = [(a, e, named[a]) for a, e in zip(spec.in_names, spec.inputs)]
        outputs = list(zip(spec.out_names, spec.outputs))
    elif name == "positions":
        rows = []
        for a, arm in enumerate(desc.arms):
            elbow = column(arm.base) + arm.proximal.length * unit(s[2 * a])
            rows += [elbow.T, (elbow + arm.distal.length * unit(s[2 * a + 1])).T]
        if i == 3:
            rows += [attachment_point(desc, a, s[2 * n_arms:]).T for a in range(n_arms)]
        inputs, outputs = [("s", s, named["s"])], [("P", ca.vertcat(*rows))]
    elif name == "drives":
        dp = d.drives
        inputs = [("Mk", d.Mk, named["Mk"]), ("u_r", d.u_r, named["u_r"])]
        outputs = [("Mk_dot", -dp.pole @ d.Mk + dp.gain @ d.u_r)]
    else:
        x = d.proj.x
        value = {"constraints": ("f", s, lambda: constraints(desc, s)),
                 "gravity": ("g_r", s, lambda: d.phys.g_r),
                 "null_space_blocks": ("R", s, lambda: null_space_blocks(desc, s)),
                 "projected_mass_matrix": ("Mr", x, lambda: d.proj.Mr)}[name]
        arg = "s" if value[1] is s else "x"
        inputs, outputs = [(arg, value[1], named[arg])], [(value[0], value[2]())]
    return inputs, outputs, _definitions(desc, d, name, inputs)


def _definitions(desc, d, name, inputs):
    """The named quantities of a quantity in the pose: the arm angles, and the projection's entries."""
    if inputs[0][0] not in ("x", "X", "Xg"):
        return []
    defs = [(desc.coordinates_s[k], d.proj.s[k]) for k in range(2 * len(desc.arms))]
    if name in ("inverse_kinematics",):
        return []
    if name == "null_space":
        return defs
    defs += _matrix_names("R", d.proj.R)
    if name in ("input_map", "gravity_force", "back_emf"):
        return defs
    M_x = ca.Function("M_of_s", [d.phys.s], [d.phys.M], FREE)(d.proj.s)
    defs += _matrix_names("M", M_x)
    if name != "projected_mass_matrix":
        defs += _matrix_names("Mr", d.proj.Mr)
    return defs


def _matrix_names(base, matrix):
    matrix = ca.SX(matrix)
    return [(f"{base}_{r + 1}_{c + 1}", matrix[r, c]) for c in range(matrix.shape[1]) for r in range(matrix.shape[0])]


def equations(desc: RobotDescription, what=None, symbols=None, format: str = "text",  # noqa: A002
              form: str = "difference", **options):
    """A robot's equations: the structured form, or printed.

    Parameters
    ----------
    desc : RobotDescription
        A loaded robot file.
    what : str or list of str or None
        Quantity names of :data:`QUANTITIES` (comma-separated, or a list); None for
        :data:`DEFAULT_WHAT`.
    symbols : str or list of str or None
        Parameters to keep symbolic: group names (``mass``, ``length``, ...), parameter names
        (``m_1p``) or ``all`` (:func:`modelgen.parameters.resolve_symbols`).
    format : {"text", "markdown", "latex", "python", "structured"}
        ``structured`` returns the :class:`Equations` (one, when ``what`` names one quantity, else a
        list); the others a string (:func:`modelgen.equations_print.render`).
    form : {"difference", "half-velocity"}
        The exact linearisation's form (:func:`modelgen.derivation.derive`).
    **options
        For the printed forms: ``max_lines`` (a quantity with more lines prints its structure),
        ``standalone`` (LaTeX: a whole document).

    Raises
    ------
    EquationError
        For an unknown quantity, parameter, format or option, in one line naming the valid ones.
    """
    from modelgen.equations_print import render

    if format not in FORMATS:
        raise EquationError(f"--format: unknown format {format!r}; valid: {', '.join(FORMATS)}")
    names = resolve_what(what)
    unknown = sorted(set(options) - {"max_lines", "standalone"})
    if unknown:
        raise EquationError(f"unknown option(s) {', '.join(unknown)}; valid: max_lines, standalone")
    if format == "structured":
        if options:
            raise EquationError(f"unknown option(s) {', '.join(sorted(options))} for the structured form; "
                                f"it takes none")
        result = _quantities(desc, names, symbols, form)
        return result[0] if isinstance(what, str) and len(names) == 1 else result
    return render(_quantities(desc, names, symbols, form), format, **options)
