"""Every status code of the compiled loop, each provoked on purpose, and the promise that goes with
the step-time ones: a failed step leaves the controller exactly as it was, so the next good step
gives bit for bit what it would have given had the bad one never been made.

Provocations: NULL pointers; dimensions that contradict the model's generated functions or each
other; settings out of range; NaN and Inf in the measurement and the reference; a model function
that returns an error; a measurement that drags the estimate of the five-bar robot to a pose out
of reach; a model whose input map turns singular away from the origin (with Qu = 0); a Kalman
design whose innovation covariance is singular; a Kalman budget too small to converge; a finite
measurement so large that the step overflows.
"""

from __future__ import annotations

import ctypes
import dataclasses
import os

import casadi as ca
import numpy as np
import pytest

from controllers.loop import model as loop_model
from controllers.loop import binding
from controllers.loop import build as loopbuild
from controllers.loop.reference import LoopStepError, ReferenceLoop

STEPS_BEFORE = 12
STEPS_AFTER = 15


def _siso_model(build):
    """y'' + 2 y' + y = u (paper 000, eq 31), continuous."""
    return loop_model.lti_model("status_siso", [[0.0, 1.0], [-1.0, -2.0]], [[0.0], [1.0]], [[1.0, 0.0]], "continuous",
                           build / "status")


def _switching_model(build):
    """Two inputs acting on x0, x1, and a third, autonomous state x2 (measured, not controllable).
    The second input's column of B vanishes where |x2| > 5: a singular input map there, which the
    control cannot steer away from."""
    X = ca.SX.sym("X", 3)
    A = ca.DM([[0.9, 0.1, 0.0], [0.0, 0.8, 0.0], [0.0, 0.0, 1.0]])
    gate = ca.if_else(ca.fabs(X[2]) > 5.0, 0.0, 1.0)
    B = ca.horzcat(ca.DM([1.0, 0.5, 0.0]), gate * ca.DM([0.2, 1.0, 0.0]))
    lin = ca.Function("status_switch_linearization", [X], [ca.densify(ca.SX(A)), ca.densify(B)], ["X"], ["A", "B"])
    src = loop_model.generate_functions([lin], "status_switch", build / "status")
    return loop_model.ModelSpec(name="switch", time="discrete", nx=3, nu=2, ny=3, nf=2, np=0, affine=False, C=np.eye(3),
                           linearization=lin, sources=(src,))


class _Named:
    """Stands for a C function by its symbol (what CLibrary.function needs of a CasADi Function)."""

    def __init__(self, name):
        self._name = name

    def name(self):
        return self._name


FAILING_C = r"""
typedef long long gpcgen_int; /* CasADi's casadi_int, as gpcgen.h has it */
int status_inner_linearization(const double **arg, double **res, gpcgen_int *iw, double *w, int mem);
int status_inner_linearization_work(gpcgen_int *a, gpcgen_int *r, gpcgen_int *i, gpcgen_int *w);
const gpcgen_int *status_inner_linearization_sparsity_in(gpcgen_int i);
const gpcgen_int *status_inner_linearization_sparsity_out(gpcgen_int i);

int status_fail_flag = 0; /* set from the test: the next evaluations return an error */

int status_failing_linearization(const double **arg, double **res, gpcgen_int *iw, double *w, int mem);
int status_failing_linearization(const double **arg, double **res, gpcgen_int *iw, double *w, int mem)
{
    if (status_fail_flag) {
        return 1;
    }
    return status_inner_linearization(arg, res, iw, w, mem);
}
int status_failing_linearization_work(gpcgen_int *a, gpcgen_int *r, gpcgen_int *i, gpcgen_int *w);
int status_failing_linearization_work(gpcgen_int *a, gpcgen_int *r, gpcgen_int *i, gpcgen_int *w)
{
    return status_inner_linearization_work(a, r, i, w);
}
const gpcgen_int *status_failing_linearization_sparsity_in(gpcgen_int i);
const gpcgen_int *status_failing_linearization_sparsity_in(gpcgen_int i)
{
    return status_inner_linearization_sparsity_in(i);
}
const gpcgen_int *status_failing_linearization_sparsity_out(gpcgen_int i);
const gpcgen_int *status_failing_linearization_sparsity_out(gpcgen_int i)
{
    return status_inner_linearization_sparsity_out(i);
}
"""


