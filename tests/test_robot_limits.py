"""robot-s-curve-limits: clipped and constrained GPCs on the robot, bounds at every sample, statements from the logs."""

from __future__ import annotations

import copy
import json
import tomllib

import numpy as np
import pytest

from controllers.experiments.limits_report import ROUNDING_EPS
from controllers.experiments.robot import run_experiment
import modelgen
from controllers.experiments.robot_scenario import drive_limits, parse_robot_scenario, prepare
from controllers.experiments.scenario_file import SCENARIO_DIR

FILE = SCENARIO_DIR / "robot-s-curve-limits.toml"
EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def data():
    return tomllib.loads(FILE.read_text())


def _fast(data, duration=0.2):
    """The shipped file over a short run whose S-curve is so fast that every bound is active."""
    d = copy.deepcopy(data)
    d["scenario"]["duration"] = duration
    d["trajectory"].update(half_width=0.01, amplitude=0.006, t_start=0.02, duration=duration - 0.08)
    return parse_robot_scenario(d, FILE)


# the default run: the compiled loop; the numpy twin's run of the same file in test-slow (both
# backends agree on the short run below, and the whole runs on both backends are slow tests)
@pytest.fixture(scope="module", params=[pytest.param("python", marks=pytest.mark.slow), "c"])
def short(request, data):
    return run_experiment(_fast(data), None, backend=request.param, figures=False)


def test_hard_bounds_hold_at_every_sample_and_are_active(short):
    """Hard bounds to rounding (ROUNDING_EPS eps of the bound: the input on an active bound comes out of
    the active-set solve within a few eps of it), and they act: the clipped GPC's command leaves them."""
    runs, lim = short.runs, short.summary["limits"]["controllers"]
    vmax = np.array(runs["gpc-global-clipped"].metrics["max_voltage_V"])
    imax = np.array(runs["gpc-global-clipped"].metrics["max_current_A"])
    mech = runs["gpc-mechanical-constrained"]
    del imax
    margin = short.scenario.gpc["mechanical-constrained"].limits["margin"]
    tmax = drive_limits(modelgen.load("platform-4rrr"))["max_torque"] * (1 - margin)
    # mechanical: the applied torque is the model input itself
    assert np.max(np.abs(mech.U) - tmax) <= ROUNDING_EPS * EPS * tmax.max()
    assert np.max(np.abs(mech.U) - tmax) > -ROUNDING_EPS * EPS * tmax.max()   # on the bound somewhere
    assert np.max(np.abs(mech.U) - tmax) == pytest.approx(lim["gpc-mechanical-constrained"]["input_bound_excess"],
                                                          abs=ROUNDING_EPS * EPS * tmax.max())
    # global: the compensated voltage u_r within +-max_voltage
    glob = runs["gpc-global-constrained"]
    assert np.max(np.abs(glob.record["model_input"]) - vmax) <= ROUNDING_EPS * EPS * vmax.max()
    # clipped: the command leaves the limit, the applied voltage does not
    clip = runs["gpc-global-clipped"]
    assert np.max(np.abs(clip.command)) > vmax.max()
    assert np.max(np.abs(clip.U)) <= vmax.max()
    assert lim["gpc-global-clipped"]["samples_clipped"] == int(np.count_nonzero(np.any(np.abs(clip.command) > vmax,
                                                                                       axis=1)))
    # the saturated PID
    assert np.max(np.abs(runs["pid"].U)) <= vmax.max()


