"""What can be decided before running is decided before running, on both backends, through the command line.

Each case is refused with exit status 2 and one line naming the key, before anything is written:
the work folder and the build folder (``GPCGEN_BUILD_DIR``, fresh per test) are compared before and
after, as in ``tests/test_refusals.py``, whose helpers these tests share. A scenario case runs on
``--backend c`` and ``--backend python`` and must give the same line on both. The one line also
shows that nothing ran first: a run prints its progress, and numpy's warnings would be more lines.
"""

from __future__ import annotations

import os

import pytest
from click.testing import CliRunner

import cli
from controllers.experiments.scenario_file import C_INT_MAX, MAX_HORIZON, MAX_SAMPLES, MAX_SIGNAL, SCENARIO_DIR
from modelgen.names import RESERVED_WORDS
from modelgen.tomltable import MAX_NESTING
from test_refusals import _robot, _scenario, place, refused, snapshot  # noqa: F401  (place: the fixture)
from conftest import slow_beyond

BACKENDS = ("c", "python")


def _robot_scenario(work, name, edits, extra=""):
    """``robot-s-curve`` edited, with its robot files beside it (the plant is a relative path)."""
    import shutil

    if not (work / "robots").exists():
        shutil.copytree(SCENARIO_DIR / "robots", work / "robots")
    path = _scenario(work, name, edits, "robot-s-curve")
    if extra:
        path.write_text(path.read_text(encoding="utf-8") + extra, encoding="utf-8")
    return path


def _on_both_backends(place, path, *expected):
    lines = {b: refused(place, ["simulate", str(path), "--backend", b, "--out", "o"], str(path), *expected)
             for b in BACKENDS}
    assert lines["c"] == lines["python"], lines
    return lines["c"]


# -- 1 bounds that no first input can meet ---------------------------------------------------------

LTI_CONTROLLER = "Nu = 10\nlambda = 0.01\n"        # the end of the first controller of siso-offset

REACH_CASES = [
    ("lti-u_min", "lti", "\n[controller.constraints]\nu_min = 1.0\ndu_max = 0.5\n",
     "controller[0].constraints.u_min", "u_min[0] = 1 > u(-1) + du_max[0] = 0.5"),
    ("lti-u_max", "lti", "\n[controller.constraints]\nu_max = [-1.0]\ndu_min = -0.25\n",
     "controller[0].constraints.u_max", "u_max[0] = -1 < u(-1) + du_min[0] = -0.25"),
    ("robot-global", "robot", '\n[gpc.global.constraints]\nu_min = "-max_voltage"\nu_max = -2.0\ndu_min = -1.0\n'
     "du_max = 1.0\n", "gpc.global.constraints.u_max", "u_max[0] = -2 < u(-1) + du_min[0] = -1"),
    ("robot-mechanical", "robot", "\n[gpc.mechanical.constraints]\nu_min = 0.5\ndu_max = 0.1\n",
     "gpc.mechanical.constraints.u_min", "u_min[0] = 0.5 > u(-1) + du_max[0] = 0.1"),
]


@pytest.mark.parametrize("case,kind,table,key,reason", slow_beyond(REACH_CASES, keep=[c for c in REACH_CASES if c[0] != "robot-mechanical"],
                                                             ids=lambda c: c[0]))
def test_bounds_no_first_input_meets_are_refused(place, case, kind, table, key, reason):
    if kind == "lti":
        path = _scenario(place[0], "s", [(LTI_CONTROLLER, LTI_CONTROLLER + table)])
    else:
        path = _robot_scenario(place[0], "r", [], extra=table)
    line = _on_both_backends(place, path, key, reason)
    assert "u(-1) = 0" in line


# -- 2 counts the C loop keeps in an int -----------------------------------------------------------

