"""The excitation trajectory (controllers/robot/excitation.py) against independent checks.

- the Fourier series starts at rest at home and repeats with its period; its velocity and acceleration
  are the derivatives of its pose (central differences);
- the design meets its stated limits (box, speed, the drives' nominal currents and voltages recomputed
  here from the DAE reference's inverse dynamics), is the same for the same seed, and its printed
  condition number is numpy's of the column-scaled base regressor at the design's points.
"""

from __future__ import annotations

import numpy as np
import pytest

import modelgen
from controllers.robot.excitation import (BOX, DESIGN_POINTS, DRIVE_MARGIN, VELOCITY_LIMIT, FourierTrajectory,
                                          design_excitation, rest_projection, scaled_condition)
from modelgen.base_parameters import base_parameters

from robot_reference import ReferenceRobot, inverse_dynamics_force

# Central differences of step d against the analytic derivatives: truncation d^2 / 6 |x'''| with
# |x'''| <= (2 pi L / T)^3 sum|coefficients| ~ 50 here, so about 1e-9 at d = 1e-5 s, plus rounding
# eps |x| / d ~ 1e-11; measured 2.4e-10 (velocity) and 2.7e-6 (acceleration: rounding eps |x| / d^2
# dominates), the tolerances an order above.
VEL_ATOL, ACC_ATOL = 3e-9, 3e-5


def _random_trajectory(rng, dof=3, harmonics=4, period=3.0):
    a, b = rest_projection(rng.uniform(-0.01, 0.01, (dof, harmonics)), rng.uniform(-0.01, 0.01, (dof, harmonics)))
    return FourierTrajectory(center=np.array([0.01, -0.02, 0.1][:dof]), period=period, a=a, b=b)


def test_the_series_starts_at_rest_and_repeats():
    traj = _random_trajectory(np.random.default_rng(3))
    x, xd, xdd = traj.evaluate([0.0, traj.period, 2 * traj.period])
    assert np.allclose(x, traj.center, atol=1e-15, rtol=0)
    assert np.max(np.abs(xd)) <= 1e-15 and np.max(np.abs(xdd)) <= 1e-14
    t = np.linspace(0, traj.period, 37)
    assert np.allclose(traj.pose(t), traj.pose(t + traj.period), atol=1e-15, rtol=0)
    # the constraint can fail: without the projection the velocity at 0 is not zero
    raw = FourierTrajectory(center=traj.center, period=traj.period, a=traj.a + 1e-3, b=traj.b)
    assert np.max(np.abs(raw.evaluate([0.0])[1])) > 1e-3


def test_velocity_and_acceleration_are_the_derivatives_of_the_pose():
    traj = _random_trajectory(np.random.default_rng(5))
    t = np.linspace(0.1, 2.9, 29)
    d = 1e-5
    _, xd, xdd = traj.evaluate(t)
    fd1 = (traj.pose(t + d) - traj.pose(t - d)) / (2 * d)
    fd2 = (traj.pose(t + d) - 2 * traj.pose(t) + traj.pose(t - d)) / d**2
    assert np.max(np.abs(fd1 - xd)) <= VEL_ATOL
    assert np.max(np.abs(fd2 - xdd)) <= ACC_ATOL


@pytest.fixture(scope="module")
def fivebar_design():
    model = modelgen.load("fivebar")
    return model, design_excitation(model, seed=4, candidates=20, refine=60)


def test_the_design_meets_its_limits(fivebar_design):
    model, design = fivebar_design
    traj = design.trajectory
    t = np.linspace(0, traj.period, 1001)
    x, xd, xdd = traj.evaluate(t)
    i = model.dof
    assert np.all(np.max(np.abs(x - model.home), axis=0) <= np.array(BOX[:i]) * (1 + 1e-9))
    assert np.all(np.max(np.abs(xd), axis=0) <= np.array(VELOCITY_LIMIT[:i]) * (1 + 1e-9))
    for p in x:
        model.check_pose(p)
    # the drives, from the independent DAE's inverse dynamics: least-norm torques -> currents, voltages
    ref = ReferenceRobot(model.description)
    drives = [j.drive for j in model.description.driven_joints]
    per_amp = np.array([d.gear_ratio * d.efficiency * d.torque_constant for d in drives])
    worst_i = worst_v = 0.0
    for k in range(0, t.size, 10):
        force, _ = inverse_dynamics_force(ref, x[k], xd[k], xdd[k])
        RtT = np.asarray(model.input_map(x[k]))
        current = np.linalg.pinv(RtT) @ force / per_amp
        w = RtT.T @ xd[k]
        voltage = np.array([d.resistance for d in drives]) * current + np.array(
            [d.speed_constant * d.gear_ratio for d in drives]) * w
        worst_i = max(worst_i, float(np.max(np.abs(current) / [d.max_current for d in drives])))
        worst_v = max(worst_v, float(np.max(np.abs(voltage) / [d.max_voltage for d in drives])))
    assert worst_i <= DRIVE_MARGIN * (1 + 1e-6) and worst_v <= DRIVE_MARGIN * (1 + 1e-6)
    assert worst_i == pytest.approx(design.peaks["current"], rel=0.05)   # the design's own figure


def test_the_condition_number_is_numpys(fivebar_design):
    model, design = fivebar_design
    bp = base_parameters(model)
    t = np.arange(DESIGN_POINTS) * design.trajectory.period / DESIGN_POINTS
    x, xd, xdd = design.trajectory.evaluate(t)
    Wb = np.vstack([bp.base_regressor(np.asarray(model.regressor(*q))) for q in zip(x, xd, xdd)])
    Wb = Wb / np.linalg.norm(Wb, axis=0)
    # from the Gram matrix the design keeps eps cond^2 relative (module docstring): 1e-9 is far above
    assert design.condition == pytest.approx(np.linalg.cond(Wb), rel=1e-9)
    assert np.isfinite(design.condition) and design.condition < 1e3
    again = design_excitation(model, seed=4, candidates=20, refine=60)
    assert np.array_equal(again.trajectory.a, design.trajectory.a) and again.condition == design.condition
    # a motion that excites nothing has no finite condition number
    still = FourierTrajectory(center=model.home, period=4.0, a=np.zeros((2, 3)), b=np.zeros((2, 3)))
    xs, vs, accs = still.evaluate(t[:5])
    Ws = np.vstack([bp.base_regressor(np.asarray(model.regressor(*q))) for q in zip(xs, vs, accs)])
    assert scaled_condition(Ws) == np.inf
