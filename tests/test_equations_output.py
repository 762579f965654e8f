"""``gpcgen inspect --symbolic``: its forms, JSON, figures and refusals, and docs/equations.md as the
tool prints it (the LaTeX is checked in tests/test_equations_latex.py)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

import cli
from modelgen.description import load_description
from modelgen.equations import equations

ROOT = Path(__file__).resolve().parent.parent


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
