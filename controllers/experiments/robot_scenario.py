"""Robot scenario files (``kind = "robot"``): the paper-001 experiment's settings, checked before any run.

A robot scenario moves a robot's platform along an S-shaped path (:class:`controllers.robot.trajectory.SCurve`)
under three controllers (:mod:`controllers.experiments.robot`). The file (every key checked; the
format with an example: ``docs/scenarios.md``)::

    kind = "robot"
    [scenario]   name, title, Ts, duration, robot, plant, notes
    [trajectory] kind = "s-curve", center, half_width, amplitude, phi (3 DOF only), t_start, duration
    [noise]      pose_std = [x, y, phi], joint_std, seed
    [pid]        w0, n_filter
    [kalman]     state_noise = [position, velocity], input_noise = [Fx, Fy, Mphi], measurement_noise, tol, max_iter,
                 disturbance = "input" (default: the random walk on u(k-1)) or "force" (global GPCs: a
                 generalised-force state, controllers.loop.force_model)
    [gpc.<name>] ...  N, Nu, N0, Qy = [x, y, phi], lambda, observer, kalman_sweeps,
                      model = "mechanical" | "global" (default: <name> when it is one of them),
                      clip = "max_voltage" (optional, global model),
                      solver = "condensed" | "riccati" | "auto" (optional, default "condensed")
    [gpc.<name>.constraints]  u_min, u_max, du_min, du_max, z = "current", z_min, z_max,
                      soft_weight, max_iter, max_active (optional; controllers.experiments.constraints_table)
    [gpc.<name>.limits]  current, voltage, margin (optional; the drives' physical limits,
                      controllers.experiments.limits_table)

The GPC controllers are the ``[gpc.<name>]`` tables in file order, named ``gpc-<name>`` in the
logs. ``clip = "max_voltage"`` clips the (unconstrained) GPC's output at the drives' voltage
limit before the plant, unknown to the controller (a baseline). In ``constraints`` a bound is a
number (inf / -inf: none), one per drive, or a name of the controllers' robot file's drive data:
``"max_voltage"`` / ``"-max_voltage"`` (global model: the compensated voltage ``u_r``),
``"max_torque"`` / ``"-max_torque"`` (mechanical model: ``ratio eta k_t max_current`` per drive);
``z = "current"`` (global model) bounds the drive currents ``M_k / k_t`` softly, with
``"max_current"`` / ``"-max_current"`` as names for ``z_min``, ``z_max``. The names resolve in
:func:`prepare` (a drive without the value is an error naming the key).

``robot`` and ``plant`` name a shipped robot or a robot file, relative to the scenario file's
folder. Per-coordinate lists give ``x, y, phi``; a robot with a point platform (2 DOF) uses the
first two entries.

:func:`fit_trajectory` re-centres the path at another robot's home pose and scales it to that
robot's workspace (``gpcgen reproduce robot-s-curve --robot FILE``).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.robot.trajectory import SCurve, TrajectoryError
from modelgen.tomltable import REQUIRED, ScenarioError, TomlTable

from controllers.experiments.limits_table import current_selector, drive_limits, read_limits, resolve_limits
from controllers.experiments.scenario_file import (DEFAULT_SOLVER, SCENARIO_DIR, check_horizon, check_kind,
                                                   check_samples, read_c_int, read_name, read_scenario_file,
                                                   read_solver)

__all__ = ["KIND", "MODELS", "RobotExperimentError", "GPCSettings", "drive_limits", "current_selector",
           "resolve_constraints", "resolve_clip", "RobotScenario", "Prepared", "parse_robot_scenario",
           "load_robot_scenario", "prepare", "fit_trajectory", "with_robot", "robot_title", "FIT_MARGIN", "MIN_SCALE"]

#: The scenario kind this module reads.
KIND = "robot"
#: :func:`fit_trajectory` keeps the path inside the workspace when it is enlarged by this factor.
FIT_MARGIN = 1.25
#: :func:`fit_trajectory` refuses a robot on which the path fits only below this fraction of its size.
MIN_SCALE = 1e-3


class RobotExperimentError(ScenarioError):
    """A robot scenario that cannot be run: a bad key, an unreachable trajectory, a failed run."""


@dataclass(frozen=True)
class GPCSettings:
    """One GPC controller entry (``[gpc.<name>]``).

    ``Qy`` (ny,) per-output square-root weights (1/m, 1/m, 1/rad); ``lam`` the square-root input
    weight (``lambda``, on the increments of the incremental algorithm; 1/Nm or 1/V); ``model``
    "mechanical" or "global"; ``clip`` None or "max_voltage"; ``constraints`` None or the table's
    entries as read (``{key: entries}``, names unresolved: :func:`resolve_constraints`); ``limits``
    None or the limits table as read (:func:`controllers.experiments.limits_table.read_limits`); ``solver``
    the loop's GPC solver, "condensed", "riccati" or "auto" (``LoopSettings.solver``).
    """

    N: int
    Nu: int
    N0: int
    Qy: tuple
    lam: float
    observer: str
    kalman_sweeps: int
    model: str = ""
    clip: str | None = None
    constraints: dict | None = None
    solver: str = DEFAULT_SOLVER
    limits: dict | None = None

    @property
    def plain(self) -> bool:
        """Neither clipped nor constrained (the GPC of paper 001)."""
        return self.clip is None and self.constraints is None and self.limits is None


#: The GPC models a ``[gpc.<name>]`` table may name.
MODELS = ("mechanical", "global")
#: Where the Kalman design puts the offset-free disturbance: a random walk on the input part
#: ``u(k-1)`` (the default), or a generalised-force state of the global model.
DISTURBANCES = ("input", "force")
#: Names a constraints entry may take, per model (resolved from the robot file's drives).
BOUND_NAMES = {"global": ("max_voltage", "-max_voltage"), "mechanical": ("max_torque", "-max_torque")}
CURRENT_NAMES = ("max_current", "-max_current")


def _read_gpc_constraints(t: TomlTable, model: str) -> dict:
    """The entries of ``[gpc.<name>.constraints]`` as read (numbers or names, not yet per drive)."""
    from controllers.experiments.constraints_table import read_entries, read_max_active, read_max_iter

    names = BOUND_NAMES[model]
    out = {k: read_entries(t, k, None, names) for k in ("u_min", "u_max", "du_min", "du_max")}
    for k in ("du_min", "du_max"):
        if out[k] is not None and any(isinstance(x, str) for x in np.atleast_1d(np.array(out[k], dtype=object))):
            raise t.error(k, "expected numbers: the drive limits bound the inputs, not their increments")
    z = t.string("z", choices=("current",)) if t.has("z") else None
    if z is not None and model != "global":
        raise t.error("z", f"expected no z for the {model} model: the drive currents are states of the global model")
    out["z"] = z
    for k in ("z_min", "z_max"):
        out[k] = read_entries(t, k, None, CURRENT_NAMES)
        if out[k] is not None and z is None:
            raise t.error(k, 'expected z = "current" with it (the soft-bounded outputs)')
    if z is not None and out["z_min"] is None and out["z_max"] is None:
        raise t.error("z", "expected z_min or z_max with it")
    sw = t.raw("soft_weight", None)
    if sw is not None:
        if z is None:
            raise t.error("soft_weight", 'expected z = "current" with it (it weights the soft bounds)')
        sw = read_entries(t, "soft_weight", None)
        vals = np.atleast_1d(np.array(sw, dtype=float))
        if not np.all(np.isfinite(vals) & (vals > 0)):
            raise t.error("soft_weight", f"expected positive finite weights, got {vals.tolist()}")
    out["soft_weight"] = sw
    out["max_iter"] = read_max_iter(t)
    out["max_active"] = read_max_active(t)
    t.done()
    return out


@dataclass(frozen=True)
class RobotScenario:
    """A parsed robot scenario file (see ``scenarios/robot-s-curve.toml`` for the keys)."""

    file: str
    name: str
    title: str
    Ts: float
    duration: float
    robot: str
    plant: str
    trajectory: SCurve
    pose_std: tuple
    joint_std: float
    seed: int
    pid_w0: float
    pid_n_filter: float
    kalman_state_noise: tuple
    kalman_input_noise: tuple
    kalman_measurement_noise: tuple
    kalman_tol: float
    kalman_max_iter: int
    gpc: dict
    notes: tuple = ()
    kalman_disturbance: str = "input"   # the offset-free disturbance: DISTURBANCES

    @property
    def samples(self) -> int:
        return int(round(self.duration / self.Ts))


def _resolve_robot(table: TomlTable, key: str, base: Path) -> str:
    """A shipped robot name, or a path relative to the scenario file's folder.

    A path to something that is there but is not a regular file (a directory, ``/dev/zero``, a
    FIFO) is refused here, naming the key; a missing file is refused when the robot is loaded.
    """
    from modelgen.description import shipped_robots

    value = table.string(key)
    if value in shipped_robots():
        return value
    path = Path(value)
    if not path.is_absolute():
        path = base / path
    _check_robot_file(path, lambda reason: table.error(key, f"{value}: {reason}"))
    return str(path)


def _check_robot_file(path: Path, error) -> None:
    """Raise ``error(reason)`` when ``path`` exists but is not a regular file (reading it would hang or fail)."""
    from modelgen.tomltable import file_problem

    if os.path.lexists(path):
        problem = file_problem(path)
        if problem is not None:
            raise error(problem)


def parse_robot_scenario(data: dict, file: str | Path = "<scenario>") -> RobotScenario:
    """Validate a robot scenario (TOML data); unknown keys are errors.

    Raises
    ------
    RobotExperimentError
        Naming the file, the key and the reason.
    """
    file = str(file)
    base = Path(file).parent if file != "<scenario>" else SCENARIO_DIR
    try:
        top = TomlTable(file, "", data, error=RobotExperimentError)
        check_kind(top, KIND)
        sc = top.table("scenario")
        name, title = read_name(sc), sc.string("title")
        Ts = sc.number("Ts", positive=True)
        duration = sc.number("duration", positive=True)
        check_samples(sc, "duration", duration / Ts + 1)
        robot = _resolve_robot(sc, "robot", base)
        plant = _resolve_robot(sc, "plant", base)
        notes = sc.raw("notes", [])
        if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
            raise sc.error("notes", "expected a list of strings")
        sc.done()
        tr = top.table("trajectory")
        tr_kind = tr.string("kind", choices=("s-curve",))
        del tr_kind
        center = tr.vector("center", 2, scalar=False)
        try:
            traj = SCurve(center=tuple(center), half_width=tr.number("half_width"),
                          amplitude=tr.number("amplitude"), phi=tr.number("phi", default=None),
                          t_start=tr.number("t_start"), duration=tr.number("duration"))
        except TrajectoryError as exc:
            raise ScenarioError(file, "trajectory", str(exc)) from None
        tr.done()
        if traj.t_end > duration:
            raise ScenarioError(file, "trajectory.duration",
                                f"expected the motion to end by scenario.duration = {duration:g} s, "
                                f"got t_start + duration = {traj.t_end:g} s")
        nz = top.table("noise")
        pose_std = tuple(nz.vector("pose_std", 3, nonnegative=True))
        joint_std = nz.number("joint_std", nonnegative=True)
        seed = nz.integer("seed", minimum=0)
        nz.done()
        pid = top.table("pid")
        w0 = pid.number("w0", positive=True)
        n_filter = pid.number("n_filter", positive=True)
        pid.done()
        ka = top.table("kalman")
        k_state = tuple(ka.vector("state_noise", 2, nonnegative=True))
        k_input = tuple(ka.vector("input_noise", 3, nonnegative=True))
        k_meas = tuple(ka.vector("measurement_noise", 3))
        if not all(v > 0 for v in k_meas):
            raise ka.error("measurement_noise", f"expected positive standard deviations, got {list(k_meas)}")
        k_tol = ka.number("tol", positive=True)
        k_max_iter = read_c_int(ka, "max_iter", "iterations", default=REQUIRED)
        k_dist = ka.string("disturbance", default="input", choices=DISTURBANCES)
        ka.done()
        gt = top.table("gpc")
        gpc = {}
        if not gt.names():
            raise gt.error("", "expected at least one [gpc.<name>] table")
        for gname in gt.names():
            g = gt.table(gname)
            if not isinstance(gname, str) or not gname or not all(ch.isalnum() or ch in "-_" for ch in gname):
                raise gt.error(gname, "expected a name of letters, digits, '-' and '_'")
            N = check_horizon(g, "N", g.integer("N", minimum=1))
            Nu = g.integer("Nu", minimum=1)
            N0 = g.integer("N0", minimum=0)
            if Nu > N:
                raise g.error("Nu", f"expected 1 <= Nu <= N = {N}, got {Nu}")
            if N0 >= N:
                raise g.error("N0", f"expected 0 <= N0 < N = {N}, got {N0}")
            model = g.string("model", **({"default": gname} if gname in MODELS else {}), choices=MODELS)
            clip = g.string("clip", choices=("max_voltage",)) if g.has("clip") else None
            if clip is not None and model != "global":
                raise g.error("clip", f"expected no clip for the {model} model (its inputs are joint torques)")
            ct = g.table("constraints", default=None)
            cons = None if ct is None else _read_gpc_constraints(ct, model)
            lt = g.table("limits", default=None)
            limits = None if lt is None else read_limits(lt, model)
            if clip is not None and (cons is not None or limits is not None):
                raise g.error("clip", "expected either clip (an unconstrained GPC, clipped) or constraints and "
                                      "limits, not both")
            if limits is not None and cons is not None:
                for k in ("u_min", "u_max", "z"):
                    if cons[k] is not None:
                        raise ct.error(k, "expected no input or current bounds beside a limits table (the "
                                          "limits give them); rate bounds may stay")
            gpc[gname] = GPCSettings(N=N, Nu=Nu, N0=N0, Qy=tuple(g.vector("Qy", 3, nonnegative=True)),
                                     lam=g.number("lambda", positive=True),
                                     observer=g.string("observer", choices=("predictor", "corrector-predictor")),
                                     kalman_sweeps=read_c_int(g, "kalman_sweeps", "updates per sample",
                                                              default=REQUIRED, minimum=0),
                                     model=model, clip=clip, constraints=cons, solver=read_solver(g),
                                     limits=limits)
            g.done()
        gt.done()
        mech = [n for n, s in gpc.items() if s.model == "mechanical"]
        if k_dist == "force" and mech:
            raise ka.error("disturbance", f"expected \"input\" with the mechanical GPC {mech[0]!r}: the force "
                                          "state is the global model's (controllers.loop.force_model)")
        top.done()
    except RobotExperimentError:
        raise
    except ScenarioError as exc:
        raise RobotExperimentError(exc.file, exc.key, exc.reason) from None
    return RobotScenario(file=file, name=name, title=title, Ts=Ts, duration=duration, robot=robot, plant=plant,
                         trajectory=traj, pose_std=pose_std, joint_std=joint_std, seed=seed, pid_w0=w0,
                         pid_n_filter=n_filter, kalman_state_noise=k_state, kalman_input_noise=k_input,
                         kalman_measurement_noise=k_meas, kalman_tol=k_tol, kalman_max_iter=k_max_iter, gpc=gpc,
                         notes=tuple(notes), kalman_disturbance=k_dist)


def load_robot_scenario(name_or_path: str | Path) -> RobotScenario:
    """Read a robot scenario: a shipped name (``robot-s-curve``) or a file path."""
    path, data = read_scenario_file(name_or_path, KIND, error=RobotExperimentError)
    return parse_robot_scenario(data, path)


@dataclass
class Prepared:
    """Models, the sampled reference with preview and the noise tables of a scenario."""

    scenario: RobotScenario
    model: object                 # the controllers' RobotModel
    plant: object                 # the plant's RobotModel
    W: np.ndarray                 # (samples + N_max, i) reference with preview
    pose_noise: np.ndarray        # (samples, i)
    joint_noise: np.ndarray       # (samples, m)
    x_start: np.ndarray           # (i,) start pose
    path_length: float
    constraints: dict = dataclasses.field(default_factory=dict)  # gpc name -> Constraints or None
    limit_notes: dict = dataclasses.field(default_factory=dict)  # gpc name -> the limits' sentences
    stated_limits: dict = dataclasses.field(default_factory=dict)  # gpc name -> {current, voltage} as stated
    clip: dict = dataclasses.field(default_factory=dict)         # gpc name -> (m,) voltage limit or None


def resolve_constraints(sc: RobotScenario, name: str, model):
    """The numeric :class:`~controllers.experiments.constraints_table.Constraints` of ``[gpc.<name>]``
    on the controllers' robot ``model``, the sentences of its limits table and the limits as it
    states them (:func:`controllers.experiments.limits_table.resolve_limits`): ``(None, [], {})``
    without a constraints or a limits table.

    Raises
    ------
    RobotExperimentError
        A name whose value a drive of the robot file lacks, or contradictory bounds, naming the key.
    """
    from controllers.experiments.constraints_table import Constraints, check, resolve

    g = sc.gpc[name]
    if g.constraints is None and g.limits is None:
        return None, [], {}
    m = model.n_drives
    values = drive_limits(model)
    prefix = f"gpc.{name}.constraints."
    nums: dict = {}
    if g.constraints is not None:
        raw = g.constraints
        nums = {k: resolve(sc.file, prefix + k, raw[k], m, values, RobotExperimentError) for k in
                ("u_min", "u_max", "du_min", "du_max", "z_min", "z_max")}
        nums["Cz"] = current_selector(model) if raw["z"] is not None else None
        nums["soft_weight"] = resolve(sc.file, prefix + "soft_weight", raw["soft_weight"], m, {}, RobotExperimentError)
        nums["max_iter"] = raw["max_iter"]
        nums["max_active"] = raw["max_active"]
    notes: list = []
    stated: dict = {}
    if g.limits is not None:
        found, notes, stated = resolve_limits(sc.file, f"gpc.{name}.limits.", g.limits, g.model, model, sc.Ts,
                                      RobotExperimentError)
        nums.update(found)
        if g.constraints is None:
            prefix = f"gpc.{name}.limits."
    c = Constraints(**{k: v for k, v in nums.items() if v is not None})
    nx = 2 * model.dof + (m if g.model == "global" else 0)
    return check(sc.file, prefix, c, m, nx, model.dof, RobotExperimentError), notes, stated


def resolve_clip(sc: RobotScenario, name: str, model) -> np.ndarray | None:
    """The voltage limits (m,) at which ``[gpc.<name>]`` is clipped (None without ``clip``)."""
    from controllers.experiments.constraints_table import resolve

    if sc.gpc[name].clip is None:
        return None
    return resolve(sc.file, f"gpc.{name}.clip", "max_voltage", model.n_drives, drive_limits(model),
                   RobotExperimentError)


def prepare(sc: RobotScenario) -> Prepared:
    """Load both robots, check the trajectory against both, draw the noise.

    Raises
    ------
    RobotExperimentError
        A robot file that does not load, or a trajectory that leaves the workspace of the model or
        of the plant (with the first bad time), before any simulation.
    """
    import modelgen
    from modelgen.description import RobotFileError

    try:
        model = modelgen.load(sc.robot)
        plant = model if sc.plant == sc.robot else modelgen.load(sc.plant)
    except RobotFileError as exc:
        raise RobotExperimentError(sc.file, "scenario.robot / scenario.plant", str(exc)) from None
    if plant.dof != model.dof or plant.n_drives != model.n_drives:
        raise RobotExperimentError(sc.file, "scenario.plant",
                                   f"expected a plant with {model.dof} DOF and {model.n_drives} drives like "
                                   f"{model.name}, got {plant.dof} and {plant.n_drives}")
    n_pre = max(g.N for g in sc.gpc.values())
    for who, rob in (("robot", model), ("plant", plant)):
        try:
            W = sc.trajectory.check(rob, sc.Ts, sc.samples + 1, n_pre)
        except TrajectoryError as exc:
            raise RobotExperimentError(sc.file, f"trajectory (scenario.{who} {rob.name})", str(exc)) from None
    rng = np.random.default_rng(sc.seed)
    i = model.dof
    pose_noise = rng.standard_normal((sc.samples, i)) * np.array(sc.pose_std[:i])
    joint_noise = rng.standard_normal((sc.samples, model.n_drives)) * sc.joint_std
    resolved = {n: resolve_constraints(sc, n, model) for n in sc.gpc}
    clip = {n: resolve_clip(sc, n, model) for n in sc.gpc}
    return Prepared(scenario=sc, model=model, plant=plant, W=W, pose_noise=pose_noise,
                    joint_noise=joint_noise, x_start=W[0].copy(), path_length=sc.trajectory.path_length(),
                    constraints={n: c for n, (c, _, _) in resolved.items()},
                    limit_notes={n: notes for n, (_, notes, _) in resolved.items() if notes},
                    stated_limits={n: st for n, (_, _, st) in resolved.items() if st}, clip=clip)


def with_robot(sc: RobotScenario, robot: str) -> RobotScenario:
    """The scenario on another robot (model and plant both, no mismatch), the path fitted to it.

    Parameters
    ----------
    sc : RobotScenario
    robot : str
        A shipped robot's name or a robot file.

    Raises
    ------
    RobotExperimentError
        The robot file does not load, or no scaled path fits its workspace (:func:`fit_trajectory`).
    """
    import modelgen
    from modelgen.description import RobotFileError, shipped_robots

    if not (isinstance(robot, str) and robot in shipped_robots()):
        _check_robot_file(Path(robot), lambda reason: RobotExperimentError(sc.file, "--robot", f"{robot}: {reason}"))
    try:
        model = modelgen.load(robot)
    except RobotFileError as exc:
        raise RobotExperimentError(sc.file, "--robot", str(exc)) from None
    traj = fit_trajectory(sc, model)
    return dataclasses.replace(sc, robot=str(robot), plant=str(robot), trajectory=traj,
                               title=robot_title(sc.title, _robot_names(sc), model.name),
                               notes=(*sc.notes, f"run on {model.name}: {fit_note(sc.trajectory, traj)}"))


def _robot_names(sc: RobotScenario) -> tuple[str, ...]:
    """The names a title may call the scenario's own robots by: ``scenario.robot`` and
    ``scenario.plant`` as written (a shipped name) and the robot files' ``name``."""
    from modelgen.description import load_description
    from modelgen.errors import GpcgenError

    names = []
    for given in (sc.robot, sc.plant):
        names.append(Path(given).stem)
        try:
            names.append(load_description(given).name)
        except (GpcgenError, OSError):  # a file that no longer reads: its file name alone
            pass
    return tuple(dict.fromkeys(n for n in names if n))


