"""The terminal voltage over the horizon: soft rows ``u_r(k+j-1) + Cv X(k+j)`` (``z_output_offset``).

* The back-EMF's state map ``Cv`` at a pose (:func:`controllers.loop.reference.output_map`, the
  compiled loop's ``gpcgen_loop_output_map`` probes the same way) against an independent
  computation: the driven joints' rates by a central difference of the inverse kinematics along
  the velocity, times the drives' ``k_e N``; and ``Cv X = v0(X)`` at random states.
* A short, fast limits run with a low supply, so that the voltage binds: on both backends the
  plant's terminal voltage at every sample stays within the stated supply, and the backends agree.
* Bad settings refused by name (binding) and by status (library).
* The current the rows predict one sample ahead against the armature equation solved by scipy.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib

import numpy as np
import pytest

from controllers.experiments.robot import run_experiment
from controllers.experiments.robot_scenario import parse_robot_scenario
from controllers.experiments.scenario_file import SCENARIO_DIR
from controllers.loop import binding
from controllers.loop.model import LoopError
from controllers.loop.reference import output_map
from controllers.loop.soft import check_soft
from conftest import shared_robot_setup

FILE = SCENARIO_DIR / "robot-s-curve-limits-quiet.toml"
#: Central difference of the inverse kinematics with step H (m or rad along the velocity): the
#: truncation is about H^2 times the third derivative (O(1) on these workspaces, 1e-12) and the
#: rounding eps / H (2e-10) of the rates; measured 1.4e-10 (of max(1, |Cv|)) at worst, 1e-8 is
#: seventy times it.
H = 1e-6
FD_RTOL = 1e-8
#: ``Cv X`` against ``v0(X)``: both are sums of a few products of O(1) numbers (measured 1.9e-16
#: relative); 1e-14 is fifty times it.
LIN_RTOL = 1e-14


@pytest.fixture(scope="module")
def global_4rrr(build):
    return shared_robot_setup("platform-4rrr-global", build)


def test_the_back_emf_map_is_k_e_n_times_the_driven_joints_rates(global_4rrr):
    setup = global_4rrr
    robot, spec = setup.robot, setup.spec
    desc = robot.description
    idx = list(desc.driven_joint_indices)
    ken = np.array([j.drive.speed_constant * j.drive.gear_ratio for j in desc.driven_joints])
    i, m = robot.dof, robot.n_drives
    rng = np.random.default_rng(5)
    for _ in range(5):
        x = robot.home + rng.uniform(-0.01, 0.01, i)
        X = np.concatenate([x, rng.standard_normal(i), rng.standard_normal(m)])
        Cv = output_map(spec, X)
        assert np.all(Cv[:, :i] == 0) and np.all(Cv[:, 2 * i:] == 0)   # pose and torques: no back-EMF
        for c in range(i):  # column c: the back-EMF of a unit velocity along x_c
            e = np.zeros(i)
            e[c] = 1.0
            ik = lambda p: np.asarray(robot.inverse_kinematics(p), dtype=float).ravel()[idx]  # noqa: E731
            rate = (ik(x + H * e) - ik(x - H * e)) / (2 * H)
            ref = ken * rate
            assert np.max(np.abs(Cv[:, i + c] - ref)) <= FD_RTOL * max(1.0, np.max(np.abs(ref)))
        v0 = np.asarray(spec.output_offset(X), dtype=float).ravel()
        assert np.max(np.abs(Cv @ X - v0)) <= LIN_RTOL * max(1.0, np.max(np.abs(v0)))


def _fast(duration=0.25):
    """The quiet limits file over a short, fast S-curve with the low-supply GPC (2.5 V) alone."""
    d = tomllib.loads(FILE.read_text())
    d["scenario"]["duration"] = duration
    d["trajectory"].update(half_width=0.01, amplitude=0.006, t_start=0.02, duration=duration - 0.08)
    return parse_robot_scenario(copy.deepcopy(d), FILE)


@pytest.fixture(scope="module")
def low_supply():
    sc = _fast()
    return {b: run_experiment(sc, None, backend=b, figures=False, controllers=("gpc-global-low-supply",))
            for b in ("c", "python")}


def test_the_plant_stays_within_the_low_supply_on_both_backends(low_supply):
    for backend, res in low_supply.items():
        r = res.runs["gpc-global-low-supply"]
        e = res.summary["limits"]["controllers"]["gpc-global-low-supply"]
        vmax = np.array(e["stated_voltage_limit_V"])
        assert np.all(vmax == 2.5)
        v = np.abs(r.signals["voltage"])   # the plant's terminal voltage, every sample and drive
        assert np.all(v <= vmax), backend
        assert np.max(v) > 0.95 * 2.5, backend   # the supply binds on this motion
        assert e["stated_voltage_excess_V"] == float(np.max(v - vmax))
        assert res.summary["gpc"]["global-low-supply"]["constraints"]["z"] == ["voltage"] * 4


def test_the_backends_agree_with_voltage_rows(low_supply):
    """The compiled loop and its numpy twin apply the same voltages: measured 2.4e-11 of the peak
    at worst (the same active sets, the last digits of two implementations); 2e-9 is eighty times it."""
    u_c = low_supply["c"].runs["gpc-global-low-supply"].U
    u_p = low_supply["python"].runs["gpc-global-low-supply"].U
    assert np.max(np.abs(u_c - u_p)) <= 2e-9 * np.max(np.abs(u_p))


def test_z_output_offset_is_refused_without_an_output_offset(lti_library):
    lib, specs = lti_library
    from test_c_mixed_rows import MODEL, _problem, _settings
    p = _problem(0, False, Nu=3)
    s = _settings(specs[MODEL], p, -np.ones(2), np.ones(2), "condensed")
    with pytest.raises(LoopError, match="z_output_offset: expected soft bounds .* and a model with an output offset"):
        binding.CLoop(lib, specs[MODEL], dataclasses.replace(s, z_output_offset=True))
    with pytest.raises(LoopError, match="GPCGEN_ERR_SETTINGS"):  # the library's own check
        binding.CLoop(lib, specs[MODEL], s, settings_override={"z_output_offset": 1})


def test_z_output_offset_needs_nu_soft_outputs(global_4rrr):
    setup = global_4rrr
    spec, s = setup.spec, setup.settings
    few = dataclasses.replace(s, Cz=np.zeros((2, spec.nx)), z_max=np.ones(2), z_output_offset=True)
    with pytest.raises(LoopError, match="z_output_offset: expected at least nu = 4 soft outputs"):
        check_soft(few, spec)
    check_soft(dataclasses.replace(few, Cz=np.zeros((4, spec.nx)), z_max=np.ones(4)), spec)  # nz = nu: accepted


def test_the_voltage_rows_act_on_that_run(low_supply, monkeypatch):
    """Without the horizon's rows (the first step's hard bound alone) the same run applies other
    voltages: the rows bind somewhere (measured 0.2 of the peak apart; 1e-2 asked)."""
    from controllers.experiments import limits_table

    monkeypatch.setattr(limits_table, "voltage_rows", lambda model, vmax, bounds: {})
    res = run_experiment(_fast(), None, backend="c", figures=False, controllers=("gpc-global-low-supply",))
    u_rows = low_supply["c"].runs["gpc-global-low-supply"].U
    u_held = res.runs["gpc-global-low-supply"].U
    assert np.max(np.abs(u_rows - u_held)) > 1e-2 * np.max(np.abs(u_rows))


def test_the_predicted_first_step_current_is_the_armature_equations(global_4rrr):
    """The current the rows predict one sample ahead, ``Cz X(k+1)`` with the current selector on the
    model's sampled prediction, against the armature equation ``L di/dt = v - R_a i - k_e N theta'``
    integrated by scipy from the datasheet values, with the terminal voltage the loop applies
    (``u_r`` plus the back-EMF of the estimate) and the velocity held over the sample (so that the
    compensation is exact). Both are the same linear ODE: measured 2.2e-14 A apart (solve_ivp at
    rtol 1e-12 against the ZOH's matrix exponential); 2e-12 A is ninety times it."""
    from scipy.integrate import solve_ivp

    from controllers.experiments.limits_table import current_selector
    from controllers.loop.reference import discrete_model

    setup = global_4rrr
    robot, spec, s = setup.robot, setup.spec, setup.settings
    drives = [j.drive for j in robot.description.driven_joints]
    i, m = robot.dof, robot.n_drives
    rng = np.random.default_rng(9)
    x = robot.home + rng.uniform(-0.01, 0.01, i)
    kt = np.array([d.torque_constant for d in drives])
    X = np.concatenate([x, 0.2 * rng.standard_normal(i), kt * rng.uniform(-0.5, 0.5, m)])   # M_k = k_t i
    u_r = rng.uniform(-2.0, 2.0, m)
    A, B, e = discrete_model(spec, s, X)
    predicted = current_selector(robot) @ (A @ X + B @ u_r + e)
    bemf = np.asarray(spec.output_offset(X), dtype=float).ravel()   # k_e N theta' of the estimate
    v = u_r + bemf
    for k, d in enumerate(drives):
        sol = solve_ivp(lambda t, c: [(v[k] - d.resistance * c[0] - bemf[k]) / d.inductance], (0.0, s.Ts),
                        [X[2 * i + k] / d.torque_constant], rtol=1e-12, atol=1e-15, method="DOP853")
        assert abs(predicted[k] - sol.y[0, -1]) <= 2e-12
