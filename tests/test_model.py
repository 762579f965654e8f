"""The symbolic robot models against independent references (docs/conventions.md section 10).

- the projected forward dynamics against the full-coordinate DAE (KKT system of Lagrange's
  equations from energies written body by body in ``robot_reference.py``);
- the reduced mass matrix, gravity force and input map against the same energies;
- ``R`` from the per-arm blocks of ``Phi`` against the Jacobian of the inverse kinematics;
- ``Ac(X) X == f(X)`` in both factorisation forms, with some or all velocities exactly zero;
- the global model's affine form against its nonlinear dynamics;
- kinetic-energy conservation in free motion and the power balance with gravity and torques.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from modelgen.description import RobotFileError, load_description, parse_description
from modelgen.kinematics import inverse_kinematics
from modelgen.model import PoseError, build

from conftest import ROBOTS, random_poses, random_states
from robot_reference import ReferenceRobot

# Tolerances. The models are smooth functions of O(1) numbers evaluated in a few hundred flops;
# the figures measured on these states are given with each, the tolerance within two orders above.
RTOL_EXACT = 1e-13     # identities that hold to rounding (measured up to 4e-15)
RTOL_DAE = 1e-13       # reduced model against the KKT solve of the DAE (measured up to 4e-15)
CLOSURE_ATOL = 1e-15   # m: closure of arms of length <= 0.55 m, a few eps of the lengths (measured 1e-16)
ENERGY_RTOL = 5e-13    # kinetic-energy drift over 1000 RK4 steps of free motion (measured 7e-15)


def close(actual, reference, rtol):
    """Normwise relative, no absolute floor: ``max|actual - reference| <= rtol * max|reference|``."""
    actual = np.asarray(actual, dtype=float)
    reference = np.asarray(reference, dtype=float)
    return float(np.max(np.abs(actual - reference))) <= rtol * float(np.max(np.abs(reference)))


def np_(value):
    return np.asarray(value, dtype=float)


def wrapped(angles):
    """Angles (rad) mapped to (-pi, pi]: the same configuration whatever the branch of atan2."""
    return np.angle(np.exp(1j * np.asarray(angles)))


@pytest.mark.parametrize("name", ROBOTS)
def test_forward_dynamics_equals_full_coordinate_dae(name, gravity_models):
    """The projected dynamics against the DAE of Lagrange's equations in full coordinates.

    The reference's mass matrix, forces and constraints come from energies and loop closures written
    body by body from the robot file's numbers (``tests/robot_reference.py``), the configuration from
    its law-of-cosines inverse kinematics; nothing is taken from the project's physical model.
    """
    model = gravity_models[name]
    ref = ReferenceRobot(model.description)
    rng = np.random.default_rng(1)
    for X in random_states(model, rng, 8):
        x, xd = X[:model.dof], X[model.dof:]
        tau = rng.standard_normal(model.n_drives)
        s = ref.s(x)
        sd = ref.ik_jacobian(x) @ xd
        assert np.max(np.abs(ref.closure(s))) <= CLOSURE_ATOL
        sdd = ref.dae_acceleration(s, sd, tau)
        xdd = np_(model.forward_dynamics(x, xd, tau)).ravel()
        assert close(xdd, sdd[-model.dof:], RTOL_DAE), np.max(np.abs(xdd - sdd[-model.dof:]))
        # and the physical accelerations follow s'' = R x'' + R' x' (eq 6), R' x' exact by AD
        R = np_(model.null_space(x))
        assert close(R @ xdd + ref.ik_velocity_product(x, xd), sdd, RTOL_DAE)


@pytest.mark.parametrize("name", ROBOTS)
def test_reduced_mass_gravity_and_input_map_equal_the_energies(name, gravity_models):
    """``R^T M R`` is the Hessian of the kinetic energy in ``x'``, ``R^T g_r = -dV/dx``, and ``R^T T``
    maps joint torques by virtual work: all three from the body-by-body energies of the reference."""
    model = gravity_models[name]
    ref = ReferenceRobot(model.description)
    rng = np.random.default_rng(11)
    for x in random_poses(model, rng, 6):
        Mr_ref, Fg_ref, T_ref = ref.reduced(x)
        s = np_(model.inverse_kinematics(x)).ravel()
        R = np_(model.null_space(x))
        assert close(R.T @ np_(model.mass_matrix(s)) @ R, Mr_ref, RTOL_EXACT)
        assert close(np_(model.gravity_force(x)).ravel(), Fg_ref, RTOL_EXACT)
        assert close(np_(model.input_map(x)), T_ref, RTOL_EXACT)


@pytest.mark.parametrize("name", ROBOTS)
def test_null_space_matches_inverse_kinematics_jacobian(name, models):
    model = models[name]
    desc = model.description
    xs = ca.SX.sym("x", model.dof)
    jac = ca.Function("ik_jacobian", [xs], [ca.jacobian(inverse_kinematics(desc, xs), xs)])
    ref = ReferenceRobot(desc)
    rng = np.random.default_rng(2)
    for x in random_poses(model, rng, 10):
        R = np_(model.null_space(x))
        s = np_(model.inverse_kinematics(x)).ravel()
        Phi = np_(model.constraint_jacobian(s))
        assert close(R, np_(jac(x)), RTOL_EXACT)
        assert close(R, ref.ik_jacobian(x), RTOL_EXACT)
        assert np.max(np.abs(Phi @ R)) <= RTOL_EXACT * np.max(np.abs(Phi))
        # the closed chain really closes at s(x): link by link from the file's numbers, without the
        # project's constraint or attachment-point functions
        assert np.max(np.abs(ref.closure(s))) <= CLOSURE_ATOL
        # and s(x) is the law-of-cosines configuration (angles compared modulo 2 pi)
        assert np.max(np.abs(wrapped(s - ref.s(x)))) <= RTOL_EXACT


@pytest.mark.parametrize("name", ROBOTS)
def test_inverse_kinematics_takes_the_elbow_branch_of_the_file(name, models):
    model = models[name]
    s = np_(model.inverse_kinematics(model.home)).ravel()
    for a, arm in enumerate(model.description.arms):
        assert np.sign(np.sin(s[2 * a + 1] - s[2 * a])) == arm.elbow


def velocity_patterns(dof, rng):
    """Velocity vectors with none, some and all entries exactly zero, and tiny ones."""
    v = rng.standard_normal(dof)
    patterns = [v, np.zeros(dof)]
    for j in range(dof):
        w = v.copy()
        w[j] = 0.0
        patterns.append(w)
        w = np.zeros(dof)
        w[j] = v[j]
        patterns.append(w)
        w = v.copy()
        w[j] = 1e-9            # tiny beside the others: a quotient would lose its digits
        patterns.append(w)
        w = np.zeros(dof)
        w[j] = 1e-8            # a lone tiny velocity: f is tiny too, and must still be matched
        patterns.append(w)
    patterns.append(np.full(dof, 3e-8))
    return patterns


@pytest.mark.parametrize("form", ["difference", "half-velocity"])
@pytest.mark.parametrize("name", ROBOTS)
def test_exact_linearization_reproduces_state_function(name, form, models):
    model = models[name] if form == "difference" else build(load_description(name), form=form)
    rng = np.random.default_rng(3)
    for x in random_poses(model, rng, 4):
        for v in velocity_patterns(model.dof, rng):
            X = np.concatenate([x, 3.0 * v])
            Ac, Bc = model.exact_linearization(X)
            f = np_(model.state_function(X)).ravel()
            if np.any(v != 0):
                assert close(np_(Ac) @ X, f, RTOL_EXACT), (X, np_(Ac) @ X - f)
            else:
                assert np.all(np_(Ac) @ X == 0.0) and np.all(f == 0.0)
            assert np.all(np_(Ac)[:, :model.dof] == 0.0)     # position columns vanish (eq 19)
            assert np.array_equal(np_(Bc), np_(model.input_matrix(X)))
        assert np.all(np_(model.state_function(np.concatenate([x, np.zeros(model.dof)]))) == 0.0)


@pytest.mark.parametrize("name", ROBOTS)
def test_linearization_forms_agree_where_they_must(name, models):
    """Both forms give ``Ac X = f``; at a velocity along one axis their columns for it coincide."""
    paper = models[name]
    half = build(load_description(name), form="half-velocity")
    rng = np.random.default_rng(4)
    x = random_poses(paper, rng, 1)[0]
    for j in range(paper.dof):
        v = np.zeros(paper.dof)
        v[j] = 0.7
        X = np.concatenate([x, v])
        Ap = np_(paper.exact_linearization(X)[0])
        Ah = np_(half.exact_linearization(X)[0])
        assert close(Ap[:, paper.dof + j], Ah[:, paper.dof + j], RTOL_EXACT)


@pytest.mark.parametrize("name", ROBOTS)
def test_difference_columns_are_the_papers_quotients(name, models):
    """Column j of the difference form is the paper's quotient ``[f2(v^(j)) - f2(v^(j+1))] / v_j``
    (eq 17), formed here from the state function, whose ``q`` goes through ``R'``; the columns are
    built from the relations' second derivatives instead (``modelgen.projection``)."""
    model = models[name]
    i = model.dof
    eps = np.finfo(float).eps
    rng = np.random.default_rng(5)
    for x in random_poses(model, rng, 3):
        v = rng.uniform(0.5, 2.0, i) * rng.choice([-1.0, 1.0], i)
        A22 = np_(model.exact_linearization(np.concatenate([x, v]))[0])[i:, i:]

        def f2(velocity):
            return np_(model.state_function(np.concatenate([x, velocity]))).ravel()[i:]

        for j in range(i):
            upper = f2(np.concatenate([np.zeros(j), v[j:]]))
            lower = f2(np.concatenate([np.zeros(j + 1), v[j + 1:]]))
            quotient = (upper - lower) / v[j]
            # The quotient's own rounding: eps of each f2's size, divided by v_j. The columns differ
            # from it by up to 7.1 times this on these states; the bound is 100 times.
            bound = 100 * eps * (np.max(np.abs(upper)) + np.max(np.abs(lower))) / abs(v[j])
            assert np.max(np.abs(A22[:, j] - quotient)) <= bound, (name, x, v, j)


