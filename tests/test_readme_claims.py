"""The README's other claims, each checked by a run: the MIMO plant's divergence with Nu = N - 1,
the validation figures of every shipped robot, ``gpcgen demo --validate-only`` and the benchmarks
printing their tables and verdicts (not their times)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from controllers.experiments.scenario_file import SCENARIO_DIR
from modelgen.validation import CHECKS, validate

from conftest import ROBOTS

#: The validation figures the README prints are at most 2.3e-15 (relative); 1e-13 is within two
#: orders of them.
VALIDATION_BOUND = 1e-13


def _mimo(tmp_path, Nu):
    text = (SCENARIO_DIR / "mimo-offset.toml").read_text()
    assert text.count("Nu = 3\n") == 2
    path = tmp_path / f"mimo-nu{Nu}.toml"
    path.write_text(text.replace("Nu = 3\n", f"Nu = {Nu}\n"))
    out = tmp_path / f"out-nu{Nu}"
    result = CliRunner().invoke(cli.main, ["simulate", str(path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return json.loads((out / "summary.json").read_text())


def test_mimo_plant_diverges_with_a_long_control_horizon(tmp_path):
    """README: "The 2 x 2 plant with a zero at s = +0.5 needs a short control horizon (N = 30,
    Nu = 3); with Nu = N - 1 its incremental loop diverges." Same scenario, only Nu changed."""
    short, long_ = _mimo(tmp_path, 3), _mimo(tmp_path, 29)
    for name, r in short["runs"].items():
        assert np.isfinite(r["peak_input"]) and r["peak_input"] < 10.0, (name, r["peak_input"])
        if r["algorithm"] == "incremental":
            assert np.abs(r["steady_state_error"]).max() < 1e-9, name
    incremental = [r for r in long_["runs"].values() if r["algorithm"] == "incremental"]
    assert len(incremental) == 2
    for r in incremental:     # diverged: non-finite, or errors 1e6 times the disturbance (0.5)
        e = np.abs(r["steady_state_error"]).max()
        assert not np.isfinite(e) or e > 5e5, e


@pytest.mark.parametrize("robot", ROBOTS)
def test_validation_figures_of_every_shipped_robot(robot):
    figures = validate(robot, samples=2)
    for key, _ in CHECKS:
        assert np.isfinite(figures[key]) and 0.0 <= figures[key] < VALIDATION_BOUND, (robot, key, figures[key])


@pytest.mark.slow
def test_demo_validate_only(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli.main, ["demo", "--validate-only"])
    assert result.exit_code == 0, result.output
    assert "largest error" in result.output
    for robot in ROBOTS:
        assert robot in result.output
    assert "robot-s-curve" not in result.output.split("largest error")[1]


@pytest.mark.slow
def test_bench_model_prints_its_table():
    result = CliRunner().invoke(cli.main, ["bench", "model", "fivebar"])
    assert result.exit_code == 0, result.output
    assert "fivebar" in result.output


@pytest.mark.slow
def test_bench_controller_c_quick_prints_its_table():
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--quick"])
    assert result.exit_code == 0, result.output
    assert result.output.strip()
