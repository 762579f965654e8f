"""The C backend of the LTI scenario kind: the scenario's model, plant, noise and runs on the harness.

The harness (:mod:`controllers.engine.harness`) runs the whole loop in C against a generated step
function of the scenario's plant; everything it is given here is what the Python backend uses
(:mod:`controllers.experiments.lti`), so the two backends' logs agree to rounding.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.loop.build import default_build_dir
from controllers.engine.harness import build_harness, first_sample_at, harness_config, log_from_result, lti_plant, run_harness
from controllers.engine.plants import discretise_system
from controllers.engine import simulate as simulate_module
from controllers.engine.simulate import Progress
from controllers.loop.model import LoopSettings, ModelSpec, lti_model

from controllers.experiments.lti_scenario import ScenarioError

__all__ = ["c_name", "ensure_dir", "scenario_model", "scenario_settings", "scenario_reference", "scenario_plant",
           "scenario_noise", "scenario_case_config", "report_run_end", "run_logs_c"]


def ensure_dir(path: Path) -> Path:
    """``path``, created with its parents when missing."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    return path




def c_name(text: str) -> str:
    """A C identifier from a scenario name (``siso-offset`` -> ``siso_offset``)."""
    out = "".join(ch if ch.isalnum() else "_" for ch in text)
    return out if out[:1].isalpha() else f"s_{out}"


def scenario_model(scenario, out_dir: Path) -> ModelSpec:
    """The controllers' model of an LTI scenario as a compiled-loop model (``<name>_model_linearization``)."""
    m = scenario.model
    return lti_model(f"{c_name(scenario.name)}_model", m.A, m.B, m.C, m.form, out_dir)


def scenario_settings(scenario, spec: ModelSpec, settings, observer: str, kalman_sweeps: int = 0) -> LoopSettings:
    """Loop settings of one controller entry of an LTI scenario, the design of :mod:`controllers.experiments.lti`.

    The GPC of ``settings`` (``Qy``, ``Qu = lambda``), the Kalman noise of ``scenario.kalman``
    (``Sq = diag(state_noise[, input_noise])``, ``G = I``, ``Sr = diag(measurement_noise)``), the
    initial factor iterated from ``S = 0`` at create with the scenario's ``tol`` and ``max_iter``
    (the steady state of :func:`controllers.engine.control.kalman_design`), and ``kalman_sweeps`` per
    sample from it (0: keep the gain of that factor, as the Python backend does for a fixed model); the bounds
    of its ``[controller.constraints]`` table when it has one; its ``solver``.
    """
    k = scenario.kalman
    noise = np.concatenate([k.state_noise, k.input_noise]) if settings.incremental else k.state_noise
    c = settings.constraints
    loop = LoopSettings.make(spec, N=settings.N, Nu=settings.Nu, N0=settings.N0, incremental=settings.incremental,
                             Ts=scenario.Ts, observer=observer, Qy=settings.Qy, Qu=settings.lam, Sq=np.diag(noise),
                             Sr=np.diag(k.measurement_noise), kalman_sweeps=kalman_sweeps, kalman_max_iter=k.max_iter,
                             kalman_tol=k.tol, solver=settings.solver, **({} if c is None else c.make_kwargs()))
    return loop if c is None else c.loop_settings(loop)


def scenario_reference(scenario, N: int) -> np.ndarray:
    """Setpoints ``w(k)``, ``k = 0 .. samples + N - 1`` (as :func:`controllers.engine.simulate.simulate` tabulates them)."""
    return np.array([scenario.reference.at(k * scenario.Ts, scenario.Ts) for k in range(scenario.samples + N)])


def scenario_plant(scenario, out_dir: Path):
    """The scenario's plant, discretised as the Python backend does, as a generated step function."""
    p = scenario.plant
    A, B, C = discretise_system(p.system.form, p.system.A, p.system.B, p.system.C, scenario.Ts)
    f, src = lti_plant(f"{c_name(scenario.name)}_plant", A, B, out_dir)
    return f, src, C


