"""The closed-loop engine: every controller against every plant kind it claims, one test per pair.

Each run is checked against replays that do not go through the engine: the plant, fed the logged
inputs ``u(k-1)`` directly, must give the logged measurements to the last bit (the engine applied
each input over the right interval), and a fresh controller, fed the logged measurements and the
reference rows built here by index (``w(k+1..k+N)`` with preview, else ``w(k)``), must give the
logged inputs to the last bit (the engine handed each controller the right sample and reference).
Each pair also has a property of its own closed loop (settling, boundedness).
"""

from __future__ import annotations

import numpy as np
import pytest

import controllers.engine.simulate as engine
from controllers.engine.control import JointPID, LoopController, ObservedGPC, ScalarController, kalman_design
from controllers.engine.plants import LTIPlant, RobotPlant, SimulationError, StepDisturbance, selector_output
from controllers.engine.simulate import StepFailure, simulate
from controllers.gpc.controller import GPC
from controllers.loop.reference import ReferenceLoop
from controllers.loop.model import LoopSettings, lti_model

A = np.array([[1.0, 0.1], [-0.05, 0.9]])
B = np.array([[0.0], [0.1]])
C = np.array([[1.0, 0.0]])


def replay_plant(make_plant, log):
    """The measurements of a fresh plant fed the logged inputs, without the engine."""
    plant = make_plant()
    ys = [plant.step(None)]
    for k in range(1, log.samples):
        ys.append(plant.step(log.u[k - 1]))
    return np.array(ys)


def replay_controller(make_controller, log, W, preview=True):
    """The inputs of a fresh controller fed the logged measurements and the reference by index."""
    ctl = make_controller()
    N = ctl.horizon
    return np.array([ctl.step(log.y[k], W[k + 1: k + 1 + N] if (N and preview) else W[k]) for k in range(log.samples)])


def check_wiring(make_plant, make_controller, W, log, preview=True):
    np.testing.assert_array_equal(replay_plant(make_plant, log), log.y)
    np.testing.assert_array_equal(replay_controller(make_controller, log, W, preview), log.u)
    np.testing.assert_array_equal(log.w, W[: log.samples])


# -- LTI plant -------------------------------------------------------------------------------------


def _lti_plant():
    return LTIPlant(A, B, C, 0.1, measurement_noise=1e-3, seed=4,
                    disturbances=[StepDisturbance("input", 3.0, np.array([-0.2]))])


def _setpoint(n):
    return np.array([[0.0] if k < 5 else [1.0] for k in range(n)])


def test_numpy_gpc_on_lti_plant():
    gpc = GPC(A, B, C, N=10, Nu=3, N0=1, Qy=1.0, Qu=0.1, incremental=True)
    gain = kalman_design(gpc, [1e-2, 1e-2], [1e-1], [1e-2], tol=1e-12, max_iter=10_000)
    W = _setpoint(80 + 10)
    log = simulate(_lti_plant(), ObservedGPC(gpc, "corrector-predictor", gain), W, 80)
    check_wiring(_lti_plant, lambda: ObservedGPC(gpc, "corrector-predictor", gain), W, log)
    assert abs(np.mean(log.w[-10:, 0] - log.y[-10:, 0])) < 0.05  # offset-free against the input step


def test_numpy_gpc_without_preview_gets_the_current_setpoint():
    gpc = GPC(A, B, C, N=10, Nu=3, Qy=1.0, Qu=0.1)
    gain = kalman_design(gpc, [1e-2, 1e-2], [0.0], [1e-2], tol=1e-12, max_iter=10_000)
    W = _setpoint(40 + 10)
    log = simulate(_lti_plant(), ObservedGPC(gpc, "predictor", gain), W, 40, preview=False)
    check_wiring(_lti_plant, lambda: ObservedGPC(gpc, "predictor", gain), W, log, preview=False)


