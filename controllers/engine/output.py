"""The one writer of every run's files: CSV logs, ``summary.json``, figures.

* CSV: one format for every command: a header row, ``\\n`` line endings, every number written as
  the shortest decimal that reads back to the same double (``repr``), so a log read back with
  ``numpy.loadtxt`` gives the run's numbers exactly;
* JSON: strict (non-finite floats become ``null``), indented, with a final newline;
* figures: PNG through matplotlib when it can be imported; otherwise no figure and a note saying why
  (matplotlib is optional, the ``plot`` extra).

Every file is written to a temporary name in its folder and renamed into place, so an interrupted
run never leaves a truncated log or summary behind.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from modelgen.errors import GpcgenError
from modelgen.permissions import publish

__all__ = ["OutputError", "usable_folder", "usable_file", "no_empty_folders_left", "inside", "write_text", "write_csv", "write_json",
           "finite_json", "figure_backend", "save_figure", "figures", "format_number"]


class OutputError(GpcgenError, ValueError):
    """An output folder or file that cannot be used (the message names it and says why)."""


def _first_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".").resolve()


def usable_folder(path: str | Path, what: str = "--out") -> Path:
    """``path`` if a run can write its files there; checked before any work, and nothing is created.

    The folder may exist (it must then be a writable folder) or not (its nearest existing ancestor
    must then be a writable folder, where it will be created).

    Raises
    ------
    OutputError
        Naming ``what`` and the path: it is a file, lies under a file, or cannot be written.
    """
    path = Path(path)
    base = _first_existing(path.absolute())
    if base == path.absolute() and not base.is_dir():
        raise OutputError(f"{what}: {path} exists and is not a folder")
    if not base.is_dir():
        raise OutputError(f"{what}: {path} lies under {base}, which is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"{what}: {path} cannot be written ({base} is not writable)")
    _probe(base, path, what)
    return path


def _probe(base: Path, path: Path, what: str) -> None:
    """Create and remove a file in ``base``: the permission bits do not tell everything (a superuser
    passes every access check, a read-only or virtual file system refuses what they allow)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".gpcgen-probe-", dir=base)
    except OSError as exc:
        raise OutputError(f"{what}: {path} cannot be written ({base}: {exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def usable_file(path: str | Path, what: str = "--json") -> Path:
    """``path`` if a file can be written there (not a folder; its folder usable, :func:`usable_folder`)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what}: {path} is a folder, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{what}: {path} cannot be written")
    base = _first_existing(path.absolute().parent)
    if not base.is_dir():
        raise OutputError(f"{what}: {path} lies under {base}, which is a file, not a folder")
    usable_folder(path.parent if str(path.parent) else Path("."), what)
    return path


@contextlib.contextmanager
def no_empty_folders_left(folder: str | Path):
    """Around a run that writes below ``folder``: if it stops (an error, Ctrl-C, SIGTERM), the folders
    it created there and that are still empty are removed, so that no empty ``out/`` is left.

    A folder that existed before, and anything a run wrote, is kept.
    """
    folder = Path(folder).absolute()
    created = [p for p in (folder, *folder.parents) if not p.exists()]      # the deepest first
    before = {p for p in folder.iterdir() if p.is_dir()} if folder.is_dir() else set()
    try:
        yield
    except BaseException:
        new = [p for p in folder.iterdir() if p.is_dir() and p not in before] if folder.is_dir() else []
        for child in new:
            for root, _, _ in os.walk(child, topdown=False):    # the deepest first
                with contextlib.suppress(OSError):
                    os.rmdir(root)                              # only when empty
        for d in created:
            with contextlib.suppress(OSError):
                d.rmdir()
        raise


def inside(folder: str | Path, name: str) -> Path:
    """``folder / name``, refused unless it resolves to a file directly inside ``folder``.

    Every file a run writes is named from something a file said (a controller's name); this keeps
    such a name from deciding a path outside the output folder whatever it holds.
    """
    folder = Path(folder)
    target = folder / name
    if os.sep in name or (os.altsep and os.altsep in name) or name in ("", ".", "..") or \
            target.resolve().parent != folder.resolve():
        raise OutputError(f"{name!r}: not a plain file name inside {folder}")
    return target


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically: a temporary file in the same folder, then a rename."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        publish(tmp, folder=False)
        os.replace(tmp, path)
    except OSError as exc:                       # a full disk, a folder removed under the run
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def format_number(value) -> str:
    """A CSV field: integers as they are, floats as the shortest round-trip decimal (``repr``)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    return repr(float(value))


def write_csv(path: str | Path, columns: Sequence[str], rows) -> Path:
    """Write a table with a header row.

    Parameters
    ----------
    path : path
    columns : sequence of str
        Column names (no commas).
    rows : array_like (n, len(columns)) or iterable of sequences
        The values; floats are written with :func:`format_number`.

    Returns
    -------
    Path
    """
    columns = list(columns)
    if any("," in c or "\n" in c for c in columns):
        raise ValueError(f"columns: expected names without commas or line breaks, got {columns}")
    lines = [",".join(columns)]
    for row in rows:
        row = list(row)
        if len(row) != len(columns):
            raise ValueError(f"rows: expected {len(columns)} values per row, got {len(row)}")
        lines.append(",".join(format_number(v) for v in row))
    return write_text(path, "\n".join(lines) + "\n")


def finite_json(obj):
    """``obj`` with every non-finite float replaced by ``None`` and numpy scalars and arrays made plain."""
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_json(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def write_json(path: str | Path, obj, strict: bool = True) -> Path:
    """Write ``obj`` as indented JSON; with ``strict`` non-finite numbers become ``null`` first."""
    data = finite_json(obj) if strict else obj
    return write_text(path, json.dumps(data, indent=2, allow_nan=not strict) + "\n")


def figure_backend() -> tuple[object | None, str | None]:
    """``(pyplot, None)`` with the non-interactive Agg backend, or ``(None, reason)`` without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception as exc:  # ImportError, or a broken backend
        return None, f"no figure: matplotlib could not be imported ({type(exc).__name__}: {exc})"
    return plt, None


def save_figure(fig, path: str | Path, dpi: int = 110, **options) -> Path:
    """Save a matplotlib figure as PNG without a software stamp (reproducible bytes), atomically, and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    except OSError as exc:
        plt.close(fig)
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, metadata={"Software": None}, **options)
        publish(tmp, folder=False)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def figures(draw: Callable[[object], list[Path]]) -> tuple[list[Path], str | None]:
    """Run ``draw(pyplot)`` when matplotlib is available; ``(paths, None)`` or ``([], reason)``."""
    plt, note = figure_backend()
    if plt is None:
        return [], note
    return draw(plt), None
