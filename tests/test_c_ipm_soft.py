"""Soft output bounds in the compiled loop's Riccati solver (controllers/c/ipm.c, ``dims.nz > 0``).

* Closed-loop LTI runs of the MIMO scenario (absolute and incremental GPC, both observers) with
  soft bounds on the outputs that the unconstrained run's estimates cross, alone and, on two
  states of their own (``Cz``), beside input and rate bounds that bind: the C loop with
  ``GPCGEN_SOLVER_RICCATI`` against :class:`controllers.loop.ReferenceLoop` with the same solver
  (controllers/ipm.py) and against the C loop's condensed solver (the active set), at every sample.
* Random inputs with random soft bounds into the interior-point method (the refusals of bad soft
  bounds are the condensed solver's).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.c import binding, harness
from controllers.experiments import lti_c
from controllers.loop import ReferenceLoop
from test_c_constraints import _cases, _run, lti  # noqa: F401  (the module fixture)
from test_c_fuzz import _bounds_cases, _check
from test_c_ipm import _near

#: C against numpy, both by the interior-point method, and against the condensed solver, per sample
#: and entry: |c - r| <= SOFT_RTOL (|r| + peak of the signal). The soft weight (1e4 here) is the
#: scale of the dual residual (its slack part is soft_weight - lambda), so the stopping test
#: TOL (1 + d) = 1e-11 (1 + 1e4) allows an absolute dual residual of 1e-7; the three solvers
#: stop at their own rounding of it. Measured worst over the eight runs below: 3.9e-8 (numpy) and
#: 6.1e-8 (condensed); 3e-7 is five times that.
SOFT_RTOL = 3e-7

KINDS = ("soft", "soft+hard")


def _soft(lib, spec, sc, ctrl, observer, case, kind, samples):
    """The unconstrained run, and settings with soft bounds its estimates cross: z = y alone
    (``"soft"``), or z = two states of the realisation beside input and rate bounds at half the
    run's peak input and a quarter of its largest step (``"soft+hard"``)."""
    base = lti_c.scenario_settings(sc, spec, ctrl, observer, 0)
    free = _run(binding.CLoop(lib, spec, base), sc, case, ctrl.N, samples)
    Cz = None if kind == "soft" else np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    z = free["xhat"][:, :spec.nx] @ (np.asarray(spec.C) if Cz is None else Cz).T
    bounds = dict(Cz=Cz, z_max=np.array([0.8 * np.max(z[:, 0]), np.inf]),
                  z_min=np.array([-np.inf, 0.8 * np.min(z[:, 1])]), soft_weight=np.array([1e4, 1e4]))
    hard = None
    if kind == "soft+hard":
        du_free = np.diff(np.vstack([np.zeros(spec.nu), free["u"]]), axis=0)
        u_max, du_max = 0.5 * np.max(np.abs(free["u"]), axis=0), 0.25 * np.max(np.abs(du_free), axis=0)
        bounds.update(u_min=-u_max, u_max=u_max, du_min=-du_max, du_max=du_max)
        hard = (u_max, du_max)
    return free, dataclasses.replace(base, **bounds, solver="riccati"), hard


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("index", range(4))
def test_soft_closed_loop_matches_the_numpy_twin_and_the_condensed_solver(lti, index, kind):  # noqa: F811
    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[index]
    samples = 200
    free, settings, hard = _soft(lib, spec, sc, ctrl, observer, case, kind, samples)
    c = _run(binding.CLoop(lib, spec, settings), sc, case, ctrl.N, samples)
    r = _run(ReferenceLoop(spec, settings), sc, case, ctrl.N, samples)
    condensed = _run(binding.CLoop(lib, spec, dataclasses.replace(settings, solver="condensed")), sc, case,
                     ctrl.N, samples)
    for label in ("u", "xhat", "move"):
        for other, ref in (("numpy", r), ("condensed", condensed)):
            ok = _near(c[label], ref[label], SOFT_RTOL)
            worst = np.max(np.abs(c[label] - ref[label])
                           / (np.abs(ref[label]) + np.max(np.abs(ref[label]), axis=0, keepdims=True)))
            print(kind, index, label, other, f"{worst:.2g}")
            assert ok.all(), (label, other, np.argwhere(~ok)[:3])
    differ = np.count_nonzero(c["iterations"] != r["iterations"])
    print(kind, index, "iterations differ", differ, "by at most", np.max(np.abs(c["iterations"] - r["iterations"])))
    if kind == "soft+hard":
        # the same iteration at nearly every sample (the stopping test sees each side's rounding)
        assert differ <= 0.1 * samples
        assert np.max(np.abs(c["iterations"] - r["iterations"])) <= 2
        u_max, du_max = hard
        tol = 1e-12 * float(np.max(u_max))
        assert np.all(np.abs(c["u"]) <= u_max + tol)
        du = np.diff(np.vstack([np.zeros(spec.nu), c["u"]]), axis=0)
        assert np.all(np.abs(du) <= du_max + tol)
    else:
        # soft bounds alone: a slack held at zero (its side not reached) gets a barrier weight
        # lambda / t of 1e19 and more, and the rounding of its step grows the dual residual in
        # the last iterations until both backends stop at their best iterate (controllers.ipm.
        # TOL_STALL), each in its own iteration; their answers stay within SOFT_RTOL
        assert np.max(np.abs(c["iterations"] - r["iterations"])) <= 6
    assert np.count_nonzero(c["iterations"]) >= 20 and np.count_nonzero(c["active"]) >= 20
    assert not np.allclose(c["u"], free["u"])  # the soft rows do bind


