"""The ``gpcgen`` command line.

Thin by design: each command parses its options, calls the packages and prints. Errors a user can
act on (a bad robot file, a bad scenario, an unreachable pose) are printed as one message and exit
with status 2, without a traceback; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
import pathlib
import shlex
import signal
import sys

import click

from controllers.engine import stop as _stop


def user_errors(func):
    """Turn the project's errors (:class:`modelgen.errors.GpcgenError`) and the operating system's
    (:class:`OSError`, a write that fails after the checks) into one line and exit status 2."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from modelgen.errors import GpcgenError, one_line

        try:
            return func(*args, **kwargs)
        except GpcgenError as exc:
            click.echo(f"error: {one_line(exc)}", err=True)
            sys.exit(2)
        except OSError as exc:      # a write refused after the checks: the disk filled, a folder went away
            where = exc.filename if exc.filename is not None else "output"
            click.echo(f"error: {where}: {exc.strerror or exc}", err=True)
            sys.exit(2)

    return wrapper


class OneLineGroup(click.Group):
    """The command group, with click's usage errors (an unknown option, a missing argument) as one line.

    Click prints a usage block and a blank line before its message; here the message alone is
    printed as ``error: gpcgen <command>: <message>`` with exit status 2, as for the project's own
    errors, so that every refusal of the command line reads the same.
    """

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        for sig in (signal.SIGTERM, signal.SIGINT):  # every cleanup runs, then "aborted"
            signal.signal(sig, _stop.on_signal)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.exceptions.NoArgsIsHelpError as exc:  # no command at all: the help, as click shows it
            click.echo(exc.format_message(), err=True)
            sys.exit(exc.exit_code)
        except click.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "gpcgen"
            click.echo(f"error: {where}: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            click.echo(f"error: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code)
        except (click.exceptions.Abort, SystemError) as exc:
            # a SystemError caused by a KeyboardInterrupt: Ctrl-C inside a C extension's call into Python
            if isinstance(exc, SystemError) and not isinstance(exc.__cause__, KeyboardInterrupt):
                raise
            click.echo("aborted", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


@click.group(cls=OneLineGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="gpcgen")
def main() -> None:
    """gpcgen: symbolic robot models to generated C, and the predictive controllers that use them."""


# ---------------------------------------------------------------------------------------------
# models and inspection (modelgen)
# ---------------------------------------------------------------------------------------------


@main.command("models")
def models_cmd() -> None:
    """List the shipped robots."""
    from modelgen.description import load_description, shipped_robots

    for name in shipped_robots():
        desc = load_description(name)
        drives = sum(1 for arm in desc.arms if arm.drive is not None)
        click.echo(f"{desc.name:<20} dof={desc.dof} arms={len(desc.arms)} drives={drives}  {desc.summary}")


@main.command("inspect")
@click.argument("robot")
@click.option("--json", "as_json", is_flag=True, help="Print everything as JSON (with --symbolic: the structured form).")
@click.option("--at", "at", metavar="x,y[,phi]", default=None,
              help="Pose (m, m[, rad]) at which to evaluate M, R, Ac, Bc; the home pose by default.")
@click.option("--no-model", is_flag=True, help="Show only the description; do not build the model.")
@click.option("--base-parameters", "base", is_flag=True,
              help="The identifiable combinations of the regressor's parameters (docs/conventions.md section 11).")
@click.option("--symbolic", is_flag=True, help="The model's equations in the robot's symbols (docs/equations.md).")
@click.option("--what", metavar="NAME[,NAME...]", default=None,
              help="--symbolic: the quantities to print (default: the model's building blocks).")
@click.option("--format", "fmt", type=click.Choice(["text", "markdown", "latex", "python"]), default=None,
              help="--symbolic: the printed form (default: text).")
@click.option("--symbols", metavar="NAME[,NAME...]", default=None,
              help="--symbolic: parameters kept symbolic, by group (mass, inertia, length, com, base, attach, "
                   "gravity, drive), by name (m_1p) or all.")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="--symbolic: write the equations to this file instead of printing them.")
@click.option("--standalone", is_flag=True, help="--symbolic --format latex --out: a whole LaTeX document.")
@click.option("--figures", type=click.Path(file_okay=False), default=None,
              help="--symbolic: write the outputs' sparsity and dependency PNGs into this folder.")