@pytest.mark.parametrize("name", ROBOTS)
def test_state_form_and_input_map_give_forward_dynamics(name, gravity_models):
    model = gravity_models[name]
    rng = np.random.default_rng(5)
    for X in random_states(model, rng, 5):
        x, xd = X[:model.dof], X[model.dof:]
        tau = rng.standard_normal(model.n_drives)
        F = np_(model.gravity_force(x)).ravel() + np_(model.input_map(x)) @ tau     # eq 11
        Xdot = np_(model.state_function(X)).ravel() + np_(model.input_matrix(X)) @ F  # eq 12
        assert close(Xdot, np.concatenate([xd, np_(model.forward_dynamics(x, xd, tau)).ravel()]), RTOL_EXACT)


@pytest.mark.parametrize("name", ROBOTS)
def test_global_linearization_is_exact(name, gravity_models):
    model = gravity_models[name]
    rng = np.random.default_rng(6)
    for X in random_states(model, rng, 5):
        Mk = rng.standard_normal(model.n_drives) * 0.02
        Xg = np.concatenate([X, Mk])
        u_r = rng.standard_normal(model.n_drives)
        Ac, Bc, c = (np_(v) for v in model.global_linearization(Xg))
        Xg_dot = np_(model.global_dynamics(Xg, u_r)).ravel()
        assert close(Ac @ Xg + Bc @ u_r + c.ravel(), Xg_dot, RTOL_EXACT)
        # the mechanical rows equal the mechanical model driven by the joint torques of the drives
        drives = [model.description.arms[a].drive for a in model.description.driven]
        tau = np.array([d.gear_ratio * d.efficiency for d in drives]) * Mk
        x, xd = X[:model.dof], X[model.dof:]
        assert close(Xg_dot[model.dof:model.nx], np_(model.forward_dynamics(x, xd, tau)).ravel(), RTOL_EXACT)
        # electrical rows: L i' + R i = u_r with M_k = k_t i
        for k, d in enumerate(drives):
            i_dot = (u_r[k] - d.resistance * Mk[k] / d.torque_constant) / d.inductance
            assert Xg_dot[model.nx + k] == pytest.approx(d.torque_constant * i_dot, rel=RTOL_EXACT, abs=0.0)


