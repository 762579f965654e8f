"""Runs started together share the build folder safely: the same logs as when each runs alone.

Four simulations of different scenarios (two LTI scenarios on the compiled loop, whose harnesses
and generated models are built into the same folder at the same time; a MAPC experiment; a
short robot run on the compiled loop with a robot that needs its own generated code) are started
at once as separate processes in a fresh build folder (``GPCGEN_BUILD_DIR``), and their CSV logs
are compared byte for byte with those of the same runs made one after the other in another
fresh build folder.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from controllers.experiments.scenario_file import SCENARIO_DIR
from modelgen.cbuild import BUILD_DIR_VARIABLE
from modelgen.description import ROBOTS_DIR

ROOT = Path(__file__).resolve().parent.parent


def _robot_files(folder: Path) -> tuple[Path, Path]:
    text = (ROBOTS_DIR / "fivebar.toml").read_text(encoding="utf-8").replace('name = "fivebar"', 'name = "par-scara"')
    robot = folder / "par_scara.toml"
    robot.write_text(text, encoding="utf-8")
    scen = (SCENARIO_DIR / "robot-s-curve.toml").read_text(encoding="utf-8")
    for a, b in {"duration = 2.5": "duration = 0.2", "t_start = 0.1": "t_start = 0.02",
                 "duration = 2.0": "duration = 0.15"}.items():
        scen = scen.replace(a, b, 1)
    (folder / "robots").mkdir(exist_ok=True)
    (folder / "robots" / "platform-4rrr-mismatch.toml").write_text(
        (SCENARIO_DIR / "robots" / "platform-4rrr-mismatch.toml").read_text(encoding="utf-8"), encoding="utf-8")
    short = folder / "short.toml"
    short.write_text(scen, encoding="utf-8")
    return robot, short


def _commands(folder: Path, out: Path) -> dict[str, list[str]]:
    robot, short = _robot_files(folder)
    run = [sys.executable, "-c", "import cli; cli.main()"]
    return {
        "siso": run + ["simulate", str(SCENARIO_DIR / "siso-offset.toml"), "--backend", "c", "--out", str(out / "siso")],
        "mimo": run + ["simulate", str(SCENARIO_DIR / "mimo-offset.toml"), "--backend", "c", "--out", str(out / "mimo")],
        "mapc": run + ["reproduce", "mapc-tracking", "--out", str(out / "mapc")],
        "robot": run + ["simulate", str(short), "--robot", str(robot), "--backend", "c", "--out", str(out / "robot")],
    }


def _env(build: Path) -> dict:
    return dict(os.environ, **{BUILD_DIR_VARIABLE: str(build), "PYTHONPATH": str(ROOT)})


def _logs(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*.csv")) if "c-harness" not in p.parts}


@pytest.mark.slow
def test_four_runs_at_once_match_the_runs_alone(tmp_path):
    alone, together = tmp_path / "alone", tmp_path / "together"
    for d in (alone, together):
        d.mkdir()
    for name, cmd in _commands(alone, alone / "out").items():
        proc = subprocess.run(cmd, cwd=ROOT, env=_env(alone / "build"), capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, (name, proc.stderr[-2000:])
    procs = {name: subprocess.Popen(cmd, cwd=ROOT, env=_env(together / "build"), stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
             for name, cmd in _commands(together, together / "out").items()}
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=900)
        assert proc.returncode == 0, (name, err[-2000:])
    a, b = _logs(alone / "out"), _logs(together / "out")
    assert set(a) == set(b) and len(a) >= 4 + 4 + 2 + 3
    for key in a:
        assert a[key] == b[key], key