@user_errors
def inspect_cmd(robot: str, as_json: bool, at: str | None, no_model: bool, base: bool, symbolic: bool,
                **options) -> None:
    """Show a robot: ROBOT is a shipped robot's name or a robot file.

    Prints the description (coordinates, arms, drives, home pose) and, unless --no-model, the
    model's dimensions, expression and work sizes, and the numeric M, R, R^T T, Ac, Bc at a pose.
    With --symbolic, the model's equations instead: positions, constraints, M(s), R(x), Mr, the
    drives, Ac(X), Bc, ... as named intermediate quantities and entries, each with its operations.
    With --base-parameters, the regressor's base parameters as named combinations, with their values.
    """
    from modelgen.description import load_description
    from modelgen.inspection import inspect_lines, parse_pose

    if base:
        if symbolic or at is not None or no_model or any(v not in (None, False) for v in options.values()):
            raise click.UsageError("--base-parameters takes none of --symbolic (and its options), --at, --no-model")
        from modelgen.base_parameters import report_lines

        for line in report_lines(load_description(robot), as_json):
            click.echo(line)
        return
    if symbolic:
        if at is not None or no_model:
            raise click.UsageError("--symbolic prints the equations, not values: it takes neither --at nor --no-model")
        from modelgen.equations_report import symbolic_inspection

        for line in symbolic_inspection(robot, as_json=as_json, **options):
            click.echo(line)
        return
    given = [name for name, value in options.items() if value not in (None, False)]
    if given:
        raise click.UsageError(f"--{given[0].replace('fmt', 'format')} belongs to --symbolic; give --symbolic too")
    if no_model and at is not None:
        raise click.UsageError("--at evaluates the model at a pose; it cannot be combined with --no-model")
    desc = load_description(robot)
    pose = None
    if at is not None:
        try:
            pose = parse_pose(at, desc.dof)
        except ValueError as exc:
            raise click.BadParameter(str(exc).removeprefix("--at: "), param_hint="--at") from None
    for line in inspect_lines(desc, as_json, not no_model, pose):
        click.echo(line)


@main.command("generate")
@click.argument("robots", nargs=-1, metavar="ROBOT|FILE...")
@click.option("--all", "all_robots", is_flag=True, help="Every shipped robot.")
@click.option("--out", type=click.Path(path_type=pathlib.Path), default=None,
              help="Output directory (default: the project's generated/ for a shipped robot, ./generated for a "
                   "robot file).")
@click.option("--check", is_flag=True,
              help="Do not write: exit 1 and name the files when OUT differs from a fresh generation.")
@user_errors
def generate_cmd(robots: tuple[str, ...], all_robots: bool, out: pathlib.Path | None, check: bool) -> None:
    """Generate C for robots into OUT/<name>/ (C source, header, manifest.json).

    Every robot is read and built before anything is written, so a bad file among several leaves
    the outputs untouched; each folder is replaced whole.
    """
    from controllers.engine.output import usable_folder
    from modelgen import codegen
    from modelgen.description import load_description, shipped_robots
    from modelgen.errors import GpcgenError
    from modelgen.model import build

    names = list(dict.fromkeys(list(robots) + (shipped_robots() if all_robots else [])))
    if not names:
        raise click.UsageError("name at least one ROBOT|FILE, or give --all")
    shipped = set(shipped_robots())
    jobs = []                                           # (model, the folder it goes to), all checked first
    for name in names:
        model = build(load_description(name))
        codegen.check_before_writing(model)             # what validate refuses, before any code is written
        is_shipped = name in shipped
        folder = out if out is not None else (codegen.DEFAULT_OUT if is_shipped else pathlib.Path("generated"))
        target = (folder / model.name).resolve()
        if not is_shipped and model.name in shipped and target == (codegen.DEFAULT_OUT / model.name).resolve():
            raise GpcgenError(f"{name}: robot name {model.name!r} is a shipped robot's, and its code would replace "
                              f"the shipped {codegen.DEFAULT_OUT / model.name}; give --out or another name")
        if any(t == target for _, _, t in jobs):
            raise GpcgenError(f"{name}: robot name {model.name!r} again: two robots would be generated into {target}")
        jobs.append((model, folder, target))
    if check:
        for tree in dict.fromkeys(str(f) for _, f, _ in jobs):
            click.echo(f"checking    {tree}")
    else:
        for tree in dict.fromkeys(f for _, f, _ in jobs):
            usable_folder(tree, "--out")
    stale = []
    for model, folder, _ in jobs:
        if check:
            result = codegen.check(model, folder)
            if result.ok:
                click.echo(f"up to date  {result.directory}")
            else:
                stale.append(result)
                for label, files in (("differs", result.differing), ("missing", result.missing),
                                     ("extra", result.extra)):
                    for f in files:
                        click.echo(f"{label:<8}    {result.directory / f}", err=True)
        else:
            target = codegen.write(model, folder)
            click.echo(f"wrote       {target}/ ({', '.join(sorted(p.name for p in target.iterdir()))})")
    if stale:
        given = {model.name: name for name, (model, _, _) in zip(names, jobs)}
        command = " ".join(["gpcgen generate", *(shlex.quote(given.get(r.robot, r.robot)) for r in stale),
                            *(["--out", shlex.quote(str(out))] if out is not None else [])])
        click.echo(f"error: generated code is stale for {', '.join(r.robot for r in stale)}; "
                   f"run '{command}' to refresh it", err=True)
        sys.exit(1)


