"""Scenario files, ``gpcgen reproduce`` / ``gpcgen simulate`` and ``gpcgen bench controller``."""

from __future__ import annotations

import builtins
import copy
import json
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from controllers.experiments import lti as reproduce
from controllers.experiments.lti_scenario import ScenarioError, load_scenario, parse_scenario
from controllers.experiments.scenario_file import SCENARIO_DIR, shipped_scenarios


def _siso_data() -> dict:
    return tomllib.loads((SCENARIO_DIR / "siso-offset.toml").read_text())


def _toml(data: dict) -> str:
    """A minimal TOML writer for the scenario documents used here (tables, arrays of tables)."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = []

    def table(prefix, t, array=False):
        lines.append(f"[[{prefix}]]" if array else f"[{prefix}]")
        subs = []
        for k, v in t.items():
            if isinstance(v, dict):
                subs.append((k, v, False))
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                subs.append((k, v, True))
            else:
                lines.append(f"{k} = {value(v)}")
        for k, v, arr in subs:
            for item in (v if arr else [v]):
                table(f"{prefix}.{k}", item, arr)

    for k, v in data.items():  # top-level keys (the kind) come before every table
        if not isinstance(v, (dict, list)):
            lines.append(f"{k} = {value(v)}")
    for k, v in data.items():
        if isinstance(v, (dict, list)):
            for item in (v if isinstance(v, list) else [v]):
                table(k, item, isinstance(v, list))
    return "\n".join(lines) + "\n"


def test_shipped_scenarios_load():
    assert {"siso-offset", "mimo-offset"} <= set(shipped_scenarios())
    for name in ("siso-offset", "mimo-offset"):
        sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
        assert sc.name == name


def test_toml_writer_round_trips():
    data = _siso_data()
    assert tomllib.loads(_toml(data)) == data


# ---------------------------------------------------------------------------------------------
# CLI runs write the files
# ---------------------------------------------------------------------------------------------


def test_reproduce_siso_writes_files(tmp_path):
    out = tmp_path / "siso"
    result = CliRunner().invoke(cli.main, ["reproduce", "siso-offset", "--out", str(out)])
    assert result.exit_code == 0, result.output
    runs = [f"{c}-{o}-{case}" for case in ("input", "output") for c in ("absolute", "incremental")
            for o in ("predictor", "corrector-predictor")]
    for name in runs:
        assert (out / f"{name}.csv").is_file()
        assert name in result.output  # the table
    assert (out / "input.png").stat().st_size > 0 and (out / "output.png").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["Ts"] == 0.1
    assert set(summary["runs"]) == set(runs)
    for name, r in summary["runs"].items():
        assert {"steady_state_error", "steady_state_input", "error_before_disturbance"} <= set(r)
        if r["algorithm"] == "incremental":
            assert abs(r["steady_state_error"][0]) < 1e-9 and abs(r["steady_state_input"][0] - 1.5) < 1e-9
        else:
            assert abs(r["steady_state_error"][0]) > 1e-3
    for k in summary["kalman"].values():
        assert k["converged"] and k["iterations"] > 1
    assert set(summary["observer_difference"]) == {"absolute-input", "absolute-output", "incremental-input",
                                                   "incremental-output"}
    # the CSV is the log
    data = np.genfromtxt(out / "incremental-predictor-input.csv", delimiter=",", names=True)
    assert data.dtype.names[:6] == ("t", "w0", "y0", "u0", "du0", "xhat0")
    assert len(data) == 401


def test_simulate_command_runs_a_file(tmp_path):
    out = tmp_path / "m"
    result = CliRunner().invoke(cli.main, ["simulate", str(SCENARIO_DIR / "mimo-offset.toml"), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert (out / "summary.json").is_file() and (out / "inputs.png").is_file()
    assert len(list(out.glob("*.csv"))) == 4


def test_default_output_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli.main, ["reproduce", "siso-offset"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out" / "siso-offset" / "summary.json").is_file()


def test_no_matplotlib_still_writes_csv_and_json(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError("No module named 'matplotlib'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    data = _siso_data()
    data["case"] = data["case"][:1]
    res = reproduce.run_scenario(parse_scenario(data), tmp_path)
    assert res.figures == [] and "matplotlib" in res.figure_note
    assert (tmp_path / "summary.json").is_file() and len(list(tmp_path.glob("*.csv"))) == 4
    assert "matplotlib" in json.loads((tmp_path / "summary.json").read_text())["figure_note"]


def test_unknown_scenario_name_exits_2():
    result = CliRunner().invoke(cli.main, ["reproduce", "no-such-thing"])
    assert result.exit_code == 2
    assert "no-such-thing" in result.output and "siso-offset" in result.output


# ---------------------------------------------------------------------------------------------
# scenario-file errors: exit 2 with file, key and reason
# ---------------------------------------------------------------------------------------------


def _mutations():
    def unknown_top(d):
        d["plnt"] = {}

    def unknown_key(d):
        d["controller"][0]["lamda"] = 0.1

    def wrong_type(d):
        d["controller"][0]["N"] = "ten"

    def float_for_int(d):
        d["controller"][1]["Nu"] = 9.0

    def bool_for_number(d):
        d["scenario"]["Ts"] = True

    def missing(d):
        del d["plant"]["A"]

    def bad_observer(d):
        d["kalman"]["observers"] = ["predictor", "luenberger"]

    def bad_shape(d):
        d["plant"]["B"] = [[0.0], [1.0], [2.0]]

    def bad_disturbance_size(d):
        d["case"][0]["disturbance"][0]["value"] = [1.0, 2.0]

    def horizon(d):
        d["controller"][0]["Nu"] = 11

    def duration(d):
        d["scenario"]["duration"] = 40.05

    def no_input_noise(d):
        d["kalman"]["input_noise"] = 0.0

    def unknown_in_case(d):
        d["case"][1]["disturbance"][0]["where"] = "input"

    return [
        (unknown_top, "plnt", "unknown key"),
        (unknown_key, "controller[0].lamda", "unknown key"),
        (wrong_type, "controller[0].N", "expected an integer"),
        (float_for_int, "controller[1].Nu", "expected an integer"),
        (bool_for_number, "scenario.Ts", "expected a number"),
        (missing, "plant.A", "required key is missing"),
        (bad_observer, "kalman.observers", "luenberger"),
        (bad_shape, "plant.B", "expected 2 rows"),
        (bad_disturbance_size, "case[0].disturbance[0].value", "expected 1 entries"),
        (horizon, "controller[0].Nu", "Nu <= N"),
        (duration, "scenario.duration", "whole number of samples"),
        (no_input_noise, "kalman.input_noise", "offset-free"),
        (unknown_in_case, "case[1].disturbance[0].where", "unknown key"),
    ]


@pytest.mark.parametrize("mutate, key, reason", _mutations(), ids=lambda x: getattr(x, "__name__", None))
def test_scenario_errors_exit_2(tmp_path, mutate, key, reason):
    data = copy.deepcopy(_siso_data())
    mutate(data)
    path = tmp_path / "bad.toml"
    path.write_text(_toml(data))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key and reason in info.value.reason, str(info.value)
    assert isinstance(info.value, ValueError)

    result = CliRunner().invoke(cli.main, ["simulate", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    assert f"{path}: {key}:" in result.output and reason in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "o").exists()


def test_toml_syntax_error_exits_2(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[scenario\nname = 1\n")
    result = CliRunner().invoke(cli.main, ["simulate", str(path)])
    assert result.exit_code == 2 and "(syntax)" in result.output


def test_missing_file_exits_2(tmp_path):
    result = CliRunner().invoke(cli.main, ["simulate", str(tmp_path / "none.toml")])
    assert result.exit_code == 2 and "cannot read" in result.output


def test_undetectable_disturbance_model_is_a_scenario_error():
    """Two inputs, one output: a random walk on both u(k-1) cannot be seen; refused before iterating."""
    data = _siso_data()
    data["plant"]["B"] = [[0.0, 1.0], [1.0, 0.0]]
    data["case"] = [{"name": "none", "disturbance": []}]
    data["reference"].pop("step")
    data["kalman"]["max_iter"] = 300
    data["controller"] = [data["controller"][1]]
    sc = parse_scenario(data, "two-inputs.toml")
    with pytest.raises(ScenarioError, match=r"^two-inputs.toml: kalman: .*\(A, C\) is not detectable.*more inputs"):
        reproduce.run_scenario(sc)


# ---------------------------------------------------------------------------------------------
# bench controller
# ---------------------------------------------------------------------------------------------


def test_bench_controller_unknown_backend_is_a_clear_error():
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "fortran"])
    assert result.exit_code == 2
    assert "expected 'python' or 'c'" in result.output


def test_bench_controller_quick_writes_json(tmp_path):
    path = tmp_path / "bench.json"
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "python", "--quick", "--no-robot", "--json", str(path)])
    assert result.exit_code == 0, result.output
    payload = json.loads(path.read_text())
    problems = {r["problem"] for r in payload["rows"]}
    assert problems == {"siso eq31 N=10", "nx14 nu4 ny3 N=10", "nx14 nu4 ny3 N=20", "nx14 nu4 ny3 N=40",
                        "nx14 nu3 ny3 N=20"}
    refs = {r["reference"] for r in payload["rows"]}
    assert "numpy.linalg.lstsq (move only)" in refs and "scipy solve_discrete_are + gain" in refs
    for r in payload["rows"]:
        assert r["median_s"] > 0
        if r["reference_median_s"] is not None:
            assert r["ratio"] == pytest.approx(r["median_s"] / r["reference_median_s"])
        elif r["reference"] is not None:  # a peer that refused its problem says why, in its row
            assert "peer refused: " in r["note"], r
    # the well-posed problems (square, or SISO) are solved by scipy's DARE on every machine
    for r in payload["rows"]:
        if r["problem"] in ("siso eq31 N=10", "nx14 nu3 ny3 N=20") and r["reference"] == "scipy solve_discrete_are + gain":
            assert r["reference_median_s"] is not None, r
