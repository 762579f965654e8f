"""The documentation in ``docs/``: its examples run, and every reference to a document resolves.

* Every ```python block of ``docs/*.md`` runs, as a script of its own, in a temporary folder
  (the blocks assert what they show); every ```c block is compiled with the strict flags against
  the loop and the generated robot it includes, and run; the complete robot file of
  ``docs/robot-format.md`` is read by the robot-file reader and built into a model.
* Every reference to a document in the repository's files (code, docstrings, comments, the
  README, the docs, the C headers) resolves: a ``*.md`` name to an existing file (relative to the
  repository's top or to the referring file), a ``docs/...`` path to an existing file or folder,
  and ``<file>.md section N`` (or ``sections N and M``, ``sections N-M``) to a heading
  ``## N ...`` of that file; inside ``docs/``, ``§N`` refers to a heading of the same file.
  The checker is run on made-up text with dangling references first (a negative control).

The files scanned are those git knows (tracked, or new and not ignored), without ``generated/``
(CasADi's output) and without this file, which holds the negative control's made-up references.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
THIS = Path(__file__).resolve().relative_to(ROOT).as_posix()
#: Folders never scanned: generated code, the environment, build products.
SKIP_PARTS = {"generated", ".venv", ".git", "build", "out", "__pycache__", ".pytest_cache", ".hypothesis"}

# ---------------------------------------------------------------------------------------------
# the reference checker
# ---------------------------------------------------------------------------------------------

_URL = re.compile(r"[a-z][a-z0-9+.-]*://\S+", re.I)
#: A markdown file name, optionally with a folder path: ``README.md``, ``docs/conventions.md``.
_MD_NAME = re.compile(r"(?<![\w/.-])((?:[\w.-]+/)*[\w-][\w.-]*\.md)(?![\w/-])")
#: A path into docs/ of any kind (a folder, a file of any extension).
_DOCS_PATH = re.compile(r"(?<![\w/.-])(docs/[\w./-]*)")
#: "section N", "sections N and M", "sections N-M", right after a file name (quotes allowed).
_SECTION = re.compile(r"[`'\"*]*,?\s+(?:in\s+)?sections?\s+(\d+(?:\s*(?:,|and|to|-)\s*\d+)*)")
#: A reference to a heading of the same docs file.
_SELF_SECTION = re.compile(r"§\s*(\d+)")
_HEADING = re.compile(r"^#+\s+(\d+)(?=[\s.])", re.M)


def _numbers(spec: str) -> list[int]:
    """The section numbers of ``"2"``, ``"2 and 5"``, ``"2, 3"``, ``"2-5"`` (a range: every one)."""
    out: list[int] = []
    for part in re.split(r"\s*(?:,|and)\s*", spec.strip()):
        ends = re.split(r"\s*(?:-|to)\s*", part)
        if len(ends) == 2:
            lo, hi = int(ends[0]), int(ends[1])
            out.extend(range(lo, hi + 1) if lo <= hi else (lo, hi))
        else:
            out.append(int(ends[0]))
    return out


def _headings(path: Path) -> set[int]:
    return {int(n) for n in _HEADING.findall(path.read_text(encoding="utf-8"))}


def _resolve(name: str, referrer: str, root: Path) -> Path | None:
    """The file or folder a reference names: relative to the top, or to the referring file."""
    for base in (root, (root / referrer).parent):
        candidate = (base / name.rstrip("/")).resolve()
        if candidate.exists():
            return candidate
    return None


def dangling_references(text: str, referrer: str, root: Path = ROOT) -> list[str]:
    """Every reference to a document in ``text`` that does not resolve, as readable lines.

    Parameters
    ----------
    text : str
        The contents of a file.
    referrer : str
        Its path relative to ``root`` (references may be relative to its folder).
    root : Path
        The repository's top.

    Returns
    -------
    list of str
        ``"<referrer>:<line>: <what>"`` per dangling reference, in order of appearance.
    """
    urls = [m.span() for m in _URL.finditer(text)]

    def in_url(pos: int) -> bool:
        return any(a <= pos < b for a, b in urls)

    def where(pos: int) -> str:
        return f"{referrer}:{text.count(chr(10), 0, pos) + 1}"

    problems: list[str] = []
    md_spans = []
    for m in _MD_NAME.finditer(text):
        if in_url(m.start()):
            continue
        md_spans.append(m.span(1))
        name = m.group(1)
        target = _resolve(name, referrer, root)
        if target is None or not target.is_file():
            problems.append(f"{where(m.start())}: {name} names no file of the repository")
            continue
        sec = _SECTION.match(text, m.end())
        if sec:
            have = _headings(target)
            for n in _numbers(sec.group(1)):
                if n not in have:
                    problems.append(f"{where(m.start())}: {name} section {n}: no heading '## {n} ...' "
                                    f"in {target.relative_to(root.resolve()).as_posix()}")
    for m in _DOCS_PATH.finditer(text):
        if in_url(m.start()) or any(a <= m.start(1) < b for a, b in md_spans):
            continue  # a .md path is checked above, with its sections
        name = m.group(1).rstrip(".,;:")
        if _resolve(name, referrer, root) is None:
            problems.append(f"{where(m.start())}: {name} does not exist")
    if referrer.startswith("docs/") and referrer.endswith(".md"):
        have = {int(n) for n in _HEADING.findall(text)}
        for m in _SELF_SECTION.finditer(text):
            if int(m.group(1)) not in have:
                problems.append(f"{where(m.start())}: §{m.group(1)}: no heading '## {m.group(1)} ...' here")
    return problems


def repository_files(root: Path = ROOT) -> list[str]:
    """Text files to scan, relative to ``root``: what git knows, else a walk of the tree."""
    try:
        proc = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=root,
                              capture_output=True, text=True, check=True)
        names = proc.stdout.splitlines()
    except (OSError, subprocess.CalledProcessError):
        names = [p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()]
    out = []
    for name in sorted(set(names)):
        parts = Path(name).parts
        if name == THIS or SKIP_PARTS.intersection(parts) or any(p.endswith(".egg-info") for p in parts):
            continue
        path = root / name
        if not path.is_file():
            continue  # deleted in the work tree
        data = path.read_bytes()
        if b"\0" in data:
            continue
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            continue
        out.append(name)
    return out


def test_checker_reports_dangling_references():
    """Negative control: made-up references that resolve nowhere are reported, good ones not."""
    text = (
        "See HANDBOOK.md for the rules,\n"
        "docs/conventions.md section 99 for the maths and docs/no-such-page.md for more;\n"
        "the pictures are in docs/figures/, the sections 2 and 77 of ``docs/conventions.md``.\n"
        "Fine: docs/conventions.md section 7, docs/robot-format.md, README.md, "
        "docs/conventions.md sections 2-4, https://example.org/NOTES.md.\n"
    )
    problems = dangling_references(text, "controllers/example.py")
    assert problems == [
        "controllers/example.py:1: HANDBOOK.md names no file of the repository",
        "controllers/example.py:2: docs/conventions.md section 99: no heading '## 99 ...' in docs/conventions.md",
        "controllers/example.py:2: docs/no-such-page.md names no file of the repository",
        "controllers/example.py:3: docs/figures/ does not exist",
    ], problems
    # "sections 2 and 77 of <file>" puts the number before the file: not a form the code uses,
    # and not one the checker reads; the forms it reads are held to the headings:
    assert dangling_references("docs/conventions.md sections 2 and 77", "x.py") == [
        "x.py:1: docs/conventions.md section 77: no heading '## 77 ...' in docs/conventions.md"]
    assert dangling_references("docs/scenarios.md sections 4-6", "x.py") == [
        "x.py:1: docs/scenarios.md section 6: no heading '## 6 ...' in docs/scenarios.md"]
    # a docs file's own sections, by §
    assert dangling_references("# T\n## 1 One\nsee §1 and §4\n", "docs/example.md") == [
        "docs/example.md:3: §4: no heading '## 4 ...' here"]
    # relative to the referring file: docs/README.md may name conventions.md
    assert dangling_references("conventions.md section 8", "docs/README.md") == []
    assert dangling_references("conventions.md section 8", "controllers/gpc/controller.py") == [
        "controllers/gpc/controller.py:1: conventions.md names no file of the repository"]


def test_scan_covers_code_docs_and_headers():
    """The scan sees the kinds of file the references live in (a guard against scanning nothing)."""
    files = set(repository_files())
    for name in ("README.md", "controllers/gpc/controller.py", "controllers/clib/gpcgen.h", "modelgen/description.py",
                 "docs/conventions.md", "docs/embedding.md", "pyproject.toml"):
        assert name in files, name
    assert not any(f.startswith("generated/") for f in files)


def test_every_reference_to_a_document_resolves():
    problems = []
    for name in repository_files():
        problems += dangling_references((ROOT / name).read_text(encoding="utf-8"), name)
    assert not problems, "dangling references:\n" + "\n".join(problems)


def test_the_docs_index_lists_every_page():
    index = (DOCS / "README.md").read_text(encoding="utf-8")
    pages = sorted(p.name for p in DOCS.glob("*.md") if p.name != "README.md")
    assert pages, "docs/ holds no pages"
    missing = [p for p in pages if f"docs/{p}" not in index]
    assert not missing, f"docs/README.md does not list {missing}"


# ---------------------------------------------------------------------------------------------
# the examples
# ---------------------------------------------------------------------------------------------

_FENCE = re.compile(r"^```(\w+)[ \t]*\n(.*?)^```[ \t]*$", re.M | re.S)


def _blocks(language: str) -> list[tuple[str, int, str]]:
    """``(page, number from 1, code)`` of every fenced block of ``language`` in docs/*.md."""
    out = []
    for page in sorted(DOCS.glob("*.md")):
        count = 0
        for m in _FENCE.finditer(page.read_text(encoding="utf-8")):
            if m.group(1) == language:
                count += 1
                out.append((page.name, count, m.group(2)))
    return out


def _ids(blocks):
    return [f"{page}:{n}" for page, n, _ in blocks]


PYTHON_BLOCKS = _blocks("python")
C_BLOCKS = _blocks("c")


def test_embedding_guide_has_runnable_examples():
    """The guide shows the compiled loop from C and from Python (CLoop); the tests below run them."""
    assert any(page == "embedding.md" and "CLoop(" in code for page, _, code in PYTHON_BLOCKS)
    assert any(page == "embedding.md" and "gpcgen_step(" in code for page, _, code in C_BLOCKS)


@pytest.mark.parametrize("page, number, code", PYTHON_BLOCKS, ids=_ids(PYTHON_BLOCKS))
def test_python_example_runs(page, number, code, tmp_path):
    script = tmp_path / f"example_{number}.py"
    script.write_text(code, encoding="utf-8")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, f"docs/{page} python block {number} failed:\n{proc.stdout}\n{proc.stderr}"


@pytest.mark.parametrize("page, number, code", C_BLOCKS, ids=_ids(C_BLOCKS))
def test_c_example_compiles_and_runs(page, number, code, tmp_path):
    """Strict flags, the loop's sources and the generated robot the example includes; exit status 0."""
    from controllers.loop import build as loopbuild

    headers = [h for h in re.findall(r'#include\s+"([\w-]+)\.h"', code) if not h.startswith("gpcgen")]
    sources = [src for h in headers for src in (ROOT / "generated").glob(f"*/{h}.c")]
    assert len(sources) == len(headers), f"docs/{page} C block {number}: generated code of {headers} not found"
    objects = loopbuild.compile_model_objects(sources)
    main = tmp_path / f"example_{number}.c"
    main.write_text(code, encoding="utf-8")
    exe = loopbuild.compile_executable([main, *loopbuild.library_sources(), *objects], tmp_path / "example",
                                   extra=[f"-I{src.parent}" for src in sources])
    proc = subprocess.run([str(exe)], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, f"docs/{page} C block {number} exited {proc.returncode}:\n{proc.stdout}{proc.stderr}"


def test_robot_file_example_is_read_and_built():
    """The complete example of docs/robot-format.md is a valid robot file (the others are fragments)."""
    import modelgen
    from modelgen.description import parse_description

    complete = [code for page, _, code in _blocks("toml") if page == "robot-format.md" and "schema = 1" in code]
    assert len(complete) == 1
    desc = parse_description(complete[0], file="docs/robot-format.md")
    assert (desc.dof, desc.n_arms, desc.n_drives) == (2, 2, 2)
    model = modelgen.build(desc)
    model.check_pose(desc.home)


def _scenario_examples():
    """The complete scenario files of docs/scenarios.md: blocks with a top-level kind and tables."""
    return [(page, n, code) for page, n, code in _blocks("toml")
            if page == "scenarios.md" and re.search(r"^kind\s*=", code, re.M) and re.search(r"^\[", code, re.M)]


def test_scenarios_page_has_an_example_of_every_kind():
    import tomllib

    from controllers.experiments.scenario_file import KINDS

    kinds = [tomllib.loads(code)["kind"] for _, _, code in _scenario_examples()]
    assert sorted(set(kinds)) == sorted(KINDS)


@pytest.mark.parametrize("page,number,code", _scenario_examples(), ids=_ids(_scenario_examples()))
def test_scenario_example_is_read_by_its_kind(page, number, code):
    """Each example is a valid file of the kind it declares (paths relative to the shipped scenarios)."""
    import tomllib

    from controllers.experiments.registry import REGISTRY
    from controllers.experiments.scenario_file import SCENARIO_DIR, file_kind

    data = tomllib.loads(code)
    kind = REGISTRY[file_kind(data, f"{page}:{number}")]
    spec = kind.parse(data, SCENARIO_DIR / f"docs-example-{number}.toml")
    assert spec.name


# ---------------------------------------------------------------------------------------------
# references to the project's own code: file paths and dotted module names
# ---------------------------------------------------------------------------------------------

#: A path into the project's folders: ``controllers/engine/simulate.py``, ``scenarios/x.toml``.
_CODE_PATH = re.compile(r"(?<![\w/.<-])((?:controllers|modelgen|scenarios|tests)/[\w./-]*[\w])(?![\w<])")
#: A dotted name in the project's packages, as documentation writes one: in backticks or a
#: Sphinx role, ``controllers.engine.simulate.simulate`` (code such as ``controllers.append(c)``
#: in a function body is not a reference).
_DOTTED = re.compile(r"(?:`|:`~?)((?:controllers|modelgen)(?:\.[A-Za-z_]\w*)+)")
#: A placeholder in a path (``scenarios/NAME.toml``, ``out/<scenario>/``).
_PLACEHOLDER = re.compile(r"(?:^|/)[A-Z][A-Z_]+(?:\.|/|$)")


def dangling_code_references(text: str, root: Path = ROOT) -> list[str]:
    """Paths to project files or folders that do not exist, and dotted names that do not resolve."""
    import importlib

    out = []
    for m in _CODE_PATH.finditer(text):
        target = m.group(1).rstrip(".")
        if "*" in target or _PLACEHOLDER.search(target):
            continue
        if not (root / target).exists():
            out.append(target)
    for m in _DOTTED.finditer(text):
        parts = m.group(1).rstrip(".").split(".")
        obj, i = None, len(parts)
        while i > 0:                              # the longest importable module prefix
            try:
                obj = importlib.import_module(".".join(parts[:i]))
                break
            except ImportError:
                i -= 1
        for attr in parts[i:]:                    # then attributes of it (of an instance: set in the class)
            if obj is not None and not hasattr(obj, attr) and isinstance(obj, type):
                import inspect

                if f"self.{attr} " in inspect.getsource(obj) or f"self.{attr}:" in inspect.getsource(obj):
                    break
            if obj is None or not hasattr(obj, attr):
                out.append(m.group(1))
                break
            obj = getattr(obj, attr)
    return out


def test_code_checker_reports_dangling_paths_and_names():
    text = ("see controllers/cloop.py and `controllers.simulate.simulate`, but controllers/engine/simulate.py, "
            "scenarios/NAME.toml, :func:`controllers.engine.simulate.simulate`, ``modelgen.errors.GpcgenError`` "
            "and :attr:`controllers.adaptive.mapc.MAPC.kalman_unconverged_samples` are fine")
    assert dangling_code_references(text) == ["controllers/cloop.py", "controllers.simulate.simulate"]


def test_every_reference_to_the_code_resolves():
    problems = []
    for name in repository_files():
        if name.startswith("tests/") or not name.endswith((".py", ".md", ".c", ".h", ".toml")):
            continue
        for ref in dangling_code_references((ROOT / name).read_text(encoding="utf-8")):
            problems.append(f"{name}: {ref}")
    assert not problems, "references to code that does not exist:\n" + "\n".join(problems)
