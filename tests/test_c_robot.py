"""Robot scenarios on both backends: the C harness (generated nonlinear plant, compiled loop) and the
Python backend (the CasADi plant, the numpy twin of the loop on the reference GPC and Kalman code).

Each run is 2 s at 1 kHz with a model mismatch (payload), measurement noise from the seeded
generator and a constant input disturbance. The inputs and estimates of the two backends agree
to 1e-9 of each signal's size at every sample; the noise generators agree bit for bit, checked
by running the compiled harness (the measurements agree to rounding of the plant); and the
incremental loop is offset-free under the disturbance while the absolute one is not.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.engine import harness
from controllers.bench import robot_cases
from controllers.engine.log import SimulationLog
from conftest import shared_robot_setup, slow_beyond

#: As in tests/test_c_loop.py: |c - r| <= RTOL |r| + RTOL max|r| per sample and entry.
LOOP_RTOL = 1e-9
#: Output agreement: the plants are the same CasADi Function, evaluated by CasADi and by its
#: generated C, and the inputs agree to LOOP_RTOL.
OUTPUT_ATOL = 1e-12


def _close(c, r, rtol=LOOP_RTOL):
    scale = np.max(np.abs(r), axis=0, keepdims=True)
    return np.abs(c - r) <= rtol * np.abs(r) + rtol * scale


#: The runs of :func:`_both` by scenario and build folder: the unconstrained five-bar runs are
#: the starting point of this file's tests and of tests/test_c_ipm.py and tests/test_c_ipm_soft.py,
#: and the numpy twin's run is the slow part of each, so each is made once per session.
_BOTH: dict = {}


def _both(name, build, tmp_path):
    """The scenario ``name`` on the C harness (run in ``tmp_path`` the first time) and on the numpy
    twin: the set-up (a fresh copy), the harness result and both logs."""
    key = (name, str(build))
    if key not in _BOTH:
        setup = shared_robot_setup(name, build)
        res = robot_cases.run_robot_c(setup, tmp_path, build_dir=build)
        assert res.returncode == 0, res.stderr
        _BOTH[key] = (res, harness.log_from_result(res), robot_cases.run_robot_python(setup))
    res, log_c, log_p = _BOTH[key]
    return shared_robot_setup(name, build), res, log_c, log_p


def _check_agreement(setup, res, log_c, log_p):
    sc = setup.scenario
    assert log_c.u.shape == (sc.samples, setup.spec.nu)
    assert res.columns == SimulationLog(t=log_p.t, w=log_p.w, y=log_p.y, u=log_p.u, du=log_p.du, xhat=log_p.xhat,
                                        cost=log_p.cost).columns()
    np.testing.assert_array_equal(log_c.t, log_p.t)
    np.testing.assert_array_equal(log_c.w, log_p.w)
    assert np.max(np.abs(log_c.y - log_p.y)) <= OUTPUT_ATOL
    for label in ("u", "du", "xhat"):
        c, p = getattr(log_c, label), getattr(log_p, label)
        ok = _close(c, p)
        assert ok.all(), (label, np.argwhere(~ok)[:3])


def _tracking(setup, log):
    """Largest pose error during the move and over the last 0.1 s (m)."""
    sc = setup.scenario
    e = np.max(np.abs(log.y - log.w), axis=1)
    k_d = setup.dist_input[0][0]
    return float(e[:k_d].max()), float(e[-int(0.1 / sc.Ts):].max())


@pytest.mark.parametrize("name", ["fivebar-mechanical", "fivebar-global"])
def test_incremental_loop_on_both_backends(build, tmp_path, name):
    setup, res, log_c, log_p = _both(name, build, tmp_path)
    _check_agreement(setup, res, log_c, log_p)
    during, final = _tracking(setup, log_c)
    noise = setup.scenario.plant_noise
    # the pose follows the 20 mm move within a fraction of a millimetre, and after the
    # disturbance settles back to the noise level: offset-free (eqs 4-6 with the random walk)
    assert during < 0.2e-3
    assert final < 6 * noise


def test_absolute_loop_keeps_an_offset(build, tmp_path):
    """The absolute algorithm has no disturbance model: the same disturbance leaves an offset."""
    setup, res, log_c, log_p = _both("fivebar-mechanical-absolute", build, tmp_path)
    _check_agreement(setup, res, log_c, log_p)
    _, final = _tracking(setup, log_c)
    assert final > 10 * setup.scenario.plant_noise


def test_noise_generator_matches_the_harness(build, tmp_path):
    """The compiled harness's generator against the Python port, bit for bit.

    The same case runs on the harness twice: once drawing its noise from its own generator
    (``noise_std``, ``noise_seed``), once reading the Python port's draws, in the harness's order
    and scaled as it scales them, as a noise table. The plant, loop and inputs are the same
    compiled code, so the two logs are equal bit for bit when every draw is (the log prints 17
    significant digits, which round-trips a double). A table with a single draw out of step is
    told apart (positive control).
    """
    setup = shared_robot_setup("fivebar-mechanical", build)
    sc, ny = setup.scenario, setup.spec.ny
    n = 300
    exe = harness.build_harness(setup.spec, setup.plant, setup.plant_sources, out_dir=build)
    common = dict(samples=n, W=setup.W[:n + setup.settings.N], preview=True, plant_x0=setup.X0,
                  plant_C=setup.spec.C, dist_input=setup.dist_input)
    own = harness.run_harness(exe, harness.harness_config(
        setup.spec, setup.settings, noise_std=np.full(ny, sc.plant_noise), noise_seed=sc.seed, **common),
        tmp_path, name="own")
    gen = harness.NoiseGenerator(sc.seed)
    table = np.array([[sc.plant_noise * gen.normal() for _ in range(ny)] for _ in range(n)])
    ported = harness.run_harness(exe, harness.harness_config(setup.spec, setup.settings, noise=table, **common),
                                 tmp_path, name="ported")
    assert own.returncode == 0 and ported.returncode == 0, (own.stderr, ported.stderr)
    assert own.table.shape == (n, len(own.columns)) and own.columns == ported.columns
    np.testing.assert_array_equal(own.table, ported.table)
    off = table.copy()
    off[n // 2, 0] = sc.plant_noise * gen.normal()     # one draw out of step
    shifted = harness.run_harness(exe, harness.harness_config(setup.spec, setup.settings, noise=off, **common),
                                  tmp_path, name="off")
    assert shifted.returncode == 0, shifted.stderr
    assert not np.array_equal(shifted.column_block("y"), own.column_block("y"))


def test_noise_generator_properties():
    """The Python port of the harness's generator: determinism, seeding and the first two moments."""
    a = harness.NoiseGenerator(5)
    b = harness.NoiseGenerator(5)
    xs = np.array([a.normal() for _ in range(20000)])
    np.testing.assert_array_equal(xs[:100], [b.normal() for _ in range(100)])
    # mean and standard deviation of 20000 standard normals: standard errors 0.007 and 0.005,
    # so 0.03 is over four standard errors
    assert abs(xs.mean()) < 0.03 and abs(xs.std() - 1.0) < 0.03
    assert not np.array_equal(xs[:10], [harness.NoiseGenerator(6).normal() for _ in range(10)])
    with pytest.raises(ValueError, match="seed"):
        harness.NoiseGenerator(-1)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["platform-4rrr-global", "platform-4rrr-mechanical"])
