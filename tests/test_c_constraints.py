"""The compiled loop with input and rate bounds against its numpy twin, and its new status codes.

* closed-loop runs of the MIMO scenario (absolute and incremental GPC, both observers) with bounds
  that the unconstrained run exceeds: the C loop (``gpcgen_dims.constrained``) and
  :class:`controllers.loop.reference.ReferenceLoop` (the numpy :class:`controllers.gpc.controller.GPC` with bounds) at
  every sample to the criterion of the unconstrained loop (``tests/test_c_loop.py``), the bounds
  met by every applied input, and the bounds active on many samples;
* every new status provoked: ``GPCGEN_ERR_BOUNDS`` at create, ``GPCGEN_ERR_INFEASIBLE_INPUT`` at a
  step (the controller unchanged), ``GPCGEN_WARN_QP_NOT_SOLVED`` at the iteration cap (the step is
  made and its input meets the hard bounds of the first step).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.loop import model as loop_model
from controllers.loop import binding
from controllers.engine.plants import LTIPlant, StepDisturbance, discretise_system
from controllers.experiments import lti_c
from controllers.experiments.lti_scenario import load_scenario
from controllers.experiments.scenario_file import scenario_path
from controllers.gpc.controller import SLACK_REF
from controllers.loop.reference import LoopStepError, ReferenceLoop
from controllers.gpc.qp import PRIMAL_RTOL

# the criterion of tests/test_c_loop.py: every entry to 1e-9 of itself, with an absolute floor of
# 64 eps times the signal's peak where it crosses zero. With active bounds the floor is
# KAPPA_SAFETY kappa eps times the peak when that is larger, kappa the stack's condition number:
# the C loop solves the constrained problem on the factor of the column-reversed stack, the numpy
# twin on the factor in the original order, and each solve carries its own rounding of order
# eps kappa. That order is a bound up to a constant, not a measurement: measured 82 eps of the
# peak at a zero crossing on one CPU and 194 eps on another (kappa = 190, so 0.4 to 1.0 kappa eps);
# other BLAS kernels sum in other orders, hence the order of magnitude above kappa eps.
LOOP_RTOL = 1e-9
FLOOR_EPS = 64.0
KAPPA_SAFETY = 10.0
NAME = "mimo-offset"


def _close(c, r, kappa=0.0):
    c, r = np.asarray(c), np.asarray(r)
    floor = max(FLOOR_EPS, KAPPA_SAFETY * kappa) * np.finfo(float).eps * np.max(np.abs(r), axis=0, keepdims=True)
    return np.abs(c - r) <= LOOP_RTOL * np.abs(r) + floor


def _kappa(twin):
    """2-norm condition number of the stack [Qy G; Qu] the twin's GPC factorised last."""
    g = twin._prepared["gpc"]
    rows = slice(g.N0 * g.ny, g.N * g.ny)
    S = np.vstack([np.kron(np.eye(g.N - g.N0), g.Qy_step) @ g.G[rows], np.kron(np.eye(g.Nu), g.Qu_step)])
    return float(np.linalg.cond(S))


@pytest.fixture(scope="module")
def lti(lti_library):
    """The session's LTI library (tests/conftest.py), the MIMO scenario's spec and the scenario."""
    lib, specs = lti_library
    return lib, specs[NAME], load_scenario(scenario_path(NAME))


def _plant(sc, case):
    p = sc.plant
    A, B, C = discretise_system(p.system.form, p.system.A, p.system.B, p.system.C, sc.Ts)
    return LTIPlant(A, B, C, sc.Ts, x0=p.x0, measurement_noise=p.measurement_noise, seed=p.seed,
                    disturbances=[StepDisturbance(d.at, d.time, d.value) for d in case.disturbances])


def _run(loop, sc, case, N, samples):
    """Closed loop with the scenario's plant; the applied inputs, estimates, moves and QP stats."""
    plant = _plant(sc, case)
    W = lti_c.scenario_reference(sc, N)
    out = {"u": [], "xhat": [], "move": [], "iterations": [], "active": []}
    applied = None
    for k in range(samples):
        y = plant.step(applied)
        applied = loop.step(y, W[k + 1:k + 1 + N])
        out["u"].append(applied)
        if isinstance(loop, binding.CLoop):
            st = loop.stats()
            out["xhat"].append(loop.estimate)
            out["move"].append(loop.move)
            out["iterations"].append(st["qp_iterations"])
            out["active"].append(st["qp_active"])
        else:
            out["xhat"].append(loop.xhat)
            out["move"].append(loop.move)
            out["iterations"].append(loop.qp_iterations)
    return {k: np.array(v) for k, v in out.items()}