@pytest.mark.parametrize("name", ROBOTS)
def test_horizontal_robot_has_no_affine_term(name, models):
    model = models[name]
    Xg = np.concatenate([model.home, 0.1 * np.ones(model.dof), np.zeros(model.n_drives)])
    assert np.all(np_(model.global_linearization(Xg)[2]) == 0.0)


@pytest.mark.parametrize("name", ROBOTS)
def test_free_motion_conserves_kinetic_energy(name, models):
    """Zero gravity and torque: 1 s of RK4 (the generated plant step) keeps T within ENERGY_RTOL."""
    model = models[name]
    rng = np.random.default_rng(7)
    x = model.home
    X = np.concatenate([x, 0.05 * rng.standard_normal(model.dof)])
    step = model.plant_step.expand()
    Ts = 1e-3
    tau = np.zeros(model.n_drives)
    E0 = float(model.energy(X)[0])
    energies = []
    for _ in range(1000):
        X = np_(step(X, tau, Ts)).ravel()
        energies.append(float(model.energy(X)[0]))
    model.check_pose(X[:model.dof])       # the run stays inside the workspace
    assert E0 > 0
    assert np.max(np.abs(np.array(energies) - E0)) / E0 < ENERGY_RTOL


@pytest.mark.parametrize("name", ROBOTS)
def test_power_balance_with_gravity_and_torques(name, gravity_models):
    """``dE/dt = tau . theta_driven'`` with ``E`` kinetic plus potential energy."""
    model = gravity_models[name]
    X_sym = ca.SX.sym("X", model.nx)
    kinetic, potential = model.energy(X_sym)
    grad = ca.Function("grad", [X_sym], [ca.gradient(kinetic + potential, X_sym)])
    rng = np.random.default_rng(8)
    driven = [2 * a for a in model.description.driven]
    for X in random_states(model, rng, 5):
        x, xd = X[:model.dof], X[model.dof:]
        tau = rng.standard_normal(model.n_drives)
        Xdot = np.concatenate([xd, np_(model.forward_dynamics(x, xd, tau)).ravel()])
        dE = float(np_(grad(X)).ravel() @ Xdot)
        theta_dot = (np_(model.null_space(x)) @ xd)[driven]
        power = float(tau @ theta_dot)
        assert dE == pytest.approx(power, rel=RTOL_EXACT, abs=0.0)


