"""The printed equations (modelgen.equations) against the model's CasADi Functions and by hand.

The references are independent of the printer: the text form is read back by the small evaluator
below (Python's ``ast`` parses each line, and the evaluator walks the tree with Python's ``math``,
sharing no code with CasADi), the structured form's trees are walked by a second evaluator, and the
Python form runs as a script. All three must equal the model's CasADi Function (the one the C code
is generated from) at random states, also with every parameter kept symbolic at random parameter
values, where the reference is the numeric model of a description with those values.

Tolerance 1e-12 relative to the largest entry of each output: the printed expression performs the
same IEEE operations in the same order as CasADi's instructions with the numbers printed exactly
(``repr`` round-trips), so the only differences come from the elementary functions of two
libraries (``math`` here, the C library in CasADi), a few ulps each; the measured largest error is
0 for the numeric models and below 3e-16 for the parametric ones (whose derivation groups the numbers
differently from the numeric one), so the tolerance keeps three orders of magnitude above it.
"""

from __future__ import annotations

import ast
import math

import casadi as ca
import numpy as np
import pytest

import modelgen
from modelgen.derivation import derive
from modelgen.description import load_description
from modelgen.equations import QUANTITIES, equations, quantity, quantity_function
from modelgen.equations_print import text_lines
from modelgen.parameters import EquationError, parameter_table, with_values
from conftest import ROBOTS, random_poses, slow_beyond

RTOL = 1e-12

_FUNCS = {"sqrt": math.sqrt, "exp": math.exp, "log": math.log, "sin": math.sin, "cos": math.cos,
          "tan": math.tan, "asin": math.asin, "acos": math.acos, "atan": math.atan, "atan2": math.atan2,
          "sinh": math.sinh, "cosh": math.cosh, "tanh": math.tanh, "hypot": math.hypot, "abs": abs,
          "min": min, "max": max}
_BIN = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
        ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a ** b}
_CMP = {ast.Lt: lambda a, b: a < b, ast.LtE: lambda a, b: a <= b, ast.Eq: lambda a, b: a == b,
        ast.NotEq: lambda a, b: a != b}


def _eval_ast(node, env):
    """The value of a parsed expression: numbers, names, + - * / **, calls, comparisons, ``a if c else b``."""
    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.Name):
        return env[node.id] if node.id not in ("inf", "nan") else float(node.id)
    if isinstance(node, ast.Subscript):                  # an earlier entry, M[1,2] or f[3]
        idx = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
        return env[(node.value.id, *(int(i.value) for i in idx))]
    if isinstance(node, ast.BinOp):
        return _BIN[type(node.op)](_eval_ast(node.left, env), _eval_ast(node.right, env))
    if isinstance(node, ast.UnaryOp):
        value = _eval_ast(node.operand, env)
        return -value if isinstance(node.op, ast.USub) else float(not value)
    if isinstance(node, ast.Call):
        return _FUNCS[node.func.id](*(_eval_ast(a, env) for a in node.args))
    if isinstance(node, ast.Compare):
        return float(_CMP[type(node.ops[0])](_eval_ast(node.left, env), _eval_ast(node.comparators[0], env)))
    if isinstance(node, ast.BoolOp):
        values = [_eval_ast(v, env) for v in node.values]
        return float(all(values) if isinstance(node.op, ast.And) else any(values))
    if isinstance(node, ast.IfExp):
        return _eval_ast(node.body, env) if _eval_ast(node.test, env) else _eval_ast(node.orelse, env)
    raise AssertionError(f"unexpected syntax in the printed equations: {ast.dump(node)}")


def eval_text(text: str, env: dict, shapes: dict) -> dict:
    """Read the text form back: every ``name = expr`` line assigns, every ``OUT[r,c] = expr`` sets an
    entry; the outputs as arrays (entries not listed are zero)."""
    env = dict(env)
    out = {name: np.zeros(shape) for name, shape in shapes.items()}
    for line in text.splitlines()[3:]:                   # after the header's three lines
        if " = " not in line or line.startswith("  every "):
            continue
        stmt = ast.parse(line.strip()).body[0]
        value = _eval_ast(stmt.value, env)
        target = stmt.targets[0]
        if isinstance(target, ast.Name) and target.id not in out:
            env[target.id] = value
            continue
        if isinstance(target, ast.Name):                 # a 1 x 1 output
            key = (target.id, 1, 1)
        else:
            idx = target.slice.elts if isinstance(target.slice, ast.Tuple) else [target.slice]
            key = (target.value.id, *(int(i.value) for i in idx))
        env[key] = value
        out[key[0]][key[1] - 1, (key[2] if len(key) > 2 else 1) - 1] = value
    return out