BIG = C_INT_MAX + 1
INT_CASES = [
    ("lti-kalman", "lti", [("max_iter = 10000", f"max_iter = {BIG}")], "", "kalman.max_iter", "iterations"),
    ("lti-qp", "lti", [(LTI_CONTROLLER, LTI_CONTROLLER + f"\n[controller.constraints]\nu_max = 2.0\nmax_iter = {BIG}\n")],
     "", "controller[0].constraints.max_iter", "active-set changes per sample"),
    ("lti-qp-huge", "lti", [(LTI_CONTROLLER, LTI_CONTROLLER + "\n[controller.constraints]\nmax_iter = 10000000000\n")],
     "", "controller[0].constraints.max_iter", "got 10,000,000,000"),
    ("robot-kalman", "robot", [("max_iter = 10000", f"max_iter = {BIG}")], "", "kalman.max_iter", "iterations"),
    ("robot-sweeps", "robot", [("kalman_sweeps = 1", f"kalman_sweeps = {BIG}")], "", "gpc.mechanical.kalman_sweeps",
     "updates per sample"),
    ("robot-qp", "robot", [], f"\n[gpc.global.constraints]\nu_max = 30.0\nmax_iter = {BIG}\n",
     "gpc.global.constraints.max_iter", "active-set changes per sample"),
]


@pytest.mark.parametrize("case,kind,edits,extra,key,units", INT_CASES, ids=[c[0] for c in INT_CASES])
def test_counts_over_the_c_int_are_refused_in_their_units(place, case, kind, edits, extra, key, units):
    if kind == "lti":
        path = _scenario(place[0], "s", edits)
    else:
        path = _robot_scenario(place[0], "r", edits, extra)
    _on_both_backends(place, path, key, f"at most {C_INT_MAX:,} ", units)


def test_the_largest_c_int_is_accepted():
    import tomllib

    from controllers.experiments.lti_scenario import parse_scenario

    data = tomllib.loads((SCENARIO_DIR / "siso-offset.toml").read_text(encoding="utf-8"))
    data["kalman"]["max_iter"] = C_INT_MAX
    data["controller"][0]["constraints"] = {"u_max": 2.0, "max_iter": C_INT_MAX}
    sc = parse_scenario(data, "largest.toml")
    assert sc.kalman.max_iter == C_INT_MAX and sc.controllers[0].constraints.max_iter == C_INT_MAX


# -- 3 horizons of the horizons benchmark ----------------------------------------------------------


@pytest.mark.parametrize("horizons", [f"10,{MAX_HORIZON + 1}", "100000"])
def test_benchmark_horizons_over_the_limit_are_refused_before_running(place, horizons):
    work, build = place
    before = snapshot(work, build)
    res = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--rows", "horizons", "--horizons",
                                        horizons, "--no-acados", "--no-robot"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1, res.output                 # refused before any row or progress line
    assert lines[0].startswith("error: --horizons: ") and f"at most {MAX_HORIZON:,} samples" in lines[0]
    assert snapshot(work, build) == before


def test_benchmark_horizons_are_checked_by_the_module():
    from controllers.bench.horizons import HorizonError, check_horizons

    assert check_horizons([10, MAX_HORIZON]) == (10, MAX_HORIZON)
    with pytest.raises(HorizonError, match=rf"^--horizons: .*at most {MAX_HORIZON:,} samples, got 1,001$"):
        check_horizons([MAX_HORIZON + 1])


# -- 4 generate refuses what validate refuses ------------------------------------------------------


def test_generate_refuses_what_validate_refuses_before_writing(place):
    """A mass of 1e308 is finite at home without gravity but not under the validation's gravity."""
    path = _robot(place[0], "robot", [("mass = 0.10 ", "mass = 1e308 ")])
    line = refused(place, ["generate", str(path), "--out", "gen"], str(path), "(model)", "not finite")
    assert not (place[0] / "gen").exists()
    # validate says the same, in the same one line, before its progress line
    assert refused(place, ["validate", str(path)]) == line


