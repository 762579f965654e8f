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

import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from modelgen.cbuild import STRICT_FLAGS, CompileError, build_root, compiler, run_compiler

from controllers.export.case import ExportError

__all__ = ["ObjectSize", "object_size", "measure_cache_dir", "measure_folder", "worst_stack", "compiler_version"]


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


#: ``#include "name"``: the folder's own headers (system headers are the compiler's, in its identity).
_INCLUDE = re.compile(r'^\s*#\s*include\s*"([^"]+)"', re.MULTILINE)
#: The stack options; an object compiled with them is the object compiled without them.
_STACK_FLAGS = ("-fstack-usage", "-fcallgraph-info=su")


def _local_headers(folder: Path, rel: str, includes: list[str]) -> list[str]:
    """The folder's headers that ``rel`` includes, directly or not, as paths relative to ``folder``.

    Resolved as the compiler resolves quoted includes: the including file's folder first, then the
    ``-I`` folders in order. A name found nowhere in the folder (a header of the compiler) is left
    out.
    """
    seen: list[str] = []
    todo = [rel]
    while todo:
        current = todo.pop()
        text = (folder / current).read_text(encoding="utf-8", errors="replace")
        for name in _INCLUDE.findall(text):
            for base in (str(Path(current).parent), *includes):
                cand = (Path(base) / name).as_posix()
                if (folder / cand).is_file():
                    cand = Path(cand).as_posix()
                    if cand not in seen:
                        seen.append(cand)
                        todo.append(cand)
                    break
    return sorted(seen)


def _measure_key(folder: Path, rel: str, includes: list[str], flags: list[str], identity: str) -> str:
    """sha256 of what an object's sizes and call graph depend on: the compiler, the flags, the
    source (named as compiled) and every header of the folder it includes."""
    h = hashlib.sha256(repr((identity, compiler(), flags, rel)).encode())
    for name in [rel, *_local_headers(folder, rel, includes)]:
        h.update(name.encode() + b"\0" + (folder / name).read_bytes() + b"\0")
    return h.hexdigest()


def _measure_file(folder: Path, rel: str, flags: list[str], work: Path, stack: bool) -> tuple[ObjectSize, str | None]:
    """Compile ``rel`` once (with the stack options when ``stack``): its sizes and its call graph."""
    obj = work / (hashlib.sha256(rel.encode()).hexdigest()[:16] + ".o")
    if stack:
        try:
            run_compiler([*flags, *_STACK_FLAGS, "-c", rel], obj, cwd=folder)
        except CompileError:
            stack = False                  # a compiler without the stack options (or a real error, raised below)
    if not stack:
        run_compiler([*flags, "-c", rel], obj, cwd=folder)
        return object_size(obj), None
    ci = sorted(work.glob("*.ci"))           # this compilation's only: each is removed once read
    text = ci[0].read_text(encoding="utf-8", errors="replace") if len(ci) == 1 else None
    for f in [*ci, *work.glob("*.su")]:
        f.unlink()
    return object_size(obj), text


def measure_cache_dir() -> Path:
    """Where measured files are kept by content (``build/measure``, see :func:`modelgen.cbuild.build_root`)."""
    return build_root() / "measure"


def measure_folder(folder: Path, sources: dict[str, list[str]], includes: list[str], defines=(),
                   entries=("gpcgen_create", "gpcgen_step"), indirect=(), cache: Path | None = None) -> dict:
    """Compile every source of ``folder`` on its own; sizes per file and the worst stacks.

    Each file is compiled once, with the stack options (they add the ``.su`` and ``.ci`` outputs
    and leave the object unchanged), from inside ``folder`` so that the call graph names files by
    their path in the folder. A file's sizes and call graph are kept in ``cache`` under the sha256
    of the compiler, the flags, the file and the folder's headers it includes, so an export that
    carries the same loop sources as an earlier one compiles only what differs.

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
    cache : Path, optional
        Default :func:`measure_cache_dir`.

    Returns
    -------
    dict
        ``{"sizes": {group: {file: {text, data, bss, total}}}, "stack": {entry: bytes} or None,
        "flags": [...], "compiler": str}``.
    """
    folder = Path(folder).absolute()
    cache = Path(cache) if cache is not None else measure_cache_dir()
    flags = [*STRICT_FLAGS, "-O2", *[f"-I{d}" for d in includes], *[f"-D{d}" for d in defines]]
    identity = compiler_version()
    sizes: dict[str, dict] = {}
    graphs: list[str | None] = []
    stack = True
    with tempfile.TemporaryDirectory(prefix="gpcgen-measure-") as tmp:
        work = Path(tmp)
        for group, files in sources.items():
            sizes[group] = {}
            for rel in files:
                entry = cache / f"{_measure_key(folder, rel, includes, flags, identity)}.json"
                try:
                    found = json.loads(entry.read_text(encoding="utf-8"))
                    sz, ci = ObjectSize(found["text"], found["data"], found["bss"]), found["ci"]
                except (OSError, ValueError, KeyError, TypeError):
                    sz, ci = _measure_file(folder, rel, flags, work, stack)
                    _keep(entry, {"text": sz.text, "data": sz.data, "bss": sz.bss, "ci": ci})
                stack = stack and ci is not None
                graphs.append(ci)
                sizes[group][rel] = {"text": sz.text, "data": sz.data, "bss": sz.bss, "total": sz.total}
        worst = None
        if stack:
            ci_files = []
            for i, text in enumerate(graphs):
                ci_files.append(work / f"graph{i}.ci")
                ci_files[-1].write_text(text, encoding="utf-8")
            worst = worst_stack(ci_files, entries, indirect)
    return {"sizes": sizes, "stack": worst, "flags": ["-O2", *STRICT_FLAGS, *[f"-D{d}" for d in defines]],
            "compiler": identity}


def _keep(path: Path, value: dict) -> None:
    """Write ``value`` as JSON to ``path`` by rename (runs started together may share the cache)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(value, f)
        os.replace(tmp, path)
    except OSError:
        pass                               # a cache that cannot be written is only slower


def compiler_version() -> str:
    """The first line of ``<compiler> --version``: which compiler the sizes are of."""
    proc = subprocess.run([*compiler(), "--version"], capture_output=True, text=True)
    lines = proc.stdout.strip().splitlines()
    return lines[0] if proc.returncode == 0 and lines else " ".join(compiler())
