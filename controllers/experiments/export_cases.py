"""The scenario kinds' side of ``gpcgen export``: one run of a scenario as an :class:`~controllers.export.case.ExportCase`.

Each kind with a GPC builds the case from exactly what its C backend gives the harness: the LTI
kind from :mod:`controllers.experiments.lti_c` (model, plant, settings, reference, noise and
disturbances of one ``<controller>-<observer>-<case>`` run), the robot kind from
:func:`controllers.experiments.robot.harness_inputs` (one plain or constrained ``gpc-<name>``).
The MAPC kind has no GPC and no export (:mod:`controllers.experiments.registry`).
"""

from __future__ import annotations

from pathlib import Path

from controllers.export.case import ExportCase, RobotColumns, choose

__all__ = ["lti_case", "robot_case", "robot_columns"]


def _settings_entries(entries: dict, settings) -> dict:
    """The harness entries of a case without ``solver``: the folder sets the solver from the settings.

    The harness takes a solver other than the condensed one as an entry; the exported folder
    writes ``settings.gpc_solver`` as ``GPCGEN_CONFIG_SOLVER`` (``controller_config.h``, set as
    ``dims->solver`` in ``controller_config.c``), so the example runs that solver without the entry.
    """
    from controllers.loop.model import LOOP_SOLVERS

    if "solver" not in entries:
        return entries
    given = LOOP_SOLVERS[int(round(float(entries["solver"].ravel()[0])))]
    if given != settings.solver:  # the entry is written from these settings; anything else is a bug
        raise AssertionError(f"harness solver entry {given!r} is not the settings' {settings.solver!r}")
    return {k: v for k, v in entries.items() if k != "solver"}


def lti_case(spec, controller: str | None, build_dir: Path) -> ExportCase:
    """One run of an LTI scenario, named ``<controller>-<observer>-<case>`` as in its summary.

    Parameters
    ----------
    spec : controllers.experiments.lti_scenario.Scenario
    controller : str or None
        The run's name; may be None when the scenario has one run only.
    build_dir : Path
        Where the model's and the plant's C are generated.
    """
    from controllers.experiments.lti import build_controller
    from controllers.experiments.lti_c import scenario_case_config, scenario_model, scenario_plant, scenario_settings

    runs = {f"{c.name}-{o}-{case.name}": (c, o, case) for c, o, case in spec.runs()}
    name = choose(spec.file, list(runs), controller, {n: None for n in runs})
    settings, observer, case = runs[name]
    build_controller(spec, settings)          # the scenario's refusals (rank, Kalman convergence) first
    model = scenario_model(spec, build_dir)
    plant, _, plant_C = scenario_plant(spec, build_dir)
    loop = scenario_settings(spec, model, settings, observer)
    entries = _settings_entries(scenario_case_config(spec, model, loop, case, plant_C), loop)
    about = (f"{settings.algorithm} GPC '{settings.name}' with the {observer} observer, disturbance case "
             f"'{case.name}'")
    return ExportCase(scenario=spec.name, file=str(spec.file), kind="lti", name=name, model=model, settings=loop,
                      plant=plant, entries=entries, about=about)


def _example_function(f, name: str):
    """The CasADi Function ``f`` under the name ``name``: the same expression graph, so that the
    example's copy of a plant function cannot clash with a model function of the loop (the
    mechanical model's ``<robot>_input_map`` is one) when plant and model are the same robot."""
    import casadi as ca

    return ca.Function(name, f.sx_in(), f.call(f.sx_in()), f.name_in(), f.name_out(), {"cse": True})


def robot_columns(prep, gname: str) -> RobotColumns:
    """What the example needs to write the simulate log of ``[gpc.<gname>]``: the plant's input map
    (and null space for the mechanical plant) and its drive constants
    (:func:`controllers.experiments.robot_report.run_metrics` computes the same signals)."""
    from controllers.experiments.robot_report import drive_arrays

    plant = prep.plant
    g = prep.scenario.gpc[gname]
    drive_plant = g.model == "global"
    d = drive_arrays(plant)
    return RobotColumns(
        drive_plant=drive_plant, input_map=_example_function(plant.input_map, f"{plant.prefix}_plant_input_map"),
        null_space=None if drive_plant else _example_function(plant.null_space, f"{plant.prefix}_plant_null_space"),
        driven=tuple(int(j) for j in plant.description.driven_joint_indices), gear=d["N"], kt=d["kt"],
        ke_ratio=d["ke_ratio"], resistance=d["R"], record=not g.plain)


def robot_case(spec, controller: str | None, build_dir: Path) -> ExportCase:
    """One GPC of a robot scenario, ``gpc-<name>`` as in its summary (the PID has no export).

    A GPC clipped before the plant (``clip``) is not exported: the clip is no part of the loop.
    ``build_dir`` is unused (a robot's C is the checked-in or cached generation).
    """
    from controllers.experiments.robot import harness_inputs
    from controllers.experiments.robot_scenario import prepare

    del build_dir
    names = [f"gpc-{n}" for n in spec.gpc]
    reasons = {f"gpc-{n}": (None if g.clip is None else "its input is clipped outside the controller")
               for n, g in spec.gpc.items()}
    reasons["pid"] = "a PID, not a GPC"
    name = choose(spec.file, ["pid", *names], controller, reasons)
    gname = name.removeprefix("gpc-")
    prep = prepare(spec)
    model, settings, plant, _, entries = harness_inputs(prep, gname)
    entries = _settings_entries(entries, settings)
    g = spec.gpc[gname]
    about = (f"incremental GPC on the {g.model} model of {prep.model.name} ({g.observer} observer), plant "
             f"{prep.plant.name}")
    return ExportCase(scenario=spec.name, file=str(spec.file), kind="robot", name=name, model=model,
                      settings=settings, plant=plant, entries=entries, about=about, robot=robot_columns(prep, gname))
