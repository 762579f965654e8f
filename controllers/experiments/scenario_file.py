"""Scenario files: where the shipped ones are, how a file says its kind, and the one way to read one.

Every scenario file begins with its kind, a top-level key before any table::

    kind = "lti"      # or "robot", "mapc", "identify"

``lti``: an LTI plant under GPC with a Kalman observer and disturbance cases (paper 000,
:mod:`controllers.experiments.lti_scenario`); ``robot``: a robot following a trajectory under
PID and GPC (paper 001, :mod:`controllers.experiments.robot_scenario`); ``mapc``: the SISO
experiments of paper 002 (:mod:`controllers.experiments.mapc_scenario`). The kind decides how the
rest of the file is read; the file's name never does. Formats: ``docs/scenarios.md``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from controllers.loop.model import LOOP_SOLVERS
from modelgen.names import name_problem
from modelgen.tomltable import ScenarioError, TomlTable, read_toml, typename

__all__ = ["KINDS", "SCENARIO_DIR", "MAX_SAMPLES", "MAX_HORIZON", "MAX_LOG_BYTES", "C_INT_MAX", "shipped_scenarios",
           "scenario_path", "resolve_scenario", "file_kind", "check_kind", "read_scenario_file", "read_name",
           "check_samples", "check_horizon", "check_log_size", "read_c_int", "MAX_SIGNAL", "check_signal", "SOLVERS",
           "DEFAULT_SOLVER", "read_solver"]

#: The longest run a scenario may ask for (samples): 2.8 hours at 1 kHz.
MAX_SAMPLES = 10_000_000
#: The longest prediction or control horizon a scenario may ask for (samples).
MAX_HORIZON = 1000
#: The most memory the logs of one scenario may take (bytes), estimated before anything runs.
MAX_LOG_BYTES = 2 * 1024**3
#: The largest count the compiled loop can hold: its caps and sweeps are C ``int``s
#: (``kalman_max_iter``, ``kalman_sweeps``, ``qp_max_iter`` of ``gpcgen_settings``), 32 bits on
#: every target gpcgen builds for.
C_INT_MAX = 2**31 - 1
#: The largest magnitude of a setpoint or a disturbance (in the units of its output or input). Far
#: above any physical value, and far below where the squares of the GPC's criterion overflow (a
#: double holds 1.8e308, its square root 1.3e154): a setpoint of 1e300 would give NaN on one backend
#: and numpy's overflow warnings on the other.
MAX_SIGNAL = 1e12

#: The GPC solvers a controller entry may choose (``solver``): the compiled loop's, which are also
#: the numpy GPC's (:data:`controllers.gpc.riccati.GPC_SOLVERS`).
SOLVERS = LOOP_SOLVERS
#: The solver of an entry without ``solver``: the condensed one, which every shipped scenario's
#: results were made with.
DEFAULT_SOLVER = "condensed"

#: The scenario kinds, in the order the documentation lists them.
KINDS = ("lti", "robot", "mapc", "identify")

#: The scenario files shipped with the project (``scenarios/`` at the project's top).
SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"


def shipped_scenarios() -> list[str]:
    """Names of the scenario files shipped in ``scenarios/``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def scenario_path(name: str, error=ScenarioError) -> Path:
    """The shipped scenario file of ``name`` (``scenarios/<name>.toml``).

    Raises
    ------
    ScenarioError
        No such scenario; the message lists the shipped ones.
    """
    path = SCENARIO_DIR / f"{name}.toml"
    if "/" in name or "\\" in name or name.startswith(".") or not path.is_file():
        known = ", ".join(shipped_scenarios()) or "none"
        raise error(name, "(name)", f"no shipped scenario of that name; known: {known}")
    return path


def resolve_scenario(name_or_path, error=ScenarioError) -> Path:
    """A shipped scenario's name (no suffix, no folder) means that file; anything else is a path."""
    text = str(name_or_path)
    if isinstance(name_or_path, str) and not Path(text).suffix and "/" not in text and "\\" not in text:
        return scenario_path(text, error)
    return Path(name_or_path)


def file_kind(data: dict, file) -> str:
    """The ``kind`` a decoded scenario file declares.

    Raises
    ------
    ScenarioError
        The key is missing, not a string, or not one of :data:`KINDS`.
    """
    if "kind" not in data:
        choices = " | ".join(f'"{k}"' for k in KINDS)
        raise ScenarioError(file, "kind", f"required key is missing: a scenario file starts with its kind, kind = {choices}")
    kind = data["kind"]
    if not isinstance(kind, str) or kind not in KINDS:
        raise ScenarioError(file, "kind", f"expected one of {', '.join(KINDS)}, got {typename(kind)}")
    return kind


