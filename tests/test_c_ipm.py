"""The compiled loop's interior-point method (controllers/clib/ipm.c): the Riccati solver with bounds.

* Closed-loop LTI runs of the MIMO scenario (absolute and incremental GPC, both observers) with
  input and rate bounds the unconstrained run exceeds: the C loop with ``GPCGEN_SOLVER_RICCATI``
  against :class:`controllers.loop.reference.ReferenceLoop` with the same solver (controllers/gpc/ipm.py) at
  every sample, and against the C loop's active set (the condensed solver).
* Single bounded steps from random states, references and bounds: the first move of the
  interior-point method against the active set's to 1e-8 relative.
* A robot run with the bounds active (fivebar, mechanical model) on both backends, and one of the
  global model in single precision against double.
* The iteration cap (``GPCGEN_WARN_QP_NOT_SOLVED``, the move projected), no heap allocation in a
  step, ``-fsanitize=address,undefined``, and random inputs with random bounds.

Soft output bounds with the recursion: tests/test_c_ipm_soft.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.loop import binding
from controllers.engine import harness
from controllers.experiments import lti_c
from controllers.bench import robot_cases
from controllers.loop.reference import ReferenceLoop
from test_c_constraints import NAME, _cases, _plant, _run, lti  # noqa: F401  (the module fixture)
from test_c_fuzz import _bounds_cases, _check
from test_c_memory import SANITIZE, SHORT, _sanitizer_env, _short_config, counted_run
from test_c_robot import _both
from conftest import shared_robot_setup, slow_beyond

#: C against numpy, both by the interior-point method, and against the C loop's active set, per
#: sample and entry: |c - r| <= RTOL (|r| + peak of the signal). The interior-point method stops
#: when its scaled residuals are below controllers.gpc.ipm.TOL = 1e-11, each backend at its own
#: rounding of them (an iteration more or fewer on a few samples), and the closed loop carries the
#: difference on. Measured worst: 2.3e-10 (numpy) and 2.8e-10 (active set) over the four LTI runs,
#: 9.8e-11 and 1.1e-9 on the robot run; 1e-8 is 9 to 100 times that.
RTOL = 1e-8
#: One bounded step, the first move against the active set's: ||a - b|| <= MOVE_RTOL ||b||.
#: Measured worst 1.3e-10 over the 40 problems below (7 to 14 iterations each) on one CPU, 9.2e-10
#: on another (an AMD EPYC, two OpenBLAS kernels alike): 1e-8 is eleven times the larger.
MOVE_RTOL = 1e-8


def _near(c, r, rtol=RTOL):
    c, r = np.asarray(c), np.asarray(r)
    return np.abs(c - r) <= rtol * (np.abs(r) + np.max(np.abs(r), axis=0, keepdims=True))


def _bounded(lib, spec, sc, ctrl, observer, case, samples):
    base = lti_c.scenario_settings(sc, spec, ctrl, observer, 0)
    free = _run(binding.CLoop(lib, spec, base), sc, case, ctrl.N, samples)
    du_free = np.diff(np.vstack([np.zeros(spec.nu), free["u"]]), axis=0)
    # bounds that the unconstrained run exceeds: half its input range, a quarter of its largest step
    u_max = 0.5 * np.max(np.abs(free["u"]), axis=0)
    du_max = 0.25 * np.max(np.abs(du_free), axis=0)
    return free, dataclasses.replace(base, u_min=-u_max, u_max=u_max, du_min=-du_max, du_max=du_max), u_max, du_max


@pytest.mark.parametrize("index", slow_beyond(range(4), keep=[2, 3]))
def test_ipm_closed_loop_matches_the_numpy_twin_and_the_active_set(lti, index):  # noqa: F811
    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[index]
    samples = 300
    free, bounded, u_max, du_max = _bounded(lib, spec, sc, ctrl, observer, case, samples)
    settings = dataclasses.replace(bounded, solver="riccati")
    c = _run(binding.CLoop(lib, spec, settings), sc, case, ctrl.N, samples)
    r = _run(ReferenceLoop(spec, settings), sc, case, ctrl.N, samples)
    active_set = _run(binding.CLoop(lib, spec, bounded), sc, case, ctrl.N, samples)
    for label in ("u", "xhat", "move"):
        ok = _near(c[label], r[label])
        assert ok.all(), (label, np.argwhere(~ok)[:3])
        ok = _near(c[label], active_set[label])  # the same problem solved by the other method
        assert ok.all(), (label, "active set", np.argwhere(~ok)[:3])
    # the same iteration at nearly every sample (the stopping test sees each side's rounding)
    assert np.count_nonzero(c["iterations"] != r["iterations"]) <= 0.05 * samples
    assert np.max(np.abs(c["iterations"] - r["iterations"])) <= 2
    assert np.count_nonzero(c["iterations"]) >= 20 and np.count_nonzero(c["active"]) >= 20
    # every applied input meets the bounds: the first move is projected onto them
    tol = 1e-12 * float(np.max(u_max))
    assert np.all(np.abs(c["u"]) <= u_max + tol)
    du = np.diff(np.vstack([np.zeros(spec.nu), c["u"]]), axis=0)
    assert np.all(np.abs(du) <= du_max + tol)
    assert not np.allclose(c["u"], free["u"])


def check_rotated_weight(lti, index, settings, samples, rtol=RTOL):  # noqa: F811
    """The loop with Qu replaced by O Qu, O a random orthogonal matrix (the same weight of every
    move, by a square root that is no triangle: every entry below the diagonal checked nonzero),
    against the loop with Qu and against the numpy twin with O Qu, per sample and entry to rtol."""
    lib, spec, sc = lti
    ctrl, _, case = _cases(sc)[index]
    O, _ = np.linalg.qr(np.random.default_rng(5).standard_normal((spec.nu, spec.nu)))
    rotated = dataclasses.replace(settings, Qu=O @ settings.Qu)
    assert np.min(np.abs(rotated.Qu[np.tril_indices(spec.nu, -1)])) > 1e-3 * np.abs(rotated.Qu).max()
    c = _run(binding.CLoop(lib, spec, rotated), sc, case, ctrl.N, samples)
    plain = _run(binding.CLoop(lib, spec, settings), sc, case, ctrl.N, samples)
    r = _run(ReferenceLoop(spec, rotated), sc, case, ctrl.N, samples)
    assert np.count_nonzero(c["active"]) >= 20
    for label in ("u", "xhat", "move"):
        for other, name in ((plain, "Qu"), (r, "numpy")):
            ok = _near(c[label], other[label], rtol)
            assert ok.all(), (label, name, np.argwhere(~ok)[:3])


@pytest.mark.parametrize("index", [1, 3], ids=["absolute", "incremental"])
def test_ipm_takes_the_whole_input_weight_not_its_upper_triangle(lti, index):  # noqa: F811
    """Qu is a square root of the weight, any one: O Qu with O orthogonal weighs every move as Qu
    does, so the bounded loop takes the same inputs with it, though O Qu is no triangle. Checked
    against the loop with Qu and against the numpy twin with O Qu (the bound block once read only
    Qu's upper triangle, and the loop solved another problem)."""
    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[index]
    samples = 300
    _, bounded, _, _ = _bounded(lib, spec, sc, ctrl, observer, case, samples)
    check_rotated_weight(lti, index, dataclasses.replace(bounded, solver="riccati"), samples)


@pytest.mark.slow   # the warm start's saving is measured by the benchmark; the twins' runs use it by default
def test_the_warm_start_saves_iterations_and_a_reset_forgets_it(lti, monkeypatch):  # noqa: F811
    """Both loops start each solve from the last one's point (checked above: the same iterations),
    which takes fewer iterations than a cold start every sample; after a reset the first solve is
    cold again, as in a new loop."""
    from controllers.gpc.controller import GPC

    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[1]
    samples = 200
    _, bounded, _, _ = _bounded(lib, spec, sc, ctrl, observer, case, samples)
    settings = dataclasses.replace(bounded, solver="riccati")
    loop = binding.CLoop(lib, spec, settings)
    warm = _run(loop, sc, case, ctrl.N, samples)
    with monkeypatch.context() as m:  # the numpy twin without carrying the interior point over
        m.setattr(GPC, "interior_start", property(lambda self: None, lambda self, value: None))
        cold = _run(ReferenceLoop(spec, settings), sc, case, ctrl.N, samples)
    ran = cold["iterations"] > 0
    assert np.array_equal(warm["iterations"] > 0, ran)
    # the solves after the first of a run of bounded samples start warm
    follow = ran & np.roll(ran, 1)
    assert np.count_nonzero(follow) >= 20
    print("iterations warm / cold", np.sum(warm["iterations"][follow]), np.sum(cold["iterations"][follow]))
    assert np.sum(warm["iterations"][follow]) < 0.9 * np.sum(cold["iterations"][follow])
    # stop the loop right after a solve that iterated (it keeps a start), then reset
    n1 = int(np.flatnonzero(ran)[len(np.flatnonzero(ran)) // 2]) + 1
    loop.reset(settings.x0, settings.u0)
    _run(loop, sc, case, ctrl.N, n1)
    loop.reset(settings.x0, settings.u0)
    again = _run(loop, sc, case, ctrl.N, samples)
    assert np.array_equal(again["iterations"], warm["iterations"])
    assert np.array_equal(again["u"], warm["u"])


def test_first_move_equals_the_active_set_s_on_random_bounded_problems(lti):  # noqa: F811
    lib, spec, sc = lti
    rng = np.random.default_rng(5)
    ran = 0
    for trial in range(40):
        ctrl = sc.controllers[trial % len(sc.controllers)]
        base = lti_c.scenario_settings(sc, spec, ctrl, "predictor", 0)
        nxp = base.x0.shape[0]
        lim = rng.uniform(0.05, 1.0, spec.nu)
        rate = rng.uniform(0.01, 0.5, spec.nu)
        u0 = rng.uniform(-1.0, 1.0, spec.nu) * lim  # inside the bounds: the first step is reachable
        s = dataclasses.replace(base, x0=rng.standard_normal(nxp), u0=u0, u_min=-lim, u_max=lim,
                                du_min=-rate, du_max=rate)
        a = binding.CLoop(lib, spec, s)
        b = binding.CLoop(lib, spec, dataclasses.replace(s, solver="riccati"))
        y = rng.standard_normal(spec.ny)
        w = rng.uniform(-3.0, 3.0, (ctrl.N, spec.ny))
        a.step(y, w)
        b.step(y, w)
        assert a.last_status == b.last_status == 0
        ma, mb = np.array(a.move), np.array(b.move)
        assert np.linalg.norm(mb - ma) <= MOVE_RTOL * np.linalg.norm(ma), (trial, ma, mb)
        ran += b.stats()["qp_iterations"] > 0
    assert ran >= 30  # the bounds bind in most of them (all 40 when measured): the method did run


def test_the_iteration_cap_warns_and_projects_the_move(lti):  # noqa: F811
    lib, spec, sc = lti
    ctrl = next(c for c in sc.controllers if c.incremental)
    bounds = dict(u_min=np.full(2, -0.3), u_max=np.full(2, 0.3), du_min=np.full(2, -0.05), du_max=np.full(2, 0.05))
    s = dataclasses.replace(lti_c.scenario_settings(sc, spec, ctrl, "predictor", 0), **bounds, qp_max_iter=1,
                            solver="riccati")
    loop, twin = binding.CLoop(lib, spec, s), ReferenceLoop(spec, s)
    plant = _plant(sc, sc.cases[0])
    W = lti_c.scenario_reference(sc, ctrl.N)
    applied, prev, warned = None, np.zeros(2), 0
    for k in range(60):
        y = plant.step(applied)
        u = loop.step(y, W[k + 1:k + 1 + ctrl.N])
        ur = twin.step(y, W[k + 1:k + 1 + ctrl.N])
        st = loop.stats()
        if loop.last_status == binding.WARN_QP_NOT_SOLVED:
            warned += 1
            assert st["qp_status"] == 1 and st["qp_iterations"] == 1 and st["steps"] == k + 1
            assert twin.qp_status == "max_iter"
        else:
            assert loop.last_status == 0 and twin.qp_status != "max_iter"
        # the projection puts u(k) inside the first step's bounds exactly (to the rounding of u(k-1) + du)
        tol = 4 * np.finfo(float).eps
        assert np.all(np.abs(u) <= 0.3 + tol) and np.all(np.abs(u - prev) <= 0.05 + tol)
        assert _near(u, ur).all(), (k, u, ur)
        prev = applied = u
    assert warned >= 5


@pytest.mark.slow   # the default run: the robot's bounded recursion in test_c_riccati and under valgrind below
def test_robot_run_with_active_bounds_on_both_backends(build, tmp_path):
    setup, _, log_c, _ = _both("fivebar-mechanical", build, tmp_path / "free")
    du = np.diff(np.vstack([np.zeros(setup.spec.nu), log_c.u]), axis=0)
    u_max = 0.8 * np.max(np.abs(log_c.u), axis=0)
    du_max = 0.5 * np.max(np.abs(du), axis=0)
    settings = dataclasses.replace(setup.settings, u_min=-u_max, u_max=u_max, du_min=-du_max, du_max=du_max,
                                   solver="riccati")
    bounded = dataclasses.replace(setup, settings=settings)
    res = robot_cases.run_robot_c(bounded, tmp_path / "ipm", build_dir=build)
    assert res.returncode == 0, res.stderr
    log_ipm, log_p = harness.log_from_result(res), robot_cases.run_robot_python(bounded)
    active_set = dataclasses.replace(setup, settings=dataclasses.replace(settings, solver="condensed"))
    res_as = robot_cases.run_robot_c(active_set, tmp_path / "as", build_dir=build)
    log_as = harness.log_from_result(res_as)
    for label in ("u", "du", "xhat"):
        c = getattr(log_ipm, label)
        for other, ref in (("numpy", log_p), ("active set", log_as)):
            ok = _near(c, getattr(ref, label))
            assert ok.all(), (label, other, np.argwhere(~ok)[:3])
    at = (np.isclose(np.abs(log_ipm.u), u_max, rtol=1e-9, atol=0.0)
          | np.isclose(np.abs(np.diff(np.vstack([np.zeros(setup.spec.nu), log_ipm.u]), axis=0)), du_max,
                       rtol=1e-9, atol=0.0)).any(axis=1)
    assert np.count_nonzero(at) >= 20  # samples with a bound reached
    assert not np.allclose(log_ipm.u, log_c.u)


# ---------------------------------------------------------------------------------------------
# memory discipline
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def robot(build):
    return shared_robot_setup("fivebar-mechanical", build)


@pytest.fixture(scope="session")
def ipm_config(build, robot, tmp_path_factory):
    """The short run's config with hard bounds at half its peak input and step, by the recursion
    (the default cap: an interior-point iterate stopped early lies inside the bounds, not on them)."""
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build)
    free = harness.run_harness(exe, _short_config(robot), tmp_path_factory.mktemp("free"))
    assert free.returncode == 0, free.stderr
    u = free.column_block("u")
    du = np.diff(np.vstack([np.zeros(u.shape[1]), u]), axis=0)
    u_max, du_max = 0.5 * np.max(np.abs(u), axis=0), 0.5 * np.max(np.abs(du), axis=0)
    cfg = _short_config(robot)
    cfg.update(u_min=-u_max.reshape(-1, 1), u_max=u_max.reshape(-1, 1), du_min=-du_max.reshape(-1, 1),
               du_max=du_max.reshape(-1, 1), solver=np.array([[1.0]]))
    return cfg, u_max


def _binds(res, u_max):
    """Samples with an input at its bound, to the interior-point method's stopping tolerance (the
    residuals scaled by 1 + |bound|: 1e-11, and a thousand times that for the closed loop)."""
    u = res.column_block("u")
    return int(np.count_nonzero(np.isclose(np.abs(u), u_max, rtol=1e-8, atol=0.0).any(axis=1)))


def test_no_heap_allocation_during_an_ipm_step(build, robot, ipm_config, tmp_path):
    cfg, u_max = ipm_config
    res, (steps, in_step, _, in_fopen) = counted_run(robot, build, cfg, tmp_path)
    assert steps == SHORT and in_step == 0 and in_fopen > 0, res.stderr  # the counter sees allocations
    assert _binds(res, u_max) >= 20


@pytest.mark.slow   # the default run: the soft interior point's robot run under the sanitizers (test_c_ipm_soft)
def test_sanitizers_on_an_ipm_robot_run_and_random_inputs(build, robot, ipm_config, tmp_path):
    cfg, u_max = ipm_config
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, opt="-O1",
                                extra=SANITIZE)
    res = harness.run_harness(exe, cfg, tmp_path / "run", env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr
    assert res.table.shape[0] == SHORT and _binds(res, u_max) >= 20
    fz = harness.run_fuzz(exe, cfg, tmp_path / "fuzz", steps=2000, seed=17, env=_sanitizer_env())
    assert fz.returncode == 0, fz.stderr[-3000:]
    assert fz.nonfinite == 0 and fz.counts["GPCGEN_OK"] > 0
    assert "runtime error" not in fz.stderr and "ERROR: AddressSanitizer" not in fz.stderr


@pytest.mark.parametrize("name, bounds, valid", _bounds_cases(), ids=[c[0] for c in _bounds_cases()])
def test_random_inputs_with_random_bounds_into_the_ipm(build, tmp_path, name, bounds, valid):
    """Hard and soft bound cases (the z_ keys), valid and refused, into the recursion's loop."""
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


#: Single against double with bounds binding, relative to each signal's peak. Measured on one
#: CPU 2.7e-2 (u) and 3.3e-2 (xhat), the active set's single run 2.2e-2 and 2.8e-2; on an AMD EPYC
#: 6.2e-2 and 7.7e-2 with the same sources and flags (no BLAS is involved: the C library's float
#: sin, cos and exp may round differently per CPU, and where a bound binds in single precision the
#: interior point's stopping test ends a sample's iterations at other points, which the closed
#: loop carries on). The bounds are five times the larger measurement.
IPM_SINGLE_MAX = {"u": 0.3, "xhat": 0.4}


@pytest.mark.slow   # the default run: single precision in test_c_precision
def test_single_precision_ipm_robot_run(build, tmp_path):
    """The global five-bar model with the drive-voltage bounds binding (rate 0.5 V per sample), in
    single precision (-DGPCGEN_SINGLE, the single tolerances of ipm.c) against double, each signal's
    largest difference relative to its peak, within :data:`IPM_SINGLE_MAX`."""
    from controllers.loop.precision import single_settings

    BOUND_MAX = IPM_SINGLE_MAX

    rc = robot_cases.ROBOT_CASES["fivebar-global"]
    setup = shared_robot_setup("fivebar-global", build)
    bounds = dict(u_min=np.full(2, -5.0), u_max=np.full(2, 5.0), du_min=np.full(2, -0.5), du_max=np.full(2, 0.5))
    logs = {}
    for precision in ("double", "single", "free"):
        s = dataclasses.replace(setup.settings, **bounds, solver="riccati") if precision != "free" else setup.settings
        s = single_settings(s) if precision == "single" else s
        precision, name = ("double", "free") if precision == "free" else (precision, precision)
        exe = harness.build_harness(setup.spec, setup.plant, setup.plant_sources, out_dir=build, precision=precision)
        cfg = harness.harness_config(setup.spec, s, samples=rc.samples, W=setup.W[: rc.samples + s.N], preview=True,
                                     plant_x0=setup.X0, plant_C=setup.spec.C,
                                     noise_std=np.full(setup.spec.ny, rc.plant_noise), noise_seed=rc.seed,
                                     dist_input=setup.dist_input)
        res = harness.run_harness(exe, cfg, tmp_path / name, name=name)
        assert res.returncode == 0 and res.table.shape[0] == rc.samples, res.stderr[-2000:]
        logs[name] = res
    d, s = logs["double"], logs["single"]
    for block in ("u", "xhat"):
        a, b = d.column_block(block), s.column_block(block)
        assert np.all(np.isfinite(b))
        assert np.max(np.abs(b - a)) <= BOUND_MAX[block] * np.max(np.abs(a)), block
    # the bounds bind: the unconstrained run's model input takes larger steps (the logged input
    # carries the back-EMF offset besides, so the steps are compared, not the bound itself)
    free = logs["free"].column_block("u")
    assert np.max(np.abs(np.diff(free, axis=0))) > 1.5 * np.max(np.abs(np.diff(d.column_block("u"), axis=0)))


@pytest.mark.parametrize("bounded", slow_beyond([False, True], keep=[True], ids=lambda b: "riccati-bounds" if b else "riccati"))
def test_valgrind_on_a_riccati_robot_run(build, robot, ipm_config, tmp_path, bounded):
    """memcheck on the recursion's run, unconstrained and with the interior point: no error, no leak."""
    from test_c_memory import _valgrind

    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, extra=["-g"])
    cfg, u_max = ipm_config
    if not bounded:
        cfg = dict(_short_config(robot), solver=np.array([[1.0]]))
    res = harness.run_harness(exe, cfg, tmp_path, prefix=_valgrind())
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.table.shape[0] == SHORT
    assert "ERROR SUMMARY" not in res.stderr or "ERROR SUMMARY: 0 errors" in res.stderr
    assert (_binds(res, u_max) >= 20) == bounded
