"""A user's own robot file through the same commands as the shipped robots (robot-s-curve --robot FILE).

The robot here is written in the test (a five-bar with other links and home pose, named like
nothing shipped); the scenario is a short robot-s-curve. Both backends run it; the S-curve is
re-centred at the robot's home pose and scaled to its workspace, and a path that leaves the
workspace is refused before anything runs, naming the first pose that fails.
"""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

import cli
import modelgen
from controllers.experiments.robot_scenario import FIT_MARGIN, fit_trajectory, load_robot_scenario
from controllers.experiments.scenario_file import SCENARIO_DIR
from modelgen.description import ROBOTS_DIR
from conftest import slow_beyond

SHORT = {"duration = 2.5": "duration = 0.35", "t_start = 0.1": "t_start = 0.02", "duration = 2.0": "duration = 0.3"}


@pytest.fixture(scope="module")
def user_files(tmp_path_factory):
    """``my_scara.toml`` (a robot of the user's) and a short robot-s-curve scenario next to it."""
    d = tmp_path_factory.mktemp("user")
    text = (ROBOTS_DIR / "fivebar.toml").read_text(encoding="utf-8")
    text = text.replace('name = "fivebar"', 'name = "my-scara"')
    text = text.replace("base = [-0.10, 0.0]", "base = [-0.08, 0.0]").replace("base = [0.10, 0.0]", "base = [0.08, 0.0]")
    text = text.replace("home = [0.0, 0.30]", "home = [0.01, 0.27]")
    (d / "my_scara.toml").write_text(text, encoding="utf-8")
    scen = (SCENARIO_DIR / "robot-s-curve.toml").read_text(encoding="utf-8")
    for a, b in SHORT.items():
        scen = scen.replace(a, b, 1)
    (d / "short.toml").write_text(scen, encoding="utf-8")
    shutil.copytree(SCENARIO_DIR / "robots", d / "robots")
    return d


def test_fit_centres_the_path_at_home_and_keeps_a_margin(user_files):
    sc = load_robot_scenario(user_files / "short.toml")
    model = modelgen.load(str(user_files / "my_scara.toml"))
    traj = fit_trajectory(sc, model)
    assert traj.center == pytest.approx(tuple(model.home)) and traj.phi is None  # 2 DOF: no orientation
    scale = traj.half_width / sc.trajectory.half_width
    assert 0 < scale <= 1 and traj.amplitude / sc.trajectory.amplitude == pytest.approx(scale, rel=1e-15)
    # the fitted path passes every check, and so does the path FIT_MARGIN times larger (the margin)
    traj.check(model, sc.Ts, sc.samples + 1)
    from dataclasses import replace

    replace(traj, half_width=FIT_MARGIN * traj.half_width, amplitude=FIT_MARGIN * traj.amplitude).check(
        model, 5 * sc.Ts, sc.samples // 5 + 2)


@pytest.mark.parametrize("backend", slow_beyond(["python", "c"], keep=[]))   # the default run: the next test runs both
def test_user_robot_runs_on_both_backends(user_files, backend, tmp_path):
    out = tmp_path / backend
    res = CliRunner().invoke(cli.main, ["simulate", str(user_files / "short.toml"), "--robot",
                                        str(user_files / "my_scara.toml"), "--backend", backend, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "S-curve centred at the home pose (0.01, 0.27) m" in res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robot"] == summary["plant"] == "my-scara" and summary["backend"] == backend
    conflict = summary["claims"][-1]
    assert conflict["quantity"] == "rms_antagonistic_Nm" and conflict["applicable"] is False
    assert "NOT APPLICABLE" in res.output  # two drives, two DOF: no null space, no conflict to judge
    m = summary["controllers"]
    assert m["gpc-global"]["rms_error_m"] < 0.05 * summary["path_length_m"]  # it tracks the fitted path
    # the user's robot was generated into the build folder, not into the shipped generated/
    assert not (modelgen.codegen.DEFAULT_OUT / "my-scara").exists()


def test_both_backends_agree_on_the_user_robot(user_files, tmp_path):
    logs = {}
    for backend in ("python", "c"):
        res = CliRunner().invoke(cli.main, ["simulate", str(user_files / "short.toml"), "--robot",
                                            str(user_files / "my_scara.toml"), "--backend", backend, "--out",
                                            str(tmp_path / backend)])
        assert res.exit_code == 0, res.output
        logs[backend] = np.genfromtxt(tmp_path / backend / "gpc-global.csv", delimiter=",", names=True)
    for col in ("x_x", "x_y", "u1_V", "u2_V"):
        a, b = logs["python"][col], logs["c"][col]
        # the two implementations order their operations differently; the loop amplifies rounding
        # by the stacked arrays' conditioning (about 1e5 here), so 1e-9 of each signal's peak
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(a)), col


def test_robot_key_may_name_a_file_relative_to_the_scenario(user_files, tmp_path):
    scen = (user_files / "short.toml").read_text(encoding="utf-8")
    scen = scen.replace('robot = "platform-4rrr"', 'robot = "my_scara.toml"')
    scen = scen.replace('plant = "robots/platform-4rrr-mismatch.toml"', 'plant = "my_scara.toml"')
    scen = re.sub(r"center = \[0.0, 0.0\]", "center = [0.01, 0.27]", scen)
    scen = scen.replace("phi = 0.0\n", "").replace("half_width = 0.06", "half_width = 0.02")
    scen = scen.replace("amplitude = 0.04", "amplitude = 0.01")
    (user_files / "relative.toml").write_text(scen, encoding="utf-8")
    res = CliRunner().invoke(cli.main, ["simulate", str(user_files / "relative.toml"), "--backend", "python",
                                        "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["robot"] == "my-scara"


def test_unreachable_path_is_refused_before_running(user_files, tmp_path):
    scen = (user_files / "short.toml").read_text(encoding="utf-8").replace("center = [0.0, 0.0]", "center = [0.5, 0.0]")
    (user_files / "far.toml").write_text(scen, encoding="utf-8")
    res = CliRunner().invoke(cli.main, ["simulate", str(user_files / "far.toml"), "--backend", "python",
                                        "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "Traceback" not in res.output
    line = res.output.strip()
    assert "\n" not in line and "trajectory" in line and "t = 0 s" in line and "cannot reach" in line
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())  # nothing ran
