"""Drive friction (modelgen/friction.py, docs/robot-format.md section 3) against independent references.

- the robot file's keys: read with their defaults, refused in one line naming the key when wrong;
- zero friction gives exactly the Functions (and so the generated code) of a robot without the keys;
- the model's forward dynamics (smooth Coulomb) and the plant's (the sign) against the
  full-coordinate DAE of ``robot_reference.py`` with the friction torques computed there from the keys;
- the model against the DAE at tiny joint speeds, on both sides of the series switch;
- the exact linearisation stays exact with friction, in both forms, at rest, at tiny and at large speeds;
- the plant's energy balance with dissipation, ``dE/dt = tau . w - sum(b w^2 + c |w|)``;
- the plant under a load below the Coulomb level comes to rest within the stated chatter bound.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

import modelgen
from modelgen.description import RobotFileError, load_description, parse_description, robot_path
from modelgen.friction import SERIES_BELOW, smooth_ratio
from modelgen.model import FUNCTION_NAMES, build

from conftest import ROBOTS, random_states
from robot_reference import TEST_ROBOT, ReferenceRobot, friction_torque, with_friction

EPS = np.finfo(float).eps
# The model's and the plant's dynamics against the DAE's KKT solve: the same figures as without
# friction (tests/test_model.py RTOL_DAE, measured up to 4e-15 there; with friction measured 3.9e-15).
RTOL_DAE = 1e-13
# A_c X = f with friction, relative to max|f| (measured 2.4e-15 over both forms and every speed here).
RTOL_EXACT = 1e-13
# phi(w) w against numpy's tanh(w / v_s): a division and a tanh, or five flops of the series, each
# within an ulp or two; measured 3.5e-16, the tolerance 4 eps (9e-16).
PHI_RTOL = 4 * EPS
# dE/dt - (tau - tau_f) . w relative to the largest term of the sum, as modelgen/validation.py
# power_balance (measured 6e-16 there; here 3.7e-16), two orders above.
POWER_RTOL = 6e-14


def _file_with(extra: str, name: str = "fivebar") -> str:
    """The shipped robot's text with ``extra`` lines added to its drive table (after ``efficiency``)."""
    text = robot_path(name).read_text()
    line = next(l for l in text.splitlines() if l.startswith("efficiency"))
    return text.replace(line, line + "\n" + extra, 1)


def _robots():
    """Every shipped robot with friction on every drive, and the test's robot (friction on some)."""
    out = {name: with_friction(load_description(name)) for name in ROBOTS}
    out["test-3rrr-passive"] = parse_description(TEST_ROBOT)
    return out


@pytest.fixture(scope="module")
def friction_models():
    return {name: build(desc) for name, desc in _robots().items()}


# ---- the robot file ----------------------------------------------------------------------------


def test_friction_keys_are_read_with_their_defaults():
    plain = parse_description(robot_path("fivebar").read_text())
    drive = plain.arms[0].drive
    assert (drive.motor_viscous_friction, drive.motor_coulomb_friction, drive.joint_viscous_friction,
            drive.joint_coulomb_friction, drive.coulomb_smoothing) == (0.0, 0.0, 0.0, 0.0, 0.01)
    given = parse_description(_file_with("motor_viscous_friction = 1e-6\nmotor_coulomb_friction = 2e-3\n"
                                         "joint_viscous_friction = 0.03\njoint_coulomb_friction = 4\n"
                                         "coulomb_smoothing = 0.5"))
    drive = given.arms[1].drive
    assert (drive.motor_viscous_friction, drive.motor_coulomb_friction, drive.joint_viscous_friction,
            drive.joint_coulomb_friction, drive.coulomb_smoothing) == (1e-6, 2e-3, 0.03, 4.0, 0.5)


