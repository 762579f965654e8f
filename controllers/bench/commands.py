"""The bodies of ``gpcgen bench controller``: its option ``--horizons``, its rows, and the robot run after them.

The command line parses the options and calls these; each prints through ``echo`` (the standard
output) and ``progress`` (the standard error), so that the command's output is what these print.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable

__all__ = ["HorizonsOptionError", "parse_horizons", "bench_controller_c", "bench_controller_python",
           "bench_robot_loop"]


class HorizonsOptionError(ValueError):
    """``--horizons`` is not a list of distinct integers >= 2 (the command line reports it as a bad option)."""


def parse_horizons(text: str | None) -> tuple[int, ...] | None:
    """``--horizons 10,40,100``: distinct prediction horizons >= 2, in the order given (None: not given).

    Raises
    ------
    HorizonsOptionError
        Not integers separated by commas, or a horizon below 2 or repeated.
    controllers.bench.horizons.HorizonError
        A horizon over the benchmark's limit (checked before any row runs or anything is installed).
    """
    if text is None:
        return None
    try:
        out = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise HorizonsOptionError(f"expected integers separated by commas, got {text!r}") from None
    if not out or min(out) < 2 or len(set(out)) != len(out):
        raise HorizonsOptionError(f"expected distinct horizons >= 2, got {text!r}")
    from controllers.bench.horizons import check_horizons

    return check_horizons(out)


def bench_robot_loop(backend: str, echo: Callable[[str], None], progress: Callable[[str], None]) -> None:
    """Control-loop time per sample of the robot-s-curve run, against its sampling period."""
    from controllers.experiments.robot import run_experiment
    from controllers.experiments.robot_report import format_timing
    from controllers.experiments.robot_scenario import load_robot_scenario

    sc = load_robot_scenario("robot-s-curve")
    echo("")
    echo(f"robot-s-curve ({sc.samples} samples at Ts = {1e3 * sc.Ts:g} ms, backend {backend}):")
    with tempfile.TemporaryDirectory() as tmp:
        result = run_experiment(sc, tmp, backend=backend, figures=False, progress=progress)
    for line in format_timing(result):
        echo("  " + line)


def _write(json_file: str | None, payload: dict, echo: Callable[[str], None]) -> None:
    if json_file:
        from controllers.engine.output import write_json

        write_json(json_file, payload, strict=False)
        echo(f"wrote {json_file}")


def bench_controller_python(json_file: str | None, quick: bool, echo: Callable[[str], None]) -> None:
    """The numpy reference against scipy, python-control and lstsq; the table, and ``json_file`` when given."""
    from controllers.bench.python_controller import format_rows, rows_as_dicts, run_benchmarks

    rows, note = run_benchmarks(quick=quick)
    echo("backend python (numpy reference); ratio = ours / reference")
    echo(format_rows(rows))
    if note:
        echo(note)
    _write(json_file, {"backend": "python", "quick": quick, "rows": rows_as_dicts(rows), "note": note}, echo)


def bench_controller_c(json_file: str | None, quick: bool, which: str, acados: bool,
                       horizons: tuple[int, ...] | None, echo: Callable[[str], None],
                       progress: Callable[[str], None]) -> None:
    """The constrained rows of platform-4rrr (N = 10 / Nu = 5, N = 20 / Nu = 19) with DAQP and OSQP, the long
    horizons of platform-4rrr (N up to 200, per solver, with acados), then gpcgen_step on every shipped
    robot (mechanical and global model), N = 10, 20, 40, Nu = N-1 and 5
    (:func:`controllers.bench.controller_c.run_rows`); ``json_file`` when given."""
    from controllers.bench.controller_c import run_rows

    _write(json_file, run_rows(quick, which, acados, horizons, echo=echo, progress=progress), echo)