def test_the_drives_limits_hold_on_the_plant(short):
    """The limits tables hold where the motor sees them: the plant's armature currents and terminal
    voltages of every drive at every sample within the datasheet's, where the unconstrained GPC's
    currents leave them; the summary's claim says so, and the bounds act (on them somewhere)."""
    runs, s = short.runs, short.summary["limits"]
    lim = s["controllers"]
    assert lim["gpc-global-clipped"]["current_excess_A"] > 0
    for n in ("gpc-global-constrained", "gpc-mechanical-constrained"):
        r = runs[n]
        imax, vmax = np.array(r.metrics["max_current_A"]), np.array(r.metrics["max_voltage_V"])
        assert np.all(np.abs(r.signals["current"]) <= imax), n          # the plant's, not the model's
        assert np.all(np.abs(r.signals["voltage"]) <= vmax), n
        assert s["claim"]["per_controller"][n] is True
    assert s["claim"]["verdict"] is True
    # the global GPC's current limit is its hard bound on u_r = R_a I_max (1 - margin), reached
    glob = runs["gpc-global-constrained"]
    c = short.summary["gpc"]["global-constrained"]["constraints"]
    u_max = np.array(c["u_max"])
    assert np.max(np.abs(glob.record["model_input"]) - u_max) <= ROUNDING_EPS * EPS * u_max.max()
    assert np.max(np.abs(glob.record["model_input"]) - u_max) > -ROUNDING_EPS * EPS * u_max.max()
    # the margin covers what the sampling does not see: the plant's departure from u_r / R_a
    margin = short.scenario.gpc["global-constrained"].limits["margin"]
    assert lim["gpc-global-constrained"]["current_departure_share"] < margin


def test_statements_are_computed_from_the_logs(short):
    runs, s = short.runs, short.summary["limits"]
    for n, r in runs.items():
        e = s["controllers"][n]
        imax = np.array(r.metrics["max_current_A"])
        over = np.abs(r.signals["current"]) - imax
        assert e["current_excess_A"] == float(np.max(over))
        assert e["samples_over_current"] == int(np.count_nonzero(np.any(over > 0, axis=1)))
        line = next(x for x in s["statements"] if x.startswith(f"{n}:"))
        assert f"on {e['samples_over_voltage']} of {e['samples']} samples" in line
    b = s["baseline"]
    assert b == "gpc-global-clipped"
    for n, t in s["tracking_against_baseline"].items():
        assert t["rms_error_ratio"] == runs[n].metrics["rms_error_m"] / runs[b].metrics["rms_error_m"]
    assert short.summary["claims"] == []   # the paper's claims need its three controllers


def test_backends_agree_on_the_short_run(data):
    """Both backends run the same loop: the figures of merit agree to 1e-6 relative (the unconstrained
    robot run's backends agree to about 1e-9 (tests/test_robot_experiment.py); an active set that
    switches one sample apart near a bound may move a figure by more, so 1e-6 keeps the margin)."""
    sc = _fast(data)
    a = run_experiment(sc, None, backend="python", figures=False, controllers=("gpc-mechanical-constrained",))
    b = run_experiment(sc, None, backend="c", figures=False, controllers=("gpc-mechanical-constrained",))
    ma, mb = a.runs["gpc-mechanical-constrained"].metrics, b.runs["gpc-mechanical-constrained"].metrics
    for k in ("rms_error_m", "peak_error_m", "sum_tau2_Ts", "copper_loss_J"):
        assert ma[k] == pytest.approx(mb[k], rel=1e-6)


@pytest.mark.slow
def test_full_experiment_summary_matches_its_logs(tmp_path):
    from controllers.experiments.robot import reproduce

    lines = []
    res = reproduce("robot-s-curve-limits", tmp_path, backend="c", echo=lines.append)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["limits"]["statements"] == res.summary["limits"]["statements"]
    for f in ("pid.csv", "gpc-global-clipped.csv", "gpc-global-constrained.csv", "gpc-mechanical-constrained.csv"):
        assert (tmp_path / f).is_file()
    # the premise of the file: the unconstrained global GPC leaves the current limit
    assert summary["limits"]["controllers"]["gpc-global-clipped"]["samples_over_current"] > 0
    assert any("gpc-global-constrained:" in x for x in lines)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["c", "python"])
@pytest.mark.parametrize("name", ["robot-s-curve-limits", "robot-s-curve-limits-nominal", "robot-s-curve-limits-quiet",
                                  "robot-s-curve-limits-force"])
