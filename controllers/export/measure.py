"""Code size and stack figures of an exported folder, measured by compiling its files.

Each C file of the folder is compiled on its own with the project's strict flags and ``-O2``
(:mod:`modelgen.cbuild`, the project's one compiler driver), and its object's ``text``, ``data``
and ``bss`` are read with binutils' ``size``. The model functions are generated one per file, so
the size of a function's object is the code that function adds to the firmware.

Stack: GCC's ``-fstack-usage -fcallgraph-info=su`` give every function's frame and the calls it
makes; the worst chain below an entry point is its frame plus the worst chain of its callees,
and a call through a function pointer (the loop calling a model function) counts as the worst of
the model functions. Recursion is not expected (none in the loop) and is refused. A compiler
without these options gives no stack figures (``None``), not wrong ones.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from modelgen.cbuild import STRICT_FLAGS, CompileError, compiler, run_compiler

from controllers.export.case import ExportError

__all__ = ["ObjectSize", "object_size", "measure_folder", "worst_stack", "compiler_version"]


@dataclass(frozen=True)
class ObjectSize:
    """Bytes of one object file by section (``size``'s Berkeley format)."""

    text: int
    data: int
    bss: int

    @property
    def total(self) -> int:
        return self.text + self.data + self.bss


def object_size(obj: Path) -> ObjectSize:
    """``text``, ``data`` and ``bss`` of an object file (``size``)."""
    tool = shutil.which("size")
    if tool is None:
        raise ExportError("the size tool (binutils) is needed to measure the code size of the exported functions")
    out = subprocess.run([tool, "-B", str(obj)], capture_output=True, text=True, check=True).stdout.splitlines()
    text, data, bss = (int(v) for v in out[1].split()[:3])
    return ObjectSize(text, data, bss)


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"\\]+)(?:\\n[^"]*?)?(?:\\n(\d+) bytes \(([^)]*)\))?"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def _callgraph(ci_files) -> tuple[dict, dict, dict]:
    """Frames by node, callees by node and the node of each function name, over ``.ci`` files."""
    frames, calls, by_name = {}, {}, {}
    for path in ci_files:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
        for title, name, size, _ in _NODE.findall(text):
            if size:
                frames[title] = int(size)
                by_name.setdefault(name, title)
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, []).append(dst)
    return frames, calls, by_name


def worst_stack(ci_files, entries, indirect) -> dict[str, int]:
    """Worst stack depth (bytes) below each entry point of ``entries``.

    Parameters
    ----------
    ci_files : iterable of Path
        GCC's ``-fcallgraph-info=su`` outputs of every file.
    entries : iterable of str
        Function names (external functions: their own name).
    indirect : iterable of str
        The functions a call through a pointer may reach (the model functions).

    Raises
    ------
    ExportError
        A recursive call chain (no bound).
    """
    frames, calls, by_name = _callgraph(ci_files)
    memo: dict[str, int] = {}
    active: set[str] = set()

    def node_of(name: str) -> str:
        return by_name.get(name, name)

    def depth(node: str) -> int:
        if node in memo:
            return memo[node]
        if node in active:
            raise ExportError(f"stack: recursive call chain through {node.rpartition(':')[2]}")
        active.add(node)
        below = 0
        for callee in calls.get(node, ()):
            if callee == "__indirect_call":
                targets = [node_of(f) for f in indirect]
            else:
                targets = [callee if callee in frames or callee in calls else node_of(callee.rpartition(":")[2])]
            for t in targets:
                below = max(below, depth(t))
        active.discard(node)
        memo[node] = frames.get(node, 0) + below
        return memo[node]

    return {name: depth(node_of(name)) for name in entries}


def measure_folder(folder: Path, sources: dict[str, list[str]], includes: list[str], defines=(),
                   entries=("gpcgen_create", "gpcgen_step"), indirect=()) -> dict:
    """Compile every source of ``folder`` on its own; sizes per file and the worst stacks.

    Parameters
    ----------
    folder : Path
        The written export.
    sources : dict of str to list of str
        Groups of sources (``"loop"``, ``"model"``, ``"config"``, ``"example"``), paths relative to ``folder``.
    includes : list of str
        Include folders relative to ``folder``.
    defines : sequence of str
        ``NAME`` or ``NAME=value``.
    entries, indirect : sequences of str
        Entry points and pointer targets of :func:`worst_stack`.

    Returns
    -------
    dict
        ``{"sizes": {group: {file: {text, data, bss, total}}}, "stack": {entry: bytes} or None,
        "flags": [...], "compiler": str}``.
    """
    folder = Path(folder)
    flags = [*STRICT_FLAGS, "-O2", *[f"-I{folder / d}" for d in includes], *[f"-D{d}" for d in defines]]
    sizes: dict[str, dict] = {}
    stack = None
    with tempfile.TemporaryDirectory(prefix="gpcgen-measure-") as tmp:
        work = Path(tmp)
        ci_files = []
        try:
            probe = work / "probe"
            probe.mkdir()
            for group, files in sources.items():
                for rel in files:
                    obj = probe / (Path(rel).stem + ".o")
                    run_compiler([*flags, "-fstack-usage", "-fcallgraph-info=su", "-c", str(folder / rel)], obj)
            ci_files = sorted(probe.glob("*.ci"))
        except CompileError:
            ci_files = []                 # a compiler without the stack options: sizes only
        for group, files in sources.items():
            sizes[group] = {}
            for rel in files:
                obj = run_compiler([*flags, "-c", str(folder / rel)], work / group / (Path(rel).stem + ".o"))
                sz = object_size(obj)
                sizes[group][rel] = {"text": sz.text, "data": sz.data, "bss": sz.bss, "total": sz.total}
        if ci_files:
            stack = worst_stack(ci_files, entries, indirect)
    return {"sizes": sizes, "stack": stack, "flags": ["-O2", *STRICT_FLAGS, *[f"-D{d}" for d in defines]],
            "compiler": compiler_version()}


def compiler_version() -> str:
    """The first line of ``<compiler> --version``: which compiler the sizes are of."""
    proc = subprocess.run([*compiler(), "--version"], capture_output=True, text=True)
    lines = proc.stdout.strip().splitlines()
    return lines[0] if proc.returncode == 0 and lines else " ".join(compiler())