def eval_tree(t, env, entries):
    """The value of a structured-form tree (modelgen.equations_graph)."""
    op = t[0]
    if op == "num":
        return t[1]
    if op in ("sym", "ref"):
        return env[t[1]]
    if op == "entry":
        return entries[t[1:]]
    a = [eval_tree(c, env, entries) for c in t[1:]]
    table = {"add": lambda: a[0] + a[1], "sub": lambda: a[0] - a[1], "mul": lambda: a[0] * a[1],
             "div": lambda: a[0] / a[1], "neg": lambda: -a[0], "pow": lambda: a[0] ** a[1],
             "sq": lambda: a[0] * a[0], "twice": lambda: 2 * a[0], "inv": lambda: 1 / a[0],
             "fabs": lambda: abs(a[0]), "fmin": lambda: min(a), "fmax": lambda: max(a),
             "lt": lambda: float(a[0] < a[1]), "le": lambda: float(a[0] <= a[1]),
             "eq": lambda: float(a[0] == a[1]), "ne": lambda: float(a[0] != a[1]),
             "not": lambda: float(not a[0]), "and": lambda: float(a[0] and a[1]),
             "or": lambda: float(a[0] or a[1]), "if_else_zero": lambda: a[1] if a[0] else 0.0}
    return table[op]() if op in table else getattr(math, op)(*a)


def eval_structured(eq, env) -> dict:
    env = dict(env)
    for ln in eq.lines:
        env[ln.name] = eval_tree(ln.tree, env, {})
    out = {name: np.zeros((r, c)) for name, r, c in eq.outputs}
    entries = {}
    for e in eq.entries:
        entries[(e.output, e.row, e.col)] = value = eval_tree(e.tree, env, entries)
        out[e.output][e.row - 1, e.col - 1] = value
    return out


def eval_python(source: str, env: dict, name: str):
    scope = dict(env)
    exec(compile(source, "<printed equations>", "exec"), scope)  # noqa: S102 - the printed script itself
    return scope[name]


def state_values(eq, rng, model, params=None) -> tuple[dict, list]:
    """Random values of the quantity's inputs (reachable poses near home, velocities of order 1) as a
    name -> value dict, and the same as the reference Function's arguments."""
    x = random_poses(model, rng, 1)[0]
    values = {"x": x, "s": np.array(model.inverse_kinematics(x)).ravel()}
    i, m = model.dof, model.n_drives
    values["xd"] = rng.standard_normal(i)
    values["X"] = np.concatenate([x, values["xd"]])
    values["Mk"] = 0.1 * rng.standard_normal(m)
    values["Xg"] = np.concatenate([values["X"], values["Mk"]])
    values["tau"] = rng.standard_normal(m)
    values["u_r"] = rng.standard_normal(m)
    env, args = {}, []
    for arg, names in eq.inputs:
        env.update(zip(names, values[arg]))
        args.append(values[arg])
    if params:
        env.update(params)
    return env, args


def _relative(got, want) -> float:
    want = np.atleast_2d(np.asarray(want, dtype=float))
    scale = max(np.max(np.abs(want)), 1e-300) if want.size else 1.0
    return float(np.max(np.abs(np.atleast_2d(got) - want)) / scale) if want.size else 0.0


def round_trip(desc, model, reference, names, symbols=None, params=None, seed=0, states=2) -> float:
    """Largest relative error of the text, structured and Python forms against ``reference(name)``."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for eq in equations(desc, list(names), symbols=symbols, format="structured"):
        text = "\n".join(text_lines(eq, max_lines=10**9))
        python = equations(desc, eq.name, symbols=symbols, format="python")
        shapes = {n: (r, c) for n, r, c in eq.outputs}
        for _ in range(states):
            env, args = state_values(eq, rng, model, params)
            want = reference(eq.name)(*args)
            want = [np.array(w) for w in (want if isinstance(want, (tuple, list)) else [want])]
            forms = (eval_text(text, env, shapes), eval_structured(eq, env))
            got_py = eval_python(python, env, eq.name)
            got_py = got_py if len(eq.outputs) > 1 else (got_py,)
            for k, (out, _, _) in enumerate(eq.outputs):
                for form in forms:
                    worst = max(worst, _relative(form[out], want[k]))
                worst = max(worst, _relative(np.array(got_py[k], dtype=float), want[k]))
    return worst


def _reference(desc, model):
    def ref(name):
        return model.functions[name] if name in model.functions else quantity_function(desc, name)
    return ref


@pytest.mark.parametrize("robot", slow_beyond(ROBOTS, {"fivebar"}))
def test_every_quantity_round_trips_through_its_printed_forms(robot, models):
    """Text, structured and Python forms of every quantity equal the model's Functions at random states."""
    desc, model = load_description(robot), models[robot]
    worst = round_trip(desc, model, _reference(desc, model), QUANTITIES)
    print(f"{robot}: largest relative error {worst:.2e}")
    assert worst < RTOL, worst


