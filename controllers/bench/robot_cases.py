"""Robot cases for the tests and the benchmark: shipped robots in closed loop, on both backends.

A :class:`RobotCase` is a short closed-loop experiment defined in code (not a scenario file): a
shipped robot's nonlinear plant with a payload mismatch, a quintic point-to-point move of the pose,
a constant input disturbance, and the GPC + square-root Kalman design. :func:`robot_setup` builds
what both backends need; :func:`run_robot_c` runs it in the compiled harness and
:func:`run_robot_python` through the engine with the numpy twin of the loop, so that the two can be
compared sample by sample.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

import modelgen.model as mm
from controllers.loop.build import default_build_dir
from controllers.engine.harness import (
    HarnessResult,
    NoiseGenerator,
    build_harness,
    first_sample_at,
    harness_config,
    run_harness,
)
from controllers.engine.control import LoopController
from controllers.engine.log import SimulationLog
from controllers.engine.plants import RobotPlant, selector_output
from controllers.engine.simulate import simulate
from controllers.loop.reference import ReferenceLoop
from controllers.loop.model import LoopError, LoopSettings, ModelSpec, generate_functions, robot_model
from controllers.robot.noise import robot_process_noise
from modelgen.description import load_description

__all__ = ["RobotCase", "ROBOT_CASES", "RobotSetup", "robot_setup", "run_robot_c", "run_robot_python"]


@dataclass(frozen=True)
class RobotCase:
    """A closed-loop case on a shipped robot: the nonlinear plant, its mismatch, the move, the design.

    The plant is the robot's RK4 ``plant_step`` (mechanical: torques in) or ``plant_step_drives``
    (global: terminal voltages in), built from the robot file with the platform mass multiplied by
    ``payload`` (the model's mismatch); the measurement is the platform pose with white noise of
    std ``plant_noise`` from the seeded generator (:class:`NoiseGenerator`); a constant
    disturbance ``disturbance`` (per drive: Nm, or V) is added to the plant input from
    ``disturbance_time`` on. The reference is a quintic point-to-point move of the pose by
    ``move`` from home, starting at ``move_start`` and lasting ``move_time``, known over the
    horizon (preview).

    The controller's model is :func:`controllers.loop.model.robot_model` of ``kind``; the Kalman
    design (:func:`controllers.robot.noise.robot_process_noise` at home) has process noise stds
    ``state_noise`` (pose, velocity, and drive torque of the global model) and, for the
    incremental algorithm, a random walk of std ``input_noise`` on the generalised force;
    ``measurement_noise`` is the design's output noise std.
    """

    name: str
    robot: str
    kind: str
    algorithm: str = "incremental"
    observer: str = "corrector-predictor"
    Ts: float = 1e-3
    duration: float = 2.0
    N: int = 20
    Nu: int | None = None
    N0: int | None = None
    Qy: float = 1e3
    Qu: float = 1e-2
    move: tuple = (0.02, -0.02, 0.05)
    move_start: float = 0.1
    move_time: float = 0.4
    state_noise: tuple = (1e-6, 1e-4, 1e-3)
    input_noise: float = 1e-2
    measurement_noise: float = 1e-5
    plant_noise: float = 1e-5
    seed: int = 1
    disturbance_time: float = 1.2
    disturbance: float = 0.05
    payload: float = 1.2
    kalman_sweeps: int = 1
    kalman_tol: float = 1e-10
    kalman_max_iter: int = 100_000

    @property
    def incremental(self) -> bool:
        return self.algorithm == "incremental"

    @property
    def samples(self) -> int:
        return int(round(self.duration / self.Ts)) + 1


#: The robot cases of the tests and the benchmark (2 s at 1 kHz each).
ROBOT_CASES = {
    sc.name: sc
    for sc in (
        RobotCase("fivebar-mechanical", "fivebar", "mechanical", N=10),
        RobotCase("fivebar-global", "fivebar", "global", N=10, disturbance=0.5),
        RobotCase("fivebar-mechanical-absolute", "fivebar", "mechanical", algorithm="absolute", N=10),
        RobotCase("fivebar-redundant-global", "fivebar-redundant", "global", N=10, disturbance=0.5),
        RobotCase("platform-4rrr-global", "platform-4rrr", "global", disturbance=0.5),
        RobotCase("platform-4rrr-mechanical", "platform-4rrr", "mechanical"),
    )
}


@dataclass
class RobotSetup:
    """Everything both backends of a :class:`RobotCase` need."""

    scenario: RobotCase
    robot: object            # modelgen RobotModel of the controller
    plant_robot: object      # modelgen RobotModel of the plant (the payload mismatch)
    spec: ModelSpec
    settings: LoopSettings
    plant: object            # casadi.Function (X, u, Ts) -> X_next
    plant_sources: tuple
    W: np.ndarray            # (samples + N, i) setpoints
    X0: np.ndarray           # plant's initial state
    dist_input: list


def _quintic(t, t0, T):
    tau = np.clip((np.asarray(t) - t0) / T, 0.0, 1.0)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def robot_setup(sc: RobotCase, build_dir: Path | None = None) -> RobotSetup:
    """Models, plant, settings and reference of a robot scenario (generating C into ``build_dir``)."""
    build = Path(build_dir) if build_dir is not None else default_build_dir()
    if sc.kind not in ("mechanical", "global"):
        raise LoopError(f"kind: expected 'mechanical' or 'global', got {sc.kind!r}")
    if sc.algorithm not in ("absolute", "incremental"):
        raise LoopError(f"algorithm: expected 'absolute' or 'incremental', got {sc.algorithm!r}")
    desc = load_description(sc.robot)
    robot = mm.build(desc)
    spec = robot_model(robot, sc.kind, out_dir=build / "generated")
    i, nx, nu = robot.dof, spec.nx, spec.nu
    quantity = "plant_step" if sc.kind == "mechanical" else "plant_step_drives"
    plant_desc = dataclasses.replace(desc, name=f"{desc.name}-plant",
                                     platform=dataclasses.replace(desc.platform, mass=desc.platform.mass * sc.payload))
    plant_robot = mm.build(plant_desc)
    plant = plant_robot.functions[quantity]
    # a folder per kind: the mechanical and the drives' plant are different functions of one name
    # prefix, and a setup of the other kind in the same build folder must not overwrite this one's
    plant_src = generate_functions([plant], plant_robot.prefix, build / "generated" / f"{plant_desc.name}-{sc.kind}")

    incremental = sc.incremental
    nxp = nx + (nu if incremental else 0)
    pos, vel, mk = sc.state_noise
    G, Sq = robot_process_noise(robot, sc.kind, robot.home, pos, vel, sc.input_noise, incremental=incremental,
                                torque_std=mk if sc.kind == "global" else None)
    x0 = np.zeros(nxp)
    x0[:i] = robot.home
    Nu = sc.Nu if sc.Nu is not None else (sc.N - 1 if incremental else sc.N)
    N0 = sc.N0 if sc.N0 is not None else (1 if incremental else 0)
    settings = LoopSettings.make(spec, N=sc.N, Nu=Nu, N0=N0, incremental=incremental, Ts=sc.Ts, observer=sc.observer,
                                 Qy=sc.Qy, Qu=sc.Qu, G=G, Sq=Sq, Sr=sc.measurement_noise * np.eye(i), x0=x0,
                                 kalman_sweeps=sc.kalman_sweeps, kalman_tol=sc.kalman_tol,
                                 kalman_max_iter=sc.kalman_max_iter)
    t = np.arange(sc.samples + sc.N) * sc.Ts
    W = robot.home + np.outer(_quintic(t, sc.move_start, sc.move_time), np.array(sc.move[:i], dtype=float))
    X0 = np.zeros(nx)
    X0[:i] = robot.home
    k_d = first_sample_at(sc.disturbance_time, sc.Ts, sc.samples)
    return RobotSetup(scenario=sc, robot=robot, plant_robot=plant_robot, spec=spec, settings=settings, plant=plant,
                      plant_sources=(plant_src,), W=W, X0=X0, dist_input=[(k_d, np.full(nu, sc.disturbance))])


def run_robot_c(setup: RobotSetup, workdir: Path, build_dir: Path | None = None, timing: bool = False,
                opt: str = "-O2", extra: Sequence[str] = (), prefix: Sequence[str] = (),
                profile: bool = True) -> HarnessResult:
    """The scenario on the C harness (generated plant, compiled loop).

    With ``timing`` the harness times every step (and, with ``profile``, its phases, at the cost of
    a dozen clock reads per step).
    """
    sc = setup.scenario
    exe = build_harness(setup.spec, setup.plant, setup.plant_sources, out_dir=build_dir, opt=opt, extra=extra)
    cfg = harness_config(setup.spec, setup.settings, samples=sc.samples, W=setup.W[:sc.samples + setup.settings.N],
                         preview=True, plant_x0=setup.X0, plant_C=setup.spec.C,
                         noise_std=np.full(setup.spec.ny, sc.plant_noise), noise_seed=sc.seed,
                         dist_input=setup.dist_input)
    if not profile:
        cfg["profile"] = np.array([[0.0]])
    return run_harness(exe, cfg, workdir, name=sc.name, timing=timing, prefix=prefix)


def run_robot_python(setup: RobotSetup, samples: int | None = None) -> SimulationLog:
    """The case on the Python backend: the CasADi plant and the numpy twin of the loop, through the engine.

    The plant's noise is the harness's generator (:class:`controllers.engine.harness.NoiseGenerator`)
    drawn in the harness's order, so the log has the harness's numbers to rounding.
    """
    sc = setup.scenario
    n = sc.samples if samples is None else samples
    spec = setup.spec
    gen = NoiseGenerator(sc.seed)
    noise = np.array([[sc.plant_noise * gen.normal() for _ in range(spec.ny)] for _ in range(n)])
    plant = RobotPlant(setup.plant, setup.X0, sc.Ts, spec.nu, selector_output(spec.C), noise,
                       input_disturbances=setup.dist_input)
    controller = LoopController(ReferenceLoop(spec, setup.settings), setup.settings)
    log = simulate(plant, controller, setup.W, n, preview=True, label=sc.name)
    return log
