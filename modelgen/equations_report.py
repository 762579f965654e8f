"""What ``gpcgen inspect ROBOT --symbolic`` does: the equations printed, written to a file, or as JSON,
and their figures (``docs/equations.md``)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from modelgen.description import load_description
from modelgen.equations import equations, resolve_what
from modelgen.equations_print import render
from modelgen.parameters import EquationError


def structured_json(eqs) -> list[dict]:
    """The structured forms as JSON-ready dicts (the trees as nested lists)."""
    return [dataclasses.asdict(eq) for eq in eqs]


def symbolic_inspection(robot: str, what=None, fmt: str | None = None, symbols=None, out=None,
                        standalone: bool = False, figures=None, as_json: bool = False) -> list[str]:
    """Print or write a robot's equations; the lines to show.

    Parameters
    ----------
    robot : str
        A shipped robot's name or a robot file.
    what, symbols
        As :func:`modelgen.equations.equations` takes them (comma-separated names).
    fmt : {"text", "markdown", "latex", "python"} or None
        The form; text by default.
    out : path or None
        Write the document to this file (the lines then say so) instead of returning it.
    standalone : bool
        A whole LaTeX document; needs ``fmt="latex"`` and ``out``.
    figures : path or None
        A folder for the sparsity and dependency PNGs (:mod:`modelgen.equations_figures`).
    as_json : bool
        The structured form as JSON instead of a printed form.

    Raises
    ------
    EquationError
        For an unknown quantity, parameter or format, or options that do not go together.
    """
    if as_json and fmt is not None:
        raise EquationError(f"--json prints the structured form; it cannot be combined with --format {fmt}")
    if standalone and (fmt != "latex" or out is None):
        raise EquationError("--standalone writes a whole LaTeX document: it needs --format latex and --out FILE")
    desc = load_description(robot)
    eqs = equations(desc, list(resolve_what(what)), symbols=symbols, format="structured")
    if as_json:
        document = json.dumps(structured_json(eqs), indent=1) + "\n"
    else:
        document = render(eqs, fmt or "text", standalone=standalone)
    shown = []
    if out is not None:
        Path(out).write_text(document, encoding="utf-8")
        shown.append(f"wrote {out}")
    else:
        shown.append(document.rstrip("\n"))
    if figures is not None:
        from modelgen.equations_figures import write_figures

        shown += [f"wrote {path}" for path in write_figures(eqs, figures)]
    return shown