def _failing_model(build):
    """The SISO plant behind a wrapper that fails while ``status_fail_flag`` is set."""
    inner = loop_model.lti_model("status_inner", [[0.0, 1.0], [-1.0, -2.0]], [[0.0], [1.0]], [[1.0, 0.0]],
                            "continuous", build / "status")
    wrapper = build / "status" / "status_failing.c"
    wrapper.write_text(FAILING_C)
    return loop_model.ModelSpec(name="failing", time="continuous", nx=2, nu=1, ny=1, nf=1, np=0, affine=False,
                           C=np.array([[1.0, 0.0]]), linearization=_Named("status_failing_linearization"),
                           sources=(*inner.sources, wrapper))


@pytest.fixture(scope="session")
def models(build):
    import modelgen.model as mm

    fivebar = mm.load("fivebar")
    specs = {
        "siso": _siso_model(build),
        "switch": _switching_model(build),
        "failing": _failing_model(build),
        "fivebar": loop_model.robot_model(fivebar, "mechanical", out_dir=build / "generated"),
    }
    lib = binding.CLibrary(loopbuild.build_library(list(specs.values()), build))
    return lib, specs, fivebar


def _siso_settings(spec, **kw):
    base = dict(N=10, Nu=9, N0=1, incremental=True, Ts=0.1, observer="corrector-predictor", Qy=1.0, Qu=0.01,
                Sq=np.diag([0.01, 0.01, 0.1]), Sr=[[0.01]], kalman_sweeps=1)
    base.update(kw)
    return loop_model.LoopSettings.make(spec, **base)


def _fivebar_settings(spec, fivebar):
    i = fivebar.dof
    x0 = np.zeros(spec.nx + spec.nu)
    x0[:i] = fivebar.home
    sq = np.r_[np.full(i, 1e-6), np.full(i, 1e-4), np.full(spec.nu, 1e-3)]
    return loop_model.LoopSettings.make(spec, N=10, Nu=9, N0=1, incremental=True, Ts=1e-3, observer="corrector-predictor",
                                   Qy=1e3, Qu=1e-2, Sq=np.diag(sq), Sr=1e-5 * np.eye(i), x0=x0, kalman_sweeps=1,
                                   kalman_tol=1e-10, kalman_max_iter=100000)


def _status(lib, code):
    return lib.status_name(code)


def _good_data(ny, N, k, seed=0):
    rng = np.random.default_rng(seed + k)
    return 0.05 * rng.normal(size=ny), np.full((N, ny), 0.3) + 0.01 * rng.normal(size=(N, ny))


def _snapshot(loop):
    """Everything a caller can read of a controller: estimate, prior, gain, factor, initial factor,
    the model matrices, the input and the move of the last step, and every figure of the stats."""
    A, B, e = loop.model_matrices()
    return {"estimate": loop.estimate, "prior": loop.prior, "filter_gain": loop.filter_gain,
            "covariance_factor": loop.covariance_factor, "initial_factor": loop.initial_factor, "A": A, "B": B,
            "e": e, "input": loop.input,
            "move": loop.move, "stats": loop.stats()}


def _assert_same_state(before, after):
    assert before.keys() == after.keys()
    for key in before:
        if key == "stats":
            assert before[key] == after[key]
        else:
            np.testing.assert_array_equal(before[key], after[key], err_msg=key)


