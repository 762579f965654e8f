"""Documents of the structured equations (:class:`modelgen.equations.Equations`): text, Markdown,
LaTeX (a fragment of ``align*`` environments, or a whole document) and Python.

A quantity whose readable form would take more than ``max_lines`` lines (one per named intermediate
and per non-zero entry) prints its structure instead, in every form but Python: each output's
pattern of non-zero entries, and per entry its operations and the coordinates it depends on. The
Python form is always whole, since it is for a program to run.
"""

from __future__ import annotations

from modelgen.equations_format import (latex_entry, latex_expr, latex_symbol, math_functions, py_expr,
                                       py_number)
from modelgen.parameters import EquationError

#: A quantity with more lines than this prints its structure (platform-4rrr's ``Mr`` takes 166).
DEFAULT_MAX_LINES = 400
_RENDERERS = ("text", "markdown", "latex", "python")


def render(eqs, format: str, max_lines: int = DEFAULT_MAX_LINES, standalone: bool = False) -> str:  # noqa: A002
    """The document of the quantities ``eqs`` in ``format`` (one of text, markdown, latex, python).

    Parameters
    ----------
    eqs : list of Equations
    format : str
    max_lines : int
        A quantity with more readable lines prints its structure (not in the Python form).
    standalone : bool
        LaTeX only: a whole document (``\\documentclass`` to ``\\end{document}``) instead of a fragment.

    Raises
    ------
    EquationError
        For an unknown format, a ``max_lines`` below 1, or ``standalone`` with another format than LaTeX.
    """
    if format not in _RENDERERS:
        raise EquationError(f"--format: unknown format {format!r}; valid: {', '.join(_RENDERERS)}")
    if isinstance(max_lines, bool) or not isinstance(max_lines, int) or max_lines < 1:
        raise EquationError(f"max_lines: expected a positive integer, got {max_lines!r}")
    if standalone and format != "latex":
        raise EquationError(f"--standalone makes a whole LaTeX document; it needs --format latex, not {format!r}")
    if format == "latex":
        return latex_document(eqs, max_lines, standalone)
    parts = []
    for eq in eqs:
        if format == "python":
            parts.append("\n".join(python_lines(eq)))
        elif format == "markdown":
            parts.append("\n".join(markdown_lines(eq, max_lines)))
        else:
            parts.append("\n".join(text_lines(eq, max_lines)))
    return "\n\n".join(parts) + "\n"


# ---- shared pieces ----------------------------------------------------------------------------


def _shape(eq, output):
    for name, rows, cols in eq.outputs:
        if name == output:
            return rows, cols
    raise KeyError(output)


def text_entry(eq, output, row, col) -> str:
    """``M[1,2]``, ``f[3]`` of a column, the bare name of a 1 x 1 output."""
    rows, cols = _shape(eq, output)
    if (rows, cols) == (1, 1):
        return output
    return f"{output}[{row}]" if cols == 1 else f"{output}[{row},{col}]"


def _signature(eq) -> str:
    outs = ", ".join(f"{n} ({r} x {c})" for n, r, c in eq.outputs)
    return f"{eq.name}({', '.join(a for a, _ in eq.inputs)}) -> {outs}"


def _inputs_text(eq) -> str:
    text = "; ".join(f"{a} = ({', '.join(names)})" for a, names in eq.inputs)
    if eq.parameters:
        text += f"; parameters kept symbolic: {', '.join(eq.parameters)}"
    return text


def _zero_note(eq, output) -> str | None:
    rows, cols = _shape(eq, output)
    listed = sum(1 for e in eq.entries if e.output == output)
    if listed == rows * cols:
        return None
    return f"every entry of {output} is 0" if listed == 0 else f"every other entry of {output} is 0"


def _size_note(e) -> str:
    if e.tree[0] == "ref":
        return f"{e.total} in all"
    return f"{e.ops}" if e.total == e.ops else f"{e.ops} ({e.total} in all)"


def _too_large(eq, max_lines) -> str | None:
    if eq.n_lines <= max_lines:
        return None
    return (f"too large to be readable: {eq.operations} operations in {eq.n_lines} lines (more than {max_lines}); "
            f"its structure follows (--format python prints it whole, and its building blocks print readably "
            f"with --what)")


def _pattern(eq, output) -> list[str]:
    """The output's entries as a grid: '*' an expression, a number as it is, '.' zero."""
    rows, cols = _shape(eq, output)
    grid = [["."] * cols for _ in range(rows)]
    for e in eq.entries:
        if e.output == output:
            grid[e.row - 1][e.col - 1] = py_number(e.tree[1]) if e.tree[0] == "num" else "*"
    width = max(len(v) for row in grid for v in row)
    return [" ".join(v.rjust(width) for v in row) for row in grid]