def _cases(sc):
    """(controller settings, observer, case) of the scenario's runs: absolute and incremental."""
    out = []
    for ctrl in sc.controllers:
        for observer in ("predictor", "corrector-predictor"):
            out.append((ctrl, observer, sc.cases[0]))
    return out


@pytest.mark.parametrize("index", range(4))
def test_constrained_closed_loop_matches_the_numpy_twin(lti, index):
    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[index % len(_cases(sc))]
    base = lti_c.scenario_settings(sc, spec, ctrl, observer, 0)
    samples = 300
    free = _run(binding.CLoop(lib, spec, base), sc, case, ctrl.N, samples)
    du_free = np.diff(np.vstack([np.zeros(spec.nu), free["u"]]), axis=0)
    # bounds that the unconstrained run exceeds: half its input range, a quarter of its largest step
    u_max = 0.5 * np.max(np.abs(free["u"]), axis=0)
    du_max = 0.25 * np.max(np.abs(du_free), axis=0)
    settings = dataclasses.replace(base, u_min=-u_max, u_max=u_max, du_min=-du_max, du_max=du_max)
    c = _run(binding.CLoop(lib, spec, settings), sc, case, ctrl.N, samples)
    twin = ReferenceLoop(spec, settings)
    r = _run(twin, sc, case, ctrl.N, samples)
    kappa = _kappa(twin)  # an LTI model: the same stack at every sample
    # the floor with its safety factor stays far below the 1e-9 relative criterion: it relaxes
    # only entries near a zero crossing
    assert KAPPA_SAFETY * kappa * np.finfo(float).eps < 1e-3 * LOOP_RTOL
    for label in ("u", "xhat", "move"):
        ok = _close(c[label], r[label], kappa)
        assert ok.all(), (label, np.argwhere(~ok)[:3])
    # the bounds bind, and every applied input meets them (to rounding of the solver)
    assert np.count_nonzero(c["active"]) >= 20
    tol = PRIMAL_RTOL * (ctrl.Nu + 1) * float(np.max(u_max))  # as in the cap test below
    assert np.all(np.abs(c["u"]) <= u_max + tol)
    du = np.diff(np.vstack([np.zeros(spec.nu), c["u"]]), axis=0)
    assert np.all(np.abs(du) <= du_max + tol)
    assert not np.allclose(c["u"], free["u"])
    # the same active-set path: the same iteration count at every sample
    np.testing.assert_array_equal(c["iterations"], r["iterations"])


def _settings(lti, **bounds):
    lib, spec, sc = lti
    ctrl = next(c for c in sc.controllers if c.incremental)
    base = lti_c.scenario_settings(sc, spec, ctrl, "predictor", 0)
    return lib, spec, sc, ctrl, dataclasses.replace(base, **bounds)


BAD_BOUNDS = [
    ("u_min > u_max", dict(u_min=[1.0, 0.0], u_max=[0.5, 1.0])),
    ("du_min positive", dict(du_min=[0.1, -1.0])),
    ("du_max negative", dict(du_max=[-0.1, 1.0])),
    ("nan", dict(u_max=[np.nan, 1.0])),
    ("lower +inf", dict(u_min=[np.inf, 0.0])),
    ("upper -inf", dict(du_max=[1.0, -np.inf])),
]


@pytest.mark.parametrize("override", [b[1] for b in BAD_BOUNDS], ids=[b[0] for b in BAD_BOUNDS])
def test_contradictory_bounds_are_refused_at_create(lti, override):
    lib, spec, sc, ctrl, settings = _settings(lti, u_max=np.full(2, 5.0))
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_BOUNDS"):
        binding.CLoop(lib, spec, settings, settings_override=override)


