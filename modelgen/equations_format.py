"""The printed forms of a quantity's equations: text, Markdown, LaTeX and Python.

Each takes an :class:`modelgen.equations.Equations` (the structured form) and returns a string.
The expressions of the text and Python forms are Python expressions with the functions of the
``math`` module (``x**2`` a square, ``(a if c else 0)`` CasADi's ``if_else`` branch, ``abs``, ``min``,
``max`` the absolute value and the extremes); the LaTeX form writes the same trees in the robot's
symbols (``\\theta_{1p}``, ``\\dot{x}``, ``m_{1p}``), with the Iverson bracket ``[c]\\,a`` for a branch.
"""

from __future__ import annotations

import math
import re

#: Python precedence levels of the printed operations (higher binds tighter).
_ATOM, _POW, _NEG, _MUL, _ADD, _CMP, _NOT, _AND, _OR = 9, 8, 7, 6, 5, 4, 3, 2, 1
_BINARY = {"add": (" + ", _ADD), "sub": (" - ", _ADD), "mul": ("*", _MUL), "div": ("/", _MUL),
           "lt": (" < ", _CMP), "le": (" <= ", _CMP), "eq": (" == ", _CMP), "ne": (" != ", _CMP),
           "and": (" and ", _AND), "or": (" or ", _OR)}
#: Python spelling of the calls; the functions of ``math`` the Python form imports are those of :data:`MATH`.
_CALLS = {"sqrt": "sqrt", "exp": "exp", "log": "log", "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin",
          "acos": "acos", "atan": "atan", "atan2": "atan2", "sinh": "sinh", "cosh": "cosh", "tanh": "tanh",
          "hypot": "hypot", "fabs": "abs", "fmin": "min", "fmax": "max"}
MATH = {"sqrt", "exp", "log", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
        "hypot", "inf", "nan"}
_LATEX_CALLS = {"sin": r"\sin", "cos": r"\cos", "tan": r"\tan", "asin": r"\arcsin", "acos": r"\arccos",
                "atan": r"\arctan", "exp": r"\exp", "log": r"\log", "sinh": r"\sinh", "cosh": r"\cosh",
                "tanh": r"\tanh", "atan2": r"\operatorname{atan2}", "hypot": r"\operatorname{hypot}",
                "fmin": r"\min", "fmax": r"\max"}
_LATEX_BINARY = {"lt": " < ", "le": r" \leq ", "eq": " = ", "ne": r" \neq ", "and": r" \wedge ", "or": r" \vee "}
#: LaTeX of the output names (others print upright).
_LATEX_OUTPUTS = {"Phi": r"\Phi", "Mr": "M_r", "Ac": "A_c", "Bc": "B_c", "RtT": "R^T T", "Fg": "F_g",
                  "xdd": r"\ddot{x}", "Xg_dot": r"\dot{X}_g", "ue": "u_e", "kinetic": r"E_{\mathrm{kin}}",
                  "potential": r"E_{\mathrm{pot}}", "Mk_dot": r"\dot{M}_k", "g_r": "g_r", "P": "P", "f": "f",
                  "M": "M", "R": "R", "s": "s", "c": "c"}
#: Short upright heads of the named functions of one quantity (``c_{\theta_{1p}}`` for ``cos_th1p``).
_LATEX_HEADS = {"sin": "s", "cos": "c"}
_TWO_LETTER = re.compile(r"^([A-Za-z])([a-z])$")


# ---- numbers ---------------------------------------------------------------------------------


def py_number(v: float) -> str:
    """``v`` as a Python literal that reads back exactly (``2``, ``0.1``, ``1e-07``, ``inf``)."""
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


def latex_number(v: float) -> str:
    """``v`` in LaTeX, exactly as :func:`py_number` has it (``2.5 \\cdot 10^{-5}``)."""
    text = py_number(v)
    if text in ("inf", "-inf", "nan"):
        return {"inf": r"\infty", "-inf": r"-\infty", "nan": r"\mathrm{NaN}"}[text]
    if "e" in text:
        mant, exp = text.split("e")
        power = f"10^{{{int(exp)}}}"
        return power if mant == "1" else (f"-{power}" if mant == "-1" else f"{mant} \\cdot {power}")
    return text