# ---- text and Markdown ---------------------------------------------------------------------


def text_lines(eq, max_lines: int = DEFAULT_MAX_LINES) -> list[str]:
    """The text form of one quantity: a header, then its lines and entries (or its structure)."""
    return [f"{_signature(eq)}   [{eq.robot}]", f"  {eq.summary}", f"  {_inputs_text(eq)}"] + \
        ["  " + ln for ln in _body(eq, max_lines)]


def markdown_lines(eq, max_lines: int = DEFAULT_MAX_LINES) -> list[str]:
    """The Markdown form of one quantity: a heading, what it is, and the text form's body in a code block."""
    return [f"### `{eq.name}` of {eq.robot}: {', '.join(f'{n} ({r} x {c})' for n, r, c in eq.outputs)}", "",
            f"{eq.summary}.", "", f"Inputs: `{_inputs_text(eq)}`.", "", "```text", *_body(eq, max_lines), "```"]


def _body(eq, max_lines) -> list[str]:
    """The lines under the header: readable, or the structure of a quantity too large to read."""
    def name(*e):
        return text_entry(eq, *e)

    note = _too_large(eq, max_lines)
    if note is not None:
        out = [note]
        for output, rows, cols in eq.outputs:
            out.append(f"{output} ({rows} x {cols}): '*' an expression, '.' zero")
            out += ["    " + row for row in _pattern(eq, output)]
        for e in eq.entries:
            if e.tree[0] != "num":
                out.append(f"{name(e.output, e.row, e.col)}: {e.total} operations, "
                           f"depends on {', '.join(e.depends) or 'nothing'}")
        return out
    out = [f"{eq.operations} operations in {eq.n_lines} lines ({len(eq.lines)} intermediates, "
           f"{len(eq.entries)} non-zero entries); '# n' ends a line with its operations"]
    out += [f"{ln.name} = {py_expr(ln.tree, name)}  # {ln.ops}" for ln in eq.lines]
    for e in eq.entries:
        size = "" if e.tree[0] in ("num", "sym", "entry") else f"  # {_size_note(e)}"
        out.append(f"{name(e.output, e.row, e.col)} = {py_expr(e.tree, name)}{size}")
    for output, _, _ in eq.outputs:
        zero = _zero_note(eq, output)
        if zero:
            out.append(zero)
    return out


# ---- LaTeX ---------------------------------------------------------------------------------------


def latex_rows(eq, max_lines: int = DEFAULT_MAX_LINES) -> list[tuple[str, str, str]]:
    """Every equation of one quantity in LaTeX, as ``(left side, right side, note)`` (the note: operations)."""
    def name(output, row, col):
        return latex_entry(output, row, col, _shape(eq, output))

    if _too_large(eq, max_lines) is not None:
        rows = []
        for e in eq.entries:
            if e.tree[0] == "num":
                rhs = latex_expr(e.tree, name)
            else:
                rhs = rf"f\left({', '.join(latex_symbol(d) for d in e.depends)}\right)"
            rows.append((name(e.output, e.row, e.col), rhs, f"{e.total}"))
        return rows
    rows = [(latex_symbol(ln.name), latex_expr(ln.tree, name), f"{ln.ops}") for ln in eq.lines]
    for e in eq.entries:
        if e.tree == ("ref", f"{e.output}_{e.row}_{e.col}"):
            continue                                     # the line of that name is this entry
        note = "" if e.tree[0] in ("num", "sym", "entry") else _size_note(e)
        rows.append((name(e.output, e.row, e.col), latex_expr(e.tree, name), note))
    return rows


def latex_text(text: str) -> str:
    """Plain text escaped for LaTeX's text mode."""
    out = []
    for ch in text:
        out.append({"\\": r"\textbackslash{}", "{": r"\{", "}": r"\}", "_": r"\_", "^": r"\^{}", "&": r"\&",
                    "%": r"\%", "$": r"\$", "#": r"\#", "~": r"\~{}"}.get(ch, ch))
    return "".join(out)


