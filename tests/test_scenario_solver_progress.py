"""Three things a new user trips over, through the command line: the GPC solver chosen in a scenario
file (``solver``, LTI and robot kinds, both backends and ``gpcgen export``), the LTI kind's progress
lines on stderr (both backends, the robot kind's format), and the title of a ``--robot`` run.
"""

from __future__ import annotations

import json
import re
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from controllers.experiments import lti
from controllers.experiments.lti_c import scenario_model, scenario_settings
from controllers.experiments.lti_scenario import parse_scenario
from controllers.experiments.robot_scenario import parse_robot_scenario, robot_title, with_robot
from controllers.experiments.scenario_file import DEFAULT_SOLVER, SCENARIO_DIR, SOLVERS
from controllers.gpc.riccati import GPC_SOLVERS
from controllers.loop.model import LOOP_SOLVERS
from conftest import slow_beyond

LTI_FILE = SCENARIO_DIR / "siso-offset.toml"
ROBOT_FILE = SCENARIO_DIR / "robot-s-curve.toml"
#: robot-s-curve cut to 0.1 s (100 samples), its path to 0.08 s after 0.01 s at rest.
SHORT_ROBOT = {"duration = 2.5": "duration = 0.1", "t_start = 0.1": "t_start = 0.01", "duration = 2.0": "duration = 0.08"}
#: The largest difference between the riccati and the condensed solver's logs of siso-offset, relative
#: to each signal's peak (y, u, du, the estimate), is 10 times the largest measured on either
#: backend: 1.1e-14 (python), 5.8e-15 (c). The unconstrained criterion has one minimiser; the two
#: solvers reach it by different rounding.
SOLVER_RTOL = 1.1e-13


def _lti_data(solver=None) -> dict:
    data = tomllib.loads(LTI_FILE.read_text())
    if solver is not None:
        for c in data["controller"]:
            c["solver"] = solver
    return data


def _with_solver(text: str, table_start: str, value: str) -> str:
    """``text`` with ``solver = value`` (a TOML value as written) after the first line starting
    ``table_start`` (a table header) and its keys."""
    lines = text.splitlines()
    i = next(j for j, line in enumerate(lines) if line.startswith(table_start))
    lines.insert(i + 1, f"solver = {value}")
    return "\n".join(lines) + "\n"


def _write_lti(tmp_path, value: str, name="lti.toml"):
    path = tmp_path / name
    path.write_text(_with_solver(LTI_FILE.read_text(), "[[controller]]", value), encoding="utf-8")
    return path


def _short_robot_text() -> str:
    text = ROBOT_FILE.read_text()
    for a, b in SHORT_ROBOT.items():
        text = text.replace(a, b, 1)
    return text.replace('plant = "robots/', f'plant = "{(SCENARIO_DIR / "robots").as_posix()}/')


def _refused(args, key: str, reason: str):
    res = CliRunner().invoke(cli.main, args)
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert f": {key}: " in lines[0] and reason in lines[0], lines[0]
    return lines[0]


# -- the solver key: accepted, refused ---------------------------------------------------------------


def test_the_choices_are_both_implementations_and_the_default_is_todays():
    assert SOLVERS == LOOP_SOLVERS == GPC_SOLVERS and DEFAULT_SOLVER == "condensed"
    sc = parse_scenario(_lti_data(), LTI_FILE)
    assert all(c.solver == "condensed" for c in sc.controllers)
    rs = parse_robot_scenario(tomllib.loads(ROBOT_FILE.read_text()), ROBOT_FILE)
    assert all(g.solver == "condensed" for g in rs.gpc.values())