def test_generate_check_refuses_it_too(place):
    path = _robot(place[0], "robot", [("mass = 0.10 ", "mass = 1e308 ")])
    refused(place, ["generate", str(path), "--out", "gen", "--check"], "(model)", "not finite")
    assert not (place[0] / "gen").exists()


def test_a_bad_robot_among_good_ones_leaves_every_output_unwritten(place):
    good = _robot(place[0], "good", [('name = "fivebar"', 'name = "goodbar"')])
    bad = _robot(place[0], "bad", [('name = "fivebar"', 'name = "badbar"'), ("mass = 0.10 ", "mass = 1e308 ")])
    refused(place, ["generate", str(good), str(bad), "--out", "gen"], str(bad), "not finite")
    assert not (place[0] / "gen").exists()


# -- 5 nesting -------------------------------------------------------------------------------------

DEEP = 5000
NESTING_CASES = [
    ("scenario-arrays", "scenario", 'kind = "lti"\nx = ' + "[" * DEEP + "]" * DEEP + "\n"),
    ("scenario-tables", "scenario", 'kind = "lti"\nx = ' + "{a = " * DEEP + "1" + "}" * DEEP + "\n"),
    ("robot-arrays", "robot", "schema = 1\nname = " + "[" * DEEP + "]" * DEEP + "\n"),
    ("robot-tables", "robot", "schema = 1\n[platform]\nmass = " + "{a = " * DEEP + "1" + "}" * DEEP + "\n"),
]


@pytest.mark.parametrize("case,what,text", NESTING_CASES, ids=[c[0] for c in NESTING_CASES])
def test_deeply_nested_toml_is_one_line(place, case, what, text):
    path = place[0] / "deep.toml"
    path.write_text(text, encoding="utf-8")
    args = (["simulate", str(path), "--backend", "python", "--out", "o"] if what == "scenario"
            else ["inspect", str(path)])
    refused(place, args, str(path), "(syntax)", f"at most {MAX_NESTING} levels")


def test_nesting_up_to_the_limit_is_read_and_brackets_in_strings_do_not_count():
    from modelgen.tomltable import decode_toml

    deep = decode_toml(("x = " + "[" * MAX_NESTING + "]" * MAX_NESTING).encode(), "f")
    assert isinstance(deep["x"], list)
    text = 'a = "' + "[" * 500 + '"\nb = \'' + "{" * 500 + "'\n# " + "[" * 500 + '\nc = """\n' + "[" * 500 + '"""\n'
    assert set(decode_toml(text.encode(), "f")) == {"a", "b", "c"}


# -- 6 names CasADi reserves -----------------------------------------------------------------------


@pytest.mark.parametrize("word", RESERVED_WORDS)
def test_names_casadi_reserves_are_refused_by_the_naming_rule(place, word):
    path = _robot(place[0], "robot", [('name = "fivebar"', f'name = "{word}"')])
    for command in (["generate", str(path), "--out", "gen"], ["inspect", str(path)]):
        refused(place, command, str(path), "name: expected", "CasADi reserves", "'null', 'jac', 'hess'")
    scen = _scenario(place[0], "s", [('name = "siso-offset"', f'name = "{word.upper()}"')])
    refused(place, ["simulate", str(scen), "--backend", "python", "--out", "o"], "scenario.name", "CasADi reserves")


def test_the_reserved_words_are_those_casadi_refuses():
    import casadi as ca

    for word in RESERVED_WORDS:
        with pytest.raises(RuntimeError):
            ca.CodeGenerator(f"{word}.c")
    for fine in ("main", "int", "casadi_real", "jac_x", "hessian"):
        ca.CodeGenerator(f"{fine}.c")


def test_readme_and_docs_state_one_naming_rule():
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    rule = ("letters and digits in groups joined by single `-`, starting with a letter, at most 48 characters, "
            "not starting with `casadi` or `gpcgen`, and not one of the words CasADi reserves, `null`, `jac` and "
            "`hess`")
    for doc in ("README.md", "docs/robot-format.md", "docs/scenarios.md"):
        text = " ".join((root / doc).read_text(encoding="utf-8").split())
        assert rule in text, doc


