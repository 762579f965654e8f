"""10^5 steps of random finite and non-finite measurements and references into the compiled loop.

The harness's ``--fuzz`` mode feeds the controller half plausible samples and half drawn from
moderately large, huge (up to 1e300), tiny, zero, infinite and NaN values. The loop must never
crash, never return a status outside the enum, and never write a non-finite input or estimate;
and since a failed step leaves the controller as it was, it keeps working between the bad samples.
A huge but finite reference is followed faithfully, and the estimate it leads to can make every
later step fail (the model there is not finite); after 100 failures in a row the harness resets
the controller, as an application would, and the resets are counted.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.engine import harness
from controllers.experiments import lti_c
from controllers.bench import robot_cases
from conftest import shared_robot_setup

STEPS = 100_000


def _check(res, steps=STEPS):
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.nonfinite == 0
    assert sum(res.counts.values()) == steps
    made = res.counts["GPCGEN_OK"] + res.counts.get("GPCGEN_WARN_QP_NOT_SOLVED", 0)  # the warning: a step made
    assert made > 0.2 * steps  # it keeps working between the bad samples
    assert res.counts["GPCGEN_ERR_NONFINITE_INPUT"] > 0.05 * steps
    # create-time codes never come out of a step
    for code in ("GPCGEN_ERR_NULL_ARGUMENT", "GPCGEN_ERR_DIMENSIONS", "GPCGEN_ERR_SETTINGS"):
        assert res.counts[code] == 0


# slow: 100 000 robot steps per case; the default run fuzzes the same harness path with
# test_random_inputs_into_an_lti_loop (this file's checks) and the five-bar robot loop with
# tests/test_c_memory.py::test_sanitizers_on_random_inputs
@pytest.mark.slow
@pytest.mark.parametrize("name", ["fivebar-mechanical", "fivebar-global"])
def test_random_inputs_into_a_robot_loop(build, tmp_path, name):
    setup = shared_robot_setup(name, build)
    exe = harness.build_harness(setup.spec, setup.plant, setup.plant_sources, out_dir=build)
    sc = setup.scenario
    cfg = harness.harness_config(setup.spec, setup.settings, samples=sc.samples, W=setup.W, preview=True,
                                  plant_x0=setup.X0, plant_C=setup.spec.C)
    res = harness.run_fuzz(exe, cfg, tmp_path, STEPS, seed=2024)
    _check(res)
    # a huge but finite measurement drags the estimate out of the robot's reach: refused
    assert res.counts["GPCGEN_ERR_MODEL_NONFINITE"] > 0


@pytest.mark.parametrize("incremental", [False, True])
def test_random_inputs_into_an_lti_loop(build, tmp_path, incremental):
    from controllers.experiments.lti_scenario import load_scenario
    from controllers.experiments.scenario_file import scenario_path

    sc = load_scenario(scenario_path("siso-offset"))
    spec = lti_c.scenario_model(sc, build / "lti")
    plant, plant_src, plant_C = lti_c.scenario_plant(sc, build / "lti")
    exe = harness.build_harness(spec, plant, [plant_src], out_dir=build)
    settings = next(c for c in sc.controllers if c.incremental == incremental)
    case = sc.cases[0]
    cfg = lti_c.scenario_case_config(sc, spec, lti_c.scenario_settings(sc, spec, settings, "corrector-predictor", 1),
                                        case, plant_C)
    cfg["plant_x0"] = np.array([[0.3], [0.0]])  # plausible measurements around y = 0.3
    res = harness.run_fuzz(exe, cfg, tmp_path, STEPS, seed=99)
    _check(res)
    assert res.counts["GPCGEN_ERR_NONFINITE_RESULT"] > 0  # the overflowing ones


def _bounds_cases():
    """Bounds for the SISO loop: contradictory ones, infinite ones, and random finite mixtures."""
    inf = np.inf
    cases = [
        ("contradictory u", dict(u_min=[1.0], u_max=[-1.0]), False),
        ("positive du_min", dict(du_min=[0.2], du_max=[1.0]), False),
        ("lower +inf", dict(u_min=[inf]), False),
        ("upper -inf", dict(du_max=[-inf]), False),
        ("all infinite", dict(u_min=[-inf], u_max=[inf], du_min=[-inf], du_max=[inf]), True),
        ("contradictory z", dict(z_min=[1.0], z_max=[0.0]), False),
        ("soft infinite", dict(z_min=[-inf], z_max=[inf]), True),
        ("soft and hard", dict(z_max=[0.35], u_min=[-1.0], u_max=[1.0], du_max=[0.2]), True),
    ]
    rng = np.random.default_rng(31)
    for i in range(4):  # tight to loose, some sides infinite
        b = dict(u_min=[-rng.uniform(0.05, 2.0)], u_max=[rng.uniform(0.05, 2.0)],
                 du_min=[-rng.uniform(0.01, 0.5)], du_max=[rng.uniform(0.01, 0.5)])
        for key in b:
            if rng.random() < 0.25:
                b[key] = [inf if key.endswith("max") else -inf]
        cases.append((f"random {i}", b, True))
    return cases


@pytest.mark.parametrize("name, bounds, valid", _bounds_cases(), ids=[c[0] for c in _bounds_cases()])
def test_random_inputs_with_random_bounds(build, tmp_path, name, bounds, valid):
    from controllers.experiments.lti_scenario import load_scenario
    from controllers.experiments.scenario_file import scenario_path

    sc = load_scenario(scenario_path("siso-offset"))
    spec = lti_c.scenario_model(sc, build / "lti")
    plant, plant_src, plant_C = lti_c.scenario_plant(sc, build / "lti")
    exe = harness.build_harness(spec, plant, [plant_src], out_dir=build)
    settings = next(c for c in sc.controllers if c.incremental)
    case = sc.cases[0]
    cfg = lti_c.scenario_case_config(sc, spec, lti_c.scenario_settings(sc, spec, settings, "corrector-predictor", 1),
                                        case, plant_C)
    cfg["plant_x0"] = np.array([[0.3], [0.0]])
    for key, value in bounds.items():  # raw values, past the Python checks: C must refuse or cope
        cfg[key] = np.array(value, dtype=float).reshape(-1, 1)
    cfg["qp_max_iter"] = np.array([[4.0]])
    steps = 20_000
    res = harness.run_fuzz(exe, cfg, tmp_path, steps, seed=7)
    if not valid:
        assert res.returncode == 2 and "GPCGEN_ERR_BOUNDS" in res.stderr, res.stderr[-2000:]
        return
    _check(res, steps)
    # the loop's own inputs always meet the bounds, so u(k-1) is never out of reach
    assert res.counts["GPCGEN_ERR_INFEASIBLE_INPUT"] == 0