# ---------------------------------------------------------------------------------------------
# closed-loop scenarios (controllers.experiments)
# ---------------------------------------------------------------------------------------------

_BACKEND_OPTION = click.option(
    "--backend", type=click.Choice(["c", "python"]), default=None,
    help="Controller implementation: the compiled C loop or the numpy reference (default: the kind's "
         "first, c where there is one). MAPC scenarios run on the numpy reference only.")


def _progress(msg: str) -> None:
    click.echo(msg, err=True)


def _run_options(func):
    """The options ``simulate`` and ``reproduce`` share: --out, --backend, --robot."""
    func = click.option("--robot", "robot", metavar="ROBOT|FILE", default=None,
                        help="Robot scenarios: run on this robot (a shipped name or a robot file) instead, the "
                             "S-curve centred at its home pose and scaled to its workspace.")(func)
    func = _BACKEND_OPTION(func)
    return click.option("--out", type=click.Path(), default=None,
                        help="Output folder (default out/<scenario name>/).")(func)


def _run(scenario: pathlib.Path, out: str | None, backend: str | None, robot: str | None) -> None:
    from controllers.engine.output import no_empty_folders_left, usable_folder
    from controllers.experiments import registry


    usable_folder(out if out is not None else "out")
    with no_empty_folders_left(out if out is not None else "out"):
        registry.run(scenario, out, backend, echo=click.echo, progress=_progress, robot=robot)


@main.command("simulate")
@click.argument("scenario_file", type=click.Path(dir_okay=False))
@_run_options
@user_errors
def simulate_cmd(scenario_file: str, out: str | None, backend: str | None, robot: str | None) -> None:
    """Run a scenario file of any kind: CSV logs, summary.json, PNG figures, and a table.

    The file's first line says its kind (kind = "lti", "robot" or "mapc"); the kind decides how it
    is read and run. Outputs go to out/<scenario name>/ unless --out is given.
    """
    _run(pathlib.Path(scenario_file), out, backend, robot)


@main.command("reproduce")
@click.argument("name")
@_run_options
@user_errors
def reproduce_cmd(name: str, out: str | None, backend: str | None, robot: str | None) -> None:
    """Reproduce a paper experiment: NAME is a shipped scenario (scenarios/NAME.toml)."""
    from controllers.experiments.scenario_file import scenario_path

    _run(scenario_path(name), out, backend, robot)


@main.command("export")
@click.argument("scenario_file", type=click.Path(dir_okay=False))
@click.option("--out", type=str, required=True,
              help="The folder to write (created; replaced whole with --force: an empty folder or a previous "
                   "export only).")
@click.option("--controller", default=None, metavar="NAME",
              help="The GPC to export, by the name the scenario's summary uses (an LTI run "
                   "<controller>-<observer>-<case>, a robot gpc-<name>); may be left out when there is one.")
@click.option("--precision", type=click.Choice(["double", "single"]), default="double", show_default=True,
              help="The C type of the controller's data and model code.")
@click.option("--force", is_flag=True, help="Replace a non-empty --out folder.")
@click.option("--target", "board_class", default=None, metavar="BOARD",
              help="A board class (cortex-m4f: 128 KiB of RAM, cortex-m7: 320 KiB): the summary and the manifest "
                   "hold the controller memory against its RAM, with a warning line when it exceeds it.")
