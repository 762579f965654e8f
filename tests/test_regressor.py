"""The regressor ``Y(x, x', x'') theta = R^T T tau`` (modelgen/regressor.py) against independent references.

- ``Y theta`` with the file's parameters equals the inverse dynamics of the full-coordinate DAE of
  ``robot_reference.py`` (energies written body by body, solved for the driven joints' torques) at
  random states, for every shipped robot, with gravity and friction too, and for the robot written in
  the tests; for a robot with as many drives as degrees of freedom the torques themselves;
- ``Y`` of the nominal model times the parameters of another robot of the same geometry (masses,
  inertias, centres of mass also off the links' lines, rotors, friction) equals that robot's inverse
  dynamics: ``Y`` depends on the geometry alone;
- the parameters' names and values; ``gpcgen inspect`` lists the generated function.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from modelgen.description import load_description, parse_description
from modelgen.model import build
from modelgen.parameters import with_values
from modelgen.regressor import parameter_names, parameter_values, parameters

from conftest import ROBOTS, random_states
from robot_reference import TEST_ROBOT, ReferenceRobot, inverse_dynamics_force, with_friction

# Y theta against the DAE's inverse dynamics, normwise relative: measured up to 5.0e-15 (the KKT
# system's least-squares solve and the reference's AD); 5e-13 is two orders above, and far inside
# the 1e-10 the issue asks for.
RTOL = 5e-13


def _cases():
    out = {name: load_description(name) for name in ROBOTS}
    for name in ROBOTS:
        vertical = dataclasses.replace(load_description(name), gravity=(0.0, -9.81))
        out[f"{name}+gravity+friction"] = with_friction(vertical)
    out["test-3rrr-passive"] = parse_description(TEST_ROBOT)
    return out


CASES = _cases()


def _rel(got, want) -> float:
    return float(np.max(np.abs(np.asarray(got) - want)) / np.max(np.abs(want)))


@pytest.mark.parametrize("case", list(CASES))
def test_regressor_times_the_parameters_is_the_inverse_dynamics_of_the_dae(case):
    desc = CASES[case]
    model = build(desc)
    ref = ReferenceRobot(desc)
    theta = parameter_values(desc)
    rng = np.random.default_rng(21)
    for X in random_states(model, rng, 6):
        x, xd = X[:model.dof], X[model.dof:]
        xdd = rng.standard_normal(model.dof)
        force, tau = inverse_dynamics_force(ref, x, xd, xdd)
        Y = np.asarray(model.regressor(x, xd, xdd))
        assert Y.shape == (model.dof, theta.size)
        assert _rel(Y @ theta, force) <= RTOL, _rel(Y @ theta, force)
        if model.n_drives == model.dof:           # the torques themselves are determined
            RtT = np.asarray(model.input_map(x))
            assert _rel(np.linalg.solve(RtT, Y @ theta), tau) <= RTOL
    # the comparison can fail: a parameter off by 10 % is seen
    wrong = theta.copy()
    wrong[parameter_names(desc).index("Io_1d")] *= 1.1
    assert _rel(Y @ wrong, force) > 1e3 * RTOL


def _other_robot(desc, rng):
    """The same geometry with other masses, inertias, centres of mass (also off the links' lines, as
    reference offsets), rotors and friction; returns the description, the offsets and its theta."""
    values = {}
    for k, arm in enumerate(desc.arms, 1):
        for tag, link in (("p", arm.proximal), ("d", arm.distal)):
            values[f"m_{k}{tag}"] = link.mass * rng.uniform(0.5, 1.5)
            values[f"I_{k}{tag}"] = link.inertia * rng.uniform(0.5, 1.5)
            values[f"lc_{k}{tag}"] = link.com + rng.uniform(-0.05, 0.05)
        if arm.drive is not None:
            values[f"Jr_{k}"] = arm.drive.rotor_inertia * rng.uniform(0.5, 1.5)
    if desc.dof == 3:
        values.update(I_platform=desc.platform.inertia * 1.3, xc_platform=0.02, yc_platform=-0.01)
    values["m_platform"] = desc.platform.mass * 0.7
    other = with_friction(with_values(desc, values), scale=rng.uniform(0.5, 2.0))
    offsets = {(a, tag): rng.uniform(-0.03, 0.03) for a in range(len(desc.arms)) for tag in ("p", "d")}
    theta = dict(zip(parameter_names(other), parameter_values(other)))
    for (a, tag), off in offsets.items():        # what the offsets add: my = m off, Io += m off^2
        link = other.arms[a].proximal if tag == "p" else other.arms[a].distal
        theta[f"my_{a + 1}{tag}"] = link.mass * off
        theta[f"Io_{a + 1}{tag}"] += link.mass * off ** 2
    return other, offsets, np.array([theta[n] for n in parameter_names(desc)])


@pytest.mark.parametrize("case", [*ROBOTS, "test-3rrr-passive"])
def test_the_regressor_depends_on_the_geometry_alone(case):
    """The nominal model's ``Y`` times another robot's parameters is that robot's inverse dynamics."""
    desc = dataclasses.replace(CASES[case], gravity=(0.0, -9.81))
    model = build(desc)
    rng = np.random.default_rng(8)
    other, offsets, theta = _other_robot(desc, rng)
    ref = ReferenceRobot(other, offsets)
    for X in random_states(model, rng, 5):
        x, xd = X[:model.dof], X[model.dof:]
        xdd = rng.standard_normal(model.dof)
        force, _ = inverse_dynamics_force(ref, x, xd, xdd)
        Y = np.asarray(model.regressor(x, xd, xdd))
        assert _rel(Y @ theta, force) <= RTOL, _rel(Y @ theta, force)


def test_parameters_are_named_and_valued_from_the_file():
    desc = parse_description(TEST_ROBOT)
    table = {p.name: p for p in parameters(desc)}
    driven = len(desc.driven)
    assert len(table) == len(parameters(desc)) == 8 * len(desc.arms) + 3 * driven + 4
    link = desc.arms[0].proximal
    assert table["mx_1p"].value == link.mass * link.com and table["my_1p"].value == 0.0
    assert table["Io_1p"].value == link.inertia + link.mass * link.com ** 2
    drive = desc.arms[0].drive
    assert table["Jm_1"].value == drive.gear_ratio ** 2 * drive.rotor_inertia
    assert table["fv_1"].value == drive.joint_viscous_friction + drive.gear_ratio ** 2 * drive.motor_viscous_friction
    assert table["fc_1"].value == drive.joint_coulomb_friction + drive.gear_ratio * drive.motor_coulomb_friction
    assert "Jm_4" not in table                             # the passive arm has no drive
    cx, cy = desc.platform.com
    assert table["my_platform"].value == desc.platform.mass * cy
    assert table["Io_platform"].value == desc.platform.inertia + desc.platform.mass * (cx * cx + cy * cy)
    assert [p.unit for p in parameters(load_description("fivebar"))][-1] == "kg"     # a point platform: its mass


def test_inspect_lists_the_generated_regressor():
    result = CliRunner().invoke(cli.main, ["inspect", "fivebar"])
    assert result.exit_code == 0, result.output
    assert "fivebar_regressor" in result.output