def test_bounds_need_the_constrained_dims_and_a_positive_cap(lti):
    lib, spec, sc, ctrl, settings = _settings(lti, u_max=np.full(2, 5.0))
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_BOUNDS"):
        binding.CLoop(lib, spec, settings, dims_override={"constrained": 0})
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_SETTINGS"):
        binding.CLoop(lib, spec, settings, settings_override={"qp_max_iter": 0})
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_DIMENSIONS"):
        binding.CLoop(lib, spec, settings, dims_override={"constrained": 2})
    free = binding.CLoop(lib, spec, dataclasses.replace(settings, u_max=None))
    bounded = binding.CLoop(lib, spec, settings)
    assert bounded.memsize > free.memsize
    assert lib.status_name(binding.WARN_QP_NOT_SOLVED) == "GPCGEN_WARN_QP_NOT_SOLVED"


def test_an_input_the_rate_bounds_cannot_bring_back_fails_the_step_and_changes_nothing(lti):
    lib, spec, sc, ctrl, settings = _settings(lti, u_min=np.full(2, -1.0), u_max=np.full(2, 1.0),
                                              du_min=np.full(2, -0.1), du_max=np.full(2, 0.1))
    settings = dataclasses.replace(settings, u0=np.array([1.5, 0.0]))  # 0.5 beyond u_max, 0.1 a step
    loop = binding.CLoop(lib, spec, settings)
    twin = ReferenceLoop(spec, settings)
    y, w = np.zeros(spec.ny), np.zeros((ctrl.N, spec.ny))
    status, u = loop.step_status(y, w)
    assert lib.status_name(status) == "GPCGEN_ERR_INFEASIBLE_INPUT"
    assert loop.stats()["steps"] == 0
    np.testing.assert_array_equal(u, 0.0)
    with pytest.raises(LoopStepError, match="GPCGEN_ERR_INFEASIBLE_INPUT"):
        twin.step(y, w)
    # from a reachable u(k-1) the same controller steps, and stays within the bounds
    loop.reset(u0=np.array([1.05, 0.0]))
    u = loop.step(y, w)
    assert np.all(u <= 1.0 + 1e-15) and abs(u[0] - 1.05) <= 0.1 + 1e-15


def test_the_iteration_cap_makes_the_step_with_an_input_within_the_hard_bounds(lti):
    bounds = dict(u_min=np.full(2, -0.3), u_max=np.full(2, 0.3), du_min=np.full(2, -0.05), du_max=np.full(2, 0.05))
    lib, spec, sc, ctrl, settings = _settings(lti, **bounds)
    capped = dataclasses.replace(settings, qp_max_iter=1)
    loop = binding.CLoop(lib, spec, capped)
    twin = ReferenceLoop(spec, capped)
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
            assert loop.last_status == 0
        assert np.all(np.isfinite(u))
        # a solved step meets the bounds to the solver's primal tolerance of the magnitudes it
        # compares (u(k-1) plus Nu increments), a capped one to the rounding of u(k-1) + du
        tol = PRIMAL_RTOL * 0.3 * (ctrl.Nu + 1)
        assert np.all(u >= -0.3 - tol) and np.all(u <= 0.3 + tol)
        assert np.all(np.abs(u - prev) <= 0.05 + tol)
        assert _close(u, ur, _kappa(twin)).all(), (k, u, ur)
        prev = applied = u
    assert warned >= 5