@pytest.mark.parametrize("name", ROBOTS)
def test_back_emf_is_speed_times_constant(name, models):
    model = models[name]
    X = np.concatenate([model.home, np.array([0.1, -0.2, 0.3][:model.dof]), np.zeros(model.n_drives)])
    theta_dot = (np_(model.null_space(model.home)) @ X[model.dof:model.nx])
    ue = np_(model.back_emf(X)).ravel()
    for k, a in enumerate(model.description.driven):
        d = model.description.arms[a].drive
        assert ue[k] == pytest.approx(d.speed_constant * d.gear_ratio * theta_dot[2 * a], rel=1e-13)


def test_drive_plant_step_matches_mechanical_plant_when_current_follows():
    """With the drives' plant fed the voltage that holds M_k constant, it tracks the torque plant."""
    model = build(load_description("fivebar"))
    x = model.home
    X = np.concatenate([x, [0.05, -0.02]])
    Mk = np.array([0.01, -0.005])
    Xg = np.concatenate([X, Mk])
    drives = [model.description.arms[a].drive for a in model.description.driven]
    tau = np.array([d.gear_ratio * d.efficiency for d in drives]) * Mk
    # voltage holding M_k: u_r = R/k_t M_k, v = u_r + back EMF at the current state
    v = np.array([d.resistance / d.torque_constant for d in drives]) * Mk + np_(model.back_emf(Xg)).ravel()
    Ts = 1e-5   # short, so that the back-EMF change within the step is negligible
    Xg1 = np_(model.plant_step_drives(Xg, v, Ts)).ravel()
    X1 = np_(model.plant_step(X, tau, Ts)).ravel()
    # the increments over the step agree up to the back-EMF change within it, which lets the motor
    # torque drift by O(k_e ratio dtheta' / R_a); measured 7.5e-7 of the increment
    assert close(Xg1[:model.nx] - X, X1 - X, 1e-5)