def _random_parameters(desc, rng) -> dict:
    """Every parameter moved by up to 5 % (a zero by up to 1 mm, 1 m/s^2 for gravity): the robot stays
    reachable near its home pose."""
    out = {}
    for p in parameter_table(desc):
        spread = 1.0 if p.group == "gravity" else 1e-3
        out[p.name] = p.value * (1 + 0.05 * rng.uniform(-1, 1)) if p.value else spread * rng.uniform(-1, 1)
    return out


@pytest.mark.parametrize("robot", slow_beyond(ROBOTS, {"fivebar"}))
def test_parametric_equations_at_random_parameter_values(robot):
    """With every parameter kept symbolic, the printed equations at random parameter values equal the
    numeric model of a description with those values."""
    desc = load_description(robot)
    rng = np.random.default_rng(3)
    params = _random_parameters(desc, rng)
    numeric = with_values(desc, params)
    model = modelgen.build(numeric)
    spec = derive(numeric).specs

    def reference(name):
        if name in spec:
            s = spec[name]
            return ca.Function(name, list(s.inputs), list(s.outputs))
        return quantity_function(numeric, name)

    names = QUANTITIES if robot != "fivebar" else ("positions", "constraint_jacobian", "mass_matrix", "gravity",
                                                   "null_space", "projected_mass_matrix", "drives", "input_matrix",
                                                   "global_linearization", "energy")
    worst = round_trip(desc, model, reference, names, symbols="all", params=params, seed=4)
    print(f"{robot}, parametric: largest relative error {worst:.2e}")
    assert worst < RTOL, worst


# ---- hand-derived closed forms -------------------------------------------------------------------


def test_two_link_arm_positions_are_the_hand_derived_ones():
    """elbow = base + l_p (cos th_p, sin th_p), tip = elbow + l_d (cos th_d, sin th_d): symbol for symbol with
    the lengths and bases symbolic, and at random angles and lengths."""
    desc = load_description("fivebar")
    eq = equations(desc, "positions", symbols="length,base", format="structured")
    text = "\n".join(text_lines(eq))
    assert "P_1_1 = bx_1 + l_1p*cos(th1p)" in text and "P[2,1] = P_1_1 + l_1d*cos(th1d)" in text, text
    rng = np.random.default_rng(1)
    for _ in range(5):
        env = dict(zip(desc.coordinates_s, rng.uniform(-3, 3, 6)))
        env.update({n: rng.uniform(0.05, 0.5) for n in ("l_1p", "l_1d", "l_2p", "l_2d")})
        env.update({n: rng.uniform(-0.2, 0.2) for n in ("bx_1", "by_1", "bx_2", "by_2")})
        got = eval_text(text, env, {"P": (4, 2)})["P"]
        for k in (1, 2):
            tp, td = env[f"th{k}p"], env[f"th{k}d"]
            elbow = np.array([env[f"bx_{k}"], env[f"by_{k}"]]) + env[f"l_{k}p"] * np.array([math.cos(tp), math.sin(tp)])
            tip = elbow + env[f"l_{k}d"] * np.array([math.cos(td), math.sin(td)])
            # 1e-15: a sum of three products of numbers of order 1, a few roundings
            np.testing.assert_allclose(got[2 * k - 2], elbow, rtol=0, atol=1e-15)
            np.testing.assert_allclose(got[2 * k - 1], tip, rtol=0, atol=1e-15)