@pytest.mark.parametrize("index", range(4))
@pytest.mark.parametrize("custom_cz", [False, True], ids=["z=y", "z=Cz X"])
def test_soft_output_bounds_match_the_numpy_twin(lti, index, custom_cz):
    """Soft bounds on the predicted outputs (or on two states, with a Cz of their own) that the
    unconstrained run's predictions cross, with an input bound beside them."""
    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[index]
    base = lti_c.scenario_settings(sc, spec, ctrl, observer, 0)
    samples = 200
    free = _run(binding.CLoop(lib, spec, base), sc, case, ctrl.N, samples)
    if custom_cz:
        Cz = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # z1, z2 of the realisation
    else:
        Cz = None
    Cm = np.asarray(spec.C) if Cz is None else Cz
    z = free["xhat"][:, :spec.nx] @ Cm.T
    z_max = np.array([0.8 * np.max(z[:, 0]), np.inf])
    z_min = np.array([-np.inf, 0.8 * np.min(z[:, 1])])
    u_max = 1.5 * np.max(np.abs(free["u"]), axis=0)
    settings = dataclasses.replace(base, u_min=-u_max, u_max=u_max, Cz=Cz, z_min=z_min, z_max=z_max,
                                   soft_weight=np.array([1e4, 1e4]))
    c = _run(binding.CLoop(lib, spec, settings), sc, case, ctrl.N, samples)
    twin = ReferenceLoop(spec, settings)
    r = _run(twin, sc, case, ctrl.N, samples)
    # the slacks enter the least-distance problem with offsets c_s = sqrt(w s_ref) / 2 (w the
    # soft weight, s_ref = SLACK_REF times the bound's scale), and both backends recover the
    # solution from vectors of that size: the floor grows by that factor (measured: 2e-12 of the
    # peak; the floor, with KAPPA_SAFETY, is 1e-10 here)
    scale = np.max(np.abs(np.where(np.isfinite(np.r_[z_min, z_max]), np.r_[z_min, z_max], 0.0)))
    c_s = np.sqrt(1e4 * SLACK_REF * scale) / 2
    kappa = _kappa(twin) * max(1.0, c_s)
    for label in ("u", "xhat", "move"):
        ok = _close(c[label], r[label], kappa)
        assert ok.all(), (label, np.argwhere(~ok)[:3])
    np.testing.assert_array_equal(c["iterations"], r["iterations"])
    assert np.count_nonzero(c["iterations"]) >= 10  # the soft rows do bind
    assert not np.allclose(c["u"], free["u"])


BAD_SOFT = [
    ("z_min > z_max", dict(z_min=[1.0, 0.0], z_max=[0.5, 1.0]), {}, "GPCGEN_ERR_BOUNDS"),
    ("z_max -inf", dict(z_max=[-np.inf, 1.0]), {}, "GPCGEN_ERR_BOUNDS"),
    ("soft_weight zero", dict(soft_weight=[0.0, 1.0]), {}, "GPCGEN_ERR_SETTINGS"),
    ("soft_weight inf", dict(soft_weight=[np.inf, 1.0]), {}, "GPCGEN_ERR_SETTINGS"),
    ("Cz nan", dict(Cz=np.full((2, 4), np.nan)), {}, "GPCGEN_ERR_SETTINGS"),
    ("nz without bounds", dict(z_max=None), {}, "GPCGEN_ERR_DIMENSIONS"),
    ("nz not ny without Cz", {}, {"nz": 1}, "GPCGEN_ERR_DIMENSIONS"),
    ("nz without constrained", {}, {"constrained": 0}, "GPCGEN_ERR_DIMENSIONS"),
]


@pytest.mark.parametrize("override, dims, status", [b[1:] for b in BAD_SOFT], ids=[b[0] for b in BAD_SOFT])
def test_bad_soft_bounds_are_refused_at_create(lti, override, dims, status):
    lib, spec, sc, ctrl, settings = _settings(lti, z_max=np.array([1.0, np.inf]))
    with pytest.raises(loop_model.LoopError, match=status):
        binding.CLoop(lib, spec, settings, settings_override=override, dims_override=dims)


def test_z_offset_is_checked():
    from controllers.gpc.controller import GPC, GPCError

    A, B, C = np.eye(2) * 0.9, np.eye(2), np.eye(2)
    g = GPC(A, B, C, N=4, Nu=2, Qu=0.1, z_max=1.0)
    with pytest.raises(GPCError, match=r"z_offset: expected shape \(4, 2\)"):
        g.solve(np.zeros(2), [0.0, 0.0], z_offset=np.zeros((3, 2)))
    with pytest.raises(GPCError, match="z_offset: expected None without soft output bounds"):
        GPC(A, B, C, N=4, Nu=2, Qu=0.1).solve(np.zeros(2), [0.0, 0.0], z_offset=np.zeros((4, 2)))
    # an offset moves the bound the way a shifted bound does
    a = g.solve(np.zeros(2), [3.0, 3.0], z_offset=np.full((4, 2), 0.5))
    b = GPC(A, B, C, N=4, Nu=2, Qu=0.1, z_max=0.5).solve(np.zeros(2), [3.0, 3.0])
    np.testing.assert_allclose(a.sequence, b.sequence, rtol=1e-12, atol=1e-14)
