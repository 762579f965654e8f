"""Mixed soft rows ``z(k+j) = Cz X(k+j) + Dz u(k+j-1)`` in the compiled loop (``gpcgen_settings.Dz``).

The first move of ``gpcgen_step`` on random problems (a random discrete LTI model of the shared
test library, random ``Cz``, ``Dz``, estimate, last input and soft bounds that cut the unconstrained
trajectory's ``z``), absolute and incremental, both solvers (the condensed active set and the
Riccati interior point), against the soft QP built in ``tests/test_mixed_rows.py`` from a plain
simulation and solved by quadprog, which shares no code with the loop. Then the C loop against its
numpy twin (:class:`controllers.loop.reference.ReferenceLoop`) over a closed-loop run, and bad
``Dz`` settings refused by the library and by the binding.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.loop import binding
from controllers.loop.model import LoopError, LoopSettings
from controllers.loop.reference import ReferenceLoop
from conftest import random_lti_models
from test_mixed_rows import _bounds_that_bind, _reference

#: First move against quadprog's, relative to the reference sequence's norm. The problems are
#: those of tests/test_mixed_rows.py (O(1), Hessian condition below about 1e4, soft weight 1);
#: measured worst 4e-14 (condensed) and 3.1e-11 (interior point, which stops at scaled residuals
#: of 1e-11); 3e-9 is a hundred times the larger.
RTOL = 3e-9
#: C against the numpy twin over a closed-loop run, both with the same solver: per sample,
#: relative to the run's peak input. Measured 3.3e-13 (condensed) and 3.4e-10 (riccati: the two
#: interior points stop at their own rounding of the residuals); 3e-8 is a hundred times that.
TWIN_RTOL = 3e-8

#: The model: ``rand1`` of the shared library, nx = 5, nu = 2, ny = 2.
MODEL = "rand1"


def _problem(seed, incremental, Nu):
    A, B, C = random_lti_models(7)[1]
    rng = np.random.default_rng(seed)
    nx, nu = B.shape
    ny, nz = C.shape[0], 2
    N = 8
    kw = dict(N=N, Nu=Nu, N0=int(rng.integers(0, 2)), Qy=np.diag(rng.uniform(0.5, 2.0, ny)),
              Qu=np.diag(rng.uniform(0.1, 1.0, nu)), incremental=incremental)
    return dict(A=A, B=B, C=C, Cz=rng.standard_normal((nz, nx)), Dz=rng.standard_normal((nz, nu)),
                X=rng.standard_normal(nx + (nu if incremental else 0)),
                u_prev=rng.standard_normal(nu) if incremental else None, w=3.0 * rng.standard_normal(ny), kw=kw)


def _settings(spec, p, z_min, z_max, solver, **extra):
    kw = p["kw"]
    nxp = p["X"].size
    s = LoopSettings.make(spec, N=kw["N"], Nu=kw["Nu"], N0=kw["N0"], incremental=kw["incremental"], Ts=1.0,
                          Qy=kw["Qy"], Qu=kw["Qu"], Sq=np.eye(nxp), Sr=np.eye(p["C"].shape[0]), x0=p["X"],
                          u0=p["u_prev"], solver=solver, **extra)
    return dataclasses.replace(s, Cz=p["Cz"], Dz=p["Dz"], z_min=z_min, z_max=z_max, soft_weight=np.ones(2))


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
@pytest.mark.parametrize("incremental", [False, True], ids=["absolute", "incremental"])
@pytest.mark.parametrize("seed", range(3))
def test_first_move_matches_an_independent_qp(lti_library, seed, incremental, solver):
    lib, specs = lti_library
    p = _problem(seed, incremental, Nu=3 if seed != 1 else 8)
    z_min, z_max = _bounds_that_bind(p, np.random.default_rng(100 + seed))
    loop = binding.CLoop(lib, specs[MODEL], _settings(specs[MODEL], p, z_min, z_max, solver))
    # predictor observer: the first step's control uses X(0|-1) = x0, whatever y is
    u = loop.step(p["C"] @ p["X"][: p["A"].shape[0]], p["w"])
    assert loop.last_status == 0
    x_ref, _, _ = _reference(p, z_min, z_max, np.ones(2))
    nu = p["B"].shape[1]
    first = x_ref[:nu] + (p["u_prev"] if incremental else 0.0)
    assert np.linalg.norm(u - first) <= RTOL * np.linalg.norm(x_ref)
    # the Dz part matters: without it the reference's first move is another
    q = dict(p, Dz=np.zeros_like(p["Dz"]))
    other = _reference(q, z_min, z_max, np.ones(2))[0][:nu] + (p["u_prev"] if incremental else 0.0)
    assert np.linalg.norm(other - first) > 1e4 * RTOL * np.linalg.norm(x_ref)  # measured 3e-2 at least


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
def test_mixed_rows_with_hard_input_bounds_match_an_independent_qp(lti_library, solver):
    lib, specs = lti_library
    p = _problem(7, True, Nu=3)
    z_min, z_max = _bounds_that_bind(p, np.random.default_rng(7))
    u_min, u_max = p["u_prev"] - 0.5, p["u_prev"] + 0.5
    s = _settings(specs[MODEL], p, z_min, z_max, solver, u_min=u_min, u_max=u_max)
    u = binding.CLoop(lib, specs[MODEL], s).step(p["C"] @ p["X"][:5], p["w"])
    x_ref, _, _ = _reference(p, z_min, z_max, np.ones(2), u_min, u_max)
    assert np.linalg.norm(u - (x_ref[:2] + p["u_prev"])) <= RTOL * np.linalg.norm(x_ref)


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
def test_closed_loop_matches_the_numpy_twin(lti_library, solver):
    lib, specs = lti_library
    p = _problem(4, True, Nu=3)
    z_min, z_max = _bounds_that_bind(p, np.random.default_rng(4))
    s = _settings(specs[MODEL], p, z_min, z_max, solver)
    c, ref = binding.CLoop(lib, specs[MODEL], s), ReferenceLoop(specs[MODEL], s)
    rng = np.random.default_rng(11)
    x = p["X"][:5].copy()
    us_c, us_r = [], []
    for k in range(40):
        y = p["C"] @ x + 0.01 * rng.standard_normal(2)
        w = p["w"] * (1.0 if k < 20 else -1.0)
        uc, ur = c.step(y, w), ref.step(y, w)
        us_c.append(uc)
        us_r.append(ur)
        x = p["A"] @ x + p["B"] @ uc
    us_c, us_r = np.array(us_c), np.array(us_r)
    assert np.max(np.abs(us_c - us_r)) <= TWIN_RTOL * np.max(np.abs(us_r))


@pytest.mark.parametrize("soft, status", [(True, "GPCGEN_ERR_SETTINGS"), (False, "GPCGEN_ERR_DIMENSIONS")],
                         ids=["not finite", "without soft bounds"])
def test_bad_dz_is_refused_by_the_library(lti_library, soft, status):
    """Past the binding's checks (``settings_override``): a ``Dz`` with NaN, or one without ``z_min``/``z_max``."""
    lib, specs = lti_library
    p = _problem(0, False, Nu=3)
    s = _settings(specs[MODEL], p, -np.ones(2), np.ones(2), "condensed")
    if not soft:
        s = dataclasses.replace(s, Cz=None, Dz=None, z_min=None, z_max=None, soft_weight=None, u_max=np.ones(2))
    bad = np.full((2, 2), np.nan) if soft else np.ones((2, 2))
    with pytest.raises(LoopError, match=status):
        binding.CLoop(lib, specs[MODEL], s, settings_override={"Dz": bad})


@pytest.mark.parametrize("changes, message", [
    (dict(Dz=np.ones((2, 3))), r"Dz: expected shape \(2, 2\)"),
    (dict(Dz=np.full((2, 2), np.inf)), "Dz: expected finite"),
    (dict(z_min=None, z_max=None, Cz=None, u_max=np.ones(2)), "Dz: expected none without z_min or z_max"),
])
def test_bad_dz_is_refused_by_the_binding_by_name(lti_library, changes, message):
    lib, specs = lti_library
    p = _problem(0, False, Nu=3)
    s = dataclasses.replace(_settings(specs[MODEL], p, -np.ones(2), np.ones(2), "condensed"), **changes)
    with pytest.raises(LoopError, match=message):
        binding.CLoop(lib, specs[MODEL], s)
