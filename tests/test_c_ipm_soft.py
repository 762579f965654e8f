"""Soft output bounds in the compiled loop's Riccati solver (controllers/clib/ipm.c, ``dims.nz > 0``).

* Closed-loop LTI runs of the MIMO scenario (absolute and incremental GPC, both observers) with
  soft bounds on the outputs that the unconstrained run's estimates cross, alone and, on two
  states of their own (``Cz``), beside input and rate bounds that bind: the C loop with
  ``GPCGEN_SOLVER_RICCATI`` against :class:`controllers.loop.reference.ReferenceLoop` with the same solver
  (controllers/gpc/ipm.py) and against the C loop's condensed solver (the active set), at every sample.
* A robot run (fivebar, mechanical model: an affine term, so the z rows' offsets) with a soft
  bound on a joint velocity that binds during the move, on both backends and both solvers.
* No heap allocation in a soft step, ``-fsanitize=address,undefined`` on a soft robot run and
  random inputs (random soft bounds into the recursion: tests/test_c_ipm.py, with the hard ones)
  and with soft bounds on both sides of every output under the sanitizers
  (the most slacks the loop has room for), and a soft robot run in single precision against
  double.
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
from test_c_constraints import _cases, _run, lti  # noqa: F401  (the module fixture)
from test_c_ipm import _near, check_rotated_weight
from test_c_memory import SANITIZE, SHORT, _sanitizer_env, _short_config, counted_run
from test_c_robot import _both
from conftest import shared_robot_setup, slow_beyond

#: C against numpy, both by the interior-point method, and against the condensed solver, per sample
#: and entry: |c - r| <= SOFT_RTOL (|r| + peak of the signal). The soft weight (1e4 here) is the
#: scale of the dual residual (its slack part is soft_weight - lambda), so the stopping test
#: TOL (1 + d) = 1e-11 (1 + 1e4) allows an absolute dual residual of 1e-7; the three solvers
#: stop at their own rounding of it. Measured worst over the eight runs below: 3.9e-8 (numpy) and
#: 6.1e-8 (condensed), the same with two OpenBLAS kernels; 6e-7 is ten times that.
SOFT_RTOL = 6e-7
#: The robot run: the three solvers' answers per sample differ by what their stopping tests allow
#: on a soft bound over the whole horizon (rows of one slack that bind together), carried on by a
#: closed loop with a state-dependent model. Measured worst 1.6e-6 (C and numpy, riccati) and
#: 1.5e-6 (C riccati and condensed) with OpenBLAS's Haswell kernel, and 1.95e-5 (C and numpy) with
#: its Sandybridge kernel (the numpy twin's sums change with the kernel); 2e-4 is ten times the
#: largest.
ROBOT_SOFT_RTOL = 2e-4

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


# the default run: the incremental GPC with soft bounds beside hard bounds
@pytest.mark.parametrize("index, kind", slow_beyond([(i, k) for k in KINDS for i in range(4)],
                                                   keep=[(3, "soft+hard")], ids=lambda v: f"{v[0]}-{v[1]}"))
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
        # the last iterations until both backends stop at their best iterate (controllers.gpc.ipm.
        # TOL_STALL), each in its own iteration; their answers stay within SOFT_RTOL
        assert np.max(np.abs(c["iterations"] - r["iterations"])) <= 6
    assert np.count_nonzero(c["iterations"]) >= 20 and np.count_nonzero(c["active"]) >= 20
    assert not np.allclose(c["u"], free["u"])  # the soft rows do bind


def test_soft_ipm_takes_the_whole_input_weight(lti):  # noqa: F811
    """The soft stage arrays take the bound block too: the moves weighed by O Qu (O orthogonal, the
    same weight by a square root that is no triangle) give the inputs of the loop with Qu, and of
    the numpy twin with O Qu (test_c_ipm.py has the hard bounds alone)."""
    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[1]
    samples = 200
    _, settings, _ = _soft(lib, spec, sc, ctrl, observer, case, "soft+hard", samples)
    check_rotated_weight(lti, 1, settings, samples, SOFT_RTOL)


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


#: The soft bound of the robot runs: the third state (a joint velocity) at most VELOCITY_SHARE of
#: its peak in the unconstrained run, soft weight 1e3.
VELOCITY_SHARE = 0.7


@pytest.mark.slow   # the default run: the soft robot runs under the sanitizers and valgrind below
def test_robot_run_with_a_soft_velocity_bound_on_both_backends(build, tmp_path):
    setup, _, log_c, _ = _both("fivebar-mechanical", build, tmp_path / "free")
    nx = setup.spec.nx
    Cz = np.zeros((1, nx))
    Cz[0, 2] = 1.0
    top = float(np.max(log_c.xhat[:, 2]))
    settings = dataclasses.replace(setup.settings, Cz=Cz, z_max=np.array([VELOCITY_SHARE * top]),
                                   soft_weight=np.array([1e3]), solver="riccati")
    soft = dataclasses.replace(setup, settings=settings)
    res = robot_cases.run_robot_c(soft, tmp_path / "ipm", build_dir=build)
    assert res.returncode == 0, res.stderr
    log_ipm, log_p = harness.log_from_result(res), robot_cases.run_robot_python(soft)
    condensed = dataclasses.replace(soft, settings=dataclasses.replace(settings, solver="condensed"))
    res_c = robot_cases.run_robot_c(condensed, tmp_path / "condensed", build_dir=build)
    assert res_c.returncode == 0, res_c.stderr
    log_cond = harness.log_from_result(res_c)
    for label in ("u", "du", "xhat"):
        c = getattr(log_ipm, label)
        for other, ref in (("numpy", log_p), ("condensed", log_cond)):
            r = getattr(ref, label)
            worst = np.max(np.abs(c - r) / (np.abs(r) + np.max(np.abs(r), axis=0, keepdims=True)))
            print(label, other, f"{worst:.2g}")
            ok = _near(c, r, ROBOT_SOFT_RTOL)
            assert ok.all(), (label, other, np.argwhere(~ok)[:3])
    assert np.max(np.abs(log_ipm.u - log_c.u)) > 0.1 * np.max(np.abs(log_c.u))  # the soft bound binds


@pytest.fixture(scope="session")
def robot(build):
    return shared_robot_setup("fivebar-mechanical", build)


@pytest.fixture(scope="session")
def soft_config(build, robot, tmp_path_factory):
    """The short run's config by the recursion with the soft velocity bound and an input bound at
    0.8 of the run's peak input."""
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build)
    free = harness.run_harness(exe, _short_config(robot), tmp_path_factory.mktemp("free"))
    assert free.returncode == 0, free.stderr
    u = free.column_block("u")
    top = float(np.max(free.column_block("xhat")[:, 2]))
    u_max = 0.8 * np.max(np.abs(u), axis=0)
    Cz = np.zeros((1, robot.spec.nx))
    Cz[0, 2] = 1.0
    cfg = _short_config(robot)
    cfg.update(Cz=Cz, z_max=np.array([[VELOCITY_SHARE * top]]), soft_weight=np.array([[1e3]]),
               u_min=-u_max.reshape(-1, 1), u_max=u_max.reshape(-1, 1), solver=np.array([[1.0]]))
    return cfg, u