def robot_title(title: str, names, robot: str) -> str:
    """``title`` on ``robot``: each of ``names`` (the scenario's robots) that it mentions as a whole word
    replaced by ``robot``; a title that mentions none of them gets `` (on <robot>)``.

    The longest names are replaced first, so that ``platform-4rrr-mismatch`` is not read as
    ``platform-4rrr`` followed by ``-mismatch``.
    """
    import re

    out, hit = title, False
    for name in sorted(set(names), key=len, reverse=True):
        pattern = re.compile(rf"(?<![\w-]){re.escape(name)}(?![\w-])")
        out, n = pattern.subn(robot, out)
        hit = hit or n > 0
    return out if hit else f"{title} (on {robot})"


def fit_note(original: SCurve, fitted: SCurve) -> str:
    """One sentence on how :func:`fit_trajectory` placed the path."""
    scale = fitted.half_width / original.half_width
    phi = "" if fitted.phi is None else f", phi {fitted.phi:.6g} rad"
    return (f"S-curve centred at the home pose ({fitted.center[0]:.6g}, {fitted.center[1]:.6g}) m{phi}, "
            f"scaled by {scale:.4g} (half-width {1e3 * fitted.half_width:.4g} mm, amplitude "
            f"{1e3 * fitted.amplitude:.4g} mm)")