def latex_lines(eq, max_lines: int = DEFAULT_MAX_LINES) -> list[str]:
    """The LaTeX fragment of one quantity: a paragraph and an ``align*`` environment."""
    inputs = ", ".join(f"${_latex_argument(a)} = " + r"\left(" + ", ".join(latex_symbol(n) for n in names)
                       + r"\right)$" for a, names in eq.inputs)
    out = [f"% {eq.robot}: {_signature(eq)}, {eq.operations} operations",
           rf"\paragraph{{{latex_text(eq.name)}}} {latex_text(eq.summary)}. Inputs {inputs}."]
    if eq.parameters:
        out.append("Parameters kept symbolic: " + ", ".join(f"${latex_symbol(p)}$" for p in eq.parameters) + ".")
    note = _too_large(eq, max_lines)
    if note is not None:
        out.append(latex_text(note.split(";")[0]) + "; each entry below is a function of the coordinates shown, "
                   "with its operations.")
    else:
        out.append(f"{eq.operations} operations in {eq.n_lines} lines; the right column gives each line's "
                   "operations (and those of the intermediates it uses).")
    rows = latex_rows(eq, max_lines)
    if rows:
        out.append(r"\begin{align*}")
        for k, (lhs, rhs, size) in enumerate(rows):
            end = r" \\" if k < len(rows) - 1 else ""
            out.append(f"{lhs} &= {rhs} && {size}{end}" if size else f"{lhs} &= {rhs}{end}")
        out.append(r"\end{align*}")
    for output, _, _ in eq.outputs:
        zero = _zero_note(eq, output)
        if zero:
            out.append(latex_text(zero.capitalize()) + ".")
    return out


def _latex_argument(name: str) -> str:
    return {"xd": r"\dot{x}", "Xg": "X_g", "u_r": "u_r", "Mk": "M_k", "tau": r"\tau"}.get(name, name)


def latex_document(eqs, max_lines: int = DEFAULT_MAX_LINES, standalone: bool = False) -> str:
    """The fragments of ``eqs``; with ``standalone`` a whole document that pdflatex compiles."""
    body = []
    for eq in eqs:
        body += latex_lines(eq, max_lines) + [""]
    if not standalone:
        return "\n".join(body)
    robots = ", ".join(dict.fromkeys(eq.robot for eq in eqs))
    head = [r"\documentclass[10pt]{article}", r"\usepackage{amsmath}", r"\allowdisplaybreaks",
            r"\setlength{\textwidth}{17cm}", r"\setlength{\oddsidemargin}{-0.5cm}", r"\begin{document}",
            rf"\section*{{{latex_text(robots)}: the model's equations}}",
            r"Generated by \texttt{gpcgen inspect --symbolic}; a named line is defined before it is used, "
            r"and $[c]\,a$ is $a$ where $c$ holds and $0$ elsewhere.", ""]
    return "\n".join(head + body + [r"\end{document}", ""])


# ---- Python --------------------------------------------------------------------------------------


def python_lines(eq) -> list[str]:
    """The Python form of one quantity: ``math`` imports, the intermediates as assignments, the entries,
    and last the quantity as lists of rows under its name, its inputs stated in a comment above it."""
    def var(output, row, col):
        return f"{output}_{row}_{col}"

    trees = [ln.tree for ln in eq.lines] + [e.tree for e in eq.entries]
    functions = math_functions(trees)
    out = [f"# {eq.robot}: {_signature(eq)}", f"# {eq.summary}"]
    if functions:
        out.append(f"from math import {', '.join(functions)}")
    out += [f"{ln.name} = {py_expr(ln.tree, var)}" for ln in eq.lines]
    value = {}
    for e in eq.entries:
        if e.tree[0] == "entry":
            value[(e.output, e.row, e.col)] = value[e.tree[1:]]
        elif e.tree[0] in ("num", "sym", "ref"):
            value[(e.output, e.row, e.col)] = py_expr(e.tree, var)
        else:
            out.append(f"{var(e.output, e.row, e.col)} = {py_expr(e.tree, var)}")
            value[(e.output, e.row, e.col)] = var(e.output, e.row, e.col)
    matrices = []
    for output, rows, cols in eq.outputs:
        body = [f"[{', '.join(value.get((output, r, c), '0') for c in range(1, cols + 1))}]"
                for r in range(1, rows + 1)]
        matrices.append((output, body))
    args = ", ".join(a for a, _ in eq.inputs) + (", parameters" if eq.parameters else "")
    out.append(f"# {eq.name}({args}): {_inputs_text(eq)}")
    if len(matrices) == 1:
        out.append(f"{eq.name} = [")
        out += [f"    {row}," for row in matrices[0][1]]
        out.append("]")
    else:
        out.append(f"{eq.name} = (")
        for output, body in matrices:
            out.append(f"    [  # {output}")
            out += [f"        {row}," for row in body]
            out.append("    ],")
        out.append(")")
    return out
