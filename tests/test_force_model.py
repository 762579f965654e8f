"""The global model with the offset-free disturbance as a generalised-force state (controllers.loop.force_model).

* Exactness of the state-dependent form: ``A_c(X) X + B_c u + c`` of the extended model equals the
  global model's nonlinear right-hand side (``global_dynamics``) plus ``M_r^-1 f`` with ``M_r =
  R^T M R`` formed here from the full-coordinate mass matrix and the null-space matrix (not the
  model's ``input_matrix``), and ``f' = 0``, at random states of every shipped robot.
* The Kalman design: the random walk on the force states only, detectable (the filter converges).
* The scenario key: a mechanical GPC with ``disturbance = "force"`` is refused by name; a short
  limits run gives the same figures on both backends.
"""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

import modelgen
from controllers.estimation.kalman import steady_state
from controllers.experiments.robot import run_experiment
from controllers.experiments.robot_scenario import RobotExperimentError, parse_robot_scenario
from controllers.experiments.scenario_file import SCENARIO_DIR
from controllers.loop.force_model import force_disturbance_model, force_state_noise
from controllers.loop.reference import _evaluate
from conftest import ROBOTS

#: The two sides are the same expressions grouped differently (one linear solve each, O(1)
#: conditioning of M_r on these workspaces): measured 2.5e-17 of max(1, |f(X)|) at worst; 2e-15
#: is eighty times it.
RTOL = 2e-15
FILE = SCENARIO_DIR / "robot-s-curve-limits-force.toml"


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_force_states_enter_the_accelerations_exactly(robot, tmp_path):
    model = modelgen.load(robot)
    spec = force_disturbance_model(model, tmp_path)
    i, m = model.dof, model.n_drives
    ng = 2 * i + m
    rng = np.random.default_rng(3)
    for _ in range(4):
        x = model.home + rng.uniform(-0.005, 0.005, i)
        Xf = np.concatenate([x, rng.standard_normal(i), 0.1 * rng.standard_normal(m), rng.standard_normal(i)])
        u = rng.standard_normal(m)
        Ac, Bc, c = _evaluate(spec.linearization, Xf)
        lhs = Ac @ Xf + Bc @ u + c.ravel()
        R = np.asarray(model.null_space(x), dtype=float)
        M = np.asarray(model.mass_matrix(np.asarray(model.inverse_kinematics(x), dtype=float).ravel()), dtype=float)
        ref = np.zeros(ng + i)
        ref[:ng] = np.asarray(model.global_dynamics(Xf[:ng], u), dtype=float).ravel()
        ref[i:2 * i] += np.linalg.solve(R.T @ M @ R, Xf[ng:])
        assert np.max(np.abs(lhs - ref)) <= RTOL * max(1.0, np.max(np.abs(ref)))


def test_the_force_walk_is_detectable(tmp_path):
    """The Kalman iteration of the incremental GPC on the extended model converges at 1 ms."""
    from controllers.loop.model import LoopSettings
    from controllers.loop.reference import discrete_model

    model = modelgen.load("platform-4rrr")
    spec = force_disturbance_model(model, tmp_path)
    i, m = model.dof, model.n_drives
    G, Sq = force_state_noise(model, 1e-6, 1e-3, [0.1, 0.1, 0.01])
    assert G.shape == (spec.nx + m, 3 * i) and not np.any(G[2 * i:2 * i + m]) and not np.any(G[spec.nx:])
    x0 = np.zeros(spec.nx + m)
    x0[:i] = model.home
    s = LoopSettings.make(spec, N=10, Nu=5, incremental=True, Ts=1e-3, Qy=1.0, Qu=0.1, G=G, Sq=Sq,
                          Sr=1e-5 * np.eye(i), x0=x0, u0=np.zeros(m))
    A, B, _ = discrete_model(spec, s, x0)
    nx = spec.nx
    Ap = np.block([[A, B], [np.zeros((m, nx)), np.eye(m)]])
    Cp = np.hstack([spec.C, np.zeros((i, m))])
    gain = steady_state(Ap, Cp, Sq, s.Sr, G=G, tol=1e-9)
    assert gain.converged


def test_a_mechanical_gpc_with_the_force_state_is_refused():
    d = tomllib.loads((SCENARIO_DIR / "robot-s-curve-limits.toml").read_text())
    d["kalman"]["disturbance"] = "force"
    with pytest.raises(RobotExperimentError, match="kalman.disturbance: expected \"input\" with the mechanical GPC"):
        parse_robot_scenario(d, SCENARIO_DIR / "robot-s-curve-limits.toml")


@pytest.mark.slow   # 50 s: two closed-loop runs; the default run checks the model and its Kalman design
def test_a_short_force_run_agrees_on_both_backends():
    """The short, fast limits run of tests/test_robot_limits.py on the force model: the figures of
    merit of the two backends agree to 1e-6 relative (as the input model's do there)."""
    d = copy.deepcopy(tomllib.loads(FILE.read_text()))
    d["scenario"]["duration"] = 0.2
    d["trajectory"].update(half_width=0.01, amplitude=0.006, t_start=0.02, duration=0.12)
    sc = parse_robot_scenario(d, FILE)
    runs = {b: run_experiment(sc, None, backend=b, figures=False, controllers=("gpc-global-constrained",))
            for b in ("python", "c")}
    a, b = (runs[k].runs["gpc-global-constrained"].metrics for k in ("python", "c"))
    for k in ("rms_error_m", "peak_error_m", "peak_current_A", "peak_voltage_V"):
        assert a[k] == pytest.approx(b[k], rel=1e-6)
    from controllers.experiments.robot_scenario import drive_limits, prepare

    assert a["peak_current_A"] <= min(drive_limits(prepare(sc).plant)["max_current"])   # the rating
