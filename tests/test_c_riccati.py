"""The compiled loop with the Riccati solver (``gpcgen_dims.solver``) against the numpy twin.

* Closed-loop LTI runs of the scenario files through ctypes: the C loop with
  ``GPCGEN_SOLVER_RICCATI`` against :class:`controllers.loop.reference.ReferenceLoop` with the same solver
  (controllers/gpc/riccati.py), and against the reference runs of the condensed solver, u and the
  estimate at every sample.
* Robot runs (C harness against the numpy loop), both with the recursion: fivebar at N = 10, also
  against the condensed C run, and platform-4rrr at N = 60.
* Refusals (unknown solver, the recursion with soft bounds), the ``"auto"`` rule shared by both sides,
  no heap allocation during a step and a clean run under ``-fsanitize=address,undefined``.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import re
import subprocess
import types
from pathlib import Path

import numpy as np
import pytest

from controllers.loop import model as loop_model
from controllers.loop import binding
from controllers.engine import harness
from controllers.loop import build as loopbuild
from controllers.engine.plants import LTIPlant, StepDisturbance, discretise_system
from controllers.experiments import lti_c
from controllers.bench import robot_cases
from controllers.experiments.lti_scenario import load_scenario
from controllers.experiments.scenario_file import scenario_path
from controllers.loop.reference import ReferenceLoop
from modelgen import cbuild
from test_c_loop import LOOP_RTOL, SCENARIOS, _close, _worst
from test_c_memory import INTERPOSER, SANITIZE, SHORT, _sanitizer_env, _short_config
from test_c_robot import _check_agreement
from conftest import shared_robot_setup, slow_beyond

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def lti(lti_library):
    """The session's LTI library (tests/conftest.py) and the scenario models' specs."""
    lib, specs = lti_library
    return lib, {name: specs[name] for name in SCENARIOS}


@pytest.fixture(scope="session")
def reference_runs(lti_reference_runs):
    return lti_reference_runs


def _closed_loop(ctl, sc, settings, case):
    p = sc.plant
    A, B, C = discretise_system(p.system.form, p.system.A, p.system.B, p.system.C, sc.Ts)
    plant = LTIPlant(A, B, C, sc.Ts, x0=p.x0, measurement_noise=p.measurement_noise, seed=p.seed,
                     disturbances=[StepDisturbance(d.at, d.time, d.value) for d in case.disturbances])
    W = lti_c.scenario_reference(sc, settings.N)
    us, xs, applied = [], [], None
    for k in range(sc.samples):
        y = plant.step(applied)
        applied = np.array(ctl.step(y, W[k + 1:k + 1 + settings.N] if sc.preview else W[k]))
        us.append(applied)
        xs.append(np.array(ctl.estimate if hasattr(ctl, "estimate") else ctl.xhat))
    return np.array(us), np.array(xs)


@pytest.mark.parametrize("name", slow_beyond(SCENARIOS, keep=["siso-offset"]))
def test_lti_closed_loop_with_the_recursion_matches_the_numpy_twin(lti, reference_runs, name):
    lib, specs = lti
    sc = load_scenario(scenario_path(name))
    spec = specs[name]
    for run in reference_runs[name].runs:
        ctrl = next(c for c in sc.controllers if c.name == run.controller)
        case = next(c for c in sc.cases if c.name == run.case)
        s = dataclasses.replace(lti_c.scenario_settings(sc, spec, ctrl, run.observer, 0), solver="riccati")
        u_c, x_c = _closed_loop(binding.CLoop(lib, spec, s), sc, ctrl, case)
        u_p, x_p = _closed_loop(ReferenceLoop(spec, s), sc, ctrl, case)
        for label, c, r in (("u", u_c, u_p), ("xhat", x_c, x_p), ("u, condensed", u_c, run.log.u),
                            ("xhat, condensed", x_c, run.log.xhat)):
            assert _close(c, r).all(), (run.name, label, _worst(c, r))


def test_robot_run_with_the_recursion_on_both_backends(build, tmp_path):
    setup = shared_robot_setup("fivebar-global", build)
    condensed = harness.log_from_result(robot_cases.run_robot_c(setup, tmp_path / "condensed", build_dir=build))
    setup.settings = dataclasses.replace(setup.settings, solver="riccati")
    res = robot_cases.run_robot_c(setup, tmp_path / "riccati", build_dir=build)
    assert res.returncode == 0, res.stderr
    log_c = harness.log_from_result(res)
    _check_agreement(setup, res, log_c, robot_cases.run_robot_python(setup))
    # the two solvers of the compiled loop: the same sequence to rounding, sample by sample
    for label in ("u", "xhat"):
        c, r = getattr(log_c, label), getattr(condensed, label)
        scale = np.max(np.abs(r), axis=0, keepdims=True)
        assert np.all(np.abs(c - r) <= LOOP_RTOL * (np.abs(r) + scale)), label


def test_refusals(lti):
    lib, specs = lti
    sc = load_scenario(scenario_path(SCENARIOS[0]))
    spec = specs[SCENARIOS[0]]
    ctrl = sc.controllers[0]
    s = lti_c.scenario_settings(sc, spec, ctrl, "predictor", 0)
    # the solver is part of the dims (it decides the memory): an unknown one is refused there
    assert lib.lib.gpcgen_memsize(ctypes.byref(_dims(nx=2, nu=1, ny=1, N=5, Nu=2, solver=3))) == 0
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_DIMENSIONS"):
        binding.CLoop(lib, spec, s, dims_override={"solver": 3})
    with pytest.raises(loop_model.LoopError, match="settings_override: expected keys"):
        binding.CLoop(lib, spec, s, settings_override={"solver": 1})
    # bounds, hard and soft: the interior-point method (tests/test_c_ipm.py, tests/test_c_ipm_soft.py)
    bounded = dataclasses.replace(s, solver="riccati", u_min=np.full(spec.nu, -1.0), u_max=np.full(spec.nu, 1.0))
    binding.CLoop(lib, spec, bounded)
    binding.CLoop(lib, spec, dataclasses.replace(bounded, z_max=np.full(spec.ny, 1.0)))
    binding.CLoop(lib, spec, dataclasses.replace(bounded, z_max=np.full(spec.ny, 1.0), solver="condensed"))
    with pytest.raises(loop_model.LoopError, match="solver: expected one of"):
        loop_model.LoopSettings.make(spec, N=5, Nu=2, Ts=sc.Ts, Sq=np.eye(spec.nx), Sr=np.eye(spec.ny), solver="qr")


def test_auto_rule_is_the_header_s():
    header = (ROOT / "controllers" / "clib" / "gpcgen.h").read_text()
    for name in ("RATIO", "RATIO_BOUNDED", "STAGE"):
        m = re.search(rf"#define GPCGEN_RICCATI_{name} (\d+)", header)
        assert m and int(m.group(1)) == getattr(loop_model, f"RICCATI_{name}")


@pytest.mark.parametrize("N, Nu", [(10, 9), (80, 79)])
def test_auto_resolves_as_the_numpy_twin_says(lti, N, Nu):
    lib, specs = lti
    sc = load_scenario(scenario_path(SCENARIOS[1]))
    spec = specs[SCENARIOS[1]]
    s = dataclasses.replace(lti_c.scenario_settings(sc, spec, sc.controllers[0], "predictor", 0), N=N, Nu=Nu,
                            solver="auto")
    # the measured crossover: condensed at N = 10, the recursion at N = 80 (docs/solvers.md section 6)
    want = "riccati" if N == 80 else "condensed"
    assert s.gpc_solver == want
    fixed = binding.CLoop(lib, spec, dataclasses.replace(s, solver=want))
    auto = binding.CLoop(lib, spec, s)
    W = np.ones((N, spec.ny))
    for k in range(5):
        y = np.full(spec.ny, 0.1 * k)
        np.testing.assert_array_equal(auto.step(y, W), fixed.step(y, W))  # the same code path


@pytest.mark.parametrize("N, Nu, want", [(40, 39, 0), (100, 99, 0), (200, 199, 1), (100, 5, 0)])
def test_auto_with_hard_bounds_follows_the_bounded_crossover(lti, N, Nu, want):
    """With hard bounds the interior point wins from longer horizons on than the recursion without
    them (the active set against it: GPCGEN_RICCATI_RATIO_BOUNDED); both sides resolve alike."""
    lib = lti[0].lib
    nx, nu, ny = 10, 4, 3  # the platform-4rrr global model's sizes
    size = {s: lib.gpcgen_memsize(ctypes.byref(_dims(nx, nu, ny, N, Nu, solver=s, constrained=1))) for s in (0, 1, 2)}
    assert size[0] != size[1] and size[2] == size[want]
    fields = types.SimpleNamespace(solver="auto", constrained=True, soft=False, incremental=True, N=N, Nu=Nu,
                                   Qu=np.eye(nu), Qy=np.eye(ny), x0=np.zeros(nx + nu))
    assert loop_model.LoopSettings.gpc_solver.fget(fields) == ("condensed", "riccati")[want]
    soft = types.SimpleNamespace(**{**vars(fields), "soft": True})
    assert loop_model.LoopSettings.gpc_solver.fget(soft) == "condensed"


# ---------------------------------------------------------------------------------------------
# memory discipline
# ---------------------------------------------------------------------------------------------


def _dims(nx, nu, ny, N, Nu, N0=1, solver=0, constrained=0):
    d = binding._Dims(nx=nx, nu=nu, ny=ny, nf=nu, np=0, N=N, Nu=Nu, N0=N0, incremental=1, nw=nx + nu, nq=nx + nu,
                      nr=ny, constrained=constrained, nz=0, solver=solver)
    d.sz_arg, d.sz_res, d.sz_iw, d.sz_w = 3, 3, 0, 10
    return d


def _solver_bytes(nx, nu, ny, N, Nu, N0=1, constrained=0):
    """Bytes of the arrays only one solver takes (loop.c's layout, each array from a 64-byte boundary),
    from the sizes of gpcgen_internal.h: (condensed, riccati). Real, size_t 8 bytes, int 4."""
    def blocks(arrays):
        return sum(64 * math.ceil(b / 64) for b in arrays)
    n, m = Nu * nu, (N - N0) * ny + Nu * nu
    rows, hi = 0, N - 1
    prof = 0
    for p in range(Nu):  # gpcgen_gpc_profile_size: the stack's columns, last decision first
        lo = max(Nu - 1 - p, N0)
        if lo <= hi:
            rows, hi = rows + (hi - lo + 1) * ny, lo - 1
        rows += nu
        prof += nu * rows
    rn, rc, rp = nx + nu, 2 * nu + nx, max(nx + nu, ny)
    srows = nu + ny + rp  # a stage array's rows (gpcgen_ric_size): the input, output and cost-to-go rows
    condensed = blocks(8 * r for r in (ny * nx, ny * nx, nx * nx, nu * nx, ny * ny, ny * nu, N * ny * nu,
                                       N * ny * nu, N * ny, nx, nx, n, m) + (n if constrained else 0,))
    condensed += blocks((4 * n, 4 * m, 4 * m)) + 2 * blocks((8 * prof, 8 * n, 8 * n))
    riccati = blocks(8 * r for r in (rn * rn, rn * rn, rn * nu, ny * rn, rp * rn, rc, nu + ny + rp, rp, n, N * ny,
                                     N * ny, nx, nx, rn, rn, max(nu, ny), ny))
    riccati += blocks((4 * rc,)) + 2 * blocks((8 * N * srows * rc, 8 * N * rc, 8 * N * rc))
    return condensed, riccati


@pytest.mark.parametrize("nx, nu, ny, N, Nu", [(10, 4, 3, 10, 5), (10, 4, 3, 40, 39), (2, 1, 1, 30, 3),
                                               (6, 2, 4, 100, 99)])
def test_memsize_reserves_the_arrays_of_the_resolved_solver_only(lti, nx, nu, ny, N, Nu):
    lib = lti[0].lib
    size = {s: lib.gpcgen_memsize(ctypes.byref(_dims(nx, nu, ny, N, Nu, solver=s))) for s in (0, 1, 2)}
    condensed, riccati = _solver_bytes(nx, nu, ny, N, Nu)
    # everything else is the same for both: the difference is that of the solvers' own arrays, to the
    # rounding of the last array to its 64-byte boundary (under 64 bytes); a shared reservation of
    # both solvers' arrays (the size of the larger for either) fails it by kilobytes
    assert abs((size[0] - size[1]) - (condensed - riccati)) < 64, (size, condensed, riccati)
    fields = types.SimpleNamespace(solver="auto", constrained=False, soft=False, incremental=True, N=N, Nu=Nu,
                                   Qu=np.eye(nu), Qy=np.eye(ny), x0=np.zeros(nx + nu))  # what gpc_solver reads
    auto = 1 if loop_model.LoopSettings.gpc_solver.fget(fields) == "riccati" else 0
    assert size[2] == size[auto]  # "auto" resolved from the dims alone, and reserved as that solver
    # the docs' claim: the condensed factorisation is the smaller at short horizons, the larger at long ones
    if N <= 10:
        assert size[0] < size[1]
    if N == Nu + 1 and N >= 40:
        assert size[0] > size[1]




@pytest.fixture(scope="session")
def robot(build):
    return shared_robot_setup("fivebar-mechanical", build)


def _riccati_config(robot):
    cfg = _short_config(robot)
    cfg["solver"] = np.array([[1.0]])
    return cfg


def test_no_heap_allocation_during_a_riccati_step(build, robot, tmp_path):
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, shared=True)
    src = tmp_path / "count_alloc.c"
    src.write_text(INTERPOSER)
    lib = tmp_path / "libcountalloc.so"
    subprocess.run([*cbuild.compiler(), "-O2", "-fPIC", "-shared", str(src), "-o", str(lib), "-ldl"], check=True)
    res = harness.run_harness(exe, _riccati_config(robot), tmp_path, env=dict(os.environ, LD_PRELOAD=str(lib)))
    assert res.returncode == 0, res.stderr
    m = re.search(r"alloc-count steps (\d+) in-step (\d+) opens (\d+) in-fopen (\d+)", res.stderr)
    assert m and int(m.group(1)) == SHORT and int(m.group(2)) == 0 and int(m.group(4)) > 0, res.stderr


@pytest.mark.slow   # the default run: the soft interior point's robot run under the sanitizers (test_c_ipm_soft)
def test_sanitizers_on_a_riccati_robot_run_and_random_inputs(build, robot, tmp_path):
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, opt="-O1",
                                extra=SANITIZE)
    res = harness.run_harness(exe, _riccati_config(robot), tmp_path / "run", env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr
    assert res.table.shape[0] == SHORT
    fz = harness.run_fuzz(exe, _riccati_config(robot), tmp_path / "fuzz", steps=2000, seed=13, env=_sanitizer_env())
    assert fz.returncode == 0, fz.stderr[-3000:]
    assert fz.nonfinite == 0 and fz.counts["GPCGEN_OK"] > 0
    assert "runtime error" not in fz.stderr and "ERROR: AddressSanitizer" not in fz.stderr


# slow: the platform at N = 60 on both backends; the default run covers the recursion on a robot
# against the numpy twin with test_robot_run_with_the_recursion_on_both_backends (the same
# harness, twin and checks on the five-bar), and steps of the recursion at N = 80 with
# test_auto_resolves_as_the_numpy_twin_says
@pytest.mark.slow
def test_long_horizon_robot_run_with_the_recursion(build, tmp_path):
    # platform-4rrr global model at N = 60, Nu = 59 (condition of the condensed Hessian 6.8e8 at home),
    # the move started at once and 0.2 s of it: C against the numpy twin, both by the recursion
    case = dataclasses.replace(robot_cases.ROBOT_CASES["platform-4rrr-global"], name="long-riccati", N=60,
                               duration=0.2, move_start=0.0, move_time=0.2)
    setup = robot_cases.robot_setup(case, build)
    setup.settings = dataclasses.replace(setup.settings, solver="riccati")
    res = robot_cases.run_robot_c(setup, tmp_path, build_dir=build)
    assert res.returncode == 0, res.stderr
    log_c = harness.log_from_result(res)
    _check_agreement(setup, res, log_c, robot_cases.run_robot_python(setup))
    assert np.max(np.abs(log_c.u)) > 0.1  # the move does drive the inputs


def test_a_move_the_criterion_does_not_fix_is_singular_for_both_solvers(build):
    # input 1 reaches nothing and is not weighted: neither solver can fix it (GPCGEN_ERR_SINGULAR)
    rng = np.random.default_rng(3)
    A = 0.5 * np.eye(3) + 0.1 * rng.standard_normal((3, 3))
    B = np.column_stack([rng.standard_normal(3), np.zeros(3)])
    C = rng.standard_normal((2, 3))
    spec = loop_model.lti_model("test_ric_dead_input", A, B, C, "discrete", build / "lti-dead")
    lib = binding.CLibrary(loopbuild.build_library([spec], build / "lti-dead"))
    for solver in ("condensed", "riccati"):
        s = loop_model.LoopSettings.make(spec, N=6, Nu=3, Ts=1.0, Qy=1.0, Qu=0.0, Sq=0.1 * np.eye(3),
                                         Sr=0.1 * np.eye(2), solver=solver)
        with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_SINGULAR"):
            binding.CLoop(lib, spec, s)
        binding.CLoop(lib, spec, dataclasses.replace(s, Qu=np.diag([0.0, 0.1])))  # weighted: fixed
