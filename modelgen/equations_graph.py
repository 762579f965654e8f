"""The expression graph of a model quantity, cut into readable lines (:mod:`modelgen.equations`).

CasADi keeps a model's expressions as a graph of scalar operations in which a subexpression used
twice is one node. :func:`cut` reads that graph (from an SX Function built with common
subexpression elimination, one instruction per operation) and turns it into a sequence of lines a
reader can follow:

* a node used more than once gets a name and a line of its own (``cos_th1p = cos(th1p)``; a
  function of one coordinate or named quantity is named after it, an entry of an output that other
  lines use after the entry (``P_1_1``), any other node ``t1, t2, ...``),
  as does a node the caller names (a *definition*: the arm angles ``th1p = ...`` of a pose, the
  entries ``R_1_1`` of the null-space matrix);
* a node used once is written into the line that uses it, unless that line would exceed
  :data:`MAX_LINE_OPS` operations, in which case its largest parts get lines of their own;
* the lines come in definition order (each name is defined before it is used), then the entries of
  the outputs.

A line's expression is a tree of tuples, which the formats print (:mod:`modelgen.equations_format`)
and tools may walk: ``("sym", name)`` an input coordinate or parameter, ``("num", value)`` a
number, ``("ref", name)`` a named line, and ``(op, child, ...)`` an operation of :data:`OPS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.parameters import EquationError

#: The most operations one line holds before parts of it are given names of their own.
MAX_LINE_OPS = 12

#: CasADi operation code -> the operation's name in a tree (``"add"``, ``"sin"``, ...), with its arity.
OPS = {
    ca.OP_ADD: ("add", 2), ca.OP_SUB: ("sub", 2), ca.OP_MUL: ("mul", 2), ca.OP_DIV: ("div", 2),
    ca.OP_NEG: ("neg", 1), ca.OP_POW: ("pow", 2), ca.OP_CONSTPOW: ("pow", 2), ca.OP_SQ: ("sq", 1),
    ca.OP_TWICE: ("twice", 1), ca.OP_INV: ("inv", 1), ca.OP_SQRT: ("sqrt", 1), ca.OP_EXP: ("exp", 1),
    ca.OP_LOG: ("log", 1), ca.OP_SIN: ("sin", 1), ca.OP_COS: ("cos", 1), ca.OP_TAN: ("tan", 1),
    ca.OP_ASIN: ("asin", 1), ca.OP_ACOS: ("acos", 1), ca.OP_ATAN: ("atan", 1), ca.OP_ATAN2: ("atan2", 2),
    ca.OP_SINH: ("sinh", 1), ca.OP_COSH: ("cosh", 1), ca.OP_TANH: ("tanh", 1), ca.OP_FABS: ("fabs", 1),
    ca.OP_HYPOT: ("hypot", 2), ca.OP_FMIN: ("fmin", 2), ca.OP_FMAX: ("fmax", 2),
    ca.OP_LT: ("lt", 2), ca.OP_LE: ("le", 2), ca.OP_EQ: ("eq", 2), ca.OP_NE: ("ne", 2),
    ca.OP_NOT: ("not", 1), ca.OP_AND: ("and", 2), ca.OP_OR: ("or", 2),
    ca.OP_IF_ELSE_ZERO: ("if_else_zero", 2),
}
#: Functions of one argument after whose argument a shared node is named (``sin_th1p``).
_NAMED_AFTER_ARGUMENT = ("sin", "cos", "tan", "sqrt", "exp", "log", "sq")


@dataclass(frozen=True)
class Line:
    """One named intermediate quantity.

    Attributes
    ----------
    name : str
        A Python identifier (``cos_th1p``, ``t3``, ``th1p``, ``R_1_1``).
    tree : tuple
        Its expression (module docstring).
    ops : int
        Operations written in this line (each named quantity it uses counts once, in its own line).
    kind : str
        ``"definition"`` (named by the caller), ``"shared"`` (used more than once) or ``"part"``
        (a part of a line that would be too long).
    """

    name: str
    tree: tuple
    ops: int
    kind: str


@dataclass(frozen=True)
class Entry:
    """One structurally non-zero entry of an output.

    Attributes
    ----------
    output : str
        The output's name (``"M"``, ``"Ac"``).
    row, col : int
        Its position, counted from 1.
    tree : tuple
        Its expression; ``("entry", output, row, col)`` when it is the same expression as an earlier
        entry (a symmetric matrix's lower triangle).
    ops : int
        Operations written in the entry itself.
    total : int
        Operations it needs in all: its own and those of every line it uses, directly or not.
    depends : tuple of str
        The input coordinates and parameters it depends on, in input order.
    """

    output: str
    row: int
    col: int
    tree: tuple
    ops: int
    total: int
    depends: tuple


@dataclass(frozen=True)
class Graph:
    """A quantity's lines and entries (:func:`cut`).

    Attributes
    ----------
    lines : tuple of Line
        In definition order.
    entries : tuple of Entry
        The structurally non-zero entries of every output, output by output, column-major.
    operations : int
        Distinct operations of the outputs (the sum of ``ops`` over lines and entries).
    line_depends : dict of str to tuple of str
        The inputs each line depends on.
    """

    lines: tuple
    entries: tuple
    operations: int
    line_depends: dict


def cut(symbols, outputs, definitions=(), reserved=()) -> Graph:
    """The readable lines and entries of ``outputs``.

    Parameters
    ----------
    symbols : list of (str, casadi.SX)
        Every free symbol (an SX scalar symbol) with the name it is printed by, in input order.
    outputs : list of (str, casadi.SX)
        The output names and expressions (any shape) of the symbols.
    definitions : list of (str, casadi.SX)
        Named quantities (SX scalars of the symbols) that get a line under this name wherever the
        outputs use them; a definition that is a number or a symbol is left out.
    reserved : iterable of str
        Names the generated ones must not take (the function names of the Python form).

    Raises
    ------
    EquationError
        For an expression with an operation the printer does not know (its CasADi code is named).
    """
    names = [n for n, _ in symbols]
    sym_in = [s for _, s in symbols]
    outs = [ca.SX(o) for _, o in outputs]
    defs = [(n, ca.SX(d)) for n, d in definitions]
    fun = ca.Function("quantity", [ca.vertcat(*sym_in)] if sym_in else [ca.SX.sym("none", 0)],
                      outs + [ca.densify(ca.vertcat(*[d for _, d in defs])) if defs else ca.SX(0, 1)],
                      {"cse": True, "live_variables": False})
    nodes, out_nz = _read(fun, names)
    def_of = {}
    for k, w in enumerate(out_nz[len(outs)]):
        if w is not None and nodes[w][0] not in ("sym", "num"):
            def_of.setdefault(w, defs[k][0])
    roots = [w for o in out_nz[:len(outs)] for w in o if w is not None]
    reach, uses, out_uses = _reachability(nodes, roots)
    named = {w: def_of[w] for w in reach if w in def_of}
    taken = set(names) | set(named.values()) | set(reserved)
    order = sorted(reach)
    size = {}
    for w in order:
        node = nodes[w]
        if node[0] in ("sym", "num"):
            continue
        if w not in named and (uses[w] >= 2 or (uses[w] and out_uses[w])) and not _cheap(node, nodes):
            named[w] = None                              # a name comes below, in definition order
        size[w] = _split(w, nodes, named, size)
    first_entry = {}
    for out_name, o, nz in zip(outputs, outs, out_nz):
        rows, cols = o.sparsity().get_triplet()
        for r, c, w in zip(rows, cols, nz):
            first_entry.setdefault(w, f"{out_name[0]}_{r + 1}_{c + 1}")
    counter = 0
    for w in order:
        if w in named and named[w] is None:
            name = first_entry.get(w) or _name_after_argument(nodes[w], nodes, named, taken)
            while name is None or name in taken:
                counter += 1
                name = f"t{counter}"
            taken.add(name)
            named[w] = name
    return _assemble(nodes, named, size, order, out_nz[:len(outs)], [n for n, _ in outputs],
                     [o.sparsity() for o in outs], def_of, uses, names)


def _read(fun, names):
    """The nodes of ``fun`` (work index -> ``("sym", name)``, ``("num", v)`` or ``(op, deps...)``)
    and, per output, the work index of every non-zero."""
    nodes = {}
    out_nz = [[None] * fun.nnz_out(k) for k in range(fun.n_out())]
    for k in range(fun.n_instructions()):
        code, ins, outs = fun.instruction_id(k), fun.instruction_input(k), fun.instruction_output(k)
        if code == ca.OP_INPUT:
            nodes[outs[0]] = ("sym", names[ins[1]])
        elif code == ca.OP_CONST:
            nodes[outs[0]] = ("num", float(fun.instruction_constant(k)))
        elif code == ca.OP_OUTPUT:
            out_nz[outs[0]][outs[1]] = ins[0]
        elif code in OPS:
            op, arity = OPS[code]
            nodes[outs[0]] = (op, *ins[:arity])
        else:
            raise EquationError(f"the expression holds CasADi operation {code}, which the equation printer "
                                f"does not know; known: {', '.join(sorted({v[0] for v in OPS.values()}))}")
    return nodes, out_nz


def _reachability(nodes, roots):
    """The nodes the outputs need, how often other needed nodes use each, and how often outputs do."""
    reach = set(roots)
    uses = dict.fromkeys(nodes, 0)
    out_uses = dict.fromkeys(nodes, 0)
    for w in roots:
        out_uses[w] += 1
    for w in sorted(nodes, reverse=True):             # work indices are in topological order
        if w in reach and nodes[w][0] not in ("sym", "num"):
            for d in nodes[w][1:]:
                reach.add(d)
                uses[d] += 1
    return reach, uses, out_uses


def _cheap(node, nodes) -> bool:
    """A negation or doubling of a coordinate or number: shorter written out than named."""
    return node[0] in ("neg", "twice") and nodes[node[1]][0] in ("sym", "num")


def _split(w, nodes, named, size) -> int:
    """Operations written in ``w``'s line; gives its largest unnamed parts names while over the limit."""
    def own():
        return 1 + sum(size[d] for d in nodes[w][1:] if d in size and d not in named)

    total = own()
    while total > MAX_LINE_OPS:
        parts = [d for d in nodes[w][1:] if d in size and d not in named]
        biggest = max(parts, key=lambda d: size[d])
        named[biggest] = None
        total = own()
    return total


def _name_after_argument(node, nodes, named, taken):
    """``cos_th1p`` for the cosine of a coordinate or of a quantity with a name of its own."""
    if node[0] not in _NAMED_AFTER_ARGUMENT:
        return None
    arg = nodes[node[1]]
    base = arg[1] if arg[0] == "sym" else named.get(node[1])
    if base is None or base.startswith("t") and base[1:].isdigit():
        return None
    name = f"{node[0]}_{base}"
    return None if name in taken else name


def _tree(w, nodes, named, stop=None):
    """The expression tree of node ``w``, with named nodes (other than ``stop``) as references."""
    node = nodes[w]
    if node[0] in ("sym", "num"):
        return node
    if w in named and w != stop:
        return ("ref", named[w])
    return (node[0], *(_tree(d, nodes, named) for d in node[1:]))


def _assemble(nodes, named, size, order, out_nz, out_names, sparsities, def_of, uses, names):
    """The lines and entries, with each entry's total operations and dependencies."""
    line_index = {}
    lines, masks, deps = [], [], []
    rank = {n: k for k, n in enumerate(names)}
    for w in order:
        if w not in named:
            continue
        tree = _tree(w, nodes, named, stop=w)
        kind = "definition" if w in def_of and def_of[w] == named[w] else (
            "shared" if uses[w] >= 2 else "part")
        mask, dep = _closure(tree, line_index, masks, deps)
        line_index[named[w]] = len(lines)
        lines.append(Line(named[w], tree, size[w], kind))
        masks.append(mask)
        deps.append(dep)
    entries, seen = [], {}
    for name, sp, nz in zip(out_names, sparsities, out_nz):
        rows, cols = sp.get_triplet()
        for r, c, w in zip(rows, cols, nz):
            node = nodes[w]
            if node == ("num", 0.0):
                continue
            if w in seen and node[0] != "num" and node[0] != "sym":
                first = seen[w]
                entries.append(Entry(name, r + 1, c + 1, ("entry", first.output, first.row, first.col), 0,
                                     first.total, first.depends))
                continue
            tree = _tree(w, nodes, named, stop=None if w in named else w)
            mask, dep = _closure(tree, line_index, masks, deps)
            ops = 0 if tree[0] in ("sym", "num", "ref") else size[w]
            total = ops + sum(lines[k].ops for k in _bits(mask))
            entry = Entry(name, r + 1, c + 1, tree, ops, total, tuple(sorted(dep, key=rank.get)))
            entries.append(entry)
            seen.setdefault(w, entry)
    operations = sum(ln.ops for ln in lines) + sum(e.ops for e in entries)
    line_deps = {ln.name: tuple(sorted(d, key=rank.get)) for ln, d in zip(lines, deps)}
    return Graph(tuple(lines), tuple(entries), operations, line_deps)


def _closure(tree, line_index, masks, deps):
    """The lines a tree uses, directly or not (a bit mask of line numbers), and its input symbols."""
    mask, dep = 0, set()
    stack = [tree]
    while stack:
        t = stack.pop()
        if t[0] == "sym":
            dep.add(t[1])
        elif t[0] == "ref":
            k = line_index[t[1]]
            mask |= (1 << k) | masks[k]
            dep |= deps[k]
        elif t[0] != "num":
            stack.extend(t[1:])
    return mask, dep


def _bits(mask):
    k = 0
    while mask:
        if mask & 1:
            yield k
        mask >>= 1
        k += 1
