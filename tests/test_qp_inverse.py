"""The condensed active set with R_1^-1 (controllers/clib/bounds_rows.c, ``make_inverse``).

Once a step's triangular solves with R_1 have cost the inverse's n^3 / 6 multiply-adds, the
least-distance rows come from sums of rows of R_1^-1 and R_1^-1 v from a product
(``gpcgen_stats.qp_inverse`` says that a step did). The numpy twin
(:class:`controllers.loop.reference.ReferenceLoop`) never inverts, and the C loop follows it:

* on the stress rows' problem (platform-4rrr's global model, a 5 mm step at home, |u| <= 24 V,
  |du| <= 8 V, N = 10, Nu = 5: 20 unknowns, 80 rows), where the steps after the reference step make
  the inverse by the rule itself;
* on every closed loop of tests/test_c_constraints.py (absolute and incremental, both observers,
  input and rate bounds, soft output bounds with their slacks) with a library built with
  ``GPCGEN_QP_INVERSE_FACTOR=0``, which makes the inverse at every step's first solve.
The criterion is that file's: the same iteration count at every sample, the signals to 1e-9 of
themselves with a floor of the stack's condition number times eps.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import test_c_constraints as constraints
from controllers.bench import stress
from controllers.engine.harness import NoiseGenerator
from controllers.experiments import lti_c
from controllers.experiments.lti_scenario import load_scenario
from controllers.experiments.scenario_file import scenario_path
from controllers.loop import binding
from controllers.loop.build import build_library
from controllers.loop.reference import ReferenceLoop

FORCED = "-DGPCGEN_QP_INVERSE_FACTOR=0"


def _closed_loop(loop, setup, samples):
    """The stress case's closed loop; the twin's largest stack condition number over the samples."""
    sc, spec, N = setup.scenario, setup.spec, setup.settings.N
    noise = NoiseGenerator(sc.seed)
    X = setup.X0.copy()
    u = np.zeros(spec.nu)
    out = {"move": [], "u": [], "iterations": [], "inverse": []}
    kappa = 0.0
    for k in range(samples):
        if k > 0:
            X = np.array(setup.plant(X, u, sc.Ts), dtype=float).ravel()
        y = spec.C @ X + np.array([sc.plant_noise * noise.normal() for _ in range(spec.ny)])
        u = np.array(loop.step(y, setup.W[k + 1:k + 1 + N]), dtype=float)
        out["u"].append(u)
        out["move"].append(np.array(loop.move, dtype=float))
        if isinstance(loop, binding.CLoop):
            st = loop.stats()
            out["iterations"].append(st["qp_iterations"])
            out["inverse"].append(st["qp_inverse"])
        else:
            out["iterations"].append(loop.qp_iterations)
            kappa = max(kappa, constraints._kappa(loop))  # the model, and so the stack, changes
    return {k: np.array(v) for k, v in out.items()}, kappa


def test_the_stress_step_makes_the_inverse_and_follows_the_numpy_twin(build):
    setup = stress._case(10, 5, build)
    setup.settings = stress._settings(setup, "condensed", True)
    lib = binding.CLibrary(build_library([setup.spec], build))
    samples = int(round(stress.STEP_TIME / setup.scenario.Ts)) + 20   # through the step's binding samples
    c, _ = _closed_loop(binding.CLoop(lib, setup.spec, setup.settings), setup, samples)
    r, kappa = _closed_loop(ReferenceLoop(setup.spec, setup.settings), setup, samples)
    assert np.count_nonzero(c["inverse"]) >= 1          # the rule made it
    assert np.all(c["iterations"][c["inverse"] == 1] > 0)
    np.testing.assert_array_equal(c["iterations"], r["iterations"])
    for label in ("u", "move"):
        ok = constraints._close(c[label], r[label], kappa)
        assert ok.all(), (label, np.argwhere(~ok)[:3])


@pytest.fixture(scope="module")
def forced(build):
    """The MIMO scenario's model in a library that makes the inverse at each step's first solve."""
    sc = load_scenario(scenario_path(constraints.NAME))
    spec = lti_c.scenario_model(sc, build / "lti")
    return binding.CLibrary(build_library([spec], build, extra=[FORCED])), spec, sc


def test_the_forced_library_makes_the_inverse(forced):
    lib, spec, sc = forced
    ctrl, observer, case = constraints._cases(sc)[1]
    settings = lti_c.scenario_settings(sc, spec, ctrl, observer, 0)
    u_max = 0.3 * np.ones(spec.nu)
    loop = binding.CLoop(lib, spec, dataclasses.replace(settings, u_min=-u_max, u_max=u_max))
    plant = constraints._plant(sc, case)
    W = lti_c.scenario_reference(sc, ctrl.N)
    missed, solved, applied = 0, 0, None
    for k in range(150):
        applied = loop.step(plant.step(applied), W[k + 1:k + 1 + ctrl.N])
        st = loop.stats()
        solved += st["qp_iterations"] > 0
        missed += st["qp_iterations"] > 0 and not st["qp_inverse"]
    assert solved >= 10 and missed == 0


@pytest.mark.parametrize("index", range(4))
def test_bounds_with_the_inverse_at_once_match_the_numpy_twin(forced, index):
    constraints.test_constrained_closed_loop_matches_the_numpy_twin(forced, index)


@pytest.mark.parametrize("index", range(4))
@pytest.mark.parametrize("custom_cz", [False, True], ids=["z=y", "z=Cz X"])
def test_soft_bounds_with_the_inverse_at_once_match_the_numpy_twin(forced, index, custom_cz):
    constraints.test_soft_output_bounds_match_the_numpy_twin(forced, index, custom_cz)