def test_the_plant_stays_within_the_stated_limits_on_the_shipped_runs(name, backend):
    """The whole runs: with the mismatched plant, with the plant equal to the model, and without
    noise on a motion whose limits bind by themselves (one GPC on a 2.5 V supply, whose voltage
    binds): every controller with a limits table keeps the plant's armature current and terminal
    voltage of every drive, at every sample, within the limits its table states."""
    from controllers.experiments.robot_scenario import load_robot_scenario

    res = run_experiment(load_robot_scenario(name), None, backend=backend, figures=False)
    s = res.summary["limits"]
    limited = [n for n in res.runs if n != "pid" and res.scenario.gpc[n.removeprefix("gpc-")].limits is not None]
    assert limited and s["claim"]["verdict"] is True
    for n in limited:
        r, e = res.runs[n], s["controllers"][n]
        for key, unit in (("current", "A"), ("voltage", "V")):
            if f"stated_{key}_limit_{unit}" in e:
                assert np.all(np.abs(r.signals[key]) <= np.array(e[f"stated_{key}_limit_{unit}"])), (n, key)
    if name == "robot-s-curve-limits-quiet":       # the 2.5 V supply binds: the voltage comes to its bound
        e = s["controllers"]["gpc-global-low-supply"]
        # the horizon's voltage rows keep it a little below (measured 1.4 mV under 2.475 V): within
        # 0.5 % of the supply is binding
        assert e["terminal_bound_excess_V"] > -0.005 * 2.5
    # the premise of each file: the unconstrained GPC leaves the current rating
    assert s["controllers"]["gpc-global-clipped"]["samples_over_current"] > 0


@pytest.mark.slow
def test_without_noise_the_shipped_motion_stays_under_the_rating(data):
    """The shipped file's note: without measurement noise the unconstrained global GPC's peak current
    on the 1.5 s motion is under the 1.16 A rating, at the value the note states (to its digits)."""
    import re

    d = copy.deepcopy(data)
    d["noise"].update(pose_std=[0.0, 0.0, 0.0], joint_std=0.0)
    res = run_experiment(parse_robot_scenario(d, FILE), None, backend="c", figures=False,
                         controllers=("gpc-global-clipped",))
    peak = res.runs["gpc-global-clipped"].metrics["peak_current_A"]
    stated = float(re.search(r"peaks at ([0-9.]+) A", data["scenario"]["notes"][0]).group(1))
    assert peak < 1.16 and round(peak, 3) == stated


def _readme_limits() -> str:
    """The README's drive-limits paragraph, whitespace collapsed (the lines wrap anywhere)."""
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
    start = text.index("- **Drive limits**")
    return " ".join(text[start:text.index("- **Paper 002**", start)].split())