def _run_with_bad_step(lib, spec, settings, data, bad_y, bad_w, expected, before=STEPS_BEFORE, after=STEPS_AFTER,
                       arm=None, disarm=None):
    """Run ``before`` good steps, one bad step, ``after`` good steps; and a twin run without the bad step.

    Checks the bad step's status, that it returned the last good input, that it left everything
    :func:`_snapshot` reads as it was, and that every later output and snapshot equals the run that
    never saw it, bit for bit.
    """
    a = binding.CLoop(lib, spec, settings)
    b = binding.CLoop(lib, spec, settings)
    for k in range(before):
        y, w = data(k)
        ua = a.step(y, w)
        ub = b.step(y, w)
        np.testing.assert_array_equal(ua, ub)
    state = _snapshot(a)
    if arm is not None:
        arm()
    status, held = a.step_status(bad_y, bad_w)
    if disarm is not None:
        disarm()
    assert _status(lib, status) == expected
    np.testing.assert_array_equal(held, ub)  # the input of the last good step, held
    _assert_same_state(state, _snapshot(a))
    for k in range(before, before + after):
        y, w = data(k)
        np.testing.assert_array_equal(a.step(y, w), b.step(y, w))
        _assert_same_state(_snapshot(b), _snapshot(a))
    return a


# ---------------------------------------------------------------------------------------------
# the status table
# ---------------------------------------------------------------------------------------------


def test_status_names_and_messages(models):
    lib, _, _ = models
    names = [lib.status_name(i) for i in range(len(binding.STATUS_NAMES))]
    assert names == list(binding.STATUS_NAMES)
    messages = [lib.status_message(i) for i in range(len(binding.STATUS_NAMES))]
    assert len(set(messages)) == len(messages) and all(messages)
    assert lib.status_name(len(binding.STATUS_NAMES)) == "GPCGEN_STATUS_UNKNOWN"
    assert lib.status_name(-1) == "GPCGEN_STATUS_UNKNOWN"
    assert lib.status_message(99) == "unknown status code"


# ---------------------------------------------------------------------------------------------
# at create
# ---------------------------------------------------------------------------------------------


def test_null_arguments(models):
    lib, specs, _ = models
    loop = binding.CLoop(lib, specs["siso"], _siso_settings(specs["siso"]))
    handle = ctypes.c_void_p()
    assert _status(lib, lib.lib.gpcgen_create(ctypes.byref(loop._cdims), ctypes.byref(loop._cmodel),
                                              ctypes.byref(loop._csettings), None, ctypes.byref(handle))) \
        == "GPCGEN_ERR_NULL_ARGUMENT"
    assert handle.value is None
    assert _status(lib, lib.lib.gpcgen_create(None, ctypes.byref(loop._cmodel), ctypes.byref(loop._csettings),
                                              loop._mem, ctypes.byref(handle))) == "GPCGEN_ERR_NULL_ARGUMENT"
    u = np.zeros(1)
    w = np.zeros(10)
    assert _status(lib, lib.lib.gpcgen_step(loop._ctl, None, binding._ptr(w), binding._ptr(u))) == "GPCGEN_ERR_NULL_ARGUMENT"
    assert _status(lib, lib.lib.gpcgen_step(None, binding._ptr(w), binding._ptr(w), binding._ptr(u))) == "GPCGEN_ERR_NULL_ARGUMENT"
    assert _status(lib, lib.lib.gpcgen_reset(None, None, None)) == "GPCGEN_ERR_NULL_ARGUMENT"
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_NULL_ARGUMENT"):
        binding.CLoop(lib, specs["siso"], _siso_settings(specs["siso"]), settings_override={"Sq": None})


@pytest.mark.parametrize("override", [
    {"nx": 3},            # the model's function takes 2 states
    {"nu": 2},            # ... and has 1 input
    {"nf": 2},            # Bc has 1 column
    {"ny": 2},            # C has 1 row
    {"N0": 10},           # N0 < N
    {"Nu": 11},           # Nu <= N
    {"N": 0},
    {"incremental": 2},
    {"nw": 2},            # G = identity needs nw = nxp = 3
    {"sz_res": 1},        # the function needs 2 result pointers
    {"sz_arg": -1},
    {"nq": -1},
    {"N": 90000, "Nu": 90000},  # a stack of 10^10 entries: refused before any size overflows
])
def test_wrong_dimensions_at_create(models, override):
    lib, specs, _ = models
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_DIMENSIONS"):
        binding.CLoop(lib, specs["siso"], _siso_settings(specs["siso"]), dims_override=override)