def test_inverse_kinematics_is_the_law_of_cosines():
    """th_p = atan2(d) -/+ acos((l_p^2 + D^2 - l_d^2) / (2 l_p D)) per arm, as derived by hand."""
    desc = load_description("fivebar")
    eq = equations(desc, "inverse_kinematics", format="structured")
    rng = np.random.default_rng(2)
    model = modelgen.load("fivebar")
    for x in random_poses(model, rng, 4):
        got = eval_structured(eq, {"x": x[0], "y": x[1]})["s"].ravel()
        for k, arm in enumerate(desc.arms):
            d = x - np.array(arm.base)
            D = math.hypot(*d)
            lp, ld = arm.proximal.length, arm.distal.length
            tp = math.atan2(d[1], d[0]) - arm.elbow * math.acos((lp**2 + D**2 - ld**2) / (2 * lp * D))
            # 1e-13 rad: acos near its well-conditioned middle, differently grouped operations
            assert abs(got[2 * k] - tp) < 1e-13


def test_five_bar_constraint_jacobian_is_the_hand_derived_one():
    """Phi per arm: [[-l_p sin th_p, -l_d sin th_d, -1, 0], [l_p cos th_p, l_d cos th_d, 0, -1]] in the
    columns of its angles and of x, y; zero elsewhere, at random angles and lengths."""
    desc = load_description("fivebar")
    eq = equations(desc, "constraint_jacobian", symbols="length", format="structured")
    rng = np.random.default_rng(5)
    for _ in range(5):
        s = rng.uniform(-3, 3, 6)
        env = dict(zip(desc.coordinates_s, s))
        env.update({n: rng.uniform(0.05, 0.5) for n in ("l_1p", "l_1d", "l_2p", "l_2d")})
        want = np.zeros((4, 6))
        for k in (0, 1):
            lp, ld, tp, td = env[f"l_{k + 1}p"], env[f"l_{k + 1}d"], s[2 * k], s[2 * k + 1]
            want[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[-lp * math.sin(tp), -ld * math.sin(td)],
                                                      [lp * math.cos(tp), ld * math.cos(td)]]
            want[2 * k:2 * k + 2, 4:] = -np.eye(2)
        # the same single product per entry: equal to the last bit
        np.testing.assert_array_equal(eval_structured(eq, env)["Phi"], want)


# ---- sizes and refusals ------------------------------------------------------------------------

#: The readable form of platform-4rrr's projected mass matrix, at most this many lines (it takes 163).
#: How long printing it takes is a figure of ``gpcgen bench model`` (target 10 s), not a test.
MR_4RRR_LINES = 200


def test_platform_4rrr_projected_mass_matrix_is_readable():
    desc = load_description("platform-4rrr")
    text = equations(desc, "projected_mass_matrix")
    assert len(text.splitlines()) <= MR_4RRR_LINES, len(text.splitlines())
    assert "too large" not in text and "Mr[3,3] = " in text


def test_a_quantity_too_large_to_read_prints_its_structure():
    desc = load_description("fivebar")
    text = equations(desc, "exact_linearization", max_lines=100)
    assert "too large to be readable: " in text and "(more than 100)" in text
    assert "Ac[3,3]: " in text and "depends on x, y, x_dot, y_dot" in text
    assert "      . . 1 .\n" in text                     # the pattern of Ac's first row


@pytest.mark.parametrize("call, match", [
    (lambda d: quantity(d, "mass_matrx"), r"--what: unknown quantity 'mass_matrx'; valid: positions, "),
    (lambda d: equations(d, "mass_matrix", symbols="masss"), r"--symbols: unknown parameter or group 'masss'"),
    (lambda d: equations(d, "mass_matrix", format="html"), r"--format: unknown format 'html'; valid: text, "),
    (lambda d: equations(d, "mass_matrix", format="text", colour=True), r"unknown option\(s\) colour; valid: max_lines, standalone"),
    (lambda d: equations(d, "mass_matrix", format="text", standalone=True), r"--standalone .* needs --format latex"),
    (lambda d: equations(d, "mass_matrix", format="text", max_lines=0), r"max_lines: expected a positive integer"),
])
def test_bad_requests_are_refused_in_one_line(call, match):
    with pytest.raises(EquationError, match=match) as info:
        call(load_description("fivebar"))
    assert "\n" not in str(info.value)


def test_the_model_prints_its_own_equations(models):
    """``model.equations`` is :func:`modelgen.equations.equations` on the model's description and form."""
    model = models["fivebar"]
    assert model.equations("mass_matrix") == equations(model.description, "mass_matrix")
    eq = model.equations("null_space", format="structured")
    assert eq.function == "null_space" and eq.inputs == (("x", ("x", "y")),)
    assert [ln.name for ln in eq.lines if ln.kind == "definition"] == ["th1p", "th1d", "th2p", "th2d"]
