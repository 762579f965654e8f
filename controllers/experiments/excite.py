"""``gpcgen excite``: the excitation trajectory run in closed loop on a plant file, and the log identification reads.

The run is the robot scenario kind's (:mod:`controllers.experiments.robot`), on the settings of
``scenarios/robot-s-curve.toml`` with four things replaced: the controllers' robot (``ROBOT``), the
plant (``PLANT``), the trajectory (the excitation of :mod:`controllers.robot.excitation`, designed
on ``ROBOT``) and the duration. The controller is the scenario's global GPC ``[gpc.global]`` on
``ROBOT``'s model (compensated voltages plus the back-EMF of the estimated state), with its Kalman
design; the plant is ``PLANT``'s generated ``plant_step_drives`` (terminal voltages, its drives'
friction with its sign). Nothing of the plant is known to the controller.

The log (:data:`LOG_COLUMNS` describes each), one row per sample ``k`` at ``t = k Ts``:

* ``t`` (s);
* the measured platform pose ``x``, ``y`` (m) and, for a rigid platform, ``phi`` (rad): the plant's
  pose plus the measurement noise;
* ``x_ref``, ``y_ref`` (and ``phi_ref``): the commanded pose, the excitation trajectory at ``t``
  (identification's instruments, :mod:`controllers.robot.identification`);
* ``th<k>p`` (rad) per driven arm ``k``: its driven joint's angle as the encoder reads it (the plant's
  inverse kinematics of its true pose, plus the encoder noise);
* ``v<k>`` (V): the terminal voltage applied over ``[t, t + Ts)``;
* ``i<k>`` (A): the drive's current at ``t`` (the plant's motor torque over its torque constant),
  plus the current sensor's noise.

Noise (``--noise``): ``none``, or ``default``: the scenario's (10 um on the platform position, 0.1
mrad on phi and on the encoders) and :data:`CURRENT_STD` on the currents, all from
``numpy.random.default_rng(seed)`` (the pose and encoder tables as the robot scenarios draw them,
then the current table). A JSON beside the log (same name, ``.json``) holds the run's settings and
the excitation's coefficients and condition number.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.experiments.robot_scenario import load_robot_scenario, prepare
from modelgen.errors import GpcgenError

__all__ = ["ExciteError", "NOISES", "CURRENT_STD", "SCENARIO", "ExciteRun", "excite", "log_columns", "write_log"]

#: The ``--noise`` choices.
NOISES = ("none", "default")
#: Standard deviation (A) of the current sensor's noise with ``--noise default``: a 12-bit converter
#: over +-4 A reads 2 mA per count.
CURRENT_STD = 2e-3
#: The scenario whose GPC, Kalman design, sampling period and noise the excitation runs with.
SCENARIO = "robot-s-curve"
#: The GPC of :data:`SCENARIO` that runs.
CONTROLLER = "global"


class ExciteError(GpcgenError, ValueError):
    """An excitation that cannot run: a bad option or robot file (the message names it)."""


@dataclass(frozen=True)
class ExciteRun:
    """One excitation run.

    Attributes
    ----------
    t : numpy.ndarray
        (n,) s.
    pose, joints, voltage, current : numpy.ndarray
        The logged (measured) signals: (n, i) m and rad, (n, m) rad, (n, m) V, (n, m) A.
    X : numpy.ndarray
        (n, 2 i + m): the plant's true state ``[x; x'; M_k]`` at each sample (never logged).
    design : controllers.robot.excitation.ExcitationDesign
    settings : dict
        What the JSON beside the log holds.
    """

    t: np.ndarray
    pose: np.ndarray
    joints: np.ndarray
    voltage: np.ndarray
    current: np.ndarray
    X: np.ndarray
    design: object
    settings: dict
    plant: object


def excite(robot: str, plant: str, duration: float, noise: str = "default", seed: int | None = None,
           backend: str = "c", progress=None, design=None) -> ExciteRun:
    """Design the excitation on ``robot`` and run it in closed loop on ``plant`` (module docstring).

    Parameters
    ----------
    robot, plant : str
        Shipped robot names or robot files.
    duration : float
        Seconds (at least one sample).
    noise : {"none", "default"}
    seed : int, optional
        Seed of the noise (default: the scenario's).
    backend : {"c", "python"}
        The GPC: the compiled loop in the C harness, or the numpy reference.
    progress : callable of str, optional
    design : ExcitationDesign, optional
        A trajectory already designed on ``robot`` (default: :func:`controllers.robot.excitation.design_excitation`).

    Raises
    ------
    ExciteError
        A bad option, a robot file that does not load, no excitation that fits the robot.
    controllers.experiments.robot_scenario.RobotExperimentError
        A plant that does not load or match the robot, a trajectory it cannot follow, a run that fails.
    """
    import modelgen
    from controllers.experiments.robot import run_controller
    from controllers.robot.excitation import design_excitation
    from controllers.robot.trajectory import TrajectoryError
    from modelgen.description import RobotFileError

    sc = load_robot_scenario(SCENARIO)
    if noise not in NOISES:
        raise ExciteError(f"--noise: expected one of {', '.join(NOISES)}, got {noise!r}")
    if not (isinstance(duration, (int, float)) and np.isfinite(duration) and duration >= sc.Ts):
        raise ExciteError(f"--duration: expected at least one sample ({sc.Ts:g} s), got {duration!r}")
    seed = sc.seed if seed is None else int(seed)
    try:
        model = modelgen.load(robot)
    except RobotFileError as exc:
        raise ExciteError(str(exc)) from None
    if design is None:
        if progress is not None:
            progress(f"excitation: designing the trajectory on {model.name} ...")
        try:
            design = design_excitation(model, progress=progress)
        except TrajectoryError as exc:
            raise ExciteError(f"excitation: {exc}") from None
    quiet = noise == "none"
    run_sc = dataclasses.replace(sc, name="excite", title=f"excitation of {model.name}", robot=str(robot),
                                 plant=str(plant), trajectory=design.trajectory, duration=float(duration),
                                 pose_std=(0.0, 0.0, 0.0) if quiet else sc.pose_std,
                                 joint_std=0.0 if quiet else sc.joint_std, seed=seed,
                                 gpc={CONTROLLER: sc.gpc[CONTROLLER]})
    prep = prepare(run_sc)
    run, _, _ = run_controller(prep, f"gpc-{CONTROLLER}", backend, progress)
    pm = prep.plant
    i, m = pm.dof, pm.n_drives
    X = np.asarray(run.X, dtype=float)
    idx = list(pm.description.driven_joint_indices)
    joints = np.array([np.asarray(pm.inverse_kinematics(x)).ravel()[idx] for x in X[:, :i]]) + prep.joint_noise
    kt = np.array([j.drive.torque_constant for j in pm.description.driven_joints])
    rng = np.random.default_rng(seed)
    rng.standard_normal((run_sc.samples, i + m))             # the pose and encoder tables prepare() drew
    current = X[:, 2 * i:] / kt + (0.0 if quiet else CURRENT_STD) * rng.standard_normal((run_sc.samples, m))
    settings = {"robot": model.name, "plant": pm.name, "scenario": SCENARIO, "controller": f"gpc-{CONTROLLER}",
                "backend": backend, "Ts": sc.Ts, "duration": float(duration), "samples": run_sc.samples,
                "noise": noise, "seed": seed,
                "noise_std": {"pose": list(run_sc.pose_std[:i]), "joints": run_sc.joint_std,
                              "current": 0.0 if quiet else CURRENT_STD},
                "excitation": {**design.trajectory.as_dict(), "condition_number": design.condition,
                               "seed": design.seed, "peaks": design.peaks},
                "columns": log_columns(model)}
    return ExciteRun(t=np.asarray(run.t, dtype=float), pose=np.asarray(run.Y, dtype=float), joints=joints,
                     voltage=np.asarray(run.U, dtype=float), current=current, X=X, design=design,
                     settings=settings, plant=pm)


def log_columns(model) -> dict:
    """Column name -> what it holds (unit), in the log's order (module docstring)."""
    out = {"t": "time (s)"}
    for name, unit in zip(model.coordinates["x"], ("m", "m", "rad")):
        out[name] = f"measured platform {name} ({unit})"
    for name, unit in zip(model.coordinates["x"], ("m", "m", "rad")):
        out[f"{name}_ref"] = f"commanded platform {name}: the excitation trajectory ({unit})"
    arms = [j.arm + 1 for j in model.description.driven_joints]
    for kind, text in (("th{}p", "measured angle of arm {}'s driven joint (rad)"),
                       ("v{}", "terminal voltage of arm {}'s drive, applied over [t, t + Ts) (V)"),
                       ("i{}", "measured current of arm {}'s drive (A)")):
        for k in arms:
            out[kind.format(k)] = text.format(k)
    return out


def write_log(run: ExciteRun, path: str | Path) -> tuple[Path, Path]:
    """Write the log (CSV) and the JSON beside it (``path`` with ``.json``); returns both paths."""
    from controllers.engine.output import write_csv, write_json

    path = Path(path)
    reference = np.asarray(run.design.trajectory.evaluate(run.t)[0], dtype=float).reshape(run.t.size, -1)
    table = np.hstack([run.t[:, None], run.pose, reference, run.joints, run.voltage, run.current])
    csv = write_csv(path, list(run.settings["columns"]), table)
    side = write_json(path.with_suffix(".json"), run.settings, strict=False)
    return csv, side