@user_errors
def export_cmd(scenario_file: str, out: str, controller: str | None, precision: str, force: bool,
               board_class: str | None) -> None:
    """Write one GPC of a scenario (LTI or robot) as a folder that builds with a C99 compiler alone.

    The folder holds the loop's sources, the generated model functions the loop calls, the
    settings as static const data with a static memory (controller_config.h/.c), CMakeLists.txt
    and a plain Makefile, and example/main.c: the closed loop against the generated plant, whose
    CSV log is the one of 'gpcgen simulate --backend c'. See docs/export.md.
    """
    from controllers.experiments.registry import export_case
    from controllers.export.folder import check_out, export
    from controllers.loop.build import default_build_dir

    from controllers.engine.output import no_empty_folders_left

    if board_class is not None:    # before any work
        from controllers.export.board import board

        board(board_class, precision)
    out = check_out(out, force)
    case = export_case(pathlib.Path(scenario_file), controller, default_build_dir() / "export")
    with no_empty_folders_left(out):
        result = export(case, out, precision=precision, force=force, target=board_class)
    m = result.manifest
    click.echo(f"exported {m['scenario']} / {m['controller']} ({m['precision']}) to {result.folder}/")
    click.echo(f"  controller memory {m['memsize']} bytes (static), model functions {', '.join(m['model_functions'])}")
    for rel, size in m["sizes"]["model"].items():
        click.echo(f"  {rel:<48} {size['total']:>8} bytes")
    if m["stack"]:
        click.echo("  stack: " + ", ".join(f"{k} {v} bytes" for k, v in m["stack"].items()))
    if board_class is not None:
        from controllers.export.board import board_fit

        for line in board_fit(board_class, precision, m["memsize"]).lines():
            click.echo(line, err=line.startswith("warning:"))


@main.command("excite")
@click.argument("robot", metavar="ROBOT|FILE")
@click.option("--plant", required=True, metavar="ROBOT|FILE", help="The plant the excitation runs on (its physics).")
@click.option("--duration", type=float, required=True, help="Seconds of excitation (the period is 4 s).")
@click.option("--noise", type=click.Choice(["none", "default"]), default="default", show_default=True,
              help="Measurement noise: none, or robot-s-curve's on the pose and encoders with 2 mA on the currents.")
@click.option("--seed", type=click.IntRange(0, 2**32 - 1), default=None, help="Seed of the noise (default: robot-s-curve's).")
@_BACKEND_OPTION
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The log to write (CSV; a JSON beside it).")
@user_errors
def excite_cmd(robot: str, plant: str, duration: float, noise: str, seed: int | None, backend: str | None,
               out: str) -> None:
    """Run the excitation trajectory on PLANT with ROBOT's global GPC and write the identification log.

    The trajectory is a periodic Fourier series within the workspace, speed and drive limits, chosen
    to make ROBOT's base regressor well conditioned (docs/identification.md); its condition number is
    printed. The log has the time, the measured pose and joint angles, the applied voltages and the
    measured currents.
    """
    from controllers.engine.output import usable_file
    from controllers.experiments.excite import excite, write_log

    usable_file(out, "--out")
    run = excite(robot, plant, duration, noise=noise, seed=seed, backend=backend or "c", progress=_progress)
    for line in run.design.lines():
        click.echo(line)
    csv, side = write_log(run, out)
    click.echo(f"wrote {csv} ({run.t.size} samples, columns {', '.join(run.settings['columns'])}) and {side}")


@main.command("identify")
@click.argument("robot", metavar="ROBOT|FILE")
@click.option("--data", required=True, type=click.Path(dir_okay=False), help="The log (gpcgen excite's columns).")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="The identified robot file (default ROBOT-identified.toml; a JSON beside it).")
@user_errors
def identify_cmd(robot: str, data: str, out: str | None) -> None:
    """Identify ROBOT's base parameters from a log and write a robot file with them.

    Velocity and acceleration by a zero-phase Gaussian-derivative filter, weighted least squares
    with standard deviations and the residual, the physical parameters of one consistent solution
    (checked: positive masses, inertias consistent with them). See docs/identification.md.
    """
    from controllers.engine.output import usable_file
    from controllers.experiments.identify import default_out, identify_log

    target = out if out is not None else str(default_out(robot))
    usable_file(target, "--out")
    result = identify_log(robot, data, target, progress=_progress)
    for line in result.lines():
        click.echo(line)
    click.echo(f"wrote {result.robot_file} and {result.json_file}")