def test_soft_bounds_take_the_recursion(lti):  # noqa: F811
    """Soft bounds with the recursion are consistent dims; ``auto`` still takes the condensed
    solver with bounds (its rule); a reset forgets the warm start as with hard bounds."""
    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[1]
    samples = 80
    _, settings, _ = _soft(lib, spec, sc, ctrl, observer, case, "soft+hard", samples)
    loop = binding.CLoop(lib, spec, settings)
    binding.CLoop(lib, spec, dataclasses.replace(settings, solver="auto"))
    first = _run(loop, sc, case, ctrl.N, samples)
    assert np.count_nonzero(first["iterations"]) >= 20
    loop.reset(settings.x0, settings.u0)
    again = _run(loop, sc, case, ctrl.N, samples)
    assert np.array_equal(again["iterations"], first["iterations"])
    assert np.array_equal(again["u"], first["u"])


@pytest.fixture(scope="session")
def build(tmp_path_factory):
    return tmp_path_factory.getbasetemp() / "cloop-build"


SOFT = [c for c in _bounds_cases() if any(k.startswith("z_") for k in c[1])]


@pytest.mark.parametrize("name, bounds, valid", SOFT, ids=[c[0] for c in SOFT])
def test_random_inputs_with_random_soft_bounds_into_the_ipm(build, tmp_path, name, bounds, valid):
    from controllers.experiments.lti_scenario import load_scenario
    from controllers.experiments.scenario_file import scenario_path

    sc = load_scenario(scenario_path("siso-offset"))
    spec = lti_c.scenario_model(sc, build / "lti")
    plant, plant_src, plant_C = lti_c.scenario_plant(sc, build / "lti")
    exe = harness.build_harness(spec, plant, [plant_src], out_dir=build)
    settings = next(c for c in sc.controllers if c.incremental)
    cfg = lti_c.scenario_case_config(sc, spec, lti_c.scenario_settings(sc, spec, settings, "corrector-predictor", 1),
                                     sc.cases[0], plant_C)
    cfg["plant_x0"] = np.array([[0.3], [0.0]])
    for key, value in bounds.items():  # raw values, past the Python checks: C must refuse or cope
        cfg[key] = np.array(value, dtype=float).reshape(-1, 1)
    cfg["qp_max_iter"] = np.array([[4.0]])
    cfg["solver"] = np.array([[1.0]])
    steps = 10_000
    res = harness.run_fuzz(exe, cfg, tmp_path, steps, seed=8)
    if not valid:
        assert res.returncode == 2 and "GPCGEN_ERR_BOUNDS" in res.stderr, res.stderr[-2000:]
        return
    _check(res, steps)
    assert res.counts["GPCGEN_ERR_INFEASIBLE_INPUT"] == 0