def _readme_figures(name: str, res) -> list[str]:
    """The phrases of the README's paragraph that state ``name``'s figures, computed from its run."""
    m = {n: r.metrics for n, r in res.runs.items()}
    lim = res.summary["limits"]["controllers"]
    clip, glob = m["gpc-global-clipped"], m["gpc-global-constrained"]
    ratio = glob["rms_error_m"] / clip["rms_error_m"]
    if name == "robot-s-curve-limits":
        pid, mech = m["pid"], m["gpc-mechanical-constrained"]
        c = res.summary["gpc"]["global-constrained"]["constraints"]
        e = lim["gpc-global-constrained"]
        return [f"peak {clip['peak_voltage_V']:.3g} V) draws {clip['peak_current_A']:.3g} A",
                f"on {lim['gpc-global-clipped']['samples_over_current']} of {e['samples']} samples",
                f"(1 - margin) = {c['u_max'][0]:.3g} V",
                f"peak {glob['peak_current_A']:.3g} A and {glob['peak_voltage_V']:.3g} V",
                f"({1e3 * glob['rms_error_m']:.4f} mm, {ratio:.4g} times)",
                f"by at most {1e3 * e['current_departure_A']:.2g} mA ({100 * e['current_departure_share']:.2g} %",
                f"peaks at {mech['peak_current_A']:.3g} A at {mech['rms_error_m'] / clip['rms_error_m']:.3g} times",
                f"({1e3 * mech['rms_error_m']:.4f} mm, on its ideal-drive plant)",
                f"never reaches 24 V ({pid['peak_voltage_V']:.3g} V)",
                f"draws {pid['peak_current_A']:.2g} A, over the rating on {lim['pid']['samples_over_current']} samples, "
                f"at {pid['rms_error_m'] / clip['rms_error_m']:.2g} times the error"]
    if name == "robot-s-curve-limits-nominal":
        return [f"(clipped {clip['peak_current_A']:.2f} A; constrained {glob['peak_current_A']:.2f} A, "
                f"{glob['peak_voltage_V']:.3g} V, at {ratio:.4g} times the error)"]
    low = m["gpc-global-low-supply"]
    return [f"unconstrained GPC draws {clip['peak_current_A']:.3g} A",
            f"({max(glob['peak_current_A'], m['gpc-mechanical-constrained']['peak_current_A']):.3g} A; "
            f"{low['peak_voltage_V']:.3g} V on the 2.5 V supply)",
            f"{1e3 * glob['rms_error_m']:.2g} mm RMS ({1e3 * glob['peak_error_m']:.2g} mm peak) and "
            f"{1e3 * low['rms_error_m']:.2g} mm RMS on the low supply, against {1e3 * clip['rms_error_m']:.2g} mm"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["robot-s-curve-limits", "robot-s-curve-limits-nominal", "robot-s-curve-limits-quiet"])
def test_the_readme_states_the_limits_runs_figures(name):
    """The README's drive-limits paragraph states the figures these runs give (compiled loop)."""
    from controllers.experiments.robot_scenario import load_robot_scenario

    res = run_experiment(load_robot_scenario(name), None, backend="c", figures=False)
    text = _readme_limits()
    for phrase in _readme_figures(name, res):
        assert phrase in text, phrase


#: Parts each sample interval is re-integrated in to see the current between the samples.
WITHIN_SAMPLE_PARTS = 20


@pytest.mark.slow
def test_the_margin_covers_the_current_within_a_sample(data):
    """What the samples do not see: each sample interval of the shipped constrained run re-integrated
    in WITHIN_SAMPLE_PARTS parts from the plant's state at its start under the voltage applied. The
    current's largest excess between the samples over its larger end value, plus the summary's
    departure from u_r / R_a, stays within the file's margin; docs/scenarios.md states the excess."""
    import re
    from pathlib import Path

    from controllers.experiments.robot_report import drive_arrays

    name = "gpc-global-constrained"
    sc = parse_robot_scenario(data, FILE)
    res = run_experiment(sc, None, backend="c", figures=False, controllers=(name,))
    plant = prepare(sc).plant
    i, run = plant.dof, res.runs[name]
    kt = drive_arrays(plant)["kt"]
    X, U, h = run.X, run.U, sc.Ts / WITHIN_SAMPLE_PARTS
    excess = 0.0
    for k in range(X.shape[0] - 1):
        ends = max(np.max(np.abs(X[k, 2 * i:] / kt)), np.max(np.abs(X[k + 1, 2 * i:] / kt)))
        x = X[k]
        for _ in range(WITHIN_SAMPLE_PARTS - 1):        # the last part ends at the next sample
            x = np.array(plant.plant_step_drives(x, U[k], h)).ravel()
            excess = max(excess, float(np.max(np.abs(x[2 * i:] / kt))) - ends)
    e = res.summary["limits"]["controllers"][name]
    limit = min(drive_limits(plant)["max_current"])
    margin = data["gpc"]["global-constrained"]["limits"]["margin"]
    assert excess / limit + e["current_departure_share"] <= margin, (excess, e["current_departure_share"])
    page = (Path(__file__).resolve().parent.parent / "docs/scenarios.md").read_text().replace("\n", " ")
    stated = re.search(r"between the samples by at most ([0-9.]+) mA", page)
    assert stated and float(stated.group(1)) == float(f"{1e3 * excess:.2g}"), (stated, excess)
