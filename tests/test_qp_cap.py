"""The active set's working-set cap (``gpcgen_dims.qp_cap``, ``GPC(max_active=)``) and its memory.

* the compiled loop and its numpy twin with a cap below the bounds the solution needs: the same
  status at every sample (``qp_status`` 3, ``"cap"``), the same iterations, the same inputs, every
  applied input within the first step's hard bounds (the projection of a stopped solve);
* the numpy solver on a problem with a known number of active bounds: ``CAP`` below it, the
  optimum at it;
* ``gpcgen_memsize``: the cap decides the working set's vectors only (its triangle lives in the
  spare state's factor storage), and no bound row is stored (the bounds' memory beyond the
  orthogonal factor is a few reals per row);
* a triangle too large for the spare state's factor (soft bounds on a short horizon) in the
  bounds' own work, the loop and its twin alike with it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.gpc.qp import PRIMAL_RTOL, QPStatus, solve_box_ls
from controllers.loop import binding
from controllers.loop import model as loop_model
from controllers.experiments import lti_c
from controllers.loop.reference import ReferenceLoop

from controllers.gpc.controller import SLACK_REF
from tests.test_c_constraints import _cases, _close, _kappa, _plant, _run, _settings, lti  # noqa: F401  (the fixture)

BOUNDS = dict(u_min=np.full(2, -0.3), u_max=np.full(2, 0.3), du_min=np.full(2, -0.05), du_max=np.full(2, 0.05))


def test_the_working_set_cap_makes_the_step_with_an_input_within_the_hard_bounds(lti):  # noqa: F811
    lib, spec, sc, ctrl, settings = _settings(lti, **BOUNDS)
    capped = dataclasses.replace(settings, qp_cap=1)
    loop = binding.CLoop(lib, spec, capped)
    twin = ReferenceLoop(spec, capped)
    plant = _plant(sc, sc.cases[0])
    W = lti_c.scenario_reference(sc, ctrl.N)
    applied, prev, capped_steps = None, np.zeros(2), 0
    for k in range(60):
        y = plant.step(applied)
        u = loop.step(y, W[k + 1:k + 1 + ctrl.N])
        ur = twin.step(y, W[k + 1:k + 1 + ctrl.N])
        st = loop.stats()
        assert st["qp_iterations"] == twin.qp_iterations, k
        if loop.last_status == binding.WARN_QP_NOT_SOLVED:
            capped_steps += 1
            assert st["qp_status"] == 3 and st["qp_active"] <= 1 and st["steps"] == k + 1
            assert twin.qp_status == "cap"
        else:
            assert loop.last_status == 0 and twin.qp_status == "optimal"
        # the tolerance of the iteration-cap test of tests/test_c_constraints.py
        tol = PRIMAL_RTOL * 0.3 * (ctrl.Nu + 1)
        assert np.all(u >= -0.3 - tol) and np.all(u <= 0.3 + tol)
        assert np.all(np.abs(u - prev) <= 0.05 + tol)
        assert _close(u, ur, _kappa(twin)).all(), (k, u, ur)
        prev = applied = u
    assert capped_steps >= 5


def test_the_numpy_solver_stops_at_the_cap_and_not_below_the_bounds_it_needs():
    rng = np.random.default_rng(3)
    n = 6
    R = np.triu(rng.standard_normal((n, n))) + 4.0 * np.eye(n)
    c = 3.0 * rng.standard_normal(n)
    A = np.eye(n)
    full = solve_box_ls(R, c, A, -np.ones(n), np.ones(n))
    k = int(np.count_nonzero(full.active))
    assert full.status is QPStatus.OPTIMAL and k >= 2
    at = solve_box_ls(R, c, A, -np.ones(n), np.ones(n), max_active=k)
    np.testing.assert_array_equal(at.x, full.x)
    below = solve_box_ls(R, c, A, -np.ones(n), np.ones(n), max_active=k - 1)
    assert below.status is QPStatus.CAP and np.count_nonzero(below.active) <= k - 1
    with pytest.raises(ValueError, match="max_active"):
        solve_box_ls(R, c, A, -np.ones(n), np.ones(n), max_active=n + 1)


def test_the_cap_decides_the_triangle_and_no_bound_row_is_stored(lti):  # noqa: F811
    lib, spec, sc, ctrl, settings = _settings(lti, **BOUNDS)
    settings = dataclasses.replace(settings, N=40, Nu=20)  # 40 unknowns, 80 rows (memory only)
    free = binding.CLoop(lib, spec, dataclasses.replace(settings, u_min=None, u_max=None, du_min=None,
                                                        du_max=None)).memsize
    nv, rows, real = settings.Nu * spec.nu, 2 * settings.Nu * spec.nu, 8
    sizes = {cap: binding.CLoop(lib, spec, dataclasses.replace(settings, qp_cap=cap)).memsize
             for cap in (0, 1, nv)}
    assert sizes[0] == sizes[nv]
    # without soft bounds the working set's triangle lives in the spare state's factor storage,
    # which a step uses only after the bounds: the cap decides a column of the orthonormal
    # factor Q (nv reals), four more reals and two ints per normal, each block 64-byte aligned
    drop = (nv + 4) * (nv - 1) * real + 2 * (nv - 1) * 4
    assert abs((sizes[nv] - sizes[1]) - drop) <= 5 * 64
    # beyond Q at the full cap (nv^2): at most 16 reals per unknown and per row, and the
    # blocks' alignment; dense rows (A, A R^-1, per prepared state) would be 5 rows nv reals, 128 KB
    rest = sizes[nv] - free - nv * nv * real
    assert 0 < rest <= 16 * (nv + rows) * real + 40 * 64
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_DIMENSIONS"):
        binding.CLoop(lib, spec, settings, dims_override={"qp_cap": nv + 1})


def test_a_triangle_that_does_not_fit_the_spare_factor_has_its_own_room(lti):  # noqa: F811
    """N = 3, Nu = 1 with soft bounds: the factor holds 16 reals, the triangle of the 6 unknowns
    (Nu nu + 2 nz) 21, so the bounds' work holds it; the loop still follows its numpy twin."""
    lib, spec, sc = lti
    ctrl, observer, case = _cases(sc)[1]
    base = dataclasses.replace(lti_c.scenario_settings(sc, spec, ctrl, observer, 0), N=3, Nu=1, N0=0)
    samples = 300
    free = _run(binding.CLoop(lib, spec, base), sc, case, 3, samples)
    z = free["xhat"][:, :spec.nx] @ np.asarray(spec.C).T
    soft = dict(z_max=np.array([0.3 * np.max(z[:, 0]), np.inf]), z_min=np.array([-np.inf, 0.3 * np.min(z[:, 1])]),
                soft_weight=np.array([1e4, 1e4]))
    settings = dataclasses.replace(base, **soft)
    nv, real = 1 * spec.nu + 2 * 2, 8
    sizes = {cap: binding.CLoop(lib, spec, dataclasses.replace(settings, qp_cap=cap)).memsize for cap in (0, 1)}
    drop = (nv * (nv + 1) // 2 - 1 + 3 * (nv - 1)) * real + 2 * (nv - 1) * 4
    assert abs((sizes[0] - sizes[1]) - drop) <= 6 * 64
    c = _run(binding.CLoop(lib, spec, settings), sc, case, 3, samples)
    twin = ReferenceLoop(spec, settings)
    r = _run(twin, sc, case, 3, samples)
    # the criterion of the soft-bounds test of tests/test_c_constraints.py, its slack offsets'
    # factor included
    scale = np.max(np.abs(np.where(np.isfinite(np.r_[soft["z_min"], soft["z_max"]]),
                                   np.r_[soft["z_min"], soft["z_max"]], 0.0)))
    kappa = _kappa(twin) * max(1.0, np.sqrt(1e4 * SLACK_REF * scale) / 2)
    for label in ("u", "xhat", "move"):
        ok = _close(c[label], r[label], kappa)
        assert ok.all(), (label, np.argwhere(~ok)[:3])
    np.testing.assert_array_equal(c["iterations"], r["iterations"])
    solved = (np.asarray(c["iterations"]) > 0) | (np.asarray(c["active"]) > 0)
    assert np.count_nonzero(solved) >= 10  # the soft rows bind (the solver ran on the own triangle)