def test_redundant_platform_on_both_backends(build, tmp_path, name):
    """Four drives for three degrees of freedom, the random walk through pinv(R^T T)."""
    setup, res, log_c, log_p = _both(name, build, tmp_path)
    _check_agreement(setup, res, log_c, log_p)
    during, final = _tracking(setup, log_c)
    assert during < 0.2e-3
    assert final < 8 * setup.scenario.plant_noise


# the default run: hard bounds on the same model in tests/test_applied_input_bounds.py
@pytest.mark.parametrize("name", slow_beyond(["fivebar-mechanical", "fivebar-global"], keep=[]))
def test_constrained_loop_on_both_backends(build, tmp_path, name):
    """Input and rate bounds that the unconstrained run exceeds, on the state-dependent model:
    the C loop and the numpy twin agree to the same criterion, and every input meets the bounds."""
    import dataclasses

    setup, res, log_c, _ = _both(name, build, tmp_path / "free")
    du = np.diff(np.vstack([np.zeros(setup.spec.nu), log_c.u]), axis=0)
    # 80 % of the peak input, half the peak step. Measured worst differences of the two backends,
    # relative to each signal's peak (u, du, xhat): 3e-11, 5e-11, 3e-11 (mechanical) and 2e-11,
    # 6e-11, 2e-11 (global). Tighter bounds (50 %, 25 %) drive the loop into a rate-limited
    # sign-alternating input where the stack's conditioning (Qy = 1e3, Qu = 1e-2) is amplified
    # by the closed loop: 1.3e-9, 3.4e-9, 1.1e-9 and 2e-10, 1.1e-9, 3e-10, beyond the criterion.
    u_max = 0.8 * np.max(np.abs(log_c.u), axis=0)
    du_max = 0.5 * np.max(np.abs(du), axis=0)
    bounded = dataclasses.replace(setup, settings=dataclasses.replace(setup.settings, u_min=-u_max, u_max=u_max,
                                                                      du_min=-du_max, du_max=du_max))
    res_b = robot_cases.run_robot_c(bounded, tmp_path / "bounded", build_dir=build)
    assert res_b.returncode == 0, res_b.stderr
    log_cb, log_pb = harness.log_from_result(res_b), robot_cases.run_robot_python(bounded)
    _check_agreement(bounded, res_b, log_cb, log_pb)
    # the inputs here are the drive's (with the output offset for the global model): bound the
    # model input, which for the mechanical model is the applied one
    if name == "fivebar-mechanical":
        tol = 1e-9 * float(np.max(u_max))
        assert np.all(np.abs(log_cb.u) <= u_max + tol)
        du_b = np.diff(np.vstack([np.zeros(setup.spec.nu), log_cb.u]), axis=0)
        assert np.all(np.abs(du_b) <= du_max + tol)
        at = (np.isclose(np.abs(log_cb.u), u_max, rtol=1e-9, atol=0.0)
              | np.isclose(np.abs(du_b), du_max, rtol=1e-9, atol=0.0)).any(axis=1)
        assert np.count_nonzero(at) >= 20  # samples with a bound reached
    assert not np.allclose(log_cb.u, log_c.u)


