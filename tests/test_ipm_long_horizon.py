"""The compiled loop's interior-point method at a long horizon (controllers/clib/ipm.c).

The bounded rows of the horizons benchmark (controllers/bench/horizons.py: ``platform-4rrr``,
global model, the bounds ``"many"``, ``|u| <= 2 V``, ``|du| <= 0.5 V``) with the Riccati solver at
``N = 1001``, ``Nu = 5``. At sample 186 the iteration reaches a primal residual of 2e-11 and a
complementarity of 4e-12, but its scaled dual residual stays at 2.1e-8, the rounding of the
gradient summed over a thousand stages (the adjoint reaches 1.7e6 where the gradient is 0.6),
above ``TOL_STALL = 1e-8``. The iteration went on, the barrier weights ``lambda / t`` grew by about
200 per iteration to 4.6e300 and overflowed at the 145th: the step and the move were NaN
(``GPCGEN_ERR_NONFINITE_RESULT``). It now returns the best iterate (the 9th) with
``GPCGEN_WARN_QP_NOT_SOLVED`` once only the dual residual is left and it stops falling
(docs/solvers.md section 5).
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.bench.compiled_loop import _setup
from controllers.bench.horizons import _settings
from controllers.engine.harness import NoiseGenerator
from controllers.loop.binding import CLibrary, CLoop, _ptr
from controllers.loop.build import build_library

N, NU = 1001, 5
#: The sample whose solve overflowed, and the samples run (up to it).
SAMPLE = 186
#: The iterations of that solve now (9, to its best iterate); 145 before it overflowed.
MAX_ITERATIONS = 30


def _run(build, samples):
    """The horizons benchmark's closed loop (its plant, noise and input disturbance) with the Riccati
    solver and the bounds: per sample the status, the applied input, the model input and move (the
    bounded ones, without the output offset) and the interior-point iterations."""
    setup = _setup("platform-4rrr", "global", N, NU, build)
    settings = _settings(setup, "riccati", "bounds")
    lib = CLibrary(build_library([setup.spec], build))
    loop = CLoop(lib, setup.spec, settings)
    sc, spec = setup.scenario, setup.spec
    noise = NoiseGenerator(sc.seed)
    k_d, d = setup.dist_input[0]
    X = setup.X0.copy()
    y, u = np.zeros(spec.ny), np.zeros(spec.nu)
    W = np.ascontiguousarray(setup.W, dtype=float)
    status, applied, inputs, moves, iterations = [], [], [], [], []
    for k in range(samples):
        if k > 0:
            X = np.array(setup.plant(X, u + (d if k - 1 >= k_d else 0.0), sc.Ts), dtype=float).ravel()
        y[:] = spec.C @ X + np.array([sc.plant_noise * noise.normal() for _ in range(spec.ny)])
        st = lib.lib.gpcgen_step(loop._ctl, _ptr(y), _ptr(W[k + 1:k + 1 + N]), _ptr(u))
        status.append(lib.status_name(st))
        applied.append(u.copy())
        inputs.append(loop.input)
        moves.append(loop.move)
        iterations.append(loop.stats()["qp_iterations"])
    return settings, status, np.array(applied), np.array(inputs), np.array(moves), np.array(iterations)


# About 25 s (the robot set-up and 187 samples at N = 1001). The fast tests of the same solve loop
# (gpcgen_ipm_solve's exits at TOL, at TOL_STALL and at the cap) are in tests/test_c_ipm.py; the exit
# this test reaches, only the dual residual left above TOL_STALL, has no faster reproducer.
@pytest.mark.slow
def test_long_horizon_bounds_stay_finite(build):
    settings, status, applied, u, du, iterations = _run(build, SAMPLE + 1)
    bad = [(k, s) for k, s in enumerate(status) if s not in ("GPCGEN_OK", "GPCGEN_WARN_QP_NOT_SOLVED")]
    assert not bad, f"steps failed: {bad[:5]}"
    assert np.all(np.isfinite(applied)) and np.all(np.isfinite(u)) and np.all(np.isfinite(du))
    tol = 1e-9
    assert np.all(u <= settings.u_max + tol) and np.all(u >= settings.u_min - tol)
    assert np.all(du <= settings.du_max + tol) and np.all(du >= settings.du_min - tol)
    # the bounds bind in the run, and the solve that overflowed stops at its best iterate
    on = np.isclose(np.abs(u), settings.u_max, atol=tol) | np.isclose(np.abs(du), settings.du_max, atol=tol)
    assert np.any(on)
    assert 0 < iterations[SAMPLE] <= MAX_ITERATIONS