def _changed(res, u_free):
    """Samples whose input differs from the unconstrained run's by more than 1e-6 of its peak."""
    u = res.column_block("u")
    return int(np.count_nonzero(np.any(np.abs(u - u_free) > 1e-6 * np.max(np.abs(u_free)), axis=1)))


def test_no_heap_allocation_during_a_soft_ipm_step(build, robot, soft_config, tmp_path):
    cfg, u_free = soft_config
    res, (steps, in_step, _, in_fopen) = counted_run(robot, build, cfg, tmp_path)
    assert steps == SHORT and in_step == 0 and in_fopen > 0, res.stderr  # the counter sees allocations
    assert _changed(res, u_free) >= 20


@pytest.mark.slow   # the default run: the interior point on random inputs under the sanitizers below
def test_sanitizers_on_a_soft_ipm_robot_run_and_random_inputs(build, robot, soft_config, tmp_path):
    cfg, u_free = soft_config
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, opt="-O1",
                                extra=SANITIZE)
    res = harness.run_harness(exe, cfg, tmp_path / "run", env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr
    assert res.table.shape[0] == SHORT and _changed(res, u_free) >= 20
    fz = harness.run_fuzz(exe, cfg, tmp_path / "fuzz", steps=2000, seed=17, env=_sanitizer_env())
    assert fz.returncode == 0, fz.stderr[-3000:]
    assert fz.nonfinite == 0 and fz.counts["GPCGEN_OK"] > 0
    assert "runtime error" not in fz.stderr and "ERROR: AddressSanitizer" not in fz.stderr


def test_single_precision_soft_ipm_robot_run(build, tmp_path):
    """The global five-bar model with the soft velocity bound binding, in single precision
    (-DGPCGEN_SINGLE, the single tolerances of ipm.c) against double: the closeness of the
    unconstrained loop's (tests/test_c_precision.py: its bounds; measured here 2.7e-2 (u) and
    3.4e-2 (xhat) of the peaks, as with hard bounds in tests/test_c_ipm.py)."""
    from controllers.loop.precision import single_settings
    from test_c_ipm import IPM_SINGLE_MAX as BOUND_MAX   # measured here 2.8e-2 (u), 3.5e-2 (xhat)

    rc = robot_cases.ROBOT_CASES["fivebar-global"]
    setup = shared_robot_setup("fivebar-global", build)

    def run(settings, precision, name):
        exe = harness.build_harness(setup.spec, setup.plant, setup.plant_sources, out_dir=build, precision=precision)
        cfg = harness.harness_config(setup.spec, settings, samples=rc.samples, W=setup.W[: rc.samples + settings.N],
                                     preview=True, plant_x0=setup.X0, plant_C=setup.spec.C,
                                     noise_std=np.full(setup.spec.ny, rc.plant_noise), noise_seed=rc.seed,
                                     dist_input=setup.dist_input)
        res = harness.run_harness(exe, cfg, tmp_path / name, name=name)
        assert res.returncode == 0 and res.table.shape[0] == rc.samples, res.stderr[-2000:]
        return res

    free = run(setup.settings, "double", "free")
    Cz = np.zeros((1, setup.spec.nx))
    Cz[0, 2] = 1.0
    top = float(np.max(free.column_block("xhat")[:, 2]))
    s = dataclasses.replace(setup.settings, Cz=Cz, z_max=np.array([VELOCITY_SHARE * top]),
                            soft_weight=np.array([1e3]), solver="riccati")
    d, sg = run(s, "double", "double"), run(single_settings(s), "single", "single")
    for block in ("u", "xhat"):
        a, b = d.column_block(block), sg.column_block(block)
        assert np.all(np.isfinite(b))
        assert np.max(np.abs(b - a)) <= BOUND_MAX[block] * np.max(np.abs(a)), block
    u_free = free.column_block("u")
    assert np.max(np.abs(d.column_block("u") - u_free)) > 0.1 * np.max(np.abs(u_free))  # the soft bound binds


@pytest.mark.parametrize("name", slow_beyond(["siso-offset", "mimo-offset"], keep=["siso-offset"]))
def test_sanitizers_on_random_inputs_with_both_soft_sides(build, tmp_path, name):
    """Soft bounds on both sides of every output (2 nz slacks: the room the loop reserves) with
    input and rate bounds, random inputs under -fsanitize=address,undefined."""
    from controllers.experiments.lti_scenario import load_scenario
    from controllers.experiments.scenario_file import scenario_path

    sc = load_scenario(scenario_path(name))
    spec = lti_c.scenario_model(sc, build / "lti")
    plant, plant_src, plant_C = lti_c.scenario_plant(sc, build / "lti")
    exe = harness.build_harness(spec, plant, [plant_src], out_dir=build, opt="-O1", extra=SANITIZE)
    settings = next(c for c in sc.controllers if c.incremental)
    cfg = lti_c.scenario_case_config(sc, spec, lti_c.scenario_settings(sc, spec, settings, "corrector-predictor", 1),
                                     sc.cases[0], plant_C)
    ny, nu = spec.ny, spec.nu
    cfg["plant_x0"] = np.full((spec.nx, 1), 0.3 / spec.nx)
    for key, value in dict(z_min=[-0.3] * ny, z_max=[0.35] * ny, soft_weight=[1e3] * ny, u_min=[-1.0] * nu,
                           u_max=[1.0] * nu, du_max=[0.2] * nu, du_min=[-0.2] * nu).items():
        cfg[key] = np.array(value, dtype=float).reshape(-1, 1)
    cfg["solver"] = np.array([[1.0]])
    res = harness.run_fuzz(exe, cfg, tmp_path, 3000 if name == "siso-offset" else 800, seed=23, env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr
    assert res.nonfinite == 0 and res.counts["GPCGEN_OK"] > 0


@pytest.mark.parametrize("Nu", [5, 4])
@pytest.mark.parametrize("kind", ["hard", "soft"])
def test_more_outputs_than_stage_states(build, kind, Nu):
    """ny > nx + nu: the cost to go of the last stage, Qy Cs, has more rows than the stage state,
    which the stage arrays of both paths make room for (with hard bounds and Nu = N the P rows had
    nx + nu rows only: the Newton steps were wrong, 1000 iterations per sample, and the loop's
    input off by its own size). The recursion with bounds against the condensed solver: measured
    1.8e-9 and 2.6e-9 with the input bound, 4.4e-7 with the soft bounds beside it (the numpy
    twin's interior point is as far from the condensed answer there, and 3.9e-7 from the C one:
    what the stopping test allows at that soft weight)."""
    from controllers.bench import solver_times as st
    from controllers.loop.build import build_library
    from controllers.loop.model import lti_model

    A, B, C = st._random_model(np.random.default_rng(3), 1, 1, 4)
    spec = lti_model("ipm_tall_1_1_4", A, B, C, "discrete", build / "tall")
    lib = binding.CLibrary(build_library([spec], build / "tall"))
    N, samples = 5, 60
    w = st._reference(np.random.default_rng(1), samples, N, spec.ny)
    free = st._closed_loop(lib, spec, (A, B, C), st._settings(spec, N, Nu, "condensed"), w, samples)
    u_max = 0.5 * np.max(np.abs(free["u"]), axis=0)
    peak = np.max(np.abs(free["u"]) @ np.abs(B.T) @ np.abs(C.T))  # a scale of the outputs
    runs = {}
    for solver in ("condensed", "riccati"):
        s = st._settings(spec, N, Nu, solver, dict(u_min=-u_max, u_max=u_max))
        if kind == "soft":  # two of the four outputs bounded above
            s = dataclasses.replace(s, z_max=np.array([0.3 * peak, np.inf, np.inf, 0.3 * peak]),
                                    soft_weight=np.full(4, 1e3))
        runs[solver] = st._closed_loop(lib, spec, (A, B, C), s, w, samples)
    ric, cond = runs["riccati"], runs["condensed"]
    assert ric["warn"] == 0 and np.count_nonzero(ric["its"]) >= 4
    worst = np.max(np.abs(ric["u"] - cond["u"])) / np.max(np.abs(cond["u"]))
    print(kind, Nu, f"{worst:.2g}")
    assert worst <= (1e-7 if kind == "hard" else 5e-6)


def test_valgrind_on_a_soft_ipm_robot_run(build, robot, soft_config, tmp_path):
    """memcheck on the recursion's run with the soft velocity bound and the input bound: no error, no leak."""
    from test_c_memory import _valgrind

    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, extra=["-g"])
    cfg, u_free = soft_config
    res = harness.run_harness(exe, cfg, tmp_path, prefix=_valgrind())
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.table.shape[0] == SHORT and _changed(res, u_free) >= 20
    assert "ERROR SUMMARY" not in res.stderr or "ERROR SUMMARY: 0 errors" in res.stderr