def _lti_loop(tmp_path):
    spec = lti_model("engine_test_lti", A, B, C, "discrete", tmp_path)
    settings = LoopSettings.make(spec, N=10, Nu=3, N0=1, incremental=True, Ts=0.1, observer="corrector-predictor",
                                 Qy=1.0, Qu=0.1, Sq=np.diag([1e-2, 1e-2, 1e-1]), Sr=np.array([[1e-2]]),
                                 kalman_sweeps=1)
    return spec, settings


def test_numpy_twin_of_the_c_loop_on_lti_plant(tmp_path):
    spec, settings = _lti_loop(tmp_path)
    W = _setpoint(60 + 10)
    make = lambda: LoopController(ReferenceLoop(spec, settings), settings)  # noqa: E731
    log = simulate(_lti_plant(), make(), W, 60)
    check_wiring(_lti_plant, make, W, log)
    assert log.xhat.shape == (60, 3) and np.all(np.isfinite(log.xhat))


def test_compiled_loop_on_lti_plant(tmp_path):
    from controllers.loop.binding import CLibrary, CLoop
    from controllers.loop.build import build_library

    spec, settings = _lti_loop(tmp_path)
    lib = CLibrary(build_library([spec], tmp_path))
    W = _setpoint(60 + 10)
    make = lambda: LoopController(CLoop(lib, spec, settings), settings)  # noqa: E731
    log = simulate(_lti_plant(), make(), W, 60)
    check_wiring(_lti_plant, make, W, log)
    # the compiled loop and its numpy twin close the same loop (to rounding)
    twin = simulate(_lti_plant(), LoopController(ReferenceLoop(spec, settings), settings), W, 60)
    np.testing.assert_allclose(log.u, twin.u, rtol=1e-9, atol=1e-12)


# -- robot plants ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fivebar_cases(build):
    """Short five-bar cases in the session's build folder (tests/conftest.py), whose compiled
    five-bar loop the other files' tests link as well."""
    from controllers.bench.robot_cases import RobotCase, robot_setup

    out = {}
    for kind in ("mechanical", "global"):
        case = RobotCase(f"engine-{kind}", "fivebar", kind, N=8, duration=0.06, move_start=0.0, move_time=0.05)
        out[kind] = robot_setup(case, build)
    return build, out


def _robot_plant(setup):
    sc = setup.scenario
    noise = 1e-5 * np.random.default_rng(3).standard_normal((sc.samples, setup.spec.ny))
    return lambda: RobotPlant(setup.plant, setup.X0, sc.Ts, setup.spec.nu, selector_output(setup.spec.C), noise,
                              input_disturbances=setup.dist_input)


@pytest.mark.parametrize("kind", ["mechanical", "global"])
def test_numpy_twin_on_robot_plant(fivebar_cases, kind):
    _, setups = fivebar_cases
    setup = setups[kind]
    make_plant = _robot_plant(setup)
    make = lambda: LoopController(ReferenceLoop(setup.spec, setup.settings), setup.settings)  # noqa: E731
    log = simulate(make_plant(), make(), setup.W, setup.scenario.samples)
    check_wiring(make_plant, make, setup.W, log)
    assert log.x.shape == (setup.scenario.samples, setup.X0.size)
    assert np.max(np.abs(log.x[:, :2] - setup.W[: log.samples])) < 2e-3  # follows the 2 cm move


def test_compiled_loop_on_robot_plant(fivebar_cases):
    from controllers.loop.binding import CLibrary, CLoop
    from controllers.loop.build import build_library

    build, setups = fivebar_cases
    setup = setups["mechanical"]
    lib = CLibrary(build_library([setup.spec], build))
    make_plant = _robot_plant(setup)
    make = lambda: LoopController(CLoop(lib, setup.spec, setup.settings), setup.settings)  # noqa: E731
    log = simulate(make_plant(), make(), setup.W, setup.scenario.samples)
    check_wiring(make_plant, make, setup.W, log)


