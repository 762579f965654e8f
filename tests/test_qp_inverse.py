"""The condensed active set with R_1^-1 (controllers/clib/bounds.c, ``make_inverse``) on the stress problem.

Once a step's triangular solves with R_1 have cost the inverse's n^3 / 6 multiply-adds, the hard
rows' least-distance rows come from rows of R_1^-1 and R_1^-1 v from a product. On the stress rows'
problem (platform-4rrr's global model, a 5 mm step at home, |u| <= 24 V, |du| <= 8 V, N = 10,
Nu = 5: 20 unknowns, 80 rows) the step after the reference step makes about fifty least-distance
rows for the choice's norms, far beyond the switch. The closed loop through it follows the numpy
twin (:class:`controllers.loop.reference.ReferenceLoop`, which never inverts): the same iteration
count at every sample, the moves to the criterion of tests/test_c_constraints.py.
"""
from __future__ import annotations

import numpy as np

from controllers.bench import stress
from controllers.engine.harness import NoiseGenerator
from controllers.loop.binding import CLibrary, CLoop
from controllers.loop.build import build_library
from controllers.loop.reference import ReferenceLoop

# the relative criterion of tests/test_c_constraints.py, its floor relative to each signal's peak
LOOP_RTOL = 1e-9
FLOOR_EPS = 64.0
KAPPA_SAFETY = 10.0


def _closed_loop(loop, setup, samples):
    sc, spec, N = setup.scenario, setup.spec, setup.settings.N
    noise = NoiseGenerator(sc.seed)
    X = setup.X0.copy()
    u = np.zeros(spec.nu)
    out = {"move": [], "u": [], "iterations": []}
    for k in range(samples):
        if k > 0:
            X = np.array(setup.plant(X, u, sc.Ts), dtype=float).ravel()
        y = spec.C @ X + np.array([sc.plant_noise * noise.normal() for _ in range(spec.ny)])
        u = np.array(loop.step(y, setup.W[k + 1:k + 1 + N]), dtype=float)
        out["u"].append(u)
        out["move"].append(np.array(loop.move, dtype=float))
        out["iterations"].append(loop.stats()["qp_iterations"] if isinstance(loop, CLoop) else loop.qp_iterations)
    return {k: np.array(v) for k, v in out.items()}


def _kappa(twin):
    """2-norm condition number of the stack [Qy G; Qu] the twin's GPC factorised last."""
    g = twin._prepared["gpc"]
    rows = slice(g.N0 * g.ny, g.N * g.ny)
    S = np.vstack([np.kron(np.eye(g.N - g.N0), g.Qy_step) @ g.G[rows], np.kron(np.eye(g.Nu), g.Qu_step)])
    return float(np.linalg.cond(S))


def test_the_stress_step_follows_the_numpy_twin(build):
    setup = stress._case(10, 5, build)
    setup.settings = stress._settings(setup, "condensed", True)
    lib = CLibrary(build_library([setup.spec], build))
    samples = int(round(stress.STEP_TIME / setup.scenario.Ts)) + 20   # through the step's binding samples
    c = _closed_loop(CLoop(lib, setup.spec, setup.settings), setup, samples)
    twin = ReferenceLoop(setup.spec, setup.settings)
    r = _closed_loop(twin, setup, samples)
    assert np.max(c["iterations"]) >= 10          # the step's heavy solve
    np.testing.assert_array_equal(c["iterations"], r["iterations"])
    kappa = _kappa(twin)
    for label in ("u", "move"):
        floor = max(FLOOR_EPS, KAPPA_SAFETY * kappa) * np.finfo(float).eps * np.max(np.abs(r[label]), axis=0)
        ok = np.abs(c[label] - r[label]) <= LOOP_RTOL * np.abs(r[label]) + floor
        assert ok.all(), (label, np.argwhere(~ok)[:3])