def hand_energy(desc, s, sd):
    """Kinetic and potential energy of every body, written out link by link in numpy.

    Independent of the symbolic derivation: centre-of-mass velocities from the link geometry of
    docs/robot-format.md, the rotor spinning at ``ratio * theta_p'``, gravity potential ``-m g . r``.
    """
    def e(angle):
        return np.array([np.cos(angle), np.sin(angle)])

    def perp(angle):
        return np.array([-np.sin(angle), np.cos(angle)])

    g = np.array(desc.gravity)
    kinetic = potential = 0.0
    for a, arm in enumerate(desc.arms):
        tp, td, wp, wd = s[2 * a], s[2 * a + 1], sd[2 * a], sd[2 * a + 1]
        P, D = arm.proximal, arm.distal
        base = np.array(arm.base)
        kinetic += 0.5 * (P.mass * P.com**2 + P.inertia) * wp**2
        if arm.drive is not None:
            kinetic += 0.5 * arm.drive.rotor_inertia * (arm.drive.gear_ratio * wp) ** 2
        v_d = P.length * wp * perp(tp) + D.com * wd * perp(td)
        kinetic += 0.5 * D.mass * v_d @ v_d + 0.5 * D.inertia * wd**2
        potential -= P.mass * g @ (base + P.com * e(tp))
        potential -= D.mass * g @ (base + P.length * e(tp) + D.com * e(td))
    n = 2 * len(desc.arms)
    pos, vel = s[n:n + 2], sd[n:n + 2]
    if desc.dof == 3:
        phi, w = s[n + 2], sd[n + 2]
        c, sn = np.cos(phi), np.sin(phi)
        r = np.array([[c, -sn], [sn, c]]) @ np.array(desc.platform.com)
        v = vel + w * np.array([-r[1], r[0]])
        kinetic += 0.5 * desc.platform.mass * v @ v + 0.5 * desc.platform.inertia * w**2
        potential -= desc.platform.mass * g @ (pos + r)
    else:
        kinetic += 0.5 * desc.platform.mass * vel @ vel
        potential -= desc.platform.mass * g @ pos
    return kinetic, potential


@pytest.mark.parametrize("name", ROBOTS)
def test_energy_equals_the_bodies_energies_written_by_hand(name, gravity_models):
    """Guards the mass matrix and gravity terms (body positions, reflected rotor inertia, platform)."""
    model = gravity_models[name]
    rng = np.random.default_rng(9)
    for X in random_states(model, rng, 6):
        x, xd = X[:model.dof], X[model.dof:]
        s = np_(model.inverse_kinematics(x)).ravel()
        sd = np_(model.null_space(x)) @ xd
        kinetic, potential = (float(v) for v in model.energy(X))
        T_ref, V_ref = hand_energy(model.description, s, sd)
        assert kinetic == pytest.approx(T_ref, rel=1e-13)
        assert potential == pytest.approx(V_ref, rel=1e-13, abs=1e-15)
        # and the physical mass matrix gives the same kinetic energy
        M = np_(model.mass_matrix(s))
        assert 0.5 * sd @ M @ sd == pytest.approx(T_ref, rel=1e-13)