@main.command("validate")
@click.argument("robots", nargs=-1, required=True, metavar="ROBOT|FILE...")
@click.option("--json", "json_file", type=click.Path(dir_okay=False), default=None,
              help="Also write the figures, tolerances and verdicts to this JSON file.")
@click.option("--samples", type=click.IntRange(1, 100), default=5, show_default=True,
              help="Random reachable states near home per check.")
@click.option("--seed", type=click.IntRange(0, 2**32 - 1), default=0, show_default=True,
              help="Seed of the random states.")
@user_errors
def validate_cmd(robots: tuple[str, ...], json_file: str | None, samples: int, seed: int) -> None:
    """The validation table of any robot: each check's largest error against its tolerance.

    Generates and compiles the robot's C and compares it with the CasADi model, the reduced model
    with the full DAE, the linearisations with the dynamics, the ZOH with scipy's expm, and checks
    energy (drift without gravity; power balance with gravity). A check fails when its error is
    above its tolerance or not finite. Exit status 0 when every check passes, 1 when one fails, 2
    for a robot file that cannot be read.
    """
    from modelgen.description import load_description
    from modelgen.validation import as_json, failures, format_table, validate

    if json_file:
        from controllers.engine.output import usable_file

        usable_file(json_file)
    for name in robots:          # every file read and checked before any work
        from modelgen import codegen
        from modelgen.model import build

        codegen.check_before_writing(build(load_description(name)))
    results = []
    for name in robots:
        click.echo(f"validating {name}: generate C, compile, compare against the references ...", err=True)
        results.append(validate(name, samples=samples, seed=seed))
    for line in format_table(results):
        click.echo(line)
    if json_file:
        from controllers.engine.output import write_json

        write_json(json_file, as_json(results))
        click.echo(f"wrote {json_file}")
    failed = [(r["robot"], failures(r)) for r in results if failures(r)]
    for robot, labels in failed:
        click.echo(f"FAIL {robot}: {'; '.join(labels)}")
    if failed:
        sys.exit(1)


@main.command("demo")
@click.option("--out", type=click.Path(path_type=pathlib.Path),
              default=pathlib.Path("out/demo"), show_default=True, help="Where to write the figures.")
@click.option("--validate-only", is_flag=True, help="Only the model validation, not the robot-s-curve run.")
@click.option("--backend", type=click.Choice(["c", "python"]), default="c", show_default=True,
              help="GPC loop of the robot-s-curve run: compiled C or the numpy reference.")
@user_errors
def demo_cmd(out: pathlib.Path, validate_only: bool, backend: str) -> None:
    """Validate every shipped robot, then run robot-s-curve (paper 001) on platform-4rrr.

    First part: generate, compile and validate every shipped robot and print the validation table.
    Second part: PID vs GPC (mechanical) vs GPC (global model with drives) on the S-curve; the
    table of figures of merit and the paths of the figures (in OUT/robot-s-curve/).
    """

    from controllers.engine.output import usable_folder
    from modelgen.description import shipped_robots
    from modelgen.validation import format_table, validate

    usable_folder(out)
    results = []
    for name in shipped_robots():
        click.echo(f"validating {name}: generate C, compile, compare against the references ...", err=True)
        results.append(validate(name))
    click.echo("")
    for line in format_table(results):
        click.echo(line)
    out.mkdir(parents=True, exist_ok=True)
    from controllers.engine.output import write_json

    write_json(out / "validation.json", results, strict=False)
    click.echo(f"\nwrote {out / 'validation.json'}")
    if validate_only:
        return
    from controllers.experiments import robot

    click.echo("")
    robot.reproduce("robot-s-curve", out / "robot-s-curve", backend=backend, echo=click.echo, progress=_progress)


# ---------------------------------------------------------------------------------------------
# benchmarks
# ---------------------------------------------------------------------------------------------


@main.group("bench")
def bench() -> None:
    """Benchmarks: print figures and ratios against the stated targets."""


@bench.command("model")
@click.argument("robots", nargs=-1, metavar="[ROBOT...]")
@click.option("--json", "json_file", type=click.Path(), default=None,
              help="Also write the figures to this JSON file.")
