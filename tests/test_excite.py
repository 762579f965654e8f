"""``gpcgen excite`` (controllers/experiments/excite.py): the closed-loop excitation and its log.

- the log's columns are documented and hold what they say: without noise the pose and currents are the
  plant's true state, the joint angles the independent law-of-cosines inverse kinematics of it;
- with the default noise the differences are the stated standard deviations;
- the condition number is printed; bad options are refused in one line.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from controllers.experiments.excite import CURRENT_STD, excite, log_columns
from controllers.robot.excitation import design_excitation

from robot_reference import law_of_cosines_ik


@pytest.fixture(scope="module")
def design():
    import modelgen

    return design_excitation(modelgen.load("fivebar"), candidates=10, refine=20)


def test_the_noise_free_log_is_the_plants_state(design):
    run = excite("fivebar", "fivebar", 0.3, noise="none", backend="python", design=design)
    i, m = 2, 2
    assert run.t.size == 300 and run.pose.shape == (300, i) and run.current.shape == (300, m)
    assert np.array_equal(run.pose, run.X[:, :i])
    kt = np.array([j.drive.torque_constant for j in run.plant.description.driven_joints])
    assert np.array_equal(run.current, run.X[:, 2 * i:] / kt)
    idx = list(run.plant.description.driven_joint_indices)
    ik = np.array([np.asarray(law_of_cosines_ik(run.plant.description, x)).ravel()[idx] for x in run.X[::30, :i]])
    assert np.max(np.abs(ik - run.joints[::30])) <= 1e-12          # two constructions of the same angles
    assert np.max(np.abs(run.voltage)) > 0 and np.max(np.abs(run.pose - run.pose[0])) > 1e-5   # it moves


def test_the_default_noise_has_the_stated_deviations(design):
    run = excite("fivebar", "fivebar", 0.5, noise="default", seed=3, backend="python", design=design)
    i = 2
    kt = np.array([j.drive.torque_constant for j in run.plant.description.driven_joints])
    n = run.t.size
    for got, want in ((run.pose - run.X[:, :i], 1e-5), (run.current - run.X[:, 2 * i:] / kt, CURRENT_STD)):
        std = got.std(axis=0)
        # the sample deviation of n normal draws is within 5 / sqrt(2 n) of the truth but once in 3e6
        assert np.all(np.abs(std / want - 1) <= 5 / np.sqrt(2 * n)), std
    assert run.settings["noise_std"]["current"] == CURRENT_STD and run.settings["seed"] == 3


def test_the_command_writes_the_log_and_its_json(tmp_path):
    out = tmp_path / "log.csv"
    res = CliRunner().invoke(cli.main, ["excite", "fivebar", "--plant", "fivebar", "--duration", "0.2", "--noise",
                                        "none", "--backend", "python", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "condition number of the column-scaled base regressor" in res.stdout
    header = out.read_text().splitlines()[0].split(",")
    side = json.loads(out.with_suffix(".json").read_text())
    import modelgen

    assert header == list(log_columns(modelgen.load("fivebar"))) == list(side["columns"])
    assert header == ["t", "x", "y", "x_ref", "y_ref", "th1p", "th2p", "v1", "v2", "i1", "i2"]
    assert len(out.read_text().splitlines()) == 201
    from controllers.robot.excitation import FourierTrajectory

    table = np.loadtxt(out, delimiter=",", skiprows=1)
    ex = side["excitation"]
    traj = FourierTrajectory(center=np.array(ex["center"]), a=np.array(ex["a"]), b=np.array(ex["b"]),
                             period=ex["period"])
    # the commanded pose is the excitation written in the JSON, to the CSV's round trip of a float
    assert np.allclose(table[:, 3:5], traj.pose(table[:, 0]), rtol=0, atol=1e-15)
    assert side["excitation"]["condition_number"] > 1 and side["noise"] == "none"


@pytest.mark.parametrize("args, message", [
    (["--duration", "0"], "--duration: expected at least one sample"),
    (["--duration", "1", "--noise", "loud"], "'loud' is not one of 'none', 'default'"),
])
def test_bad_options_are_refused_in_one_line(tmp_path, args, message):
    res = CliRunner().invoke(cli.main, ["excite", "fivebar", "--plant", "fivebar", *args, "--out",
                                        str(tmp_path / "log.csv")])
    assert res.exit_code == 2 and message in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "log.csv").exists()
