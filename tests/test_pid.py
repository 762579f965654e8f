"""Decentralised PID: the discrete law against a transfer-function reference, anti-windup, tuning."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import modelgen
from controllers.robot.pid import DecentralisedPID, PIDError, PIDGains, joint_inertia, tune_drive_pid

RTOL = 1e-12
ATOL = 1e-12


@pytest.fixture(scope="module")
def robot():
    return modelgen.load("platform-4rrr")


def test_unsaturated_law_matches_the_transfer_function():
    rng = np.random.default_rng(3)
    m, Ts, n = 3, 1e-3, 400
    Kp, Ki, Kd, Tf = rng.uniform(1, 5, m), rng.uniform(10, 50, m), rng.uniform(0.01, 0.1, m), rng.uniform(1e-3, 1e-2, m)
    pid = DecentralisedPID(PIDGains.make(m, Kp=Kp, Ki=Ki, Kd=Kd, Tf=Tf, limit=1e9), Ts)
    e = rng.standard_normal((n, m))
    e[0] = 0.0                      # lfilter starts from e(-1) = 0; the PID's first difference is zero
    ref = np.zeros((n, m))
    u = np.array([pid.step(e[k], np.zeros(m)) for k in range(n)])
    for j in range(m):
        # C(z) = Kp + Ki Ts / (1 - z^-1) + Kd (1 - z^-1) / ((Tf + Ts) - Tf z^-1)
        ref[:, j] = (Kp[j] * e[:, j] + lfilter([Ki[j] * Ts], [1.0, -1.0], e[:, j])
                     + lfilter([Kd[j], -Kd[j]], [Tf[j] + Ts, -Tf[j]], e[:, j]))
    np.testing.assert_allclose(u, ref, rtol=RTOL * 1e3, atol=ATOL * 1e3)


def test_anti_windup_freezes_the_integrator_and_recovers_at_once():
    Ts = 1e-3
    pid = DecentralisedPID(PIDGains.make(1, Kp=0.1, Ki=100.0, Kd=0.0, Tf=1e-3, limit=2.0), Ts)
    for _ in range(500):
        v = pid.step([10.0], [0.0])
    assert 2.0 - 1.0 <= v[0] <= 2.0
    # the integrator stops within one increment (Ki Ts e = 1 V) of the limit: P = 1 V, I <= 2 V
    assert 1.0 <= pid.integral[0] <= 2.0 + 1e-12
    # when the error reverses, the output leaves the limit at the next sample
    v = pid.step([-0.5], [0.0])
    assert -2.0 < v[0] < 2.0
    # without anti-windup the integral would be 500 * Ki * Ts * 10 = 500: recovery would take seconds


def test_tuning_rule_places_a_triple_pole(robot):
    """The closed loop of each joint, written from physics, has its three poles at ``-w0``.

    Per joint, with the inertia ``J`` the rule assumes and the armature's inductance neglected:
    ``J theta'' = ratio eta k_t i``, ``R_a i = v - k_e ratio theta'`` and the continuous PID
    ``v = Kp e + Ki int(e) + Kd e'`` on ``e = -theta``; the state ``[int(e), theta, theta']``.
    """
    w0 = 50.0
    g = tune_drive_pid(robot, w0)
    J = joint_inertia(robot, robot.home)
    for j, arm in enumerate(robot.description.driven):
        d = robot.description.arms[arm].drive
        torque_per_volt = d.gear_ratio * d.efficiency * d.torque_constant / d.resistance
        emf = d.speed_constant * d.gear_ratio
        # theta'' = torque_per_volt / J (v - emf theta'), v = -Kp theta + Ki z - Kd theta', z' = e = -theta
        a = torque_per_volt / J[j]
        Acl = np.array([[0.0, -1.0, 0.0],
                        [0.0, 0.0, 1.0],
                        [a * g.Ki[j], -a * g.Kp[j], -a * (g.Kd[j] + emf)]])
        poles = np.linalg.eigvals(Acl)
        # a triple eigenvalue moves by (eps |Acl|)^(1/3) |Acl|^(2/3) under rounding: ~1e-4 w0 here
        # (measured 1.2e-5 w0); the characteristic polynomial is well conditioned (measured 4e-15)
        np.testing.assert_allclose(poles, -w0, atol=1e-3 * w0)
        np.testing.assert_allclose(np.poly(Acl), [1.0, 3 * w0, 3 * w0**2, w0**3], rtol=1e-13)
    np.testing.assert_allclose(g.Tf, g.Kd / g.Kp / 10.0, rtol=RTOL)
    np.testing.assert_array_equal(g.limit, 24.0)


def test_joint_inertia_is_the_kinetic_energy_of_consistent_joint_velocities(robot):
    rng = np.random.default_rng(5)
    x = robot.home + rng.uniform(-0.03, 0.03, 3)
    s = np.array(robot.inverse_kinematics(x)).ravel()
    M = np.array(robot.mass_matrix(s))
    R = np.array(robot.null_space(x))
    Jtheta = R[[0, 2, 4, 6], :]
    diag = joint_inertia(robot, x)
    # element by element: the full kinetic-energy matrix of theta' is P^T Mr P with P any left inverse
    # on the range of Jtheta; lstsq gives xd from theta' = Jtheta xd
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1.0
        # project e onto the consistent velocities, then scale so that the j-th entry stays 1 if possible
        xd = np.linalg.lstsq(Jtheta, e, rcond=None)[0]
        th = Jtheta @ xd
        ke = 0.5 * xd @ (R.T @ M @ R) @ xd
        # diag entry j is the energy of the projection of e_j, per unit |e_j|^2
        assert abs(2 * ke - diag[j]) <= 1e-12 + 1e-10 * diag[j]
        assert np.linalg.norm(th) <= 1.0 + 1e-12


def test_low_pole_is_refused(robot):
    with pytest.raises(PIDError, match="w0"):
        tune_drive_pid(robot, 0.01)


@pytest.mark.parametrize("kw, name", [({"Kp": -1.0}, "Kp"), ({"Tf": 0.0}, "Tf"), ({"limit": [1.0, 2.0]}, "limit")])
def test_bad_gains_are_named(kw, name):
    args = dict(Kp=1.0, Ki=1.0, Kd=0.0, Tf=1e-3, limit=1.0)
    args.update(kw)
    with pytest.raises(PIDError, match=name):
        PIDGains.make(3, **args)


def test_bad_step_arguments_are_named():
    pid = DecentralisedPID(PIDGains.make(2, Kp=1.0, Ki=1.0, Kd=0.0, Tf=1e-3, limit=1.0), 1e-3)
    with pytest.raises(PIDError, match="theta_ref"):
        pid.step([1.0, 2.0, 3.0], [0.0, 0.0])
    with pytest.raises(PIDError, match="Ts"):
        DecentralisedPID(pid.gains, 0.0)