def scenario_noise(scenario) -> np.ndarray:
    """The measurement noise :class:`controllers.engine.plants.LTIPlant` draws, sample by sample (samples, ny)."""
    p = scenario.plant
    rng = np.random.default_rng(p.seed)
    ny = p.system.ny
    return np.array([p.measurement_noise * rng.standard_normal(ny) for _ in range(scenario.samples)])


def scenario_case_config(scenario, spec: ModelSpec, loop_settings: LoopSettings, case, plant_C) -> dict:
    """Harness configuration of one run: reference, noise table, disturbances of ``case``."""
    n, Ts = scenario.samples, scenario.Ts
    dist_in = [(first_sample_at(d.time, Ts, n), d.value) for d in case.disturbances if d.at == "input"]
    dist_out = [(first_sample_at(d.time, Ts, n), d.value) for d in case.disturbances if d.at == "output"]
    return harness_config(spec, loop_settings, samples=n, W=scenario_reference(scenario, loop_settings.N),
                          preview=scenario.preview, plant_x0=scenario.plant.x0, plant_C=plant_C,
                          noise=scenario_noise(scenario), dist_input=dist_in, dist_output=dist_out)


def report_run_end(progress, name: str, samples: int, started: float, said: bool = False) -> None:
    """The progress line of an LTI run that has ended: ``<name>: 100 % (<samples>/<samples> samples)``.

    The format is :class:`controllers.engine.simulate.Progress`'s (the robot kind's lines); it is
    given once the scenario's runs have taken its quiet period (``PROGRESS_AFTER_S``, read at the
    call) since ``started``, so that a scenario of many short runs reports as a long run does.
    ``said``: the run has already given that line (a long run of the Python backend).
    """
    if progress is None or said or time.perf_counter() - started < simulate_module.PROGRESS_AFTER_S:
        return
    Progress(progress, name, samples, after=0.0)(samples - 1)


def run_logs_c(scenario, build_dir: Path | None = None, kalman_sweeps: int = 0, progress=None,
               started: float | None = None) -> dict:
    """Every (controller, observer, case) of an LTI scenario on the C harness: ``{run name: SimulationLog}``.

    The plant (the scenario's, discretised by :func:`controllers.engine.plants.discretise_system`),
    its noise (the draws of ``LTIPlant``) and disturbances are those of the Python backend, so the
    logs agree with it to rounding. The C loop repeats the Python Kalman design when it is created.

    ``progress`` (``str -> None``) gets the line of :func:`report_run_end` when each run ends
    (the harness runs a whole run in one call), once the scenario has run for the quiet period
    of :class:`controllers.engine.simulate.Progress` since ``started`` (a ``time.perf_counter()``
    reading; default: the call).

    Raises
    ------
    ScenarioError
        When the harness reports a failed step.
    """
    started = time.perf_counter() if started is None else started
    build = Path(build_dir) if build_dir is not None else default_build_dir()
    spec = scenario_model(scenario, build / "lti")
    plant, plant_src, plant_C = scenario_plant(scenario, build / "lti")
    exe = build_harness(spec, plant, [plant_src], out_dir=build)
    logs = {}
    with tempfile.TemporaryDirectory(prefix=f"{c_name(scenario.name)}-", dir=ensure_dir(build / "runs")) as work:
        for settings, structure, case in scenario.runs():
            loop_settings = scenario_settings(scenario, spec, settings, structure, kalman_sweeps)
            cfg = scenario_case_config(scenario, spec, loop_settings, case, plant_C)
            name = f"{settings.name}-{structure}-{case.name}"
            res = run_harness(exe, cfg, Path(work), name=name)
            if res.returncode != 0:
                raise ScenarioError(scenario.file, f"controller {settings.name!r}",
                                    f"the C loop failed in run {name}: {res.stderr.strip()}")
            logs[name] = log_from_result(res)
            report_run_end(progress, name, scenario.samples, started)
    return logs
