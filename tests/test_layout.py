"""House rules of the package layout, checked on the source (``docs/architecture.md``).

* no import cycle, between files and between folders;
* imports follow the declared order of folders downwards only (:data:`LAYERS`), and the C library
  (``controllers/clib``) includes nothing but its own headers and the C standard library;
* no Python module over :data:`MAX_LINES` lines, no C file over :data:`MAX_C_LINES`, no function
  over :data:`MAX_FUNCTION_LINES` outside generated code, unless a comment in the function says
  why (:data:`LONG_MARK`).

The import graph is built from the source with :mod:`ast` (every ``import`` and ``from ... import``
of a project module, at module level or inside a function, since a cycle through a deferred import
is still a cycle in the design; imports under ``if TYPE_CHECKING:`` are for annotations and never
run, so they do not count). Every checker takes the root of a tree, and each has a negative control
that plants a violation in a made-up tree and sees it fail.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("controllers", "modelgen")
#: The largest a module may grow (lines) before it should be split by concept.
MAX_LINES = 600
#: The largest a hand-written C file may grow (lines).
MAX_C_LINES = 900
#: The longest a function may be (lines, signature to last line) without a comment saying why.
MAX_FUNCTION_LINES = 150
#: The comment that lets a function be longer, followed by the reason: ``layout: long because ...``.
LONG_MARK = "layout: long because"
#: The folders from top to bottom: a module may import its own folder and folders below it only.
LAYERS = (
    "cli",
    "controllers.bench",
    "controllers.experiments",
    "controllers.export",
    "controllers.engine",
    "controllers.loop",
    "controllers.robot",
    "controllers.adaptive",
    "controllers.gpc",
    "controllers.estimation",
    "controllers.numerics",
    "controllers",
    "modelgen",
)
#: The C library: its sources may include only these (its own headers and the C standard library).
C_LIBRARY = "controllers/clib"
C_STANDARD = {"assert.h", "float.h", "limits.h", "math.h", "stddef.h", "stdint.h", "string.h", "stdbool.h",
              "time.h", "errno.h",
              "emmintrin.h"}  # the compiler's SSE2 intrinsics, for the x86-64 kernel of linalg.c


def project_modules(root: Path = ROOT) -> dict[str, Path]:
    """Dotted name -> file of every module of the project's packages, and ``cli``."""
    out = {"cli": root / "cli.py"} if (root / "cli.py").is_file() else {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules ``name`` imports (the module itself when ``from pkg import module``)."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and ast.unparse(block.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
                   for stmt in block.body for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in typing_only:  # imports for annotations only never run
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in modules:
                    found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in modules:
                    found.add(sub)
                elif target in modules:
                    found.add(target)
    found.discard(name)
    return found


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    modules = project_modules(root)
    return {n: imports_of(n, p, modules) for n, p in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of ``graph`` as a list of nodes (first repeated last), or None (depth-first search)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def folder_of(module: str) -> str:
    """The layer a module belongs to: the longest entry of :data:`LAYERS` that contains it."""
    for layer in sorted(LAYERS, key=len, reverse=True):
        if module == layer or module.startswith(layer + "."):
            return layer
    raise AssertionError(f"{module}: in no folder of LAYERS; add its folder to the declared order")


def folder_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The import graph between folders (an edge for every import that crosses a folder)."""
    out: dict[str, set[str]] = {}
    for mod, targets in graph.items():
        src = folder_of(mod)
        out.setdefault(src, set()).update(folder_of(t) for t in targets if folder_of(t) != src)
    return out


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every import that goes to a folder above (or beside) its own in :data:`LAYERS`."""
    rank = {layer: i for i, layer in enumerate(LAYERS)}
    bad = []
    for mod, targets in sorted(graph.items()):
        for t in sorted(targets):
            src, dst = folder_of(mod), folder_of(t)
            if src != dst and rank[dst] < rank[src]:
                bad.append(f"{mod} ({src}) imports {t} ({dst}), which is above it")
    return bad


def c_library_includes(root: Path = ROOT) -> list[str]:
    """Every ``#include`` of the C library that is neither its own header nor the C standard's."""
    lib = root / C_LIBRARY
    own = {p.name for p in lib.glob("*.h")}
    bad = []
    for path in sorted([*lib.glob("*.c"), *lib.glob("*.h")]):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            m = re.match(r'\s*#\s*include\s*[<"]([^>"]+)[>"]', line)
            if m and m.group(1) not in own and m.group(1) not in C_STANDARD:
                bad.append(f"{path.relative_to(root)}:{n}: includes {m.group(1)}")
    return bad


def hand_written_c(root: Path = ROOT) -> list[Path]:
    """The C sources and headers of the packages (``generated/`` is generated, not listed)."""
    return sorted(p for pkg in PACKAGES for ext in ("*.c", "*.h") for p in (root / pkg).rglob(ext))


def oversized(root: Path = ROOT) -> dict[str, int]:
    """Python modules over :data:`MAX_LINES` lines and C files over :data:`MAX_C_LINES`."""
    out = {}
    for path in project_modules(root).values():
        if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES:
            out[path.relative_to(root).as_posix()] = n
    for path in hand_written_c(root):
        if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_C_LINES:
            out[path.relative_to(root).as_posix()] = n
    return out


def _c_functions(text: str):
    """(name, first line, last line, body) of every function definition at file level of C ``text``.

    Comments and string literals are blanked first; a definition is a ``name(...)`` followed by
    ``{`` at brace depth 0, and its body runs to the matching ``}``.
    """
    def blank(m):
        return re.sub(r"[^\n]", " ", m.group(0))

    code = re.sub(r'/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'', blank, text, flags=re.S)
    code = re.sub(r"^\s*#[^\n]*(?:\\\n[^\n]*)*", blank, code, flags=re.M)  # preprocessor lines
    depth, i, start = 0, 0, None
    while i < len(code):
        c = code[i]
        if c == "{":
            if depth == 0:
                head = code[max(0, i - 400):i]
                m = re.search(r"(\w+)\s*\([^;{}]*\)\s*$", head)
                start = (m.group(1), i - (len(head) - m.start())) if m else None
            depth += 1
        elif c == "}":
            depth -= 1
            if depth == 0 and start is not None:
                name, pos = start
                first = code.count("\n", 0, pos) + 1
                last = code.count("\n", 0, i) + 1
                yield name, first, last, text[pos:i + 1]
                start = None
        i += 1


def long_functions(root: Path = ROOT) -> list[str]:
    """Functions over :data:`MAX_FUNCTION_LINES` lines without a :data:`LONG_MARK` comment."""
    bad = []
    for path in project_modules(root).values():
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        for node in ast.walk(ast.parse(text, str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
                n = node.end_lineno - first + 1
                if n > MAX_FUNCTION_LINES and LONG_MARK not in "\n".join(lines[first - 1:node.end_lineno]):
                    bad.append(f"{path.relative_to(root)}:{node.lineno}: {node.name} has {n} lines")
    for path in hand_written_c(root):
        for name, first, last, body in _c_functions(path.read_text(encoding="utf-8")):
            n = last - first + 1
            if n > MAX_FUNCTION_LINES and LONG_MARK not in body:
                bad.append(f"{path.relative_to(root)}:{first}: {name} has {n} lines")
    return bad


# --- negative controls: each checker fails on a tree with a planted violation ---------------------

def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text, encoding="utf-8")
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
    return tmp_path


def test_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_a_planted_folder_cycle_and_upward_import_are_found(tmp_path):
    root = _tree(tmp_path, {
        "controllers/__init__.py": "",
        "controllers/gpc/__init__.py": "",
        "controllers/gpc/solver.py": "from controllers.loop import twin\n",        # upward
        "controllers/loop/__init__.py": "",
        "controllers/loop/twin.py": "def f():\n    from controllers.gpc.other import g\n",
        "controllers/gpc/other.py": "g = 1\n",
    })
    graph = import_graph(root)
    # no file-level cycle (solver -> twin -> other), but a cycle between the two folders
    assert find_cycle(graph) is None
    assert find_cycle(folder_graph(graph)) == ["controllers.gpc", "controllers.loop", "controllers.gpc"]
    assert upward_imports(graph) == [
        "controllers.gpc.solver (controllers.gpc) imports controllers.loop.twin (controllers.loop), which is above it"]


def test_a_planted_include_from_above_is_found(tmp_path):
    root = _tree(tmp_path, {f"{C_LIBRARY}/gpcgen.h": "#include <stddef.h>\n",
                            f"{C_LIBRARY}/loop.c": '#include "gpcgen.h"\n#include "controller_config.h"\n'})
    assert c_library_includes(root) == [f"{C_LIBRARY}/loop.c:2: includes controller_config.h"]


def test_a_planted_oversize_file_and_long_function_are_found(tmp_path):
    long_py = "def f():\n" + "    x = 1\n" * MAX_FUNCTION_LINES
    marked = "def g():\n    # " + LONG_MARK + " a table\n" + "    x = 1\n" * MAX_FUNCTION_LINES
    long_c = "static int f(int a)\n{\n" + "    a += 1; /* { */\n" * MAX_FUNCTION_LINES + "    return a;\n}\n"
    root = _tree(tmp_path, {
        "controllers/__init__.py": "",
        "controllers/big.py": "x = 1\n" * (MAX_LINES + 1),
        "controllers/long.py": long_py + marked,
        f"{C_LIBRARY}/big.c": "int x;\n" * (MAX_C_LINES + 1) + long_c,
    })
    assert oversized(root) == {"controllers/big.py": MAX_LINES + 1,
                               f"{C_LIBRARY}/big.c": MAX_C_LINES + 1 + MAX_FUNCTION_LINES + 4}
    assert long_functions(root) == [f"controllers/long.py:1: f has {MAX_FUNCTION_LINES + 1} lines",
                                    f"{C_LIBRARY}/big.c:{MAX_C_LINES + 2}: f has {MAX_FUNCTION_LINES + 4} lines"]


# --- the rules on the project ---------------------------------------------------------------------

def test_the_graph_is_read_from_the_source():
    graph = import_graph()
    # a few edges that must be there: the reader sees absolute, relative and deferred imports
    assert "controllers.engine.simulate" in graph["controllers.experiments.robot"]
    assert "controllers.experiments.robot_report" in graph["controllers.experiments.robot"]
    assert "modelgen.errors" in graph["modelgen.description"]
    assert "controllers.experiments.registry" in graph["cli"]


def test_no_import_cycle():
    graph = import_graph()
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


def test_no_import_cycle_between_folders():
    graph = folder_graph(import_graph())
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


def test_imports_point_down_the_declared_order_of_folders():
    bad = upward_imports(import_graph())
    assert not bad, "imports against the order of docs/architecture.md:\n" + "\n".join(bad)


def test_the_c_library_includes_nothing_above_it():
    bad = c_library_includes()
    assert not bad, "\n".join(bad)


def test_no_module_or_c_file_over_the_size_limit():
    too_long = oversized()
    assert not too_long, (f"files over {MAX_LINES} lines (Python) or {MAX_C_LINES} (C); split them by "
                          f"concept: {too_long}")


def test_no_function_over_the_length_limit():
    bad = long_functions()
    assert not bad, (f"functions over {MAX_FUNCTION_LINES} lines without a '{LONG_MARK} ...' comment:\n"
                     + "\n".join(bad))
