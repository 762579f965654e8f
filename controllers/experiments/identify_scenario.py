"""The identification scenario kind (``kind = "identify"``): excite a robot scenario's plant, identify, compare.

``gpcgen reproduce robot-identify`` reads ``scenarios/robot-identify.toml``::

    kind = "identify"
    [scenario]  name, title, base (a robot scenario: a shipped name or a file), duration (s of excitation),
                seed (of the excitation's noise)
    [friction]  joint_viscous_friction (Nm s/rad), joint_coulomb_friction (Nm): added to every drive of the
                base scenario's plant, stated in the file before the run

and runs, on the base scenario's plant with that friction (written as ``plant.toml`` in the output):

1. ``gpcgen excite`` (:mod:`controllers.experiments.excite`) with the base scenario's robot as the model of
   the nominal GPC, the default noise and the seed, for ``duration`` seconds (``excite.csv``);
2. ``gpcgen identify`` of the base scenario's robot from that log (``identified.toml``, ``identified.json``);
3. the base scenario's global GPC ``gpc-global`` on the S-curve twice, on the same plant and noise: on the
   nominal model (the base scenario's robot) and on the identified model (``nominal/``, ``identified/``).

The table and ``summary.json`` give each base parameter's identified value, its deviation and its
error against the plant's (the plant file's ``theta`` through the model's combinations ``K``: the plant's
links are 1 mm longer than the model's, so even exact data would not give these values exactly), and
the tracking error and currents of both GPCs. No setting is chosen by the outcome: the friction, the
duration and the seed are the file's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.tomltable import ScenarioError, TomlTable

__all__ = ["KIND", "IdentifyScenario", "parse_identify_scenario", "reproduce"]

KIND = "identify"


class IdentifyScenarioError(ScenarioError):
    """An identification scenario that cannot be run (names the file, the key and the reason)."""


@dataclass(frozen=True)
class IdentifyScenario:
    file: str
    name: str
    title: str
    base: str
    duration: float
    seed: int
    viscous: float
    coulomb: float


def parse_identify_scenario(data: dict, file="<scenario>") -> IdentifyScenario:
    """Validate an identification scenario (TOML data); unknown keys are errors."""
    from controllers.experiments.scenario_file import SCENARIO_DIR, check_kind, read_name, shipped_scenarios

    file = str(file)
    top = TomlTable(file, "", data, error=IdentifyScenarioError)
    check_kind(top, KIND)
    sc = top.table("scenario")
    name, title = read_name(sc), sc.string("title")
    base = sc.string("base")
    if base not in shipped_scenarios():
        path = Path(base) if Path(base).is_absolute() else (Path(file).parent if file != "<scenario>"
                                                            else SCENARIO_DIR) / base
        try:
            found = path.is_file()
        except (OSError, ValueError):          # a name the file system cannot take (a NUL, too long)
            found = False
        if not found:
            raise sc.error("base", f"expected a shipped robot scenario or a file, got {base!r}")
        base = str(path)
    duration = sc.number("duration", positive=True)
    seed = sc.integer("seed", minimum=0)
    sc.done()
    fr = top.table("friction")
    viscous = fr.number("joint_viscous_friction", nonnegative=True)
    coulomb = fr.number("joint_coulomb_friction", nonnegative=True)
    fr.done()
    top.done()
    return IdentifyScenario(file=file, name=name, title=title, base=base, duration=duration, seed=seed,
                            viscous=viscous, coulomb=coulomb)


def _plant_with_friction(spec: IdentifyScenario, plant: str):
    from modelgen.description import load_description

    desc = load_description(plant)
    drives = {k: dataclasses.replace(d, joint_viscous_friction=d.joint_viscous_friction + spec.viscous,
                                     joint_coulomb_friction=d.joint_coulomb_friction + spec.coulomb)
              for k, d in desc.drives.items()}
    arms = tuple(a if a.drive is None else dataclasses.replace(a, drive=drives[a.drive.name]) for a in desc.arms)
    return dataclasses.replace(desc, name=f"{desc.name}-friction", arms=arms, drives=drives,
                               summary=f"{desc.summary}; drive friction {spec.viscous:g} Nm s/rad and "
                                       f"{spec.coulomb:g} Nm at each driven joint")


def _tracking(sc, robot: str, plant: str, out: Path, backend: str, progress) -> dict:
    from controllers.experiments.robot import run_experiment

    run_sc = dataclasses.replace(sc, robot=robot, plant=plant, gpc={"global": sc.gpc["global"]})
    result = run_experiment(run_sc, out, backend=backend, figures=False, progress=progress,
                            controllers=("gpc-global",))
    m = result.runs["gpc-global"].metrics
    current = result.runs["gpc-global"].signals["current"]
    return {"rms_error_m": m["rms_error_m"], "peak_error_m": m["peak_error_m"],
            "peak_orientation_error_rad": m["peak_orientation_error_rad"], "peak_current_A": m["peak_current_A"],
            "rms_current_A": float(np.sqrt(np.mean(current ** 2))), "copper_loss_J": m["copper_loss_J"]}


def reproduce(spec: IdentifyScenario, out=None, backend: str = "c", echo=print, progress=None) -> dict:
    """Run the scenario (module docstring), write its files and print its table; returns the summary."""
    from controllers.engine.output import write_json, write_text
    from controllers.experiments.excite import excite, write_log
    from controllers.experiments.identify import identify_log
    from controllers.experiments.robot_scenario import load_robot_scenario
    from modelgen.regressor import parameter_values
    from modelgen.robot_writer import robot_file_text

    out = Path(out) if out is not None else Path("out") / spec.name
    out.mkdir(parents=True, exist_ok=True)
    sc = load_robot_scenario(spec.base)
    plant_desc = _plant_with_friction(spec, sc.plant)
    plant_file = write_text(out / "plant.toml", robot_file_text(plant_desc, [
        f"The plant of {spec.name}: {sc.plant} with the stated drive friction added."]))
    if progress is not None:
        progress(f"{spec.name}: exciting {plant_desc.name} for {spec.duration:g} s ...")
    run = excite(sc.robot, str(plant_file), spec.duration, noise="default", seed=spec.seed, backend=backend,
                 progress=progress)
    log, _ = write_log(run, out / "excite.csv")
    ident = identify_log(sc.robot, log, out / "identified.toml")
    truth = ident.base.K @ parameter_values(plant_desc)
    est = ident.estimate
    runs = {label: _tracking(sc, robot, str(plant_file), out / label, backend, progress)
            for label, robot in (("nominal", sc.robot), ("identified", str(out / "identified.toml")))}
    summary = {"scenario": spec.name, "title": spec.title, "base": Path(spec.base).stem, "plant": plant_desc.name,
               "friction": {"joint_viscous_friction": spec.viscous, "joint_coulomb_friction": spec.coulomb},
               "excitation": {"duration_s": spec.duration, "seed": spec.seed,
                              "condition_number": run.design.condition},
               "identification": {"estimator": est.estimator, "samples": est.samples,
                                  "relative_residual": est.relative_residual,
                                  "condition_number": est.condition,
                                  "consistency_active": ident.summary["consistency_active"],
                                  "clipped_to_zero": ident.summary["clipped_to_zero"]},
               "base_parameters": [{"name": n, "plant": float(t), "identified": float(v), "std": float(s),
                                    "error": float(v - t), "error_over_std": float((v - t) / s)}
                                   for n, t, v, s in zip(est.names, truth, est.values, est.std)],
               "gpc_global": runs}
    write_json(out / "summary.json", summary, strict=False)
    echo(f"{spec.title}")
    echo(f"plant {plant_desc.name}: friction {spec.viscous:g} Nm s/rad, {spec.coulomb:g} Nm per driven joint; "
         f"excitation {spec.duration:g} s (condition number {run.design.condition:.4g}), seed {spec.seed}")
    echo(f"  {'base parameter':<16} {'plant':>12} {'identified':>12} {'std':>10} {'error/std':>9}")
    for b in summary["base_parameters"]:
        echo(f"  {b['name']:<16} {b['plant']:>12.5g} {b['identified']:>12.5g} {b['std']:>10.2g} "
             f"{b['error_over_std']:>9.2f}")
    echo(f"  {'gpc-global on':<16} {'rms error':>12} {'peak error':>12} {'rms current':>12} {'peak current':>12}")
    for label, m in runs.items():
        echo(f"  {label + ' model':<16} {1e3 * m['rms_error_m']:>10.4g}mm {1e3 * m['peak_error_m']:>10.4g}mm "
             f"{m['rms_current_A']:>11.4g}A {m['peak_current_A']:>11.4g}A")
    echo(f"wrote plant.toml, excite.csv, identified.toml, nominal/, identified/ and summary.json to {out}")
    return summary