UBSAN_SIZES = r"""
import ctypes, sys

from controllers.loop import binding

lib = binding.CLibrary(sys.argv[1])
for ny, nq, nf, nu in ((100000, 1, 1, 1), (40000, 100000, 1, 1), (1, 1, 100000, 30000)):
    d = binding._Dims(nx=2, nu=nu, ny=ny, nf=nf, np=0, N=2, Nu=1, N0=0, incremental=0, nw=2, nq=nq, nr=1,
                    sz_arg=1, sz_res=2, sz_iw=0, sz_w=0)
    assert lib.lib.gpcgen_memsize(ctypes.byref(d)) == 0, (ny, nq, nf, nu)
    m, s = binding._Model(), binding._Settings()
    mem = ctypes.create_string_buffer(64)
    h = ctypes.c_void_p()
    st = lib.lib.gpcgen_create(ctypes.byref(d), ctypes.byref(m), ctypes.byref(s), mem, ctypes.byref(h))
    assert lib.status_name(st) == "GPCGEN_ERR_DIMENSIONS", (ny, nq, nf, nu, lib.status_name(st))
print("ok")
"""


def _run_under_ubsan(build, script):
    """Run ``script`` in a separate process against the library built with -fsanitize=undefined
    (so a sanitizer abort fails the calling test only); it must print ``ok``."""
    import subprocess
    import sys

    path = loopbuild.build_library([], build / "ubsan", opt="-O1",
                               extra=["-fsanitize=undefined", "-fno-sanitize-recover=all", "-g"])
    proc = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True,
                          env=dict(os.environ, UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"), timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stdout + proc.stderr


def test_size_products_refused_without_overflow(build):
    """Each dimension within bounds, but ny ny (Qy), ny nq (C G Sq) or nf nu (T) past any int:
    refused with the dimensions status, and under -fsanitize=undefined no int product overflows on
    the way."""
    _run_under_ubsan(build, UBSAN_SIZES)


UBSAN_ZOH = r"""
import ctypes, sys
import numpy as np

from controllers.loop import binding

lib = binding.CLibrary(sys.argv[1])
one = np.ones(1)
out = np.zeros(1)
work = ctypes.create_string_buffer(64)
p = binding._ptr
for nx, nb in ((46341, 0), (40000, 20000), (1, 2**31 - 1), (2**31 - 1, 1), (65536, 65536)):
    st = lib.lib.gpcgen_zoh(nx, nb, p(one), p(one), 0.1, p(out), p(out), work)
    assert lib.status_name(st) == "GPCGEN_ERR_DIMENSIONS", (nx, nb, lib.status_name(st))
print("ok")
"""


def test_zoh_refuses_sizes_past_int(build):
    """gpcgen_zoh passes nx + nb and nx (nx + nb) on as ints: sizes past INT_MAX are refused with
    the dimensions status before any array is read, and no int product overflows on the way."""
    _run_under_ubsan(build, UBSAN_ZOH)


def test_model_sizes_that_contradict_the_generated_function(models):
    lib, specs, _ = models
    s = specs["siso"]
    wrong = loop_model.ModelSpec(name="wrong", time=s.time, nx=3, nu=1, ny=1, nf=1, np=0, affine=False,
                            C=np.array([[1.0, 0.0, 0.0]]), linearization=s.linearization, sources=s.sources)
    settings = loop_model.LoopSettings.make(wrong, N=5, Nu=2, Ts=0.1, Sq=np.eye(3), Sr=[[1.0]])
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_DIMENSIONS"):
        binding.CLoop(lib, wrong, settings)
    affine = loop_model.ModelSpec(name="affine", time=s.time, nx=2, nu=1, ny=1, nf=1, np=0, affine=True,
                             C=s.C, linearization=s.linearization, sources=s.sources)
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_DIMENSIONS"):
        binding.CLoop(lib, affine, loop_model.LoopSettings.make(affine, N=5, Nu=2, Ts=0.1, Sq=np.eye(2), Sr=[[1.0]]))


@pytest.mark.parametrize("override", [
    {"Ts": 0.0}, {"Ts": float("nan")}, {"kalman_sweeps": -1}, {"kalman_max_iter": 0}, {"kalman_tol": 0.0},
    {"kalman_tol": float("inf")}, {"rank_rtol": -1e-10}, {"observer": 2},
])
def test_settings_out_of_range(models, override):
    lib, specs, _ = models
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_SETTINGS"):
        binding.CLoop(lib, specs["siso"], _siso_settings(specs["siso"]), settings_override=override)


@pytest.mark.parametrize("name", ["Qy", "Qu", "Sq", "Sr", "x0"])
def test_non_finite_settings(models, name):
    lib, specs, _ = models
    s = _siso_settings(specs["siso"])
    bad = np.array(getattr(s, name), dtype=float, order="F", copy=True)
    bad.flat[0] = np.nan
    with pytest.raises(loop_model.LoopError, match="GPCGEN_ERR_SETTINGS"):
        binding.CLoop(lib, specs["siso"], s, settings_override={name: bad})


# ---------------------------------------------------------------------------------------------
# at a step: the state is kept
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("where,value", [("y", np.nan), ("y", np.inf), ("w", np.nan), ("w", -np.inf)])
def test_non_finite_measurement_or_reference(models, where, value):
    lib, specs, _ = models
    spec = specs["siso"]
    data = lambda k: _good_data(1, 10, k)  # noqa: E731
    y, w = data(STEPS_BEFORE)
    y, w = y.copy(), w.copy()
    if where == "y":
        y[0] = value
    else:
        w[4, 0] = value
    _run_with_bad_step(lib, spec, _siso_settings(spec), data, y, w, "GPCGEN_ERR_NONFINITE_INPUT")
    twin = ReferenceLoop(spec, _siso_settings(spec))
    with pytest.raises(LoopStepError) as err:
        twin.step(y, w)
    assert err.value.status == "GPCGEN_ERR_NONFINITE_INPUT"


def test_model_function_error(models):
    lib, specs, _ = models
    spec = specs["failing"]
    flag = ctypes.c_int.in_dll(lib.lib, "status_fail_flag")
    data = lambda k: _good_data(1, 10, k)  # noqa: E731
    y, w = data(STEPS_BEFORE)

    def arm():
        flag.value = 1

    def disarm():
        flag.value = 0

    _run_with_bad_step(lib, spec, _siso_settings(spec), data, y, w, "GPCGEN_ERR_MODEL_FAILED", arm=arm,
                       disarm=disarm)
    # a failure in the preparation at x0: create refuses with the status, and a reset that fails
    # there leaves the controller as it was
    arm()
    try:
        with pytest.raises(loop_model.LoopError, match="gpcgen_create: .*GPCGEN_ERR_MODEL_FAILED"):
            binding.CLoop(lib, spec, _siso_settings(spec))
    finally:
        disarm()
    loop = binding.CLoop(lib, spec, _siso_settings(spec))
    fresh = binding.CLoop(lib, spec, _siso_settings(spec))
    loop.step(*data(0))
    fresh.step(*data(0))
    before = _snapshot(loop)
    arm()
    try:
        with pytest.raises(loop_model.LoopError, match="gpcgen_reset: .*GPCGEN_ERR_MODEL_FAILED"):
            loop.reset()
    finally:
        disarm()
    _assert_same_state(before, _snapshot(loop))
    np.testing.assert_array_equal(loop.step(*data(1)), fresh.step(*data(1)))


def test_unreachable_pose(models):
    """A measurement 3 m away from the five-bar's base (reach 0.45 m): the corrected estimate and
    the prior it gives are out of reach, the model there is NaN, and the step refuses."""
    lib, specs, fivebar = models
    spec = specs["fivebar"]
    settings = _fivebar_settings(spec, fivebar)
    home = fivebar.home
    target = home + np.array([0.004, -0.003])

    def data(k):
        rng = np.random.default_rng(100 + k)
        return home + 1e-5 * rng.normal(size=2), np.tile(target, (10, 1))

    bad_y = np.array([0.0, 3.0])
    _, w = data(STEPS_BEFORE)
    _run_with_bad_step(lib, spec, settings, data, bad_y, w, "GPCGEN_ERR_MODEL_NONFINITE")
    from modelgen.model import PoseError

    with pytest.raises(PoseError):
        fivebar.check_pose(bad_y)
    twin = ReferenceLoop(spec, settings)
    for k in range(3):
        twin.step(*data(k))
    with pytest.raises(LoopStepError) as err:
        twin.step(bad_y, w)
    assert err.value.status == "GPCGEN_ERR_MODEL_NONFINITE"


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
def test_singular_input_map(models, solver):
    """The second input's column of B vanishes where |x2| > 5; with Qu = 0 the stacked system
    loses rank there. A measurement x2 = 50 drags the prior there: the step refuses, and the
    steps after it equal those of a run that never saw it (with either solver: the Riccati
    recursion's stage model, built from the failed step's model, must not outlive the failure)."""
    lib, specs, _ = models
    spec = specs["switch"]
    settings = loop_model.LoopSettings.make(spec, N=6, Nu=3, Ts=1.0, observer="corrector-predictor", Qy=1.0, Qu=0.0,
                                       Sq=0.1 * np.eye(3), Sr=0.1 * np.eye(3), kalman_sweeps=1, solver=solver)

    def data(k):
        rng = np.random.default_rng(7 + k)
        return rng.normal(size=3), np.full((6, 3), 0.5)

    _, w = data(STEPS_BEFORE)
    bad_y = np.array([0.0, 0.0, 50.0])
    _run_with_bad_step(lib, spec, settings, data, bad_y, w, "GPCGEN_ERR_SINGULAR")
    twin = ReferenceLoop(spec, settings)
    twin.step(*data(0))
    with pytest.raises(LoopStepError) as err:
        twin.step(bad_y, w)
    assert err.value.status == "GPCGEN_ERR_SINGULAR"
    # started where the map is singular, the preparation at x0 fails: create refuses, as the twin does
    x0 = np.array([0.0, 0.0, 10.0])
    with pytest.raises(loop_model.LoopError, match="gpcgen_create: .*GPCGEN_ERR_SINGULAR"):
        binding.CLoop(lib, spec, settings, settings_override={"x0": x0})
    with pytest.raises(LoopStepError) as err:
        ReferenceLoop(spec, settings, check=False).reset(x0)
    assert err.value.status == "GPCGEN_ERR_SINGULAR"


@pytest.mark.parametrize("solver", ["condensed", "riccati"])
def test_failed_reset_leaves_the_controller_as_it_was(models, solver):
    """A reset to a pose where the criterion loses rank (the switching model at |x2| > 5, Qu = 0)
    fails; the controller's next steps equal those of a twin that was never reset."""
    lib, specs, _ = models
    spec = specs["switch"]
    settings = loop_model.LoopSettings.make(spec, N=6, Nu=3, Ts=1.0, observer="corrector-predictor", Qy=1.0, Qu=0.0,
                                       Sq=0.1 * np.eye(3), Sr=0.1 * np.eye(3), kalman_sweeps=1, solver=solver)
    a = binding.CLoop(lib, spec, settings)
    b = binding.CLoop(lib, spec, settings)
    w = np.full((6, 3), 0.5)
    rng = np.random.default_rng(11)
    for _ in range(STEPS_BEFORE):
        y = rng.normal(size=3)
        np.testing.assert_array_equal(a.step(y, w), b.step(y, w))
    state = _snapshot(a)
    with pytest.raises(loop_model.LoopError, match="gpcgen_reset: .*GPCGEN_ERR_SINGULAR"):
        a.reset(np.array([0.0, 0.0, 10.0]))
    _assert_same_state(state, _snapshot(a))
    for _ in range(STEPS_AFTER):
        y = rng.normal(size=3)
        np.testing.assert_array_equal(a.step(y, w), b.step(y, w))
        _assert_same_state(_snapshot(b), _snapshot(a))


def test_singular_innovation_covariance(models):
    """No measurement noise and no process noise: Re = 0, no gain exists.

    Both loops refuse such settings when they are created, with the same reason; created without
    that check, the preparation at x0 reports the singular innovation with its status in both.
    """
    lib, specs, _ = models
    spec = specs["siso"]
    settings = _siso_settings(spec, Sq=np.zeros((3, 3)), Sr=np.zeros((1, 1)))
    with pytest.raises(loop_model.LoopError) as c_err:
        binding.CLoop(lib, spec, settings)
    with pytest.raises(loop_model.LoopError) as py_err:
        ReferenceLoop(spec, settings)
    assert str(c_err.value) == str(py_err.value) and "Sr" in str(c_err.value)
    with pytest.raises(loop_model.LoopError, match="gpcgen_create: .*GPCGEN_ERR_SINGULAR"):
        binding.CLoop(lib, spec, settings, check=False)
    with pytest.raises(LoopStepError) as err:
        ReferenceLoop(spec, settings, check=False)
    assert err.value.status == "GPCGEN_ERR_SINGULAR"


def test_kalman_not_converged(models):
    """The iteration from S = 0 runs at create: a budget of 3 updates to 1e-15 fails there, in both
    loops; with an initial factor given no iteration runs and the same budget is no obstacle."""
    lib, specs, _ = models
    spec = specs["siso"]
    settings = _siso_settings(spec, kalman_max_iter=3, kalman_tol=1e-15)
    with pytest.raises(loop_model.LoopError, match="gpcgen_create: .*GPCGEN_ERR_KALMAN_NOT_CONVERGED"):
        binding.CLoop(lib, spec, settings)
    with pytest.raises(LoopStepError) as err:
        ReferenceLoop(spec, settings)
    assert err.value.status == "GPCGEN_ERR_KALMAN_NOT_CONVERGED"
    # with the budget it needs, the same design converges
    good = binding.CLoop(lib, spec, _siso_settings(spec))
    assert good.stats()["kalman_init_iterations"] > 3
    assert good.step_status(*_good_data(1, 10, 0))[0] == 0
    # given its initial factor, the small budget is never used
    given = dataclasses.replace(settings, S0=good.initial_factor)
    loop = binding.CLoop(lib, spec, given)
    assert loop.stats()["kalman_init_iterations"] == 0
    assert loop.step_status(*_good_data(1, 10, 0))[0] == 0


def test_overflowing_measurement(models):
    lib, specs, _ = models
    spec = specs["siso"]
    data = lambda k: _good_data(1, 10, k)  # noqa: E731
    _, w = data(STEPS_BEFORE)
    _run_with_bad_step(lib, spec, _siso_settings(spec), data, np.array([1e300]), w, "GPCGEN_ERR_NONFINITE_RESULT")


def test_failure_late_in_the_first_step(models):
    """y = 1e300 at k = 0: the feedback part overflows. The controller is left exactly as created
    (with the preparation at x0 that create made), so the good steps after it, their stats
    included, equal a run that never saw the bad step."""
    lib, specs, _ = models
    spec = specs["siso"]
    a = binding.CLoop(lib, spec, _siso_settings(spec))
    b = binding.CLoop(lib, spec, _siso_settings(spec))
    created = _snapshot(a)
    _, w = _good_data(1, 10, 0)
    status, held = a.step_status(np.array([1e300]), w)
    assert _status(lib, status) == "GPCGEN_ERR_NONFINITE_RESULT"
    np.testing.assert_array_equal(held, 0.0)
    _assert_same_state(created, _snapshot(a))
    for k in range(STEPS_AFTER):
        y, w = _good_data(1, 10, k)
        np.testing.assert_array_equal(a.step(y, w), b.step(y, w))
        _assert_same_state(_snapshot(b), _snapshot(a))
    assert b.stats()["steps"] == STEPS_AFTER


def test_reset_starts_again(models):
    lib, specs, _ = models
    spec = specs["siso"]
    a = binding.CLoop(lib, spec, _siso_settings(spec))
    first = [a.step(*_good_data(1, 10, k)) for k in range(5)]
    a.reset()
    assert a.stats()["steps"] == 0
    again = [a.step(*_good_data(1, 10, k)) for k in range(5)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