# -- 7 setpoints far beyond any physical value -----------------------------------------------------

SIGNAL_CASES = [
    ("step", [("value = [1.0]", "value = [1e300]")], "reference.step[0].value[0]", "a setpoint"),
    ("initial", [("initial = [0.0]", "initial = [-1e300]")], "reference.initial[0]", "a setpoint"),
    ("disturbance", [("value = [-0.5]", "value = [1e300]")], "case[0].disturbance[0].value[0]", "a disturbance"),
]


@pytest.mark.parametrize("case,edits,key,what", SIGNAL_CASES, ids=[c[0] for c in SIGNAL_CASES])
def test_setpoints_that_overflow_the_criterion_are_refused_on_both_backends(place, case, edits, key, what):
    path = _scenario(place[0], "s", edits)
    _on_both_backends(place, path, key, f"{what} of magnitude at most {MAX_SIGNAL:g}")


def test_a_mapc_setpoint_that_overflows_is_refused(place):
    path = _scenario(place[0], "m", [("high = 1.0", "high = 1e300")], "mapc-tracking")
    refused(place, ["simulate", str(path), "--out", "o"], "setpoint.high", f"at most {MAX_SIGNAL:g}")


# -- 8 files that are not regular files, and limits in their own units -----------------------------


def _special(work, what):
    if what == "device":
        return "/dev/zero"
    path = work / f"{what}.toml"
    if what == "fifo":
        os.mkfifo(path)
    else:
        path.mkdir()
    return str(path)


@pytest.mark.parametrize("what,reason", [("device", "not a regular file (a character device)"),
                                         ("fifo", "not a regular file (a FIFO)")])
def test_a_scenario_that_is_not_a_regular_file_says_so(place, what, reason):
    path = _special(place[0], what)
    for backend in BACKENDS:
        refused(place, ["simulate", path, "--backend", backend, "--out", "o"], path, "(file)", reason)
    refused(place, ["export", path, "--out", "ex"], path, "(file)", reason)


def test_a_scenario_folder_is_refused_as_a_directory(place):
    path = _special(place[0], "folder")
    refused(place, ["simulate", path, "--out", "o"], "directory")


@pytest.mark.parametrize("what,reason", [("device", "a character device"), ("fifo", "a FIFO"),
                                         ("folder", "a directory")])
def test_a_robot_that_is_not_a_regular_file_says_so(place, what, reason):
    work = place[0]
    robot = _special(work, what)
    path = _robot_scenario(work, "r", [])
    refused(place, ["simulate", str(path), "--robot", robot, "--out", "o"], "--robot", f"not a regular file ({reason})")
    plant = _robot_scenario(work, "p", [('plant = "robots/platform-4rrr-mismatch.toml"', f'plant = "{robot}"')])
    refused(place, ["simulate", str(plant), "--out", "o"], "scenario.plant", f"not a regular file ({reason})")


@pytest.mark.parametrize("what,reason", [("device", "not a regular file (a character device)"),
                                         ("fifo", "not a regular file (a FIFO)")])
def test_a_robot_file_argument_that_is_not_a_regular_file_says_so(place, what, reason):
    robot = _special(place[0], what)
    for command in (["inspect", robot], ["generate", robot, "--out", "gen"], ["validate", robot]):
        refused(place, command, robot, reason)


def test_a_run_over_the_limit_is_counted_in_samples(place):
    path = _scenario(place[0], "s", [("duration = 40.0", "duration = 1000000.0")])   # 10^7 steps + the first
    refused(place, ["simulate", str(path), "--backend", "python", "--out", "o"], "scenario.duration",
            f"at most {MAX_SAMPLES:,} samples, got 10,000,001")
