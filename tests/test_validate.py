"""``gpcgen validate ROBOT|FILE``: the validation table of any robot, with verdicts and exit status.

A robot written here (vertical plane, gravity acting) must pass every check; before the energy
drift ran without gravity it kept the file's gravity and reported a drift of 6e3 on this robot. A
robot that passes the loader but overflows in motion must fail, its NaN figures reported as
failures (``max`` used to drop them and print 0.0).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from modelgen.model import load
from modelgen.validation import CHECKS, TOLERANCES, as_json, failures, format_table, verdicts

from conftest import ROBOTS

#: A five-bar standing in a vertical plane: gravity along -y. Steel links, 30 and 35 cm.
VERTICAL = """\
schema = 1
name = "vertical-fivebar"
summary = "five-bar in a vertical plane, gravity acting"
dof = 2
gravity = [0.0, -9.81]

[platform]
mass = 0.25

[[arm]]
base = [-0.08, 0.0]
elbow = -1
proximal = { length = 0.30, mass = 0.40, com = 0.15, inertia = 3.0e-3 }
distal   = { length = 0.35, mass = 0.30, com = 0.175, inertia = 3.1e-3 }
drive = "d"

[[arm]]
base = [0.08, 0.0]
elbow = 1
proximal = { length = 0.30, mass = 0.40, com = 0.15, inertia = 3.0e-3 }
distal   = { length = 0.35, mass = 0.30, com = 0.175, inertia = 3.1e-3 }
drive = "d"

[drives.d]
resistance = 0.611
inductance = 0.119e-3
torque_constant = 25.9e-3
speed_constant = 25.9e-3
rotor_inertia = 33.5e-7
gear_ratio = 20.0

[workspace]
home = [0.0, 0.42]
"""


def _write(tmp_path, text, name="robot.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _invoke(*args):
    return CliRunner().invoke(cli.main, ["validate", *map(str, args)])


def test_vertical_robot_with_gravity_passes_every_check(tmp_path):
    path = _write(tmp_path, VERTICAL)
    assert load(path).description.gravity == (0.0, -9.81)
    out = tmp_path / "v.json"
    result = _invoke(path, "--json", out)
    assert result.exit_code == 0, result.output
    assert "FAIL" not in result.stdout
    report = json.loads(out.read_text())
    (robot,) = report["robots"]
    assert robot["robot"] == "vertical-fivebar" and robot["passed"] is True
    assert set(robot["checks"]) == {key for key, _ in CHECKS}
    for key, check in robot["checks"].items():
        assert check["passed"] is True and 0.0 <= check["error"] <= TOLERANCES[key], (key, check)


def test_a_value_that_overflows_in_motion_fails_and_names_the_checks(tmp_path):
    # an inertia of 1e300 passes the loader and the finite-at-home check (the model at rest is
    # finite) but the kinetic energy 0.5 I w^2 of any motion overflows: NaN figures
    path = _write(tmp_path, VERTICAL.replace("inertia = 3.0e-3", "inertia = 1e300"))
    load(path)
    out = tmp_path / "v.json"
    result = _invoke(path, "--json", out)
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    fail_lines = [ln for ln in result.stdout.splitlines() if ln.startswith("FAIL vertical-fivebar:")]
    assert len(fail_lines) == 1
    assert "kinetic energy drift, 1 s free motion (rel)" in fail_lines[0]
    assert "nan FAIL" in result.stdout and "0.0e+00 ok" not in result.stdout.split("kinetic energy")[1]
    text = out.read_text()
    assert "NaN" not in text      # strict JSON: a NaN figure is written as null
    robot = json.loads(text)["robots"][0]
    assert robot["passed"] is False
    assert robot["checks"]["energy_drift"] == {"label": "kinetic energy drift, 1 s free motion (rel)",
                                               "error": None, "tolerance": TOLERANCES["energy_drift"],
                                               "passed": False}


def test_verdicts_fail_nan_inf_and_figures_above_tolerance():
    good = {"robot": "r", **{key: 0.0 for key, _ in CHECKS}}
    assert all(verdicts(good).values()) and failures(good) == []
    for bad in (math.nan, math.inf, 10 * TOLERANCES["dae"]):
        result = dict(good, dae=bad)
        assert verdicts(result)["dae"] is False
        assert failures(result) == ["reduced model vs full DAE (rel)"]
    # exactly at the tolerance passes; without scipy the ZOH figure is None and left out
    assert verdicts(dict(good, dae=TOLERANCES["dae"]))["dae"] is True
    assert "zoh_vs_expm" not in verdicts(dict(good, zoh_vs_expm=None))
    row = [ln for ln in format_table([dict(good, dae=math.nan)]) if ln.startswith("reduced model")]
    assert row[0].split()[-2:] == ["nan", "FAIL"]
    assert as_json([dict(good, dae=math.nan)])["robots"][0]["checks"]["dae"]["error"] is None


def test_nan_is_not_dropped_by_the_running_maximum():
    from modelgen.validation import _rel, _worst

    assert math.isnan(_worst(0.0, math.nan)) and math.isnan(_worst(math.nan, 1.0))
    assert _worst(1e-16, 2e-16) == 2e-16
    assert math.isnan(_rel(np.array([np.nan]), np.array([1.0])))
    assert math.isnan(_rel(np.array([1.0]), np.array([np.inf])))


@pytest.mark.slow   # the default run: every shipped robot's figures in test_readme_claims, the CLI's refusals here
def test_shipped_robots_pass():
    result = _invoke(*ROBOTS)
    assert result.exit_code == 0, result.output
    header = result.stdout.splitlines()[0]
    for robot in ROBOTS:
        assert robot in header
    assert result.stdout.count(" ok") == len(ROBOTS) * len(CHECKS)


@pytest.mark.parametrize("args, needle", [
    (["no-such-robot"], "no-such-robot"),
    (["fivebar", "--samples", "0"], "--samples"),
    (["fivebar", "--frobnicate"], "No such option"),
])
def test_bad_arguments_exit_2_in_one_line(args, needle):
    result = _invoke(*args)
    assert result.exit_code == 2, result.output
    assert needle in result.output and "Traceback" not in result.output


def test_json_target_checked_before_any_work(tmp_path):
    result = _invoke("fivebar", "--json", tmp_path)
    assert result.exit_code == 2 and "--json" in result.output
    assert "validating" not in result.output
