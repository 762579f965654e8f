"""House rules of the package layout, checked on the source: no import cycle, no oversized module.

The import graph is built from the source with :mod:`ast` (every ``import`` and ``from ... import``
of a project module, at module level or inside a function, since a cycle through a deferred import
is still a cycle in the design; imports under ``if TYPE_CHECKING:`` are for annotations and never
run, so they do not count). A negative control runs the cycle finder on a made-up graph first.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("controllers", "modelgen")
#: The largest a module may grow (lines) before it should be split by concept.
MAX_LINES = 600


def project_modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the project's packages, and ``cli``."""
    out = {"cli": ROOT / "cli.py"}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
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


def test_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_is_read_from_the_source():
    modules = project_modules()
    graph = {n: imports_of(n, p, modules) for n, p in modules.items()}
    # a few edges that must be there: the reader sees absolute, relative and deferred imports
    assert "controllers.engine.simulate" in graph["controllers.experiments.robot"]
    assert "controllers.experiments.robot_report" in graph["controllers.experiments.robot"]
    assert "modelgen.errors" in graph["modelgen.description"]
    assert "controllers.experiments.registry" in graph["cli"]


def test_no_import_cycle():
    modules = project_modules()
    graph = {n: imports_of(n, p, modules) for n, p in modules.items()}
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))
def test_no_module_over_the_size_limit():
    too_long = {name: n for name, path in project_modules().items()
                if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not too_long, f"modules over {MAX_LINES} lines (split them by concept): {too_long}"