def fit_trajectory(sc: RobotScenario, model) -> SCurve:
    """The scenario's S-curve centred at ``model``'s home pose and scaled to its workspace.

    The path keeps its shape, timing and, for a 3-DOF platform, takes the home orientation. Its
    size is the scenario's times the largest factor ``s <= 1`` for which the path enlarged by
    :data:`FIT_MARGIN` still passes :meth:`modelgen.model.RobotModel.check_pose` at every sample
    (bisection on ``s`` to a relative 1e-7), so that the fitted path keeps a margin to the workspace's border and to
    singular poses.

    Raises
    ------
    RobotExperimentError
        Even a path of :data:`MIN_SCALE` times the scenario's size leaves the workspace; the message
        names the first pose that fails and why.
    """
    base = sc.trajectory
    home = np.asarray(model.home, dtype=float)
    phi = float(home[2]) if model.dof == 3 else None

    def scaled(s: float) -> SCurve:
        return SCurve(center=(float(home[0]), float(home[1])), half_width=base.half_width * s,
                      amplitude=base.amplitude * s, phi=phi, t_start=base.t_start, duration=base.duration)

    stride = 5  # the bisection looks at every fifth sample; prepare() checks them all afterwards
    coarse = sc.samples // stride + 2

    def problem(s: float) -> str | None:
        try:
            scaled(s).check(model, stride * sc.Ts, coarse)
        except TrajectoryError as exc:
            return str(exc)
        return None

    if problem(FIT_MARGIN) is None:
        return scaled(1.0)
    reason = problem(FIT_MARGIN * MIN_SCALE)
    if reason is not None:
        raise RobotExperimentError(sc.file, "trajectory", f"no S-curve of at least {MIN_SCALE:g} times the "
                                   f"scenario's size fits {model.name} around its home pose: {reason}")
    lo, hi = MIN_SCALE, 1.0
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        if problem(FIT_MARGIN * mid) is None:
            lo = mid
        else:
            hi = mid
    return scaled(lo)