def test_a_closed_chain_singularity_is_refused():
    """Five-bar with both distal links in line: the drives cannot push along them."""
    model = build(load_description("fivebar"))
    desc = model.description
    # the pose where the two distal links are collinear: bisection on the sign of the sine of the
    # angle between them, along a vertical line below home
    s_home = np_(model.inverse_kinematics(model.home)).ravel()

    def cross_distal(x):
        s = np_(model.inverse_kinematics(x)).ravel()
        return np.sin(s[3] - s[1])

    # walk down from home along the y axis until the distal links cross
    ys = np.linspace(model.home[1], 0.06, 400)
    signs = [np.sign(cross_distal(np.array([0.02, y]))) for y in ys]
    k = next(i for i in range(1, len(ys)) if signs[i] != signs[i - 1])
    lo, hi = ys[k - 1], ys[k]
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if np.sign(cross_distal(np.array([0.02, mid]))) == signs[0]:
            lo = mid
        else:
            hi = mid
    x_sing = np.array([0.02, 0.5 * (lo + hi)])
    assert abs(cross_distal(x_sing)) < 1e-9 and np.sign(np.sin(s_home[3] - s_home[1])) == signs[0]
    with pytest.raises(PoseError, match="singular configuration of the closed chain"):
        model.check_pose(x_sing)
    from click.testing import CliRunner

    import cli

    result = CliRunner().invoke(cli.main, ["inspect", "fivebar", "--at", f"{float(x_sing[0])!r},{float(x_sing[1])!r}"])
    assert result.exit_code == 2 and "singular configuration" in result.output
    # a robot file whose home is that pose is refused naming workspace.home
    text = desc.source.replace("home = [0.0, 0.30]", f"home = [{float(x_sing[0])!r}, {float(x_sing[1])!r}]")
    assert text != desc.source
    with pytest.raises(RobotFileError, match="workspace.home.*singular configuration"):
        build(parse_description(text, "singular.toml"))


def test_links_off_their_lines_equal_the_dae():
    """``com_offset`` (a link's centre of mass beside its line) in a file written here, against the DAE.

    The reference places each centre of mass from the link's numbers itself; the file goes through the
    writer and the loader, so the key's round trip is covered too.
    """
    import dataclasses

    from modelgen.robot_writer import robot_file_text

    desc = dataclasses.replace(load_description("fivebar"), gravity=(0.0, -9.81))
    arms = [dataclasses.replace(arm, proximal=dataclasses.replace(arm.proximal, com_offset=0.02 * (a + 1)),
                                distal=dataclasses.replace(arm.distal, com_offset=-0.015 * (a + 1)))
            for a, arm in enumerate(desc.arms)]
    back = parse_description(robot_file_text(dataclasses.replace(desc, arms=tuple(arms))))
    assert [(a.proximal.com_offset, a.distal.com_offset) for a in back.arms] == [(0.02, -0.015), (0.04, -0.03)]
    model = build(back)
    ref = ReferenceRobot(back)
    plain = build(desc)
    rng = np.random.default_rng(4)
    for X in random_states(model, rng, 6):
        x, xd = X[:model.dof], X[model.dof:]
        tau = rng.standard_normal(model.n_drives)
        sdd = ref.dae_acceleration(ref.s(x), ref.ik_jacobian(x) @ xd, tau)
        xdd = np_(model.forward_dynamics(x, xd, tau)).ravel()
        assert close(xdd, sdd[-model.dof:], RTOL_DAE), np.max(np.abs(xdd - sdd[-model.dof:]))
        # the offsets matter here: the links on their lines move otherwise
        assert not close(np_(plain.forward_dynamics(x, xd, tau)).ravel(), sdd[-model.dof:], 1e3 * RTOL_DAE)
