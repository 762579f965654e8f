"""The equations' LaTeX is real LaTeX: it renders with matplotlib's mathtext and compiles with pdflatex.

Two independent readers: mathtext parses a subset of LaTeX's mathematics and fails on input it
cannot read (its negative control below); it reads every distinct equation of every shipped robot
(test-slow; the default run reads a parametric quantity, a branch and a structure). pdflatex
(Debian's ``texlive-latex-base``) compiles the standalone document; without it that test skips with
a one-line reason, and under ``GPCGEN_REQUIRE_TOOLS=1`` (CI, where ``.ci/run`` installs it) it fails.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

import cli
from conftest import ROBOTS, require_tool, slow_beyond
from modelgen.description import load_description
from modelgen.equations import DEFAULT_WHAT, QUANTITIES, equations
from modelgen.equations_print import latex_rows
from robot_reference import with_friction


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
    """A readable quantity with every parameter symbolic, a quantity printed as its structure, and the
    branches of the drives' friction near zero speed."""
    desc = load_description("fivebar")
    rows = _distinct_rows(equations(desc, ["projected_mass_matrix", "drives"], symbols="all", format="structured"))
    linearization = equations(desc, "exact_linearization", format="structured")
    structure = [(lhs, rhs) for lhs, rhs, _ in latex_rows(linearization, max_lines=50)]
    with_drag = equations(with_friction(desc), "exact_linearization", format="structured")
    branches = [(lhs, rhs) for lhs, rhs, _ in latex_rows(with_drag) if r"\left[" in rhs][:3]
    assert len(structure) == 10 and structure[0][1] == "1" and len(branches) == 3   # Ac: two ones, four entries; Bc: four
    for lhs, rhs in rows + structure + branches:
        mathtext(lhs, rhs)


@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOTS)
def test_every_equation_of_every_robot_renders(robot, mathtext):
    """Every distinct equation of every quantity; with every parameter symbolic, the building blocks of
    the rigid platform too (its parameter names: I_platform, xc_platform, ax_1, ...)."""
    desc = load_description(robot)
    rows = _distinct_rows(equations(desc, list(QUANTITIES), format="structured"))
    if desc.dof == 3:
        rows += _distinct_rows(equations(desc, list(DEFAULT_WHAT), symbols="all", format="structured"))
    for lhs, rhs in dict.fromkeys(rows):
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