@pytest.mark.slow   # the default run: soft drive bounds on the same model in tests/test_applied_z.py
def test_soft_drive_torque_bounds_on_both_backends(build, tmp_path):
    """The global five-bar model with soft bounds on its drive states (the motor torques M_k) and
    the affine term of the model in their prediction: both backends agree to the same criterion."""
    import dataclasses

    setup, res, log_c, _ = _both("fivebar-global", build, tmp_path / "free")
    nx = setup.spec.nx
    Cz = np.zeros((2, nx))
    Cz[0, nx - 2] = Cz[1, nx - 1] = 1.0
    zm = 0.7 * np.max(np.abs(log_c.xhat[:, :nx] @ Cz.T), axis=0)
    bounded = dataclasses.replace(setup, settings=dataclasses.replace(setup.settings, Cz=Cz, z_min=-zm, z_max=zm))
    res_b = robot_cases.run_robot_c(bounded, tmp_path / "bounded", build_dir=build)
    assert res_b.returncode == 0, res_b.stderr
    log_cb, log_pb = harness.log_from_result(res_b), robot_cases.run_robot_python(bounded)
    _check_agreement(bounded, res_b, log_cb, log_pb)
    assert not np.allclose(log_cb.u, log_c.u)
    # the torques stay closer to the soft bounds than without them
    over_free = np.max(np.abs(log_c.xhat[:, :nx] @ Cz.T) - zm)
    over = np.max(np.abs(log_cb.xhat[:, :nx] @ Cz.T) - zm)
    assert over < over_free
