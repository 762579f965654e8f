"""Scenario files of every kind through the command line: dispatch by the declared kind, and the refusals.

A file says its kind on its first line; the CLI reads it with that kind's reader and runs it with
that kind's runner, never by the file's name. A wrong, missing or unknown kind, an unknown key
and a robot file that does not exist are each refused with one line naming the file and the key,
exit status 2, no traceback.
"""

from __future__ import annotations

import re
import shutil

import pytest
from click.testing import CliRunner

import cli
from controllers.experiments.scenario_file import KINDS, SCENARIO_DIR

#: A shipped file of each kind.
SHIPPED = {"lti": "siso-offset", "robot": "robot-s-curve", "mapc": "mapc-tracking", "identify": "robot-identify"}


def _copy(tmp_path, kind, name=None):
    """The shipped scenario of ``kind`` copied into ``tmp_path`` (as ``name``), with its robots folder."""
    src = SCENARIO_DIR / f"{SHIPPED[kind]}.toml"
    dst = tmp_path / (name or src.name)
    shutil.copy(src, dst)
    if kind == "robot":
        shutil.copytree(SCENARIO_DIR / "robots", tmp_path / "robots", dirs_exist_ok=True)
    return dst


def _refused(args, *expected):
    res = CliRunner().invoke(cli.main, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    assert "Traceback" not in res.output
    for text in expected:
        assert text in lines[0], (text, lines[0])
    return lines[0]


def test_every_shipped_scenario_declares_its_kind():
    import tomllib

    for path in sorted(SCENARIO_DIR.glob("*.toml")):
        first = next(ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#"))
        assert re.fullmatch(r'kind = "(lti|robot|mapc|identify)"', first), (path.name, first)
        assert tomllib.loads(path.read_text(encoding="utf-8"))["kind"] in KINDS


@pytest.mark.parametrize("kind", KINDS)
def test_missing_kind_is_refused(tmp_path, kind):
    path = _copy(tmp_path, kind)
    path.write_text(re.sub(r'^kind = "\w+"\n', "", path.read_text(encoding="utf-8"), count=1, flags=re.M))
    _refused(["simulate", str(path)], str(path), "kind: required key is missing")


@pytest.mark.parametrize("kind", KINDS)
def test_unknown_kind_is_refused(tmp_path, kind):
    path = _copy(tmp_path, kind)
    path.write_text(path.read_text(encoding="utf-8").replace(f'kind = "{kind}"', 'kind = "nmpc"', 1))
    _refused(["simulate", str(path)], str(path), "kind: expected one of lti, robot, mapc, identify, got a string ('nmpc')")


@pytest.mark.parametrize("kind,other", [("lti", "robot"), ("robot", "mapc"), ("mapc", "lti")])
def test_wrong_kind_is_read_as_the_kind_it_declares_and_refused(tmp_path, kind, other):
    """A file declaring another kind than its tables are for is read as that kind and refused by it."""
    path = _copy(tmp_path, kind)
    path.write_text(path.read_text(encoding="utf-8").replace(f'kind = "{kind}"', f'kind = "{other}"', 1))
    line = _refused(["simulate", str(path)], str(path))
    assert "required key is missing" in line or "unknown key" in line


@pytest.mark.parametrize("kind,table", [("lti", "kalman"), ("robot", "pid"), ("mapc", "setpoint")])
def test_unknown_key_is_refused(tmp_path, kind, table):
    path = _copy(tmp_path, kind)
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace(f"[{table}]\n", f"[{table}]\nmisspelt_key = 1\n", 1))
    _refused(["simulate", str(path)], str(path), f"{table}.misspelt_key", "unknown key")


def test_missing_robot_file_is_refused(tmp_path):
    path = _copy(tmp_path, "robot")
    path.write_text(path.read_text(encoding="utf-8").replace('plant = "robots/platform-4rrr-mismatch.toml"',
                                                           'plant = "robots/no-such-robot.toml"'))
    _refused(["simulate", str(path)], str(path), "scenario.robot / scenario.plant", "no-such-robot.toml",
             "no such file")


def test_robot_option_is_refused_for_other_kinds(tmp_path):
    _refused(["simulate", str(_copy(tmp_path, "lti")), "--robot", "fivebar"], "--robot", "not an option")


def test_c_backend_is_refused_for_mapc(tmp_path):
    _refused(["simulate", str(_copy(tmp_path, "mapc")), "--backend", "c"], "--backend", "no C backend")


def test_dispatch_ignores_the_file_name(tmp_path):
    """An LTI scenario saved under a robot-looking name runs as the LTI kind it declares."""
    path = _copy(tmp_path, "lti", "robot-s-curve.toml")
    res = CliRunner().invoke(cli.main, ["simulate", str(path), "--backend", "python", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert "Paper 000" in res.output and (tmp_path / "o" / "summary.json").is_file()
    import json

    assert json.loads((tmp_path / "o" / "summary.json").read_text())["scenario"] == "siso-offset"


def test_simulate_writes_to_out_scenario_by_default(tmp_path, monkeypatch):
    path = _copy(tmp_path, "lti")
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(cli.main, ["simulate", str(path), "--backend", "python"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "siso-offset" / "summary.json").is_file()
    assert "to out/siso-offset" in res.output