# ---- Python and text expressions ------------------------------------------------------------


def py_expr(tree, entry_name) -> str:
    """A tree (:mod:`modelgen.equations_graph`) as a Python expression; ``entry_name(output, row, col)``
    spells a reference to an earlier entry."""
    return _py(tree, entry_name)[0]


def _walk(t, entry_name, number, symbol, paren, compose):
    """Print tree ``t`` bottom-up as ``(text, precedence)``: the leaves here, each operation by ``compose``.

    ``number`` and ``symbol`` spell a number and a name, ``paren`` wraps a text in parentheses, and
    ``compose(op, tree, args, wrap)`` writes an operation from its printed arguments.
    """
    op = t[0]
    if op == "num":
        text = number(t[1])
        return text, (_NEG if text.startswith("-") else _ATOM)
    if op in ("sym", "ref"):
        return symbol(t[1]), _ATOM
    if op == "entry":
        return entry_name(*t[1:]), _ATOM
    args = [_walk(c, entry_name, number, symbol, paren, compose) for c in t[1:]]
    if op in ("add", "sub") and t[2][0] == "num" and t[2][1] < 0:   # a - (-b) is a + b exactly, and back
        args[1] = (number(-t[2][1]), _ATOM)
        op = "sub" if op == "add" else "add"

    def wrap(arg, level):
        return arg[0] if arg[1] >= level else paren(arg[0])

    return compose(op, t, args, wrap)


def _py(t, entry_name):
    return _walk(t, entry_name, py_number, str, lambda text: f"({text})", _py_op)


def _py_op(op, t, args, wrap):
    """One operation in Python, from its printed arguments."""
    if op in _BINARY:
        sym, level = _BINARY[op]
        return wrap(args[0], level) + sym + wrap(args[1], level + 1), level
    if op == "neg":
        return "-" + wrap(args[0], _POW), _NEG
    if op in ("sq", "pow"):
        exponent = "2" if op == "sq" else wrap(args[1], _ATOM)
        return wrap(args[0], _ATOM) + "**" + exponent, _POW
    if op == "twice":
        return "2*" + wrap(args[0], _MUL + 1), _MUL
    if op == "inv":
        return "1/" + wrap(args[0], _MUL + 1), _MUL
    if op == "not":
        return "not " + wrap(args[0], _CMP), _NOT
    if op == "if_else_zero":
        return f"({args[1][0]} if {args[0][0]} else 0)", _ATOM
    return f"{_CALLS[op]}({', '.join(a[0] for a in args)})", _ATOM


def math_functions(trees) -> list[str]:
    """The names of :data:`MATH` that the trees use, sorted (the Python form's import)."""
    used = set()
    stack = list(trees)
    while stack:
        t = stack.pop()
        if t[0] == "num":
            text = py_number(t[1]).lstrip("-")
            if text in ("inf", "nan"):
                used.add(text)
        elif t[0] not in ("sym", "ref", "entry"):
            if _CALLS.get(t[0]) in MATH:
                used.add(_CALLS[t[0]])
            stack.extend(t[1:])
    return sorted(used)


# ---- LaTeX ------------------------------------------------------------------------------------


def latex_symbol(name: str) -> str:
    """LaTeX of a coordinate, parameter or intermediate name (``th1p`` -> ``\\theta_{1p}``)."""
    m = re.fullmatch(r"th(\d+)([pd])", name)
    if m:
        return rf"\theta_{{{m[1]}{m[2]}}}"
    if name.endswith("_dot"):
        return rf"\dot{{{latex_symbol(name[:-4])}}}"
    if name == "phi":
        return r"\varphi"
    m = re.fullmatch(r"(tau|Mk|u_r|t)(\d+)", name)
    if m:
        head, sub = {"tau": (r"\tau", ""), "Mk": ("M", "k"), "u_r": ("u", "r"), "t": ("t", "")}[m[1]]
        return f"{head}_{{{sub}{m[2]}}}"
    m = re.fullmatch(r"(\w+?)_(\d+)_(\d+)", name)
    if m:
        return _indexed(latex_output(m[1]), f"{m[2]},{m[3]}")
    head, sep, tail = name.partition("_")
    if not sep:
        return name if len(name) == 1 else rf"\mathrm{{{name}}}"
    if head in _LATEX_HEADS or head in ("tan", "sqrt", "exp", "log", "sq"):
        return rf"\mathrm{{{_LATEX_HEADS.get(head, head)}}}_{{{latex_symbol(tail)}}}"
    tail_tex = tail if len(tail) <= 3 else rf"\mathrm{{{tail}}}"
    two = _TWO_LETTER.match(head)
    if two:
        return f"{two[1]}_{{{two[2]},{tail_tex}}}"
    base = {"eta": r"\eta"}.get(head, head if len(head) == 1 else rf"\mathrm{{{head}}}")
    return f"{base}_{{{tail_tex}}}"


