"""The identify scenario kind (controllers/experiments/identify_scenario.py, scenarios/robot-identify.toml).

- the file's keys are checked: an unknown key, a missing one, a base that is no robot scenario are
  refused in one line;
- slow: a short run through ``gpcgen simulate`` writes the plant with the stated friction, the log,
  the identified robot, both GPC runs and a summary whose plant base parameters are the written
  plant file's, recomputed here.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from controllers.experiments.scenario_file import SCENARIO_DIR


def _copy(tmp_path, text_edit=None):
    path = tmp_path / "robot-identify.toml"
    text = (SCENARIO_DIR / "robot-identify.toml").read_text()
    path.write_text(text if text_edit is None else text_edit(text))
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("[friction]\n", "[friction]\nmotor_friction = 1\n"), "friction.motor_friction"),
    (lambda t: t.replace("joint_coulomb_friction = 0.05\n", ""), "friction.joint_coulomb_friction"),
    (lambda t: t.replace('base = "robot-s-curve"', 'base = "no-such-scenario.toml"'), "scenario.base"),
    (lambda t: t.replace("duration = 60.0", "duration = -1.0"), "scenario.duration"),
])
def test_bad_keys_are_refused_in_one_line(tmp_path, edit, message):
    res = CliRunner().invoke(cli.main, ["simulate", str(_copy(tmp_path, edit)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], res.output


@pytest.mark.slow
def test_a_short_run_writes_its_files_and_summary(tmp_path):
    from modelgen.base_parameters import base_parameters
    from modelgen.description import load_description
    from modelgen.model import load
    from modelgen.regressor import parameter_values

    path = _copy(tmp_path, lambda t: t.replace("duration = 60.0", "duration = 8.0"))
    shutil.copytree(SCENARIO_DIR / "robots", tmp_path / "robots")
    out = tmp_path / "out"
    res = CliRunner().invoke(cli.main, ["simulate", str(path), "--out", str(out)])
    assert res.exit_code == 0, res.output
    for name in ("plant.toml", "excite.csv", "excite.json", "identified.toml", "identified.json", "summary.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    plant = load_description(out / "plant.toml")
    for arm in plant.arms:
        assert arm.drive.joint_viscous_friction == 0.02 and arm.drive.joint_coulomb_friction == 0.05
    bp = base_parameters(load("platform-4rrr"))
    truth = bp.K @ parameter_values(plant)
    rows = summary["base_parameters"]
    assert [r["name"] for r in rows] == [b.name for b in bp.base]
    assert np.allclose([r["plant"] for r in rows], truth, rtol=1e-12, atol=1e-15)
    for r in rows:
        assert r["error_over_std"] == pytest.approx((r["identified"] - r["plant"]) / r["std"], rel=1e-12)
    assert set(summary["gpc_global"]) == {"nominal", "identified"}
    for m in summary["gpc_global"].values():
        assert 0 < m["rms_error_m"] <= m["peak_error_m"] and m["rms_current_A"] > 0
    assert "identified model" in res.stdout and "nominal model" in res.stdout