@pytest.mark.parametrize("solver", slow_beyond(SOLVERS, keep=["riccati"]))
def test_lti_solver_accepted_reaches_both_backends(solver, tmp_path):
    sc = parse_scenario(_lti_data(solver), LTI_FILE)
    assert [c.solver for c in sc.controllers] == [solver, solver]
    for c in sc.controllers:
        gpc, _ = lti.build_controller(sc, c)      # the python backend's GPC
        assert gpc.solver == ("condensed" if solver == "auto" else solver)  # small sizes: auto is condensed
        spec = scenario_model(sc, tmp_path)
        loop = scenario_settings(sc, spec, c, "predictor")  # the c backend's and the export's settings
        assert loop.solver == solver
    path = _write_lti(tmp_path, json.dumps(solver))
    res = CliRunner().invoke(cli.main, ["simulate", str(path), "--backend", "python", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["controllers"]["absolute"]["solver"] == solver
    assert summary["controllers"]["incremental"]["solver"] == "condensed"  # the entry without the key


@pytest.mark.parametrize("solver", SOLVERS)
def test_robot_solver_accepted_reaches_the_loop(solver):
    from controllers.experiments.robot import loop_settings
    from controllers.experiments.robot_scenario import prepare
    from controllers.loop.model import robot_model
    from modelgen.codegen import generated_source

    data = tomllib.loads(ROBOT_FILE.read_text())
    data["gpc"]["global"]["solver"] = solver
    sc = parse_robot_scenario(data, ROBOT_FILE)
    assert sc.gpc["global"].solver == solver and sc.gpc["mechanical"].solver == "condensed"
    prep = prepare(sc)
    spec = robot_model(prep.model, "global", source=generated_source(prep.model))
    assert loop_settings(prep, "global", spec).solver == solver  # both backends run these settings


@pytest.mark.parametrize("value, reason", [('"qp"', "expected one of 'condensed', 'riccati', 'auto', got 'qp'"),
                                           ('"Riccati"', "expected one of 'condensed', 'riccati', 'auto'"),
                                           ("1", "expected a string, got an integer")])
def test_lti_bad_solver_is_refused_in_one_line(tmp_path, value, reason):
    path = _write_lti(tmp_path, value)
    out = tmp_path / "o"
    _refused(["simulate", str(path), "--out", str(out)], "controller[0].solver", reason)
    assert not out.exists()
    _refused(["export", str(path), "--out", str(tmp_path / "e"), "--controller", "absolute-predictor-input"],
             "controller[0].solver", reason)


def test_robot_bad_solver_is_refused_in_one_line(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(_with_solver(_short_robot_text(), "[gpc.global]", '"fast"'), encoding="utf-8")
    _refused(["simulate", str(path), "--backend", "python", "--out", str(tmp_path / "o")], "gpc.global.solver",
             "expected one of 'condensed', 'riccati', 'auto', got 'fast'")
    assert not (tmp_path / "o").exists()


def test_a_misspelt_solver_key_is_an_unknown_key_with_a_hint(tmp_path):
    path = tmp_path / "lti.toml"
    path.write_text(LTI_FILE.read_text().replace("lambda = 0.01\n", 'lambda = 0.01\nsolvr = "riccati"\n', 1))
    line = _refused(["simulate", str(path)], "controller[0].solvr", "unknown key (did you mean 'solver'?)")
    assert "solver" in line.split("expected one of", 1)[1]


# -- riccati gives the condensed solver's logs, on both backends --------------------------------------


def _largest_difference(a, b) -> float:
    worst = 0.0
    for field in ("y", "u", "du", "xhat"):
        x, y = getattr(a, field), getattr(b, field)
        assert x.shape == y.shape
        peak = np.max(np.abs(x), axis=0)
        worst = max(worst, float(np.max(np.max(np.abs(x - y), axis=0) / np.where(peak > 0, peak, 1.0))))
    return worst


@pytest.mark.parametrize("backend", ["python", "c"])
def test_riccati_gives_the_condensed_logs(backend):
    runs = {s: lti.run_scenario(parse_scenario(_lti_data(s), LTI_FILE), None, figures=False, backend=backend).runs
            for s in ("condensed", "riccati")}
    assert [r.name for r in runs["condensed"]] == [r.name for r in runs["riccati"]] and len(runs["riccati"]) == 8
    worst = max(_largest_difference(a.log, b.log) for a, b in zip(runs["condensed"], runs["riccati"]))
    assert 0.0 < worst <= SOLVER_RTOL, worst  # not 0: the other solver ran


# -- export ----------------------------------------------------------------------------------------------


@pytest.mark.slow   # the default run: the case carries the solver (test_robot_export_case_carries_the_solver)
def test_export_carries_the_riccati_solver(tmp_path):
    path = _write_lti(tmp_path, '"riccati"')
    out = tmp_path / "firmware"
    res = CliRunner().invoke(cli.main, ["export", str(path), "--out", str(out), "--controller",
                                        "absolute-predictor-input"])
    assert res.exit_code == 0, res.output
    header = (out / "controller_config.h").read_text()
    assert re.search(r"#define GPCGEN_CONFIG_SOLVER GPCGEN_SOLVER_RICCATI\b", header), header
    assert "dims->solver = GPCGEN_CONFIG_SOLVER;" in (out / "controller_config.c").read_text()


def test_export_of_the_default_keeps_the_condensed_solver(tmp_path):
    from controllers.experiments.registry import export_case

    case = export_case(LTI_FILE, "absolute-predictor-input", tmp_path)
    assert case.settings.solver == "condensed" and "solver" not in case.entries


def test_robot_export_case_carries_the_solver(tmp_path):
    from controllers.experiments.export_cases import robot_case

    data = tomllib.loads(ROBOT_FILE.read_text())
    data["gpc"]["global"]["solver"] = "riccati"
    case = robot_case(parse_robot_scenario(data, ROBOT_FILE), "gpc-global", tmp_path)
    assert case.settings.solver == case.settings.gpc_solver == "riccati"
    assert "solver" not in case.entries  # the folder writes it from the settings (GPCGEN_CONFIG_SOLVER)


# -- LTI progress on stderr ----------------------------------------------------------------------------


@pytest.mark.parametrize("backend", slow_beyond(["python", "c"], keep=["c"]))
def test_lti_progress_lines_on_stderr(backend, tmp_path, monkeypatch):
    import controllers.engine.simulate as engine

    monkeypatch.setattr(engine, "PROGRESS_AFTER_S", 0.0)  # report these short runs as a long scenario's
    res = CliRunner().invoke(cli.main, ["reproduce", "siso-offset", "--backend", backend, "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    lines = [line for line in res.stderr.splitlines() if " % (" in line]
    runs = [f"{c}-{o}-{case}" for case in ("input", "output") for c in ("absolute", "incremental")
            for o in ("predictor", "corrector-predictor")]
    for name in runs:  # every run ends with its 100 % line, once, in the robot kind's format
        assert lines.count(f"{name}: 100 % (401/401 samples)") == 1, lines
    assert all(re.fullmatch(r"[\w-]+: +\d+ % \(\d+/401 samples\)", line) for line in lines), lines
    if backend == "python":  # the engine's lines about every 10 % of each run
        assert "absolute-predictor-input:  19 % (80/401 samples)" in lines
    assert " % (" not in res.stdout  # progress goes to stderr only


def test_lti_progress_stays_quiet_on_a_quick_scenario(tmp_path, monkeypatch):
    import controllers.engine.simulate as engine

    monkeypatch.setattr(engine, "PROGRESS_AFTER_S", 3600.0)
    res = CliRunner().invoke(cli.main, ["reproduce", "siso-offset", "--backend", "python", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert " % (" not in res.stderr


# -- the title of a --robot run --------------------------------------------------------------------------


def test_robot_title_replaces_the_scenarios_robots_by_whole_words():
    names = ("platform-4rrr", "platform-4rrr-mismatch")
    assert robot_title("platform-4rrr on an S-curve", names, "fivebar") == "fivebar on an S-curve"
    assert robot_title("plant platform-4rrr-mismatch, model platform-4rrr.", names, "fivebar") == \
        "plant fivebar, model fivebar."
    assert robot_title("platform-4rrrx on an S-curve", names, "fivebar") == "platform-4rrrx on an S-curve (on fivebar)"
    assert robot_title("an S-curve", names, "my-scara") == "an S-curve (on my-scara)"


def test_with_robot_titles_the_scenario_with_that_robot():
    sc = parse_robot_scenario(tomllib.loads(ROBOT_FILE.read_text()), ROBOT_FILE)
    assert "platform-4rrr" in sc.title
    moved = with_robot(sc, "fivebar")
    assert moved.title == sc.title.replace("platform-4rrr", "fivebar") and "platform-4rrr" not in moved.title


def test_robot_option_run_is_titled_with_the_robot_run(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(_short_robot_text(), encoding="utf-8")
    out = tmp_path / "o"
    res = CliRunner().invoke(cli.main, ["simulate", str(path), "--robot", "fivebar", "--backend", "python",
                                        "--out", str(out)])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robot"] == summary["plant"] == "fivebar"
    assert summary["title"].startswith("Paper 001: fivebar on an S-curve") and "4rrr" not in summary["title"]
    assert f"{summary['title']}  (Ts = 0.001 s, 100 samples, backend python)" in res.stdout.splitlines()
