"""The one registry of scenario kinds: a file's ``kind`` decides how it is read and run.

``gpcgen simulate FILE`` and ``gpcgen reproduce NAME`` both come here: :func:`load` reads the file
once (:func:`controllers.experiments.scenario_file.read_scenario_file`), takes its ``kind`` and
hands the tables to that kind's reader; :func:`run` runs the result with the kind's runner. A kind
is a :class:`Kind`: its name, what it reproduces, its reader, its runner, the backends it has and,
for a kind with a GPC, how one of its controllers is exported (``gpcgen export``, :func:`export_case`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from modelgen.tomltable import ScenarioError

from controllers.experiments.scenario_file import KINDS, read_scenario_file

__all__ = ["Kind", "REGISTRY", "load", "run", "backends", "export_case"]


@dataclass(frozen=True)
class Kind:
    """A scenario kind.

    Attributes
    ----------
    name : str
        The value of ``kind`` in the file.
    about : str
        What scenarios of this kind are, in a few words.
    parse : callable ``(data, file) -> spec``
        The kind's reader of the decoded file.
    reproduce : callable
        ``(spec, out, backend, echo, progress, **options) -> result``: runs it, writes its files,
        prints its table.
    backends : tuple of str
        The implementations it runs on (the first is the default).
    export : callable or None
        ``(spec, controller, build_dir) -> controllers.export.case.ExportCase``: one of its GPC
        controllers as ``gpcgen export`` writes it; None for a kind without a GPC.
    """

    name: str
    about: str
    parse: Callable
    reproduce: Callable
    backends: tuple[str, ...]
    export: Callable | None = None


def _lti_parse(data, file):
    from controllers.experiments.lti_scenario import parse_scenario

    return parse_scenario(data, file)


def _lti_run(spec, out, backend, echo, progress, **options):
    from controllers.experiments import lti

    _no_options("lti", options)
    out_dir = Path(out) if out is not None else Path("out") / spec.name
    if backend == "c" and progress is not None:
        progress("building and running the C harness ...")
    result = lti.run_scenario(spec, out_dir, backend=backend, progress=progress)
    lti.echo_result(result, out_dir, echo)
    return result


def _robot_parse(data, file):
    from controllers.experiments.robot_scenario import parse_robot_scenario

    return parse_robot_scenario(data, file)


def _robot_run(spec, out, backend, echo, progress, robot=None, **options):
    from controllers.experiments import robot as experiment

    _no_options("robot", options)
    return experiment.reproduce_scenario(spec, out, backend=backend, echo=echo, progress=progress, robot=robot)


def _mapc_parse(data, file):
    from controllers.experiments.mapc_scenario import parse_experiment

    return parse_experiment(data, file)


def _mapc_run(spec, out, backend, echo, progress, **options):
    from controllers.experiments import mapc

    _no_options("mapc", options)
    return mapc.reproduce(spec, out, echo=echo, progress=progress)


def _identify_parse(data, file):
    from controllers.experiments.identify_scenario import parse_identify_scenario

    return parse_identify_scenario(data, file)


def _identify_run(spec, out, backend, echo, progress, **options):
    from controllers.experiments import identify_scenario

    _no_options("identify", options)
    return identify_scenario.reproduce(spec, out, backend=backend, echo=echo, progress=progress)


def _lti_export(spec, controller, build_dir):
    from controllers.experiments.export_cases import lti_case

    return lti_case(spec, controller, build_dir)


def _robot_export(spec, controller, build_dir):
    from controllers.experiments.export_cases import robot_case

    return robot_case(spec, controller, build_dir)


def _no_options(kind: str, options: dict) -> None:
    given = [k for k, v in options.items() if v is not None]
    if given:
        raise ScenarioError(f"({kind} scenario)", f"--{given[0].replace('_', '-')}",
                            f"not an option of {kind} scenarios")


#: Every scenario kind by name, in :data:`controllers.experiments.scenario_file.KINDS` order.
REGISTRY: dict[str, Kind] = {
    k.name: k for k in (
        Kind("lti", "an LTI plant under GPC with a Kalman observer (paper 000)", _lti_parse, _lti_run, ("c", "python"),
             _lti_export),
        Kind("robot", "a robot on an S-curve under PID and GPC (paper 001)", _robot_parse, _robot_run,
             ("c", "python"), _robot_export),
        Kind("mapc", "SISO adaptive predictive control (paper 002)", _mapc_parse, _mapc_run, ("python",)),
        Kind("identify", "a robot scenario's plant excited and identified, then its GPC on the identified model",
             _identify_parse, _identify_run, ("c", "python")),
    )
}
assert tuple(REGISTRY) == KINDS


def load(name_or_path) -> tuple[Kind, object]:
    """Read a scenario file (a path or a shipped scenario's name): its kind and its checked settings.

    Raises
    ------
    ScenarioError
        The file cannot be read, is not TOML, declares no or an unknown kind, or fails its kind's checks.
    """
    path, data = read_scenario_file(name_or_path)
    kind = REGISTRY[data["kind"]]
    return kind, kind.parse(data, path)


def backends(kind: Kind) -> tuple[str, ...]:
    """The backends of ``kind``, the default first."""
    return kind.backends


def run(name_or_path, out=None, backend: str | None = None, echo=print, progress=None, **options):
    """Read a scenario and run it with its kind's runner (``gpcgen simulate`` / ``reproduce``).

    Parameters
    ----------
    name_or_path : str or Path
    out : path, optional
        Output folder (default ``out/<scenario name>/``).
    backend : str, optional
        One of the kind's backends; its default when None.
    echo, progress : callable ``str -> None``
        Where the table and the progress lines go.
    **options
        Options of the kind (``robot=`` for robot scenarios); an option the kind does not have is
        an error.

    Raises
    ------
    ScenarioError
        A bad file, or a backend or option the kind does not have.
    """
    kind, spec = load(name_or_path)
    if backend is None:
        backend = kind.backends[0]
    if backend not in kind.backends:
        raise ScenarioError(getattr(spec, "file", name_or_path), "--backend",
                            f"{kind.name} scenarios have no {backend.upper() if backend == 'c' else backend} backend; "
                            f"they run on {' or '.join(kind.backends)}")
    return kind.reproduce(spec, out, backend, echo, progress, **options)


def export_case(name_or_path, controller: str | None, build_dir):
    """Read a scenario and build the :class:`~controllers.export.case.ExportCase` of one of its GPCs.

    Raises
    ------
    ScenarioError
        A bad file, or a kind without a GPC (MAPC).
    controllers.export.case.ExportError
        ``controller`` missing (with several), unknown, or not exportable; the message lists the names.
    """
    kind, spec = load(name_or_path)
    if kind.export is None:
        exportable = ", ".join(k.name for k in REGISTRY.values() if k.export is not None)
        raise ScenarioError(getattr(spec, "file", name_or_path), "kind",
                            f"{kind.name} scenarios have no GPC to export; gpcgen export takes {exportable} scenarios")
    return kind.export(spec, controller, build_dir)
