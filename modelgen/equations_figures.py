"""Sparsity and dependency pictures of a quantity's outputs (``gpcgen inspect --symbolic --figures``).

Per output of each quantity two PNGs: ``<robot>-<quantity>-<output>-sparsity.png``, which entries
are structurally zero, a constant or an expression, and ``<robot>-<quantity>-<output>-dependency.png``,
on which coordinates and parameters each entry that is an expression depends. matplotlib (the
``plot`` extra) is imported only here, when a figure is asked for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modelgen.parameters import EquationError


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise EquationError(f"--figures needs matplotlib, the 'plot' extra (pip install 'gpcgen[plot]'): {exc}") \
            from None
    return plt


def sparsity(eq, output) -> np.ndarray:
    """The output's entries as 0 (structurally zero), 1 (a constant) or 2 (an expression), rows x cols."""
    rows, cols = next((r, c) for n, r, c in eq.outputs if n == output)
    grid = np.zeros((rows, cols), dtype=int)
    for e in eq.entries:
        if e.output == output:
            grid[e.row - 1, e.col - 1] = 1 if e.tree[0] == "num" else 2
    return grid


def dependency(eq, output) -> tuple[list[str], list[str], np.ndarray]:
    """``(entry labels, symbols, table)``: table[k, j] is True when entry k (an expression) depends on symbol j."""
    symbols = list(eq.symbols)
    entries = [e for e in eq.entries if e.output == output and e.tree[0] != "num"]
    table = np.zeros((len(entries), len(symbols)), dtype=bool)
    for k, e in enumerate(entries):
        for name in e.depends:
            table[k, symbols.index(name)] = True
    return [f"{output}[{e.row},{e.col}]" for e in entries], symbols, table


def write_figures(eqs, folder) -> list[Path]:
    """Write the sparsity and dependency PNGs of every output of ``eqs`` into ``folder`` (created).

    Returns
    -------
    list of Path
        The files written, in order.

    Raises
    ------
    EquationError
        Without matplotlib.
    """
    plt = _pyplot()
    from matplotlib.colors import ListedColormap

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    colours = ListedColormap(["white", "#9ecae1", "#08519c"])
    for eq in eqs:
        for output, rows, cols in eq.outputs:
            stem = folder / f"{eq.robot}-{eq.name}-{output}"
            fig, ax = plt.subplots(figsize=(1.2 + 0.35 * cols, 1.2 + 0.35 * rows))
            ax.imshow(sparsity(eq, output), cmap=colours, vmin=0, vmax=2)
            ax.set_xticks(range(cols), [str(c + 1) for c in range(cols)], fontsize=7)
            ax.set_yticks(range(rows), [str(r + 1) for r in range(rows)], fontsize=7)
            ax.set_title(f"{eq.robot} {output}: light a constant,\ndark an expression, white zero", fontsize=8)
            written.append(_save(plt, fig, stem.with_name(stem.name + "-sparsity.png")))
            labels, symbols, table = dependency(eq, output)
            if not labels:
                continue
            fig, ax = plt.subplots(figsize=(max(3.0, 1.5 + 0.3 * len(symbols)), 1.4 + 0.22 * len(labels)))
            ax.imshow(table, cmap=ListedColormap(["white", "#08519c"]), vmin=0, vmax=1, aspect="auto")
            ax.set_xticks(range(len(symbols)), symbols, rotation=90, fontsize=7)
            ax.set_yticks(range(len(labels)), labels, fontsize=7)
            ax.set_xticks(np.arange(-0.5, len(symbols)), minor=True)
            ax.set_yticks(np.arange(-0.5, len(labels)), minor=True)
            ax.grid(which="minor", color="white", linewidth=1)
            ax.tick_params(which="minor", length=0)
            ax.set_title(f"{eq.robot} {output}:\nwhat each entry depends on", fontsize=8)
            written.append(_save(plt, fig, stem.with_name(stem.name + "-dependency.png")))
    return written


def _save(plt, fig, path: Path) -> Path:
    """Save without a software stamp (the same bytes on every run), and close."""
    try:
        fig.tight_layout()
        fig.savefig(path, dpi=110, metadata={"Software": None})
    finally:
        plt.close(fig)
    return path