def test_pid_on_robot_plant_with_drives(fivebar_cases):
    from controllers.robot.pid import DecentralisedPID, tune_drive_pid

    _, setups = fivebar_cases
    setup = setups["global"]
    robot, sc = setup.robot, setup.scenario
    joints = [2 * a for a in robot.description.driven]
    noise = np.zeros((sc.samples, robot.n_drives))

    def make_plant():
        return RobotPlant(robot.plant_step_drives, setup.X0, sc.Ts, robot.n_drives,
                          lambda X: np.array(robot.inverse_kinematics(X[:2])).ravel()[joints], noise)

    gains = tune_drive_pid(robot, 50.0)
    make = lambda: JointPID(DecentralisedPID(gains, sc.Ts), robot)  # noqa: E731
    log = simulate(make_plant(), make(), setup.W, sc.samples)
    check_wiring(make_plant, make, setup.W, log)
    assert log.y.shape == (sc.samples, robot.n_drives)  # the PID measures its joints, not the pose


# -- paper-002 plants ------------------------------------------------------------------------------


@pytest.mark.parametrize("name,controller", [("mapc-noise", "mapc"), ("mapc-noise", "gpc"),
                                             ("mapc-mismatch", "mapc")])
def test_siso_laws_on_paper_002_plants(name, controller):
    from controllers.experiments.mapc import make_plant as experiment_plant
    from controllers.experiments.mapc_scenario import load_experiment, make_controller

    spec = load_experiment(name)
    c = next(c for c in spec.controllers if c.name == controller)
    n = min(spec.samples, 150)
    W = np.array([[spec.setpoint.at(t)] for t in range(n)])
    make_plant = lambda: experiment_plant(spec.plant, n, 1)  # noqa: E731
    make = lambda: ScalarController(lambda: make_controller(c, 1))  # noqa: E731
    log = simulate(make_plant(), make(), W, n, divergence=1e12)
    check_wiring(make_plant, make, W, log)
    assert np.all(np.isfinite(log.y)) and np.max(np.abs(log.y)) < 10 * np.max(np.abs(W)) + 1


# -- the loop's own rules --------------------------------------------------------------------------


class _Unstable:
    """y(k+1) = 3 y(k) + u: a plant that runs away under a controller that does nothing."""

    nu = ny = 1
    Ts = 1.0

    def __init__(self):
        self.y, self.k = 1.0, -1

    def step(self, u=None):
        if self.k >= 0:
            self.y = 3.0 * self.y + float(np.ravel(u)[0])
        self.k += 1
        return np.array([self.y])

    @property
    def state(self):
        return np.array([self.y])


class _Zero:
    horizon = 0

    def step(self, y, w):
        return np.zeros(1)

    def info(self):
        return {"du": np.zeros(1), "xhat": np.zeros(0), "cost": float("nan")}


def test_divergence_stops_the_run_and_fills_nan():
    log = simulate(_Unstable(), _Zero(), np.zeros((30, 1)), 30, divergence=1e6)
    k = int(np.argmax(np.isnan(log.y[:, 0])))
    assert 3.0 ** (k - 1) <= 1e6 < 3.0 ** k  # stopped at the first measurement past the limit
    assert np.all(np.isnan(log.y[k:])) and np.all(np.isnan(log.u[k:])) and np.all(np.isfinite(log.y[:k]))


def test_a_failing_step_names_the_sample():
    class Fails(_Zero):
        def step(self, y, w):
            if y[0] > 5:
                raise SimulationError("y: too large")
            return np.zeros(1)

    with pytest.raises(StepFailure, match="sample 2: y: too large") as info:
        simulate(_Unstable(), Fails(), np.zeros((10, 1)), 10, label="run")
    assert info.value.sample == 2


def test_progress_only_on_long_runs(monkeypatch):
    lines = []
    simulate(_Unstable(), _Zero(), np.zeros((20, 1)), 20, progress=lines.append, label="quick")
    assert lines == []  # a run of milliseconds stays quiet
    monkeypatch.setattr(engine, "PROGRESS_AFTER_S", 0.0)
    simulate(_Unstable(), _Zero(), np.zeros((20, 1)), 20, progress=lines.append, label="slow")
    assert lines[0] == "slow:  10 % (2/20 samples)" and lines[-1] == "slow: 100 % (20/20 samples)"
    assert len(lines) == 10
