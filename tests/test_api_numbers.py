"""The Python API takes numbers as numbers: strings, booleans and None are refused, naming the key.

numpy reads ``"1.5"`` as 1.5, ``True`` as 1 and ``None`` as NaN, and a bool is an ``int`` to
Python, so without an explicit check a bound given as ``"1"`` or ``True`` is solved with. Every
key of the two public entry points, :class:`controllers.gpc.controller.GPC` and
:meth:`controllers.loop.model.LoopSettings.make`, is tried here with each bad value alone and
inside arrays, with a wrong length and a nested list: each is refused with the module's error
class and a message that starts with the key. Horizons and counts take Python or numpy integers
only (no bool, no float, not even ``2.0``).

Then the settings the compiled loop refuses at create with ``GPCGEN_ERR_SETTINGS``
(``check_settings`` and the noise products of ``gpcgen_create`` in controllers/clib/loop.c, the
model's time, ``affine`` and ``C`` in ``check_model``, ``qp_max_iter`` with the bounds): each is
refused by ``LoopSettings.make`` first, naming the key, and for those a caller can still hand to
the C loop past the Python checks the library is shown to refuse the same.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.gpc.controller import GPC, GPCError
from controllers.loop import model as loop_model
from controllers.loop.model import C_INT_MAX, LoopError, LoopSettings, ModelSpec

# ---------------------------------------------------------------------------------------------
# the bad values
# ---------------------------------------------------------------------------------------------

#: Bad in every key: text, a flag, nothing, and each of them inside an array.
COMMON = {
    "str": "1",
    "bool": True,
    "None": None,
    "list with a str": [1.0, "a"],
    "list of bools": [True, False],
    "list with None": [None, 1.0],
    "numpy str array": np.array(["1"]),
    "numpy bool array": np.array([True]),
    "numpy bool scalar": np.True_,
}
#: Not a bad value for keys where None means "not given" (a bound, Cz, G, x0, ...).
OPTIONAL = ("None",)
#: Not bad for the flag ``incremental``.
FLAG = ("bool", "numpy bool scalar")


def _cases(table):
    """``(key, label, value, base changes)`` for every key of ``table`` and every bad value of it."""
    out = []
    for key, spec in table.items():
        skip = (OPTIONAL if spec.get("optional") else ()) + (FLAG if spec.get("flag") else ())
        values = {k: v for k, v in COMMON.items() if k not in skip}
        values.update(spec.get("extra", {}))
        for label, value in values.items():
            out.append(pytest.param(key, value, spec.get("base", {}), id=f"{key}-{label}"))
    return out


def _assert_named(excinfo, cls, key):
    assert type(excinfo.value) is cls, f"{type(excinfo.value).__name__}: {excinfo.value}"
    assert str(excinfo.value).startswith(f"{key}:"), str(excinfo.value)


INTEGER_EXTRA = {"float": 2.0, "integral numpy float": np.float64(3.0), "nested list": [[3]], "list": [3, 3]}

# ---------------------------------------------------------------------------------------------
# GPC(...)
# ---------------------------------------------------------------------------------------------

A0 = np.array([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.0, 0.0, 0.7]])
B0 = np.array([[0.0, 0.1], [0.2, 0.0], [0.1, 0.3]])
C0 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
GPC_BASE = dict(A=A0, B=B0, C=C0, N=5, Nu=3, N0=0, Qy=1.0, Qu=0.1)

#: Every numeric key of GPC (nu = 2, ny = 2, nz = ny = 2): the bad values beyond COMMON, and what
#: the key needs beside it. ``solver`` takes a name and is checked against its choices.
GPC_KEYS = {
    "A": dict(extra={"wrong shape": np.ones((3, 2)), "nested list": [[[0.5]]]}),
    "B": dict(extra={"wrong rows": np.ones((2, 2)), "nested list": [[[0.5]]]}),
    "C": dict(extra={"wrong columns": np.ones((2, 4)), "nested list": [[[0.5]]]}),
    "N": dict(extra=INTEGER_EXTRA),
    "Nu": dict(extra=INTEGER_EXTRA),
    "N0": dict(extra={**INTEGER_EXTRA, "float": 0.0}),
    "Qy": dict(extra={"wrong length": [1.0, 1.0, 1.0], "nested list": [[1.0, 1.0]]}),
    "Qu": dict(extra={"wrong length": [0.1, 0.1, 0.1], "nested list": [[0.1, 0.1]]}),
    "incremental": dict(flag=True, extra={"int": 1, "list": [True]}),
    "u_min": dict(optional=True, extra={"wrong length": [-1.0, -1.0, -1.0], "nested list": [[-1.0, -1.0]]}),
    "u_max": dict(optional=True, extra={"wrong length": [1.0, 1.0, 1.0], "nested list": [[1.0, 1.0]]}),
    "du_min": dict(optional=True, extra={"wrong length": [-1.0], "nested list": [[-1.0, -1.0]]}),
    "du_max": dict(optional=True, extra={"wrong length": [1.0], "nested list": [[1.0, 1.0]]}),
    "Cz": dict(optional=True, base=dict(z_max=1.0), extra={"wrong columns": np.ones((1, 2)),
                                                            "nested list": [[[1.0, 0.0, 0.0]]]}),
    "z_min": dict(optional=True, extra={"wrong length": [-1.0, -1.0, -1.0], "nested list": [[-1.0, -1.0]]}),
    "z_max": dict(optional=True, extra={"wrong length": [1.0, 1.0, 1.0], "nested list": [[1.0, 1.0]]}),
    "soft_weight": dict(base=dict(z_max=1.0), extra={"wrong length": [1.0, 1.0, 1.0], "nested list": [[1.0, 1.0]]}),
    "max_iter": dict(base=dict(u_max=1.0), extra=INTEGER_EXTRA),
}


@pytest.mark.parametrize("key, value, base", _cases(GPC_KEYS))
def test_gpc_refuses_a_non_number_naming_the_key(key, value, base):
    with pytest.raises(GPCError) as excinfo:
        GPC(**{**GPC_BASE, **base, key: value})
    _assert_named(excinfo, GPCError, key)


def test_gpc_messages_say_what_was_given():
    cases = [
        (dict(u_max="1"), "u_max: expected numbers, got a str ('1')"),
        (dict(u_max=True), "u_max: expected numbers, got a bool (True)"),
        (dict(u_min=[-1.0, "a"]), "u_min: expected numbers, got a str ('a') at [1]"),
        (dict(du_max=[None, 1.0]), "du_max: expected numbers, got None at [0]"),
        (dict(Qy=np.array([True])), "Qy: expected an array of real numbers, got a numpy array of booleans (shape (1,))"),
        (dict(u_max=[1.0, 1.0, 1.0]), r"u_max: expected a scalar or shape (2,) (one per input), got shape (3,)"),
        (dict(N=6.0), "N: expected an integer, got 6.0 of type float (a Python or numpy integer; a bool is no "
                      "integer and a float is refused even when integral)"),
    ]
    for changes, message in cases:
        with pytest.raises(GPCError) as excinfo:
            GPC(**{**GPC_BASE, **changes})
        assert str(excinfo.value) == message


def test_gpc_still_takes_numbers_in_every_form():
    """Python and numpy integers for the horizons, numbers of any numpy type and lists of them for
    the rest: the same controller, the same solution, as before the checks."""
    X, w = np.array([0.3, -0.2, 0.1]), np.array([1.0, 0.5])
    kw = dict(u_min=-0.5, u_max=[0.5, 0.25], du_min=np.array([-0.2, -0.3]), du_max=0.3, z_max=[2.0, 0.8])
    ref = GPC(**{**GPC_BASE, "incremental": True, "N0": 1}, **kw).solve(np.r_[X, 0.0, 0.0], w)
    # float32 values that are exact in binary, so that the numbers are the same
    forms = dict(N=np.int64(5), Nu=np.int32(3), N0=np.uint8(1), Qy=np.float32(1.0), Qu=[0.1, 0.1],
                 u_min=np.float64(-0.5), u_max=(0.5, np.float32(0.25)), du_min=[-0.2, np.int64(0) - 0.3],
                 du_max=np.array(0.3), z_max=np.array([2.0, 0.8], dtype=object), incremental=np.True_)
    got = GPC(**{**GPC_BASE, **kw, **forms, "A": A0.tolist()}).solve(np.r_[X, 0.0, 0.0], w)
    np.testing.assert_array_equal(got.u, ref.u)
    np.testing.assert_array_equal(got.sequence, ref.sequence)


# ---------------------------------------------------------------------------------------------
# LoopSettings.make(spec, ...)
# ---------------------------------------------------------------------------------------------

#: make reads the model's sizes, time, affine and C only: no generated C is needed here.
SPEC = ModelSpec(name="api-numbers", time="discrete", nx=3, nu=2, ny=2, nf=2, np=0, affine=False, C=C0,
                 linearization=None)
CONTINUOUS = dataclasses.replace(SPEC, time="continuous")
LOOP_BASE = dict(N=5, Nu=3, N0=0, Ts=1.0, Qy=1.0, Qu=0.1, Sq=0.1 * np.eye(3), Sr=0.1 * np.eye(2))

#: Every key of LoopSettings.make (nx = nxp = 3, nu = 2, ny = 2).
LOOP_KEYS = {
    "N": dict(extra={**INTEGER_EXTRA, "past a C int": C_INT_MAX + 1}),
    "Nu": dict(extra=INTEGER_EXTRA),
    "N0": dict(extra={**INTEGER_EXTRA, "float": 0.0}),
    "incremental": dict(flag=True, extra={"int": 1, "list": [True]}),
    "Ts": dict(extra={"wrong length": [1.0, 1.0], "nested list": [[1.0]]}),
    "observer": dict(extra={"int": 0, "list": ["predictor"]}),
    "Qy": dict(extra={"wrong length": [1.0, 1.0, 1.0], "nested list": [[1.0, 1.0]]}),
    "Qu": dict(extra={"wrong length": [0.1, 0.1, 0.1], "nested list": [[0.1, 0.1]]}),
    "G": dict(optional=True, extra={"wrong rows": np.eye(4), "nested list": [[[1.0]]]}),
    "Sq": dict(extra={"wrong rows": np.eye(4), "nested list": [[[1.0]]]}),
    "Sr": dict(extra={"wrong rows": np.eye(3), "nested list": [[[1.0]]]}),
    "x0": dict(optional=True, extra={"wrong length": [0.0] * 4, "nested list": [[0.0, 0.0, 0.0]]}),
    "u0": dict(optional=True, extra={"wrong length": [0.0] * 3, "nested list": [[0.0, 0.0]]}),
    "kalman_sweeps": dict(extra={**INTEGER_EXTRA, "past a C int": C_INT_MAX + 1}),
    "kalman_max_iter": dict(extra={**INTEGER_EXTRA, "past a C int": 2**32}),
    "kalman_tol": dict(extra={"wrong length": [1e-12, 1e-12], "nested list": [[1e-12]]}),
    "rank_rtol": dict(extra={"wrong length": [1e-10, 1e-10], "nested list": [[1e-10]]}),
    "u_min": dict(optional=True, extra={"wrong length": [-1.0, -1.0, -1.0], "length one": [-1.0],
                                        "nested list": [[-1.0, -1.0]]}),
    "u_max": dict(optional=True, extra={"wrong length": [1.0, 1.0, 1.0], "length one": [1.0],
                                        "nested list": [[1.0, 1.0]]}),
    "du_min": dict(optional=True, extra={"wrong length": [-1.0, -1.0, -1.0], "nested list": [[-1.0, -1.0]]}),
    "du_max": dict(optional=True, extra={"wrong length": [1.0, 1.0, 1.0], "nested list": [[1.0, 1.0]]}),
    "qp_max_iter": dict(base=dict(u_max=1.0), extra={**INTEGER_EXTRA, "past a C int": 2**32}),
    "S0": dict(optional=True, extra={"wrong shape": np.eye(4), "nested list": [[[1.0]]]}),
    "solver": dict(extra={"int": 0, "list": ["condensed"]}),
}


@pytest.mark.parametrize("key, value, base", _cases(LOOP_KEYS))
def test_loop_settings_refuse_a_non_number_naming_the_key(key, value, base):
    with pytest.raises(LoopError) as excinfo:
        LoopSettings.make(SPEC, **{**LOOP_BASE, **base, key: value})
    _assert_named(excinfo, LoopError, key)


def test_loop_settings_messages_say_what_was_given():
    cases = [
        (dict(u_max="1"), "u_max: expected numbers, got a str ('1')"),
        (dict(u_max=[True, False]), "u_max: expected numbers, got a bool (True) at [0]"),
        (dict(u_max=[1.0, 1.0, 1.0]), "u_max: expected a scalar or shape (2,) (one per input), got shape (3,)"),
        (dict(Ts=None), "Ts: expected an array of real numbers, got None"),
        (dict(N=5.0), "N: expected an integer >= 1, got 5.0 of type float (a Python or numpy integer; a bool "
                      "is no integer and a float is refused even when integral)"),
        (dict(kalman_max_iter=2**32), f"kalman_max_iter: expected an integer <= {C_INT_MAX} (a C int of the "
                                      f"compiled loop), got {2**32}"),
    ]
    for changes, message in cases:
        with pytest.raises(LoopError) as excinfo:
            LoopSettings.make(SPEC, **{**LOOP_BASE, **changes})
        assert str(excinfo.value) == message


def test_loop_settings_still_take_numbers_in_every_form():
    ref = LoopSettings.make(SPEC, **LOOP_BASE, u_min=-1.0, u_max=[1.0, 2.0], du_max=0.5, kalman_sweeps=2)
    got = LoopSettings.make(SPEC, **{**LOOP_BASE, "N": np.int64(5), "Nu": np.int32(3), "N0": np.uint8(0),
                                     "Ts": np.float32(1.0), "Qu": [0.1, 0.1], "Sq": (0.1 * np.eye(3)).tolist()},
                            u_min=np.float64(-1.0), u_max=(1.0, np.float32(2.0)), du_max=np.array(0.5),
                            kalman_sweeps=np.int16(2))
    for f in dataclasses.fields(LoopSettings):
        a, b = getattr(ref, f.name), getattr(got, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
            assert a.dtype == b.dtype == float, f.name
        else:
            assert a == b and type(a) is type(b), f.name


# ---------------------------------------------------------------------------------------------
# what gpcgen_create refuses as GPCGEN_ERR_SETTINGS, refused by LoopSettings.make first
# ---------------------------------------------------------------------------------------------

NAN_Q = np.array([[np.nan, 0.0], [0.0, 1.0]])

#: (key named, the model, the arguments of make); the C check each stands for, in
#: controllers/clib/loop.c unless said otherwise.
SETTINGS_CASES = [
    ("Ts", CONTINUOUS, dict(Ts=0.0)),                      # continuous model: Ts finite and > 0
    ("Ts", CONTINUOUS, dict(Ts=np.nan)),
    ("observer", SPEC, dict(observer="smoother")),          # observer a gpcgen_observer
    ("kalman_sweeps", SPEC, dict(kalman_sweeps=-1)),       # kalman_sweeps >= 0
    ("kalman_sweeps", SPEC, dict(kalman_sweeps=2**31)),    # a C int: ctypes would wrap it negative
    ("kalman_max_iter", SPEC, dict(kalman_max_iter=0)),    # kalman_max_iter >= 1
    ("kalman_max_iter", SPEC, dict(kalman_max_iter=2**32)),  # ctypes would wrap it to 0
    ("kalman_tol", SPEC, dict(kalman_tol=0.0)),            # kalman_tol finite and > 0
    ("kalman_tol", SPEC, dict(kalman_tol=np.inf)),
    ("rank_rtol", SPEC, dict(rank_rtol=-1e-10)),           # rank_rtol finite and >= 0
    ("rank_rtol", SPEC, dict(rank_rtol=np.nan)),
    ("Qy", SPEC, dict(Qy=NAN_Q)),                          # Qy, Qu, Sq, Sr, G, x0, u0 finite
    ("Qu", SPEC, dict(Qu=NAN_Q)),
    ("Sq", SPEC, dict(Sq=np.diag([np.nan, 1.0, 1.0]))),
    ("Sr", SPEC, dict(Sr=NAN_Q)),
    ("G", SPEC, dict(G=np.diag([np.inf, 1.0, 1.0]))),
    ("x0", SPEC, dict(x0=[0.0, np.nan, 0.0])),
    ("u0", SPEC, dict(u0=[np.inf, 0.0])),
    ("model.C", dataclasses.replace(SPEC, C=np.array([[np.nan, 0.0, 0.0], [0.0, 1.0, 1.0]])), {}),  # model C finite
    ("model.affine", dataclasses.replace(SPEC, affine=2), {}),          # check_model: affine 0 or 1
    ("model.time", dataclasses.replace(SPEC, time="sampled"), {}),      # check_model: continuous or discrete
    ("S0", SPEC, dict(S0=np.triu(np.ones((3, 3))))),        # S0 finite, zero above the diagonal
    ("S0", SPEC, dict(S0=np.diag([1.0, np.nan, 1.0]))),
    ("G, Sq", SPEC, dict(G=1e200 * np.eye(3), Sq=1e200 * np.eye(3))),  # G Sq finite (formed at create)
    ("Sq", SPEC, dict(Sq=np.full((3, 3), 1e308))),          # C_g G Sq finite: [0, 1, 1] @ Sq overflows
    ("qp_max_iter", SPEC, dict(u_max=1.0, qp_max_iter=0)),  # bounds.c: qp_max_iter >= 1
    ("qp_max_iter", SPEC, dict(u_max=1.0, qp_max_iter=2**32)),
]
# Not here: a soft_weight that is not finite and positive, and a non-finite Cz (bounds.c), are
# GPCGEN_ERR_SETTINGS too, but the soft bounds are no arguments of make (the scenario's
# constraints set them with dataclasses.replace); GPC(...) refuses them, naming the key.


@pytest.mark.parametrize("key, spec, changes", SETTINGS_CASES,
                         ids=[f"{c[0]}-{i}" for i, c in enumerate(SETTINGS_CASES)])
def test_settings_the_c_loop_refuses_are_refused_by_make(key, spec, changes):
    with pytest.raises(LoopError) as excinfo:
        LoopSettings.make(spec, **{**LOOP_BASE, **changes})
    _assert_named(excinfo, LoopError, key)


@pytest.fixture(scope="module")
def c_lti(build):
    """A compiled loop with the model of SPEC (one small LTI library)."""
    from controllers.loop import binding
    from controllers.loop import build as loopbuild

    spec = loop_model.lti_model("test_api_numbers_lti", A0, B0, C0, "discrete", build / "api_numbers")
    return binding, binding.CLibrary(loopbuild.build_library([spec], build / "api_numbers")), spec


#: What the binding can still hand to gpcgen_create past make: (key of the Python refusal, the
#: settings override or model change, the arguments of make the Python side is given).
C_CASES = [
    ("kalman_max_iter", dict(kalman_max_iter=2**32), None, dict(kalman_max_iter=2**32)),
    ("kalman_sweeps", dict(kalman_sweeps=2**31), None, dict(kalman_sweeps=2**31)),
    ("qp_max_iter", dict(qp_max_iter=2**32), None, dict(qp_max_iter=2**32)),
    ("G, Sq", dict(G=1e200 * np.eye(3), Sq=1e200 * np.eye(3)), None, dict(G=1e200 * np.eye(3), Sq=1e200 * np.eye(3))),
    ("Sq", dict(Sq=np.full((3, 3), 1e308)), None, dict(Sq=np.full((3, 3), 1e308))),
    ("model.C", None, dict(C=np.array([[np.nan, 0.0, 0.0], [0.0, 1.0, 1.0]])), {}),
    ("model.affine", None, dict(affine=2), {}),
]


@pytest.mark.parametrize("key, override, model_change, changes", C_CASES, ids=[c[0] for c in C_CASES])
def test_the_c_loop_refuses_the_same(c_lti, key, override, model_change, changes):
    binding, lib, spec = c_lti
    good = LoopSettings.make(spec, **LOOP_BASE, u_max=5.0)   # constrained: qp_max_iter is read
    binding.CLoop(lib, spec, good)                            # the good settings are taken
    bad_spec = spec if model_change is None else dataclasses.replace(spec, **model_change)
    with pytest.raises(LoopError, match="^gpcgen_create: .*GPCGEN_ERR_SETTINGS"):
        binding.CLoop(lib, bad_spec, good, settings_override=override)
    with pytest.raises(LoopError) as excinfo:
        LoopSettings.make(bad_spec, **{**LOOP_BASE, "u_max": 5.0, **changes})
    _assert_named(excinfo, LoopError, key)


#: Soft bounds set on the settings after make (as the scenarios set them): (key, the replaced
#: fields, the same refusal given to gpcgen_create past the Python check, the status it returns).
SOFT_CASES = [
    ("soft_weight", dict(soft_weight=np.array([0.0, 1.0])), dict(soft_weight=np.array([0.0, 1.0])), "SETTINGS"),
    ("soft_weight", dict(soft_weight=np.array([np.inf, 1.0])), dict(soft_weight=np.array([np.inf, 1.0])),
     "SETTINGS"),
    ("Cz", dict(Cz=np.array([[np.nan, 0.0, 0.0]]), z_max=np.array([1.0])), dict(Cz=np.array([[np.nan, 0.0, 0.0]])),
     "SETTINGS"),
    ("z_min", dict(z_min=np.array([2.0, 0.0])), dict(z_min=np.array([2.0, 0.0])), "BOUNDS"),
    ("z_max", dict(z_max=np.array([-np.inf, 1.0])), dict(z_max=np.array([-np.inf, 1.0])), "BOUNDS"),
    ("z_max", dict(z_max=np.array(["1", "2"], dtype=object)), None, None),
    ("z_max", dict(z_max=np.array([1.0, 2.0, 3.0])), None, None),
    ("Cz", dict(Cz=np.ones((1, 2)), z_max=np.array([1.0])), None, None),
    ("Cz", dict(Cz=np.ones((1, 3)), z_max=None), None, None),
]


@pytest.mark.parametrize("key, fields, override, status", SOFT_CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(SOFT_CASES)])
def test_soft_bounds_set_after_make_are_refused_by_key(c_lti, key, fields, override, status):
    binding, lib, spec = c_lti
    good = dataclasses.replace(LoopSettings.make(spec, **LOOP_BASE, u_max=5.0), z_max=np.array([1.0, 1.0]),
                               soft_weight=np.array([1e3, 1e3]))
    binding.CLoop(lib, spec, good)                            # the good soft settings are taken
    with pytest.raises(LoopError) as excinfo:
        binding.CLoop(lib, spec, dataclasses.replace(good, **fields))
    _assert_named(excinfo, LoopError, key)
    if override is not None:                                  # the library refuses the same values
        base = good if "Cz" not in override else dataclasses.replace(good, z_max=np.array([1.0]), soft_weight=None,
                                                                      Cz=np.ones((1, 3)))
        with pytest.raises(LoopError, match=f"^gpcgen_create: .*GPCGEN_ERR_{status}"):
            binding.CLoop(lib, spec, base, settings_override=override)
