"""The pose from driven joints' angles and the currents from terminal voltages (controllers/robot/log_signals.py).

- The pose: the closed-form inverse kinematics of random reachable poses, back through the Gauss-Newton
  of :func:`pose_from_joints`, gives the poses to rounding; angles no pose gives are refused in one line.
- The current: the armature ``L i' + R_a i = v - k_e ratio w`` integrated by scipy's ``solve_ivp`` with
  a held voltage and a smooth joint speed, sampled, against :func:`current_from_voltage`.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import modelgen
from controllers.robot.log_signals import SignalError, current_from_voltage, pose_from_joints

from conftest import random_poses

# Poses of O(0.1) m through a Newton iteration that stops below 1e-12 m: measured up to 3e-16 m and
# 2.5e-15 rad off (a few eps of the coordinates); 1e-13 leaves two orders for other BLAS kernels.
POSE_ATOL = 1e-13


@pytest.mark.parametrize("name", ["fivebar", "platform-4rrr"])
def test_the_pose_from_the_driven_joints_inverts_the_inverse_kinematics(name):
    model = modelgen.load(name)
    poses = np.array(random_poses(model, np.random.default_rng(5), 40))
    idx = list(model.description.driven_joint_indices)
    joints = np.array([np.asarray(model.inverse_kinematics(x)).ravel()[idx] for x in poses])
    joints[::3] += 2 * np.pi                                  # an encoder counting another turn
    assert np.max(np.abs(pose_from_joints(model, joints) - poses)) <= POSE_ATOL


def test_angles_no_pose_gives_are_refused_in_one_line():
    # redundant arms that disagree: platform-4rrr's arm 1 turned 0.05 rad from where the others put it
    model = modelgen.load("platform-4rrr")
    idx = list(model.description.driven_joint_indices)
    joints = np.tile(np.asarray(model.inverse_kinematics(model.home)).ravel()[idx], (4, 1))
    joints[2, 0] += 0.05
    with pytest.raises(SignalError, match=r"^joint angles of sample 2: the nearest pose misses them by .* rad"):
        pose_from_joints(model, joints)
    model = modelgen.load("fivebar")
    x = model.home
    idx = list(model.description.driven_joint_indices)
    joints = np.tile(np.asarray(model.inverse_kinematics(x)).ravel()[idx], (5, 1))
    joints[3] += (1.5, -1.5)                                  # the arms apart beyond the distal links' reach
    with pytest.raises(SignalError, match=r"^joint angles of sample 3: ") as info:
        pose_from_joints(model, joints)
    assert "\n" not in str(info.value)


# The formula neglects exp(-Ts R_a / L) of the previous interval's transient (4.5e-5 of a voltage step
# over R_a) and the armature's second-order response to the speed's curvature, (L/R_a)^2 e''/R_a:
# measured 7.8e-5 A at the samples after a voltage step of up to 4 V, 1.4e-7 A elsewhere; the
# tolerances about six times those.
CURRENT_ATOL = 5e-4
SMOOTH_ATOL = 1e-6


def test_the_current_from_the_voltage_against_the_integrated_armature():
    model = modelgen.load("fivebar")
    drives = [j.drive for j in model.description.driven_joints]
    Ts, n = 1e-3, 400
    t = np.arange(n) * Ts
    rng = np.random.default_rng(2)
    v = np.repeat(rng.uniform(-2, 2, (n // 20, len(drives))), 20, axis=0)      # held over each interval
    f = np.array([1.3, 0.7])

    def speed(s):
        return np.stack([3 * np.sin(2 * np.pi * f * s_) for s_ in np.atleast_1d(s)])

    def accel(s):
        return np.stack([3 * 2 * np.pi * f * np.cos(2 * np.pi * f * s_) for s_ in np.atleast_1d(s)])

    Ra = np.array([d.resistance for d in drives])
    L = np.array([d.inductance for d in drives])
    ke = np.array([d.speed_constant * d.gear_ratio for d in drives])
    i = np.zeros((n, len(drives)))
    state = (v[0] - ke * speed(0.0)[0]) / Ra
    i[0] = state
    for k in range(n - 1):
        sol = solve_ivp(lambda s, y: (v[k] - ke * speed(s)[0] - Ra * y) / L, (t[k], t[k + 1]), state,
                        method="Radau", rtol=1e-11, atol=1e-13)
        state = sol.y[:, -1]
        i[k + 1] = state
    held = np.vstack([v[:1], v[:-1]])
    got = current_from_voltage(model, held, speed(t), accel(t))
    err = np.abs(got[1:] - i[1:])
    assert np.max(err) <= CURRENT_ATOL, np.max(err)
    steps = np.any(held[1:] != held[:-1], axis=1)               # row k + 1 follows a new voltage
    assert np.max(err[~steps]) <= SMOOTH_ATOL, np.max(err[~steps])
    # the formula's speed terms matter: without the back-EMF the currents are far off
    assert np.max(np.abs(held[1:] / Ra - i[1:])) > 100 * CURRENT_ATOL