@user_errors
def bench_model_cmd(robots: tuple[str, ...], json_file: str | None) -> None:
    """Build, generation and compile times, and per-call times of the model in C and via CasADi."""
    from controllers.bench import model as benchmark

    if json_file:
        from controllers.engine.output import usable_file

        usable_file(json_file)  # before minutes of timing, not after
    results = benchmark.run(list(robots) or None, progress=lambda msg: click.echo(msg, err=True))
    for line in benchmark.report(results):
        click.echo(line)
    if json_file:

        from controllers.engine.output import write_json

        write_json(json_file, benchmark.as_json(results), strict=False)
        click.echo(f"wrote {json_file}")


@bench.command("controller")
@click.option("--backend", default="python", show_default=True,
              help="Implementation to time: 'python' (the numpy reference) or 'c' (the compiled loop).")
@click.option("--json", "json_file", type=click.Path(), default=None,
              help="Also write the figures to this JSON file.")
@click.option("--quick", is_flag=True, help="Few repetitions (a smoke run; the medians are noisy).")
@click.option("--robot/--no-robot", default=True, show_default=True,
              help="Also run robot-s-curve and report the control-loop time per sample against Ts.")
@click.option("--rows", type=click.Choice(["all", "unconstrained", "constrained", "horizons", "stress"]),
              default="all", show_default=True,
              help="Backend c: which rows to time (constrained: platform-4rrr with bounds, DAQP and OSQP, then the "
                   "measured worst case over them and the shipped constrained scenarios; horizons: "
                   "platform-4rrr at N up to 200 per solver, with acados; stress: a 5 mm step at home that "
                   "binds tens of bounds, N up to 100, against acados and DAQP).")
@click.option("--acados/--no-acados", default=True, show_default=True,
              help="Backend c, horizons and stress: also time acados (installed on first use into its own "
                   "environment under the build folder, about 100 MB).")
@click.option("--horizons", "horizons", default=None, metavar="N,N,...",
              help="Backend c, horizons: these prediction horizons instead of 10, 20, 40, 100, 200.")
@user_errors
def bench_controller_cmd(backend: str, json_file: str | None, quick: bool, robot: bool, rows: str,
                         acados: bool, horizons: str | None) -> None:
    """Median time of GPC solve + observer step and of the Kalman steady state, with reference ratios.

    With --robot (the default) the robot-s-curve run of paper 001 follows: the control step's time
    per sample as a fraction of the 1 ms sampling period, and the simulated run's wall time.
    """
    if backend not in ("python", "c"):
        raise click.BadParameter(f"expected 'python' or 'c', got {backend!r}", param_hint="--backend")
    if json_file:
        from controllers.engine.output import usable_file

        usable_file(json_file)  # before minutes of timing, not after
    from controllers.bench import commands

    try:
        chosen = commands.parse_horizons(horizons)
    except commands.HorizonsOptionError as exc:
        raise click.BadParameter(str(exc), param_hint="--horizons") from None
    if chosen is not None and (backend != "c" or rows not in ("all", "horizons")):
        raise click.BadParameter("only with --backend c and --rows horizons or all", param_hint="--horizons")
    if backend == "c":
        commands.bench_controller_c(json_file, quick, rows, acados, chosen, echo=click.echo, progress=_progress)
    else:
        commands.bench_controller_python(json_file, quick, echo=click.echo)
    if robot:
        commands.bench_robot_loop(backend, echo=click.echo, progress=_progress)


@bench.command("export")
@click.option("--json", "json_file", type=click.Path(), default=None,
              help="Also write the figures to this JSON file.")
@click.option("--quick", is_flag=True, help="A shorter run and one timing run (a smoke run; the times are noisy).")
@user_errors
def bench_export_cmd(json_file: str | None, quick: bool) -> None:
    """Host step times, ARM code and data sizes, static RAM and deviations of the exported controller.

    platform-4rrr, global model, N = 10, Nu = 5, in double and single precision; then
    robot-s-curve-limits's constrained GPC in single precision, its controller memory and its
    Cortex-M4F firmware's RAM. Needs the ARM toolchains and qemu-arm (docs/embedded.md).
    """
    from controllers.bench.export_folder import format_export_bench, run_export_bench

    if json_file:
        from controllers.engine.output import usable_file

        usable_file(json_file)  # before minutes of building, not after
    result = run_export_bench(quick=quick, progress=lambda msg: click.echo(msg, err=True))
    click.echo(format_export_bench(result))
    if json_file:
        from controllers.engine.output import write_json

        write_json(json_file, result, strict=False)
        click.echo(f"wrote {json_file}")


if __name__ == "__main__":  # pragma: no cover
    main()
