"""The documents of the symbolic inspection: LaTeX that renders and compiles, the command line, the
figures, and docs/equations.md as the tool prints it.

The LaTeX checks use two independent readers: matplotlib's mathtext, which parses a subset of
LaTeX's mathematics and fails on input it cannot read (its negative control below), for every
equation of every shipped robot; and pdflatex (Debian's ``texlive-latex-base``), which compiles the
standalone document. Without pdflatex that test skips with a one-line reason; under
``GPCGEN_REQUIRE_TOOLS=1`` (CI) it fails instead.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

import cli
from conftest import ROBOTS, require_tool, slow_beyond
from modelgen.description import load_description
from modelgen.equations import QUANTITIES, equations
from modelgen.equations_print import latex_rows

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def mathtext():
    pytest.importorskip("matplotlib", reason="matplotlib (the plot extra) is not installed")
    from matplotlib.mathtext import MathTextParser

    parser = MathTextParser("path")

    def render(lhs: str, rhs: str) -> None:
        parser.parse(f"${lhs} = {rhs}$")

    return render


def _distinct_rows(eqs) -> list[tuple[str, str]]:
    """Each distinct equation once (the arm angles recur in every quantity of the pose)."""
    return list(dict.fromkeys((lhs, rhs) for eq in eqs for lhs, rhs, _ in latex_rows(eq)))


def test_mathtext_refuses_bad_latex(mathtext):
    """Negative control: the reader fails on LaTeX it cannot parse, so a pass below means something."""
    with pytest.raises(ValueError):
        mathtext(r"M_{1,1}", r"\frac{a}{b")
    with pytest.raises(ValueError):
        mathtext(r"M_{1,1}", r"\begin{cases}a\end{cases}")


def test_latex_of_parameters_and_structure_renders(mathtext):
    """A readable quantity with every parameter symbolic, and a quantity printed as its structure."""
    desc = load_description("fivebar")
    rows = _distinct_rows(equations(desc, ["projected_mass_matrix", "drives"], symbols="all", format="structured"))
    linearization = equations(desc, "exact_linearization", format="structured")
    structure = [(lhs, rhs) for lhs, rhs, _ in latex_rows(linearization, max_lines=50)]
    branches = [(lhs, rhs) for lhs, rhs, _ in latex_rows(linearization) if r"\left[" in rhs][:3]
    assert len(structure) == 10 and structure[0][1] == "1" and len(branches) == 3   # Ac: two ones, four entries; Bc: four
    for lhs, rhs in rows + structure + branches:
        mathtext(lhs, rhs)


@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOTS)
def test_every_equation_of_every_robot_renders(robot, mathtext):
    for symbols in (None, "all"):
        for lhs, rhs in _distinct_rows(equations(load_description(robot), list(QUANTITIES), symbols=symbols,
                                                 format="structured")):
            mathtext(lhs, rhs)


def _compile(tex: str, folder: Path) -> subprocess.CompletedProcess:
    pdflatex = require_tool("pdflatex")
    (folder / "equations.tex").write_text(tex, encoding="utf-8")
    return subprocess.run([pdflatex, "-interaction=nonstopmode", "-halt-on-error", "equations.tex"], cwd=folder,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("robot, what, symbols", slow_beyond(
    [("fivebar", "projected_mass_matrix,drives", "mass"), *((r, ",".join(QUANTITIES), "all") for r in ROBOTS)],
    {("fivebar", "projected_mass_matrix,drives", "mass")}, ids=lambda v: v[0] + ("-all" if v[2] == "all" else "")))
def test_standalone_document_compiles_with_pdflatex(robot, what, symbols, tmp_path):
    out = tmp_path / "doc.tex"
    result = CliRunner().invoke(cli.main, ["inspect", robot, "--symbolic", "--what", what, "--symbols", symbols,
                                           "--format", "latex", "--standalone", "--out", str(out)])
    assert result.exit_code == 0, result.output
    proc = _compile(out.read_text(encoding="utf-8"), tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert (tmp_path / "equations.pdf").stat().st_size > 1000


# ---- the command line ----------------------------------------------------------------------


def invoke(*args):
    return CliRunner().invoke(cli.main, ["inspect", *args])


def test_inspect_symbolic_prints_what_the_python_call_gives():
    result = invoke("fivebar", "--symbolic", "--what", "mass_matrix,null_space", "--symbols", "mass")
    assert result.exit_code == 0, result.output
    assert result.output == equations(load_description("fivebar"), "mass_matrix,null_space", symbols="mass")


def test_inspect_symbolic_writes_python_that_runs(tmp_path):
    out = tmp_path / "m.py"
    result = invoke("fivebar", "--symbolic", "--what", "constraint_jacobian", "--format", "python", "--out", str(out))
    assert result.exit_code == 0 and result.output == f"wrote {out}\n", result.output
    scope = {"th1p": 0.1, "th1d": 0.2, "th2p": 0.3, "th2d": 0.4, "x": 0.0, "y": 0.3}
    exec(out.read_text(encoding="utf-8"), scope)  # noqa: S102 - the printed script itself
    phi = scope["constraint_jacobian"]
    assert len(phi) == 4 and len(phi[0]) == 6 and phi[0][4] == -1


def test_inspect_symbolic_json_is_the_structured_form():
    result = invoke("fivebar", "--symbolic", "--json", "--what", "drives")
    assert result.exit_code == 0, result.output
    (eq,) = json.loads(result.output)
    assert eq["name"] == "drives" and eq["inputs"] == [["Mk", ["Mk1", "Mk2"]], ["u_r", ["u_r1", "u_r2"]]]
    assert eq["entries"][0]["tree"][0] == "add" and eq["operations"] == 6


def test_inspect_symbolic_figures(tmp_path):
    pytest.importorskip("matplotlib", reason="matplotlib (the plot extra) is not installed")
    result = invoke("fivebar", "--symbolic", "--what", "mass_matrix,exact_linearization", "--figures", str(tmp_path))
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(f"fivebar-{q}-{o}-{kind}.png" for q, o in (("mass_matrix", "M"), ("exact_linearization", "Ac"),
                                                                       ("exact_linearization", "Bc"))
                           for kind in ("sparsity", "dependency"))
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in tmp_path.iterdir())


def test_dependency_table_is_the_entries_coordinates():
    from modelgen.equations_figures import dependency, sparsity

    eq = equations(load_description("fivebar"), "constraint_jacobian", format="structured")
    grid = sparsity(eq, "Phi")
    assert grid[0].tolist() == [2, 2, 0, 0, 1, 0]        # -l sin, -l sin, zero, zero, -1, zero
    labels, symbols, table = dependency(eq, "Phi")
    assert labels[0] == "Phi[1,1]" and symbols == ["th1p", "th1d", "th2p", "th2d", "x", "y"]
    assert table[0].tolist() == [True, False, False, False, False, False]


@pytest.mark.parametrize("args, message", [
    (["--symbolic", "--what", "mass_matrx"], "--what: unknown quantity 'mass_matrx'; valid: positions, inverse_kinematics"),
    (["--symbolic", "--symbols", "masss"], "--symbols: unknown parameter or group 'masss' for robot 'fivebar'; valid: all"),
    (["--symbolic", "--format", "pdf"], "Invalid value for '--format': 'pdf' is not one of 'text', 'markdown'"),
    (["--symbolic", "--standalone"], "--standalone writes a whole LaTeX document: it needs --format latex and --out"),
    (["--symbolic", "--json", "--format", "latex"], "--json prints the structured form"),
    (["--symbolic", "--at", "0,0.3"], "--symbolic prints the equations, not values"),
    (["--what", "mass_matrix"], "--what belongs to --symbolic"),
    (["--figures", "f"], "--figures belongs to --symbolic"),
])
def test_bad_symbolic_requests_are_refused_in_one_line(args, message):
    result = invoke("fivebar", *args)
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and message in result.output, result.output


# ---- the documentation -------------------------------------------------------------------------

#: The command whose output docs/equations.md shows.
DOCS_COMMAND = ["fivebar", "--symbolic", "--what", "projected_mass_matrix", "--format", "markdown"]


def test_docs_page_shows_the_tool_output():
    """docs/equations.md holds the five-bar's projected mass matrix exactly as the tool prints it now."""
    page = (ROOT / "docs/equations.md").read_text(encoding="utf-8")
    assert "gpcgen inspect " + " ".join(DOCS_COMMAND) in page
    result = invoke(*DOCS_COMMAND)
    assert result.exit_code == 0, result.output
    assert result.output.strip() in page, "docs/equations.md is stale: paste the command's output again"
    assert re.search(r"platform-4rrr`'s projected mass matrix.* at most 200 lines", page.replace("\n", " "))