def latex_output(name: str) -> str:
    """LaTeX of an output's name (``Ac`` -> ``A_c``)."""
    return _LATEX_OUTPUTS.get(name, rf"\mathrm{{{name}}}".replace("_", r"\_"))


def latex_entry(output: str, row: int, col: int, shape) -> str:
    """LaTeX of an entry: ``M_{1,2}``, ``(A_c)_{3,4}``, ``f_{3}`` of a column, the name of a 1 x 1."""
    base = latex_output(output)
    if tuple(shape) == (1, 1):
        return base
    return _indexed(base, f"{row}" if shape[1] == 1 else f"{row},{col}")


def _indexed(base: str, index: str) -> str:
    """``M_{1,2}``; a name with a sub- or superscript of its own in parentheses, ``(A_c)_{1,2}``."""
    return rf"\left({base}\right)_{{{index}}}" if "_" in base or "^" in base else f"{base}_{{{index}}}"


def latex_expr(tree, entry_latex) -> str:
    """A tree as LaTeX; ``entry_latex(output, row, col)`` spells a reference to an earlier entry."""
    return _tex(tree, entry_latex)[0]


def _tex(t, entry_latex):
    return _walk(t, entry_latex, latex_number, latex_symbol, lambda text: rf"\left({text}\right)", _tex_op)


def _tex_op(op, t, args, wrap):  # noqa: C901 - one case per operation
    """One operation in LaTeX, from its printed arguments."""
    if op in ("add", "sub"):
        return wrap(args[0], _ADD) + (" + " if op == "add" else " - ") + wrap(args[1], _ADD + 1), _ADD
    if op == "mul":
        right = wrap(args[1], _MUL + 1)
        glue = r" \cdot " if right[:1].isdigit() or right.startswith("-") else r" \, "
        return wrap(args[0], _MUL) + glue + right, _MUL
    if op in ("div", "inv"):
        top, bottom = ("1", args[0][0]) if op == "inv" else (args[0][0], args[1][0])
        return rf"\frac{{{top}}}{{{bottom}}}", _ATOM
    if op == "twice":
        return r"2 \, " + wrap(args[0], _MUL + 1), _MUL
    if op == "neg":
        return "-" + wrap(args[0], _MUL), _NEG
    if op in ("sq", "pow"):
        exponent = "2" if op == "sq" else args[1][0]
        return f"{{{wrap(args[0], _ATOM)}}}^{{{exponent}}}", _POW
    if op == "sqrt":
        return rf"\sqrt{{{args[0][0]}}}", _ATOM
    if op == "fabs":
        return rf"\left|{args[0][0]}\right|", _ATOM
    if op in _LATEX_BINARY:
        level = {"and": _AND, "or": _OR}.get(op, _CMP)
        return wrap(args[0], level) + _LATEX_BINARY[op] + wrap(args[1], level + 1), level
    if op == "not":
        return r"\neg " + wrap(args[0], _CMP), _NOT
    if op == "if_else_zero":
        return rf"\left[{args[0][0]}\right] " + wrap(args[1], _MUL + 1), _MUL
    name = _LATEX_CALLS[op]
    if len(args) == 1 and t[1][0] in ("sym", "ref") and not name.startswith(r"\operatorname"):
        return f"{name} {args[0][0]}", _MUL
    joined = r",\, ".join(a[0] for a in args)
    return rf"{name}\left({joined}\right)", _ATOM
