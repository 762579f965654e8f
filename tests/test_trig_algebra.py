"""The generated C's algebraic sines and cosines of the arm angles (modelgen.trig_algebra).

References: numpy's own ``sin``, ``cos``, ``arctan2``, ``arccos`` and ``arcsin`` for the identities,
and each robot's trigonometric CasADi Function (the Python model, which the rewrite leaves as it
is) for every Function written to C, at reachable random states.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from modelgen.codegen import written
from modelgen.trig_algebra import algebraic_angles, angle_calls
from conftest import ROBOTS, random_poses

#: |written - trigonometric| <= TOL (1 + max |trigonometric|) per output: the largest measured over
#: every rewritten Function of the shipped robots is 1.2e-14 (platform-4rrr's exact linearisation,
#: whose difference quotients amplify rounding); two orders above that.
TOL = 1e-12


def _inputs(model, f, rng, x):
    """Arguments of ``f`` at pose ``x``: a pose or a state starts with it, the rest is random."""
    args = []
    for i in range(f.n_in()):
        v = rng.standard_normal(f.nnz_in(i))
        if f.name_in(i) in ("x", "X", "Xg"):
            v[: model.dof] = x
        args.append(v)
    return args


def _outputs(f, args):
    out = f(*args)
    return [np.array(o, dtype=float) for o in (out if isinstance(out, (list, tuple)) else [out])]


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_written_function_equals_the_trigonometric_one(models, robot):
    model = models[robot]
    rng = np.random.default_rng(11)
    poses = random_poses(model, rng, 8)
    rewritten = set()
    for name, f in model.functions.items():
        g = written(f)
        if g is f:
            continue
        rewritten.add(name)
        assert g.name() == f.name() and g.name_in() == f.name_in() and g.name_out() == f.name_out()
        for x in poses:
            args = _inputs(model, f, rng, x)
            for ref, got in zip(_outputs(f, args), _outputs(g, args)):
                assert got.shape == ref.shape
                err = np.max(np.abs(got - ref), initial=0.0)
                assert err <= TOL * (1.0 + np.max(np.abs(ref), initial=0.0)), (name, err)
    # the model functions of the pose the compiled loop calls, the null space and the dynamics
    assert {"null_space", "forward_dynamics", "exact_linearization", "global_linearization", "global_dynamics",
            "back_emf", "input_map"} <= rewritten


def test_a_robot_with_offset_centres_of_mass_and_gravity():
    """Links whose centre of mass lies off their line (the sine and cosine of an arm angle plus a
    quarter turn) and gravity in the plane (the potential's sines): the same agreement."""
    import dataclasses

    from modelgen.description import load_description
    from modelgen.model import build

    desc = dataclasses.replace(load_description("fivebar"), gravity=(0.0, -9.81))
    arms = tuple(dataclasses.replace(arm, proximal=dataclasses.replace(arm.proximal, com_offset=0.02 * (a + 1)),
                                     distal=dataclasses.replace(arm.distal, com_offset=-0.015 * (a + 1)))
                 for a, arm in enumerate(desc.arms))
    model = build(dataclasses.replace(desc, arms=arms))
    rng = np.random.default_rng(3)
    poses = random_poses(model, rng, 6)
    for name in ("forward_dynamics", "global_linearization", "exact_linearization", "gravity_force", "energy"):
        f = model.functions[name]
        g = written(f)
        assert angle_calls(g)["atan2"] == angle_calls(g)["acos"] == 0, name
        for x in poses:
            args = _inputs(model, f, rng, x)
            for ref, got in zip(_outputs(f, args), _outputs(g, args)):
                assert np.max(np.abs(got - ref), initial=0.0) <= TOL * (1.0 + np.max(np.abs(ref), initial=0.0)), name


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_written_code_calls_no_inverse_trigonometry_but_for_the_angles_themselves(models, robot):
    """Only the inverse kinematics, whose outputs are the angles, keeps atan2 and acos; the pose's
    functions keep at most the sine and cosine of the platform's own angle. The MX Functions (the
    plant's integrator steps, the discretisations) are written as they are."""
    model = models[robot]
    for name, f in model.functions.items():
        if not f.is_a("SXFunction"):
            assert written(f) is f, name              # the integrator steps, the discretisations
            continue
        g = written(f)
        if g is f:
            continue
        before, after = angle_calls(f), angle_calls(g)
        if name != "inverse_kinematics":
            assert after["atan2"] == after["acos"] == after["asin"] == 0, (name, after)
            assert after["sin"] + after["cos"] <= 2, (name, after)
        assert sum(after.values()) < sum(before.values()), name


def test_out_of_reach_stays_nan(models):
    """acos of a number beyond 1 is NaN; so is the square root that replaces its sine, and every
    quantity built on the pose (the loop refuses a non-finite model)."""
    model = models["fivebar"]
    x = model.home + 10.0
    for name in ("null_space", "global_linearization", "forward_dynamics"):
        f = model.functions[name]
        args = _inputs(model, f, np.random.default_rng(0), x)
        refs, gots = _outputs(f, args), _outputs(written(f), args)
        assert any(np.any(np.isnan(ref)) for ref in refs), name
        for ref, got in zip(refs, gots):
            assert np.array_equal(np.isnan(got), np.isnan(ref)), name


def test_the_identities_against_numpy():
    y, x, z, w = (ca.SX.sym(n) for n in "yxzw")
    a, b, c = ca.atan2(y, x), ca.acos(z), ca.asin(w)
    exprs = [ca.sin(a), ca.cos(a), ca.sin(b), ca.cos(b), ca.sin(c), ca.cos(c),
             ca.sin(a - b), ca.cos(a - b), ca.sin(a + c), ca.cos(b + c), ca.sin(-b), ca.cos(-a),
             ca.sin((a - b) - (c + a)),
             ca.sin(-1 * b), ca.cos(1 * b)]        # CasADi makes these a negation and b itself
    f = ca.Function("f", [ca.vertcat(y, x, z, w)], [ca.vertcat(*exprs)], {"cse": True})
    g = algebraic_angles(f)
    assert angle_calls(g) == dict.fromkeys(("sin", "cos", "atan2", "acos", "asin"), 0)
    rng = np.random.default_rng(5)
    for _ in range(200):
        yy, xx = rng.standard_normal(2) * 10.0 ** rng.integers(-3, 4)
        zz, ww = rng.uniform(-1.0, 1.0, 2)
        A, B, C = np.arctan2(yy, xx), np.arccos(zz), np.arcsin(ww)
        ref = np.array([np.sin(A), np.cos(A), np.sin(B), np.cos(B), np.sin(C), np.cos(C),
                        np.sin(A - B), np.cos(A - B), np.sin(A + C), np.cos(B + C), np.sin(-B), np.cos(-A),
                        np.sin((A - B) - (C + A)), np.sin(-B), np.cos(B)])
        got = np.array(g([yy, xx, zz, ww])).ravel()
        # values of at most 1 from a few roundings each (numpy's angle itself is rounded): measured
        # 4.3 eps at most over these draws, an order of magnitude of margin
        np.testing.assert_allclose(got, ref, rtol=0.0, atol=50 * np.finfo(float).eps)


def test_a_function_without_such_angles_is_returned_as_it_is(models):
    f = models["fivebar"].functions["mass_matrix"]       # of the physical coordinates: plain sin, cos
    assert algebraic_angles(f) is f
    assert written(f) is f


def test_the_rewrite_refuses_what_it_cannot_replay():
    x = ca.MX.sym("x")
    with pytest.raises(TypeError, match="SX Function.*'m'"):
        algebraic_angles(ca.Function("m", [x], [ca.sin(ca.atan2(x, 1))]))
    v = ca.MX.sym("v")
    f = ca.Function("m2", [v], [v])
    assert written(f) is f                                # MX Functions are written as they are