@pytest.mark.parametrize("line, key, reason", [
    ("motor_viscous_friction = -1e-6", "motor_viscous_friction", "expected a number >= 0, got -1e-06"),
    ("motor_coulomb_friction = -0.1", "motor_coulomb_friction", "expected a number >= 0, got -0.1"),
    ("joint_viscous_friction = '0.1'", "joint_viscous_friction", "expected a number, got a string"),
    ("joint_coulomb_friction = true", "joint_coulomb_friction", "expected a number"),
    ("joint_coulomb_friction = inf", "joint_coulomb_friction", "finite"),
    ("coulomb_smoothing = 0", "coulomb_smoothing", "expected a number > 0, got 0"),
    ("coulomb_smoothing = -0.01", "coulomb_smoothing", "expected a number > 0"),
    ("viscous_friction = 0.1", "viscous_friction", "unknown key"),
])
def test_bad_friction_keys_are_refused_in_one_line_naming_the_key(line, key, reason):
    with pytest.raises(RobotFileError) as info:
        parse_description(_file_with(line), file="bad.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"bad.toml: drives.re25-gp32c.{key}: "), message
    assert reason in message, message


@pytest.mark.parametrize("name", ROBOTS)
def test_zero_friction_gives_the_functions_of_a_robot_without_the_keys(name, models):
    """Every generated Function is the same graph (serialised, byte for byte) with explicit zero keys."""
    zeros = _file_with("motor_viscous_friction = 0\nmotor_coulomb_friction = 0.0\njoint_viscous_friction = 0\n"
                       "joint_coulomb_friction = 0\ncoulomb_smoothing = 0.3", name)
    model = build(parse_description(zeros))
    for quantity in FUNCTION_NAMES:
        assert model.functions[quantity].serialize() == models[name].functions[quantity].serialize(), quantity
    # and a non-zero coefficient changes them (the comparison can fail)
    some = build(parse_description(_file_with("joint_viscous_friction = 0.01", name)))
    assert some.exact_linearization.serialize() != models[name].exact_linearization.serialize()


# ---- the dynamics ------------------------------------------------------------------------------


def _dae_check(model, ref, x, xd, tau, smooth, rhs):
    s = ref.s(x)
    sd = ref.ik_jacobian(x) @ xd
    w = sd[ref.driven]
    sdd = ref.dae_acceleration(s, sd, tau + friction_torque(model.description, w, smooth))
    xdd = rhs(x, xd, tau)
    return float(np.max(np.abs(xdd - sdd[-model.dof:]))), float(np.max(np.abs(sdd[-model.dof:])))


@pytest.mark.parametrize("name", [*ROBOTS, "test-3rrr-passive"])
def test_model_and_plant_with_friction_equal_the_full_coordinate_dae(name, friction_models):
    """The model (tanh) and the plant (sign) against the DAE with the friction torques of the keys."""
    model = friction_models[name]
    ref = ReferenceRobot(model.description)
    plant = model.plant_rhs["plant_step"]
    rng = np.random.default_rng(5)
    for X in random_states(model, rng, 6):
        x, xd = X[:model.dof], X[model.dof:]
        tau = rng.standard_normal(model.n_drives)
        err, scale = _dae_check(model, ref, x, xd, tau, True,
                                lambda x, xd, t: np.asarray(model.forward_dynamics(x, xd, t)).ravel())
        assert err <= RTOL_DAE * scale, (err, scale)
        err, scale = _dae_check(model, ref, x, xd, tau, False,
                                lambda x, xd, t: np.asarray(plant(np.r_[x, xd], t)).ravel()[model.dof:])
        assert err <= RTOL_DAE * scale, (err, scale)
    # the friction is really there: without it the DAE's accelerations differ by far more
    x, xd = model.home, np.full(model.dof, 0.3)
    tau = np.zeros(model.n_drives)
    s, sd = ref.s(x), ref.ik_jacobian(x) @ xd
    free = ref.dae_acceleration(s, sd, tau)[-model.dof:]
    assert np.max(np.abs(np.asarray(model.forward_dynamics(x, xd, tau)).ravel() - free)) > 1e3 * RTOL_DAE * np.max(np.abs(free))


@pytest.mark.parametrize("name", [*ROBOTS, "test-3rrr-passive"])
def test_model_at_tiny_joint_speeds_equals_the_dae(name, friction_models):
    """The model's smooth Coulomb term where a driven joint's speed w is tiny, below and above the
    series switch (z = w / v_s from 1e-9 to 2 SERIES_BELOW), against the DAE with numpy's tanh: the
    series branch inside the whole dynamics, not only in isolation."""
    model = friction_models[name]
    desc = model.description
    ref = ReferenceRobot(desc)
    rng = np.random.default_rng(6)
    v_s = desc.arms[desc.driven[0]].drive.coulomb_smoothing
    for X in random_states(model, rng, 2):
        x, v = X[:model.dof], X[model.dof:]
        J0 = (ref.ik_jacobian(x))[ref.driven[0]]            # the first driven joint's speed, w0 = J0 x'
        for z in (1e-9, 1e-4, 0.5 * SERIES_BELOW, 2.0 * SERIES_BELOW):
            xd = v - (J0 @ v) / (J0 @ J0) * J0 + z * v_s * J0 / (J0 @ J0)
            assert abs(J0 @ xd - z * v_s) <= 1e-12 * v_s
            tau = rng.standard_normal(model.n_drives)
            err, scale = _dae_check(model, ref, x, xd, tau, True,
                                    lambda x, xd, t: np.asarray(model.forward_dynamics(x, xd, t)).ravel())
            assert err <= RTOL_DAE * scale, (z, err, scale)


@pytest.mark.parametrize("form", ["difference", "half-velocity"])
@pytest.mark.parametrize("name", [*ROBOTS, "test-3rrr-passive"])
def test_exact_linearization_stays_exact_with_friction(name, form):
    """``A_c(X) X = f(X)`` with friction: random, one platform speed zero, platform speeds scaled down
    to 0.3 and 3 times the series switch of the smoothing speed and to 1e-9 of it, and zero; and the
    global model's affine form. The joint speeds follow from the platform's, so only the 1e-9 and the
    zero cases are sure to be below the switch at every joint; ``f`` uses the same ``D(X) x'`` as
    ``A_c``, so this checks the factorisation, and the test above checks the series against the DAE."""
    desc = _robots()[name]
    model = build(desc, form=form)
    rng = np.random.default_rng(9)
    v_s = min(j.drive.coulomb_smoothing for j in desc.driven_joints)
    for X in random_states(model, rng, 4):
        x, xd = X[:model.dof], X[model.dof:]
        speeds = [xd, np.where(np.arange(model.dof) == 0, 0.0, xd)]
        speeds += [xd / np.max(np.abs(xd)) * v_s * k for k in (0.3 * SERIES_BELOW, 3 * SERIES_BELOW, 1e-9)]
        for v in speeds:
            Xv = np.concatenate([x, v])
            Ac = np.asarray(model.exact_linearization(Xv)[0])
            f = np.asarray(model.state_function(Xv)).ravel()
            assert np.max(np.abs(Ac @ Xv - f)) <= RTOL_EXACT * np.max(np.abs(f)), (v, Ac @ Xv - f)
        Ac0 = np.asarray(model.exact_linearization(np.concatenate([x, np.zeros(model.dof)]))[0])
        assert np.all(np.isfinite(Ac0))
        Xg = np.concatenate([X, 0.01 * rng.standard_normal(model.n_drives)])
        u_r = rng.standard_normal(model.n_drives)
        Ag, Bg, cg = (np.asarray(v) for v in model.global_linearization(Xg))
        ref = np.asarray(model.global_dynamics(Xg, u_r)).ravel()
        assert np.max(np.abs(Ag @ Xg + Bg @ u_r + cg.ravel() - ref)) <= RTOL_EXACT * np.max(np.abs(ref))


def test_smooth_ratio_is_tanh_over_w_at_every_scale():
    """``phi(w) w = tanh(w / v_s)`` on both sides of the series switch and at large speeds; ``phi(0) = 1/v_s``."""
    w = ca.SX.sym("w")
    v_s = 0.02
    phi = ca.Function("phi", [w], [smooth_ratio(w, v_s)])
    z = np.concatenate([np.logspace(-12, 2, 141), SERIES_BELOW * np.array([0.999999, 1.0, 1.000001])])
    for sign in (1.0, -1.0):
        for zk in z:
            wk = sign * zk * v_s
            got = float(phi(wk)) * wk
            assert abs(got - np.tanh(zk * sign)) <= PHI_RTOL * abs(np.tanh(zk)), (zk, got)
    assert float(phi(0.0)) == 1.0 / v_s
    dphi = ca.Function("dphi", [w], [ca.jacobian(smooth_ratio(w, v_s), w)])
    assert np.isfinite(float(dphi(0.0))) and float(dphi(0.0)) == 0.0


# ---- the plant ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [*ROBOTS, "test-3rrr-passive"])
def test_plant_energy_balance_with_dissipation(name, friction_models):
    """``dE/dt = grad E . X' = tau . w - sum(b w^2 + c |w|)`` on the plant's right-hand side (with gravity)."""
    base = friction_models[name]
    desc = base.description
    model = base if any(desc.gravity) else build(dataclasses.replace(desc, gravity=(0.0, -9.81)))
    desc = model.description
    Xs = ca.SX.sym("X", model.nx)
    kin, pot = model.energy(Xs)
    grad = ca.Function("grad", [Xs], [ca.gradient(kin + pot, Xs)])
    rhs = model.plant_rhs["plant_step"]
    rng = np.random.default_rng(3)
    for X in random_states(model, rng, 6):
        x, xd = X[:model.dof], X[model.dof:]
        tau = rng.standard_normal(model.n_drives)
        Xdot = np.asarray(rhs(X, tau)).ravel()
        terms = np.asarray(grad(X)).ravel() * Xdot
        w = (np.asarray(model.null_space(x)) @ xd)[list(desc.driven_joint_indices)]
        friction = friction_torque(desc, w, smooth=False)
        assert np.all(friction * w <= 0) and np.any(friction * w < 0)     # dissipation, nothing else
        power = float(tau @ w + friction @ w)
        scale = max(abs(power), float(np.max(np.abs(terms))))
        assert abs(float(np.sum(terms)) - power) <= POWER_RTOL * scale
        # without the friction power the balance fails by far
        assert abs(float(np.sum(terms)) - float(tau @ w)) > 1e3 * POWER_RTOL * scale


def test_plant_held_by_coulomb_friction_comes_to_rest_within_the_chatter_bound():
    """A load below the Coulomb level: the speeds settle within ``h |G| c`` (modelgen.model._rk4),
    ``G = T^T R Mr^-1 R^T T``, h the RK4 substep; without friction the same load accelerates it."""
    desc = with_friction(load_description("fivebar"))
    model = build(desc)
    idx = list(desc.driven_joint_indices)
    step = model.plant_step.expand()
    # c_k from the keys: -tau_f(1) = b + c, -tau_f(2) = 2 b + c  ->  c = 2 (-tau_f(1)) - (-tau_f(2))
    c = 2 * (-friction_torque(desc, np.ones(2), False)) - (-friction_torque(desc, 2 * np.ones(2), False))
    tau = 0.3 * c * np.array([1.0, -1.0])
    Ts, h = 1e-3, 1e-3 / modelgen.model.PLANT_SUBSTEPS
    X = np.concatenate([model.home, [0.05, -0.03]])
    speeds = []
    for _ in range(2000):
        X = np.asarray(step(X, tau, Ts)).ravel()
        speeds.append((np.asarray(model.null_space(X[:2])) @ X[2:])[idx])
    x = X[:2]
    Bc = np.asarray(model.input_matrix(np.r_[x, 0.0, 0.0]))[2:, :]     # Mr^-1
    RtT = np.asarray(model.input_map(x))
    bound = h * np.abs(RtT.T @ Bc @ RtT) @ c
    late = np.max(np.abs(np.array(speeds[1000:])), axis=0)
    assert np.all(late <= bound), (late, bound)                     # measured 0.4 of the bound
    free = build(dataclasses.replace(desc, arms=load_description("fivebar").arms,
                                     drives=load_description("fivebar").drives))
    Xf = np.concatenate([model.home, [0.05, -0.03]])
    step_f = free.plant_step.expand()
    for _ in range(200):
        Xf = np.asarray(step_f(Xf, tau, Ts)).ravel()
    wf = (np.asarray(free.null_space(Xf[:2])) @ Xf[2:])[idx]
    assert np.max(np.abs(wf)) > 100 * np.max(bound)


@pytest.mark.slow   # generates, compiles and checks a whole model (about 10 s)
def test_the_validation_chain_passes_for_the_tests_robot_with_friction(tmp_path):
    """``gpcgen validate`` on the tests' robot (friction, a passive arm, gravity): its generated C (the
    sign, tanh and the series switch, the regressor) against CasADi, the DAE and the power balance
    with the friction, the energy drift without it, every figure within its tolerance."""
    from modelgen.validation import TOLERANCES, validate

    path = tmp_path / "test-3rrr-passive.toml"
    path.write_text(TEST_ROBOT)
    result = validate(path)
    for key, tol in TOLERANCES.items():
        assert result[key] is not None and 0.0 <= result[key] <= tol, (key, result[key])
