"""The robot scenario kind (paper 001): GPC of the redundant robot with DC drives against decentralised PID.

``gpcgen reproduce robot-s-curve`` reads ``scenarios/robot-s-curve.toml``
(:mod:`controllers.experiments.robot_scenario`) and runs three controllers on the same S-shaped
platform trajectory (:mod:`controllers.robot.trajectory`), the same plant and the same measurement noise:

``pid``
    decentralised PID/PSD per drive (:mod:`controllers.robot.pid`, the paper's "setSISO" baseline) on the
    plant with drives: terminal voltages from the joint-angle errors, joint references from the
    inverse kinematics of the controllers' model.
``gpc-mechanical``
    state-dependent GPC on the mechanical model (paper 001 eqs 10-21, 27, 33-40; Fig 4): joint
    torques to the mechanical plant, ideal drives ("transfer = 1"). The input map ``R^T T`` has
    more columns than rows on a redundant robot, so the input weight ``lambda`` decides how the
    torques are shared.
``gpc-global``
    state-dependent GPC on the global model with the drives (eqs 22-25, 29; Figs 5-6): compensated
    voltages ``u_r`` plus the back-EMF ``u_e`` of the estimated state, to the plant with drives.

Every run goes through the one engine (:func:`controllers.engine.simulate.simulate`): the GPCs are
:class:`controllers.loop.reference.ReferenceLoop` (``--backend python``), or the whole loop runs in the C
harness (:mod:`controllers.engine.harness`, ``--backend c``), which returns the same log. Both are the
incremental algorithm with the square-root Kalman filter on the augmented state, with the noise
design of :mod:`controllers.robot.noise` (a random walk on the generalised force). The PID runs in
Python with either backend.

Plant and measurement
---------------------
The plant is the generated nonlinear model of its own robot file (``plant`` in the scenario):
``plant_step`` (mechanical, RK4) for ``gpc-mechanical``, ``plant_step_drives`` (terminal voltages,
RK4) for the other two. The shipped scenario's plant is
``scenarios/robots/platform-4rrr-mismatch.toml`` (links +1 mm, masses and inertias +10 %). The
GPCs measure the platform pose plus noise (``noise.pose_std``); the PID measures its joint angles
(the plant's own inverse kinematics of the true pose, the encoders) plus noise
(``noise.joint_std``). All noise comes from ``numpy.random.default_rng(noise.seed)``, drawn once
for the run, and is the same table for both backends.

Outputs (``out/<scenario>/``): ``<controller>.csv``, ``summary.json``, ``timing.json`` (control-step
time per sample against ``Ts`` and wall time per run; kept apart so that the summaries of the two
backends compare), ``path.png``, ``error.png``, ``torques.png`` (paper Fig 7) when matplotlib is
available; the figures of merit and the claims: :mod:`controllers.experiments.robot_report`.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from controllers.engine.control import JointPID, LoopController
from controllers.engine.output import figures as run_figures
from controllers.engine.output import inside, write_json
from controllers.engine.plants import RobotPlant, selector_output
from controllers.engine.simulate import StepFailure, simulate
from controllers.loop.force_model import force_state_noise
from controllers.robot.noise import robot_process_noise
from modelgen.codegen import generated_source

from controllers.experiments import robot_report as report
from controllers.experiments.robot_scenario import Prepared, RobotExperimentError, RobotScenario, load_robot_scenario, prepare, with_robot

__all__ = ["BACKENDS", "CONTROLLERS", "loop_settings", "harness_inputs", "run_controller", "run_experiment",
           "reproduce", "reproduce_scenario"]

BACKENDS = ("c", "python")
CONTROLLERS = report.CONTROLLERS


def loop_settings(prep: Prepared, name: str, spec):
    """:class:`controllers.loop.model.LoopSettings` of the GPC ``[gpc.<name>]`` (on its model,
    "mechanical" or "global", with its resolved constraints when it has them, and its ``solver``).

    Noise model of the augmented state ``[X; u(k-1)]``: :func:`controllers.robot.noise.robot_process_noise`
    at the start pose with ``kalman.state_noise`` = (position, velocity) standard deviations, none
    on the drive torques, and the random walk of ``kalman.input_noise`` on the generalised force.

    The augmented global model has an unobservable integrator (a voltage in the null space of
    ``R^T T N``, with the drive torque it causes, moves nothing); rounding couples the observable
    covariance into it, so the covariance factor keeps changing at about 1e-8 relative after its
    observable part has converged. The iteration's stopping rule looks at the filter gain, which
    that integrator does not reach (docs/conventions.md section 8); the scenario's ``kalman.tol``
    (1e-9 in the shipped files) is the gain's relative change at the stop.
    """
    from controllers.loop.model import LoopSettings

    sc = prep.scenario
    g = sc.gpc[name]
    kind = g.model
    cons = prep.constraints.get(name)
    model = prep.model
    i, m = model.dof, model.n_drives
    if sc.kalman_disturbance == "force":  # the random walk on the force states of the model
        G, Sq = force_state_noise(model, sc.kalman_state_noise[0], sc.kalman_state_noise[1],
                                  np.array(sc.kalman_input_noise[:i]))
        if cons is not None and cons.Cz is not None and cons.Cz.shape[1] < spec.nx:  # rows on [x; x'; M_k]
            cons = dataclasses.replace(cons, Cz=np.hstack([cons.Cz, np.zeros((cons.Cz.shape[0], spec.nx - cons.Cz.shape[1]))]))
    else:
        G, Sq = robot_process_noise(model, kind, prep.x_start, sc.kalman_state_noise[0], sc.kalman_state_noise[1],
                                    np.array(sc.kalman_input_noise[:i]))
    x0 = np.zeros(spec.nx + m)
    x0[:i] = prep.x_start
    settings = LoopSettings.make(spec, N=g.N, Nu=g.Nu, N0=g.N0, incremental=True, Ts=sc.Ts, observer=g.observer,
                             Qy=np.diag(g.Qy[:i]), Qu=g.lam, G=G, Sq=Sq,
                             Sr=np.diag(sc.kalman_measurement_noise[:i]), x0=x0, u0=np.zeros(m),
                             kalman_sweeps=g.kalman_sweeps, kalman_tol=sc.kalman_tol,
                             kalman_max_iter=sc.kalman_max_iter, solver=g.solver,
                             **({} if cons is None else cons.make_kwargs()))
    return settings if cons is None else cons.loop_settings(settings)


def _spec(prep: Prepared, kind: str):
    """The loop's model of a ``kind`` GPC: the generated robot model, or with ``kalman.disturbance =
    "force"`` the global model with generalised-force states (:mod:`controllers.loop.force_model`)."""
    from controllers.loop.model import default_generated_dir, robot_model

    if prep.scenario.kalman_disturbance == "force":
        from controllers.loop.force_model import force_disturbance_model

        return force_disturbance_model(prep.model, default_generated_dir() / f"{prep.model.name}-force")
    return robot_model(prep.model, kind, source=generated_source(prep.model))


def _plant_function(robot, kind: str):
    return robot.plant_step if kind == "mechanical" else robot.plant_step_drives


def _plant_x0(prep: Prepared, kind: str) -> np.ndarray:
    i, m = prep.plant.dof, prep.plant.n_drives
    X = np.zeros(2 * i if kind == "mechanical" else 2 * i + m)
    X[:i] = prep.x_start
    return X


def _replay(f, X0, U, Ts) -> np.ndarray:
    """Plant states ``X(0..n-1)`` under the inputs ``U(0..n-2)`` (``X(k+1) = f(X(k), U(k), Ts)``)."""
    X = np.empty((U.shape[0], X0.size))
    X[0] = X0
    for k in range(1, U.shape[0]):
        X[k] = np.array(f(X[k - 1], U[k - 1], Ts)).ravel()
    return X


def _pose_plant(prep: Prepared, kind: str) -> RobotPlant:
    i = prep.plant.dof
    X0 = _plant_x0(prep, kind)
    C = np.zeros((i, X0.size))
    C[:, :i] = np.eye(i)
    return RobotPlant(_plant_function(prep.plant, kind), X0, prep.scenario.Ts, prep.plant.n_drives,
                      selector_output(C), prep.pose_noise)


def _joint_plant(prep: Prepared) -> RobotPlant:
    plant = prep.plant
    idx = list(plant.description.driven_joint_indices)
    i = plant.dof

    def joints(X):
        return np.array(plant.inverse_kinematics(X[:i])).ravel()[idx]

    return RobotPlant(plant.plant_step_drives, _plant_x0(prep, "global"), prep.scenario.Ts, plant.n_drives, joints,
                      prep.joint_noise)


def _gpc_python(prep: Prepared, name: str, progress):
    from controllers.loop.reference import ReferenceLoop

    sc = prep.scenario
    kind = sc.gpc[name].model
    spec = _spec(prep, kind)
    settings = loop_settings(prep, name, spec)
    label = f"gpc-{name} (python)"
    try:
        return simulate(_pose_plant(prep, kind), LoopController(ReferenceLoop(spec, settings), settings), prep.W,
                        sc.samples, preview=True, progress=progress, label=label, timing=True)
    except StepFailure as exc:
        raise RobotExperimentError(sc.file, f"gpc.{name}", f"sample {exc.sample} (t = {exc.sample * sc.Ts:.6g} s): "
                                   f"{exc.cause}") from None


def harness_inputs(prep: Prepared, name: str, precision: str = "double") -> tuple:
    """What the C harness runs for the plain GPC ``[gpc.<name>]``: ``(spec, settings, plant, plant_sources,
    entries)``, the loop's model and settings, the plant Function ``(X, u, Ts) -> X_next`` with its
    generated C, and the harness configuration (:func:`controllers.engine.harness.harness_config`).

    With ``precision="single"`` the settings are those of a single-precision loop
    (:func:`controllers.loop.precision.single_settings`). ``gpcgen export`` writes its folder from the
    same values, so that the exported example and ``gpcgen simulate --backend c`` run the same loop
    on the same data.
    """
    from controllers.engine import harness
    from controllers.loop.precision import single_settings

    sc = prep.scenario
    kind = sc.gpc[name].model
    spec = _spec(prep, kind)
    settings = loop_settings(prep, name, spec)
    if precision == "single":  # a float cannot meet a double Kalman tolerance
        settings = single_settings(settings)
    plant_sources = () if prep.plant is prep.model else (generated_source(prep.plant),)
    f = _plant_function(prep.plant, kind)
    n = sc.samples
    X0 = _plant_x0(prep, kind)
    i = prep.plant.dof
    C = np.zeros((i, X0.size))
    C[:, :i] = np.eye(i)
    entries = harness.harness_config(spec, settings, samples=n, W=prep.W[: n + settings.N], preview=True,
                                     plant_x0=X0, plant_C=C, noise=prep.pose_noise)
    return spec, settings, f, plant_sources, entries


def _gpc_c(prep: Prepared, name: str, progress, work: Path, precision: str = "double"):
    from controllers.engine import harness

    sc = prep.scenario
    spec, _, f, plant_sources, entries = harness_inputs(prep, name, precision)
    _echo(progress, f"gpc-{name} (c, {precision}): compiling the harness ...")
    exe = harness.build_harness(spec, f, plant_sources, precision=precision)
    n = sc.samples
    X0 = entries["plant_x0"].ravel()
    _echo(progress, f"gpc-{name} (c): running {n} samples ...")
    res = harness.run_harness(exe, entries, work, name=f"gpc-{name}", timing=True)
    if res.returncode != 0 or res.table is None or res.table.shape[0] != n:
        raise RobotExperimentError(sc.file, f"gpc.{name}", f"the C harness failed (exit {res.returncode}): "
                                   f"{res.stderr.strip()}")
    U = res.column_block("u")
    return harness.log_from_result(res, x=_replay(f, X0, U, sc.Ts))


class _ClippedPlant:
    """A plant whose input is clipped to ``[-limit, limit]`` before it acts (the controller does not know)."""

    def __init__(self, plant, limit):
        self.plant, self.limit = plant, np.asarray(limit, dtype=float)

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def step(self, u=None):
        return self.plant.step(None if u is None else np.clip(u, -self.limit, self.limit))


class _RecordedLoop:
    """A loop (:class:`controllers.loop.reference.ReferenceLoop` or a compiled ``CLoop``) that keeps, per sample,
    the constrained solver's iterations, active-set size (C only; NaN in numpy), whether a cap (or
    rounding) ended the solve early, its status (``gpcgen_stats.qp_status``: 0 optimal, 1 the
    iteration cap, 2 no feasible step, 3 the working-set cap; numpy's status mapped alike), and the
    model input ``u_r`` (without the output offset)."""

    def __init__(self, loop):
        self.loop = loop
        self.iterations, self.active, self.capped, self.status, self.model_input = [], [], [], [], []

    def __getattr__(self, name):
        return getattr(self.loop, name)

    def reset(self, x0=None, u0=None):
        self.iterations, self.active, self.capped, self.status, self.model_input = [], [], [], [], []
        return self.loop.reset(x0, u0)

    def step(self, y, w):
        u = self.loop.step(y, w)
        if hasattr(self.loop, "stats"):          # the compiled loop
            st = self.loop.stats()
            self.iterations.append(st["qp_iterations"])
            self.active.append(st["qp_active"])
            self.capped.append(st["qp_status"] != 0)
            self.status.append(st["qp_status"])
            self.model_input.append(np.array(self.loop.input))
        else:
            self.iterations.append(self.loop.qp_iterations)
            self.active.append(np.nan)
            self.capped.append(self.loop.qp_status != "optimal")
            self.status.append(_QP_STATUSES.index(self.loop.qp_status))
            self.model_input.append(np.array(self.loop.u))
        return u

    def record(self) -> dict:
        return {"iterations": np.array(self.iterations, dtype=float), "active": np.array(self.active, dtype=float),
                "capped": np.array(self.capped, dtype=bool), "status": np.array(self.status, dtype=int),
                "model_input": np.array(self.model_input)}


#: The numpy solvers' statuses in the order of the compiled loop's ``qp_status`` codes.
_QP_STATUSES = ("optimal", "max_iter", "infeasible", "cap")


def _gpc_engine(prep: Prepared, name: str, backend: str, progress):
    """A clipped or constrained GPC through the engine: the numpy loop or the compiled one (ctypes)
    against the Python plant; returns the log, the loop's record and the applied inputs."""
    from controllers.loop.reference import ReferenceLoop

    sc = prep.scenario
    kind = sc.gpc[name].model
    spec = _spec(prep, kind)
    settings = loop_settings(prep, name, spec)
    if backend == "python":
        loop = ReferenceLoop(spec, settings)
    else:
        from controllers.loop.binding import CLibrary, CLoop
        from controllers.loop.build import build_library

        _echo(progress, f"gpc-{name} (c): compiling the loop ...")
        loop = CLoop(CLibrary(build_library([spec])), spec, settings)
    rec = _RecordedLoop(loop)
    plant = _pose_plant(prep, kind)
    limit = prep.clip.get(name)
    if limit is not None:
        plant = _ClippedPlant(plant, limit)
    try:
        log = simulate(plant, LoopController(rec, settings), prep.W, sc.samples, preview=True, progress=progress,
                       label=f"gpc-{name} ({backend})", timing=True)
    except StepFailure as exc:
        raise RobotExperimentError(sc.file, f"gpc.{name}", f"sample {exc.sample} (t = {exc.sample * sc.Ts:.6g} s): "
                                   f"{exc.cause}") from None
    applied = log.u if limit is None else np.clip(log.u, -limit, limit)
    return log, rec.record(), applied


def _pid(prep: Prepared, progress):
    from controllers.robot.pid import DecentralisedPID, tune_drive_pid

    sc = prep.scenario
    gains = tune_drive_pid(prep.model, sc.pid_w0, n_filter=sc.pid_n_filter)
    controller = JointPID(DecentralisedPID(gains, sc.Ts), prep.model)
    log = simulate(_joint_plant(prep), controller, prep.W, sc.samples, preview=False, progress=progress, label="pid",
                   timing=True)
    return log, gains


def _echo(progress, msg):
    if progress is not None:
        progress(msg)


def run_controller(prep: Prepared, name: str, backend: str, progress=None, work: Path | None = None,
                   precision: str = "double"):
    """One controller's run: ``(ControllerRun, pid_gains or None)``.

    ``precision`` ``"single"`` runs a plain GPC's C harness with the loop in float
    (:func:`controllers.engine.harness.build_harness`; the Kalman tolerance by
    :func:`controllers.loop.precision.single_settings`); the other runs ignore it.
    """
    sc = prep.scenario
    i = prep.plant.dof
    n = sc.samples
    start = time.perf_counter()
    gains = None
    record = None
    if name == "pid":
        log, gains = _pid(prep, progress)
        drives = True
        U = log.u
    else:
        gname = name.removeprefix("gpc-")
        if gname not in sc.gpc:
            raise RobotExperimentError(sc.file, "(controllers)", f"expected pid or gpc-<name> of a [gpc.<name>] "
                                       f"table ({', '.join(sc.gpc)}), got {name!r}")
        if not sc.gpc[gname].plain:
            log, record, U = _gpc_engine(prep, gname, backend, progress)
        elif backend == "python":
            log = _gpc_python(prep, gname, progress)
        elif work is not None:
            log = _gpc_c(prep, gname, progress, work, precision)
        else:                                   # the harness's files go with the folder
            with tempfile.TemporaryDirectory(prefix=f"{sc.name}-") as tmp:
                log = _gpc_c(prep, gname, progress, Path(tmp), precision)
        if record is None:
            U = log.u
        drives = sc.gpc[gname].model == "global"
    wall = time.perf_counter() - start
    W = prep.W[:n]
    # the measured pose: what the GPCs measured; for the PID (which measures its joints) the same
    # pose measurement formed from the true pose and the pose-noise table
    Y = log.x[:, :i] + prep.pose_noise if name == "pid" else log.y
    signals, metrics = report.run_metrics(prep.plant, sc.Ts, W, log.x, U, drives)
    run = report.ControllerRun(name=name, t=log.t, X=log.x, U=U, Y=Y, signals=signals, metrics=metrics,
                               step_times=log.step_time, wall_time=wall, record=record, command=log.u)
    return run, gains, drives


def run_experiment(sc: RobotScenario, out_dir: str | Path | None = None, backend: str = "c",
                   figures: bool = True, progress: Callable[[str], None] | None = None,
                   controllers: tuple | None = None, precision: str = "double") -> report.ExperimentResult:
    """Run the controllers of a robot scenario; write CSV logs, ``summary.json`` and figures.

    Parameters
    ----------
    sc : RobotScenario
    out_dir : path, optional
        Output folder; nothing is kept when None (the C harness then works in a temporary folder,
        removed after each run).
    backend : {"c", "python"}
        The GPC implementation: the compiled loop in the C harness, or the numpy reference.
    figures : bool
        Write the PNG figures (when matplotlib is available).
    progress : callable, optional
        Called with a line of progress about every 10 % of each run that takes a few seconds.
    controllers : tuple of str, optional
        A subset of the scenario's controllers (``pid`` and ``gpc-<name>`` of every ``[gpc.<name>]``
        table; all by default; the paper's claims need all three of ``robot-s-curve``).
    precision : {"double", "single"}
        The C backend's loop for the plain GPCs: double, or float (``-DGPCGEN_SINGLE``).
    """
    if backend not in BACKENDS:
        raise RobotExperimentError(sc.file, "(backend)", f"expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if precision not in ("double", "single") or (precision == "single" and backend != "c"):
        raise RobotExperimentError(sc.file, "(precision)", f"expected 'double', or 'single' with the c backend, "
                                   f"got {precision!r} with {backend!r}")
    names = report.scenario_controllers(sc)
    controllers = names if controllers is None else tuple(controllers)
    unknown = [c for c in controllers if c not in names]
    if unknown or not controllers:
        raise RobotExperimentError(sc.file, "(controllers)", f"expected a subset of {', '.join(names)}, "
                                   f"got {list(controllers)}")
    prep = prepare(sc)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    W = prep.W[: sc.samples]
    runs = {}
    pid_gains = None
    for name in names:
        if name not in controllers:
            continue
        run, gains, drives = run_controller(prep, name, backend, progress, None if out is None else out / "c-harness",
                                            precision)
        pid_gains = gains if gains is not None else pid_gains
        runs[name] = run
        if out is not None:
            run.csv = report.write_run_csv(inside(out, f"{name}.csv"), run, W, drives)
    summary = report.summary(prep, backend, runs, pid_gains)
    result = report.ExperimentResult(scenario=sc, backend=backend, runs=runs, summary=summary, out_dir=out)
    if out is not None:
        write_json(out / "summary.json", summary, strict=False)
        write_json(out / "timing.json", {"backend": backend, "Ts": sc.Ts, "runs": report.timing_summary(result)},
                   strict=False)
        if figures:
            result.figures, result.figure_note = run_figures(lambda plt: report.draw_figures(plt, prep, runs, out))
    return result


def reproduce(name, out: str | Path | None = None, backend: str = "c", echo: Callable[[str], None] = print,
              progress: Callable[[str], None] | None = None, robot: str | None = None) -> report.ExperimentResult:
    """``gpcgen reproduce robot-s-curve [--robot FILE]``: read the scenario, run, write, print."""
    return reproduce_scenario(load_robot_scenario(name), out, backend, echo, progress, robot)


def reproduce_scenario(sc: RobotScenario, out: str | Path | None = None, backend: str = "c",
                       echo: Callable[[str], None] = print, progress: Callable[[str], None] | None = None,
                       robot: str | None = None) -> report.ExperimentResult:
    """Run a robot scenario, write its files and print its table and timing.

    With ``robot`` the scenario runs on that robot (model and plant) with the path fitted to it
    (:func:`controllers.experiments.robot_scenario.with_robot`), and the output folder is named
    after the robot unless ``out`` is given.
    """
    default = Path("out") / sc.name
    if robot is not None:
        sc = with_robot(sc, robot)
        echo(sc.notes[-1])
        default = Path("out") / f"{sc.name}-{Path(str(robot)).stem}"
    out_dir = Path(out) if out is not None else default
    result = run_experiment(sc, out_dir, backend=backend, progress=progress)
    echo(f"{sc.title}  (Ts = {sc.Ts:g} s, {sc.samples} samples, backend {backend})")
    echo(report.format_table(result))
    echo("")
    for line in report.format_timing(result):
        echo(line)
    echo(f"wrote {', '.join(r.csv.name for r in result.runs.values())}, summary.json and timing.json to {out_dir}")
    for f in result.figures:
        echo(f"wrote {f}")
    if result.figure_note:
        echo(result.figure_note)
    return result
