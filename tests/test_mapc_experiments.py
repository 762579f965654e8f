"""The paper-002 experiments: files, summaries, claim verdicts, scenario validation, CLI.

The default run uses a few seeds per experiment (fast); the full 50-seed runs are marked slow.
No test asserts one of the paper's numbers: the claims' verdicts are whatever the runs give.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from controllers.experiments import mapc as mx
from controllers.experiments import mapc_claims as mc
from controllers.experiments.mapc import run_experiment
from controllers.experiments.mapc_claims import CLAIMS as EXPERIMENTS
from controllers.experiments.mapc_scenario import ExperimentError, parse_experiment
from controllers.experiments.scenario_file import SCENARIO_DIR

FEW_SEEDS = {"mapc-tracking": 1, "mapc-noise": 3, "mapc-load": 3, "mapc-mismatch": 2}


def shipped(name: str) -> dict:
    return tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = {}
    for name, seeds in FEW_SEEDS.items():
        d = tmp_path_factory.mktemp(name)
        out[name] = (run_experiment(name, d, seeds=seeds), d)
    return out


def test_registry_names_the_four_examples_and_their_files_exist():
    assert set(EXPERIMENTS) == {"mapc-tracking", "mapc-noise", "mapc-load", "mapc-mismatch"}
    for name in EXPERIMENTS:
        assert (SCENARIO_DIR / f"{name}.toml").is_file()
        assert mx.load_experiment(name).name == name


@pytest.mark.parametrize("name", sorted(FEW_SEEDS))
def test_outputs_are_written(results, name):
    result, d = results[name]
    spec = result.spec
    summary = json.loads((d / "summary.json").read_text(encoding="utf-8"))  # strict JSON
    assert summary["experiment"] == name and summary["seeds"] == FEW_SEEDS[name]
    # one CSV of the seed-0 signals, one of the per-seed figures of merit
    with (d / f"{name}.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:2] == ["t", "w"] and len(rows) == spec.samples + 1
    assert len(rows[0]) == 2 + 2 * len(spec.controllers)
    with (d / f"{name}-runs.csv").open(newline="") as fh:
        runs = list(csv.reader(fh))
    assert len(runs) == FEW_SEEDS[name] + 1
    # a PNG per paper figure
    figures = [c for c in spec.controllers if c.figure]
    pngs = sorted(p.name for p in d.glob("fig*.png"))
    assert pngs == sorted(f"fig{c.figure}-{c.name}.png" for c in figures)
    for p in d.glob("fig*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(summary["files"]) == {p.name for p in d.iterdir()}


@pytest.mark.parametrize("name", sorted(FEW_SEEDS))
def test_every_claim_states_verdict_numbers_and_criterion(results, name):
    result, _ = results[name]
    claims = result.summary["claims"]
    assert claims
    for c in claims:
        assert isinstance(c["confirmed"], bool)
        assert c["claim"] and c["criterion"]
        assert c["reproduction"]
    report = mx.format_report(result)
    assert report.count("confirmed]") == len(claims)


def test_sae_is_the_sum_over_the_stated_window(results):
    result, d = results["mapc-noise"]
    a, b = result.spec.sae_window
    assert (a, b) == (50, 200)
    with (d / "mapc-noise.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for name in ("mapc", "gpc", "adaptive-mapc"):
        ref = sum(abs(float(r["w"]) - float(r[f"y_{name}"])) for r in rows[a : b + 1])
        assert result.summary["controllers"][name]["sae"]["seed0"] == pytest.approx(ref, rel=1e-12)
    # SAE statistics over the seeds are those of the per-seed file
    with (d / "mapc-noise-runs.csv").open(newline="") as fh:
        per_seed = [float(r["sae_mapc"]) for r in csv.DictReader(fh)]
    s = result.summary["controllers"]["mapc"]["sae"]
    assert s["mean"] == pytest.approx(np.mean(per_seed)) and s["std"] == pytest.approx(np.std(per_seed, ddof=1))


def test_controllers_see_the_same_noise_realisation(results):
    # paired comparison: the seed fixes e, so a controller that ignored y would see the same output
    spec = results["mapc-noise"][0].spec
    p1 = mx.make_plant(spec.plant, spec.samples, 7)
    p2 = mx.make_plant(spec.plant, spec.samples, 7)
    assert np.array_equal(p1.e, p2.e)
    assert np.var(p1.e) == pytest.approx(0.01, rel=0.25)


def test_mismatch_plant_is_the_sampled_continuous_plant():
    from scipy import signal

    spec = mx.load_experiment("mapc-mismatch")
    plant = mx.make_plant(spec.plant, spec.samples, 0)
    y = [plant.step(None)[0]] + [plant.step(1.0)[0] for _ in range(39)]  # a held unit step: exact ZOH samples
    den = np.polymul(np.polymul([1.0, 1.0], [1.0, 1.0]), np.polymul([3.0, 1.0], [3.0, 1.0]))
    _, ref = signal.step(signal.lti([1.0], den), T=np.arange(40.0))
    assert np.max(np.abs(np.array(y) - ref)) <= 1e-9


def test_polynomial_plant_is_eq_1_and_2_multiplied_out():
    from scipy.signal import lfilter

    spec = mx.load_experiment("mapc-load")
    plant = mx.make_plant(spec.plant, spec.samples, 3)
    u = np.random.default_rng(1).standard_normal(spec.samples)
    y = [plant.step(None if t == 0 else u[t - 1])[0] for t in range(spec.samples)]
    # A y = B u + d, d = e / ((1 - z^-1)(1 - 0.9 z^-1)), by lfilter
    d = lfilter([1.0], np.convolve([1.0, -1.0], [1.0, -0.9]), plant.e)
    ref = lfilter([0.0, 1.0], [1.0, -0.7], u) + lfilter([1.0], [1.0, -0.7], d)
    assert np.max(np.abs(np.array(y) - ref)) <= 1e-9 * max(1.0, float(np.max(np.abs(ref))))


def test_exact_load_knowledge_verdict_is_computed_not_assumed(results):
    result, _ = results["mapc-load"]
    exact = [c for c in result.summary["claims"] if "exact knowledge of the load" in c["claim"]][0]
    log = result.runs["exact"][0]
    mask = np.ones(result.spec.samples, dtype=bool)
    mask[list(result.spec.plant.pulse_times)] = False
    assert exact["reproduction"]["max_abs_error_outside_pulses_nominal"] == pytest.approx(
        float(np.max(np.abs(log.w[mask] - log.y[mask]))), abs=1e-15)


# --------------------------------------------------------------------------------------------
# the verdict logic on constructed runs: it can say yes and it can say no
# --------------------------------------------------------------------------------------------


def fake_runs(spec, sae_by_controller):
    """RunLogs whose SAE over the window is the given value (error spread evenly, w = 0)."""
    a, b = spec.sae_window
    n = b - a + 1
    runs = {}
    for name, values in sae_by_controller.items():
        logs = []
        for seed, v in enumerate(values):
            y = np.zeros(spec.samples)
            y[a : b + 1] = v / n
            logs.append(mx.RunLog(name, seed, np.zeros(spec.samples), y, np.zeros(spec.samples)))
        runs[name] = logs
    return runs


def test_noise_verdicts_follow_the_stated_criteria():
    spec = mx.load_experiment("mapc-noise")
    rng = np.random.default_rng(0)
    gpc = 40.0 + rng.standard_normal(50)
    paper_ratio = mc.PAPER_SAE_MAPC / mc.PAPER_SAE_GPC
    mapc = paper_ratio * gpc * (1 + 0.02 * rng.standard_normal(50))
    better = fake_runs(spec, {"mapc": mapc, "gpc": gpc, "adaptive-mapc": 0.8 * gpc, "gpc-P0-100": gpc})
    claims = mc._claims_noise(spec, better, mx._summary(spec, better)["controllers"])
    assert claims[0]["confirmed"] and claims[1]["confirmed"]
    same = fake_runs(spec, {"mapc": gpc * (1 + 0.01 * rng.standard_normal(50)), "gpc": gpc, "adaptive-mapc": gpc,
                            "gpc-P0-100": gpc})
    claims = mc._claims_noise(spec, same, mx._summary(spec, same)["controllers"])
    assert not claims[0]["confirmed"] and not claims[1]["confirmed"]
    r = claims[0]["reproduction"]["ratio"]
    ratios = same["mapc"][0].y.sum() / same["gpc"][0].y.sum()
    assert r["n"] == 50 and r["min"] <= ratios <= r["max"]
    assert r["ci95"][1] - r["ci95"][0] == pytest.approx(2 * 1.96 * r["std"] / math.sqrt(50))


def test_load_verdict_follows_the_stated_criterion():
    spec = mx.load_experiment("mapc-load")
    exact = np.full(10, 4.0)
    match = fake_runs(spec, {"no-prior": exact * 9, "exact": exact, "residual": exact * 1.05})
    assert mc._claims_load(spec, match, mx._summary(spec, match)["controllers"])[0]["confirmed"]
    miss = fake_runs(spec, {"no-prior": exact * 9, "exact": exact, "residual": exact * 1.3})
    claim = mc._claims_load(spec, miss, mx._summary(spec, miss)["controllers"])[0]
    assert not claim["confirmed"]
    assert claim["reproduction"]["gap_closed_nominal"] == pytest.approx((36 - 5.2) / (36 - 4))


def test_satisfactory_needs_every_plateau_settled():
    spec = mx.load_experiment("mapc-mismatch")
    w = np.array([spec.setpoint.at(t) for t in range(spec.samples)])
    good = mx.RunLog("mapc", 0, w, w.copy(), np.zeros_like(w))
    assert mc.plateau_report(spec, good, 50)["satisfactory"]
    bad_y = w.copy()
    bad_y[140:150] += 0.2  # 10 % of the step of 2 left at the end of one plateau
    bad = mx.RunLog("mapc", 0, w, bad_y, np.zeros_like(w))
    rep = mc.plateau_report(spec, bad, 50)
    assert not rep["satisfactory"] and [p["settled"] for p in rep["plateaus"]].count(False) == 1
    diverged = mx.RunLog("mapc", 0, w, np.where(np.arange(w.size) > 200, np.nan, w), np.zeros_like(w))
    assert not mc.plateau_report(spec, diverged, 50)["bounded"]


def test_summary_counts_unconverged_steady_state_gains(results):
    # the shipped runs: every controller reports the count, and none is left unconverged
    summary = results["mapc-noise"][0].summary
    assert {c: e["kalman_unconverged_samples"] for c, e in summary["controllers"].items()} == dict.fromkeys(
        summary["controllers"], 0
    )
    # an adaptive MAPC with the steady-state gain and one sweep per sample: counted, run by run
    data = mutate("mapc-noise", ("controller", 2, "disturbance", "kalman"), "steady")
    data["controller"][2]["disturbance"]["kalman_sweeps"] = 1
    data["experiment"]["samples"] = 220
    data["experiment"]["name"] = "steady-gain-sweeps"  # not a registered experiment: no claims
    data["controller"] = [data["controller"][2]]
    spec = parse_experiment(data, "mapc-noise.toml")
    logs = [mx._run(spec, spec.controllers[0], seed) for seed in range(2)]
    assert all(log.kalman_unconverged_samples > 0 for log in logs)
    entry = mx._summary(spec, {"adaptive-mapc": logs})["controllers"]["adaptive-mapc"]
    assert entry["kalman_unconverged_samples"] == sum(log.kalman_unconverged_samples for log in logs)


# --------------------------------------------------------------------------------------------
# scenario validation
# --------------------------------------------------------------------------------------------


def mutate(name, path, value=None, delete=False):
    data = copy.deepcopy(shipped(name))
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "path, value, match",
    [
        (("experiment", "sampels"), 3, "experiment.sampels: unknown key"),
        (("plant", "noise_varience"), 0.1, "plant.noise_varience: unknown key"),
        (("controller", 0, "lamda"), 0.1, r"controller\[0\].lamda: unknown key"),
        (("controller", 0, "disturbance", "Rww"), 0.1, "disturbance.Rww: unknown key"),
        (("controller", 2, "adaptation", "forget"), 0.9, "adaptation.forget: unknown key"),
        (("controller", 0, "N1"), 9, r"controller\[0\].*N2"),
        (("controller", 0, "N2"), 0, "N2"),
        (("controller", 0, "disturbance", "D"), [1.0, -1.5], "D: must be stable"),
        (("controller", 0, "disturbance", "case"), 5, "case"),
        (("controller", 1, "kind"), "pid", "kind"),
        (("controller", 1, "name"), "mapc", "unique"),
        (("plant", "D"), [1.0, -2.0, 1.0], "plant.D: must be stable"),
        (("plant", "A"), [2.0, 1.0], "plant.A: must be monic"),
        (("plant", "B"), [1.0, 0.5], "plant.B: must be strictly proper"),
        (("plant", "noise_variance"), -1.0, "noise_variance"),
        (("experiment", "sae_window"), [100, 50], "sae_window"),
        (("experiment", "sae_window"), [0, 300], "sae_window"),
        (("setpoint", "kind"), "ramp", "setpoint.kind"),
        (("controller", 0, "B"), [0.0, float("nan")], "B"),
        (("controller", 0, "disturbance", "kalman_sweeps"), 0, "disturbance.kalman_sweeps"),
        (("controller", 2, "disturbance", "kalman_sweeps"), 5, "kalman_sweeps: only used with kalman = 'steady'"),
    ],
)
def test_bad_scenarios_are_errors_naming_the_key(path, value, match):
    data = mutate("mapc-noise", path, value)
    with pytest.raises(ExperimentError, match=match):
        parse_experiment(data, "mapc-noise.toml")
    assert issubclass(ExperimentError, ValueError)
    from modelgen.tomltable import ScenarioError

    assert issubclass(ExperimentError, ScenarioError)  # reported by the CLI as a bad scenario file


def test_missing_keys_and_bad_files():
    with pytest.raises(ExperimentError, match="experiment.samples: required key is missing"):
        parse_experiment(mutate("mapc-noise", ("experiment", "samples"), delete=True))
    with pytest.raises(ExperimentError, match="controller"):
        parse_experiment(mutate("mapc-noise", ("controller",), delete=True))
    # with model = "plant" the delay is the plant's: a controller delay key is not read, hence unknown
    with pytest.raises(ExperimentError, match=r"controller\[0\].delay: unknown key"):
        parse_experiment(mutate("mapc-load", ("controller", 0, "delay"), 3))
    with pytest.raises(ExperimentError, match="no shipped scenario of that name"):
        mx.load_experiment("mapc-nothing")


def test_syntax_error_names_the_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[experiment\nname = 1\n", encoding="utf-8")
    with pytest.raises(ExperimentError, match="broken.toml: \\(syntax\\)"):
        mx.load_experiment(p)


def test_seeds_override_is_checked():
    with pytest.raises(ExperimentError, match="seeds"):
        run_experiment("mapc-tracking", None, seeds=0)


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------


def test_cli_reproduce_dispatches_paper_002(tmp_path):
    import cli

    runner = CliRunner()
    res = runner.invoke(cli.main, ["reproduce", "mapc-tracking", "--out", str(tmp_path / "t")])
    assert res.exit_code == 0, res.output
    assert "confirmed]" in res.output and (tmp_path / "t" / "summary.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_full_runs(tmp_path, name):
    """The experiments as shipped (50 seeds where stated), as ``gpcgen reproduce`` runs them."""
    result = run_experiment(name, tmp_path)
    assert result.summary["seeds"] == mx.load_experiment(name).seeds
    assert all(isinstance(c["confirmed"], bool) for c in result.summary["claims"])