def check_kind(top: TomlTable, expected: str) -> None:
    """Read ``kind`` from the top table: absent (a table built in code) or equal to ``expected``."""
    if not top.has("kind"):
        return
    kind = top.raw("kind")
    if kind != expected:
        raise top.error("kind", f"expected {expected!r} for this reader, got {typename(kind)}")


def read_scenario_file(name_or_path, expected: str | None = None, error=ScenarioError) -> tuple[Path, dict]:
    """Read a scenario file (a path, or a shipped scenario's name) and check the kind it declares.

    Parameters
    ----------
    name_or_path : str or Path
    expected : str, optional
        The kind the caller reads; the file must declare it.
    error : exception class
        The class of the errors (a :class:`ScenarioError`).

    Returns
    -------
    (Path, dict)
        The file and its decoded tables.
    """
    path = resolve_scenario(name_or_path, error)
    data = read_toml(path, error)
    kind = file_kind(data, path)
    if expected is not None and kind != expected:
        raise error(path, "kind", f"expected {expected!r} here, got {kind!r} (this file is a {kind} scenario)")
    return path, data


def read_name(table: TomlTable, key: str = "name") -> str:
    """A scenario's, controller's or case's name (:mod:`modelgen.names`): it names output files.

    Raises
    ------
    ScenarioError
        (Of the table's class.) Not a name by the rule of :func:`modelgen.names.name_problem`.
    """
    value = table.raw(key)
    problem = name_problem(value)
    if problem is not None:
        raise table.error(key, f"expected {problem}")
    return value


def check_samples(table: TomlTable, key: str, samples: float) -> int:
    """``samples`` as an int, refused (naming ``key``) beyond :data:`MAX_SAMPLES` before anything is allocated."""
    if not samples <= MAX_SAMPLES:
        got = f"{round(samples):,}" if math.isfinite(samples) else "more than any float holds"
        raise table.error(key, f"expected a run of at most {MAX_SAMPLES:,} samples, got {got}")
    return int(round(samples))


def check_horizon(table: TomlTable, key: str, value: int) -> int:
    """A horizon, refused (naming ``key``) beyond :data:`MAX_HORIZON` samples."""
    if value > MAX_HORIZON:
        raise table.error(key, f"expected a horizon of at most {MAX_HORIZON} samples, got {value}")
    return value


def read_c_int(table: TomlTable, key: str, units: str, default=None, minimum: int = 1) -> int | None:
    """An integer the C loop keeps in an ``int``, refused (naming ``key``, in ``units``) above :data:`C_INT_MAX`.

    Both backends take the same settings, so the numpy one refuses it too. ``default`` as for
    :meth:`modelgen.tomltable.TomlTable.integer` (``None``: ``None`` for a missing key).
    """
    value = table.integer(key, default=default, minimum=minimum)
    if value is not None and value > C_INT_MAX:
        raise table.error(key, f"expected at most {C_INT_MAX:,} {units} (the C loop keeps it in an int), "
                               f"got {value:,}")
    return value


def read_solver(table: TomlTable) -> str:
    """The optional key ``solver`` of a GPC entry: one of :data:`SOLVERS`, default :data:`DEFAULT_SOLVER`.

    ``"condensed"`` (the condensed criterion, bounds by the dual active set), ``"riccati"`` (the
    stage-wise Riccati recursion, bounds by the interior-point method) or ``"auto"`` (the one the
    implementation that runs predicts faster for the entry's sizes); docs/solvers.md.
    """
    return table.string("solver", default=DEFAULT_SOLVER, choices=SOLVERS)


def check_signal(table: TomlTable, key: str, values, what: str = "a setpoint"):
    """``values`` (a number or a vector read from ``key``), refused beyond :data:`MAX_SIGNAL` in magnitude.

    An entry of a vector is named by its own key (``reference.step[0].value[1]``).
    """
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    big = np.flatnonzero(~(np.abs(arr) <= MAX_SIGNAL))
    if big.size:
        j = int(big[0])
        full = table.key(key) + (f"[{j}]" if np.ndim(values) else "")
        raise table.error_class(table.file, full, f"expected {what} of magnitude at most {MAX_SIGNAL:g}, "
                                                  f"got {arr[j]:g}")
    return values


def check_log_size(table: TomlTable, key: str, samples: int, values_per_sample: int, runs: int) -> None:
    """Refuse a scenario whose logs would take more than :data:`MAX_LOG_BYTES` (8 bytes a value)."""
    need = 8 * samples * values_per_sample * runs
    if need > MAX_LOG_BYTES:
        raise table.error(key, f"the logs of {runs} run(s) of {samples:,} samples would take {need / 1024**3:.3g} GiB, "
                          f"more than the {MAX_LOG_BYTES / 1024**3:g} GiB allowed; shorten the run or use fewer runs")
