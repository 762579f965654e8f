"""The robot's Kalman noise design (controllers.robot.noise) against an independent construction.

The random walk on the generalised force ``F_w`` must enter the input part of the state as the
input that produces ``F_w`` in steady state. The reference here does not use the datasheet
formula of the module: it takes the generated model's own matrices at the pose, the drive rows
and the acceleration rows of the global linearisation (``M_k' = A_MM M_k + B_M u``, ``x'' = ... +
A_vM M_k``) and the force input matrix of the mechanical model (``x'' = ... + Bc F``), so that a
constant input ``u`` settles at ``M_k = -A_MM^-1 B_M u`` and acts as the force
``F = Bc^-1 A_vM M_k``. The design's ``P`` must be the pseudo-inverse of that map.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.robot.noise import RobotNoiseError, force_to_input, robot_process_noise

ROBOTS = ("fivebar", "fivebar-redundant", "platform-4rrr")


def steady_force_map(model, kind, pose):
    """``F = Fmap u`` in steady state at rest at ``pose``, from the generated linearisations."""
    i, m = model.dof, model.n_drives
    X = np.concatenate([pose, np.zeros(i)])
    Ac_m, Bc_m = (np.array(a, dtype=float) for a in model.exact_linearization(X))
    force_to_accel = Bc_m[i:, :]                     # (i, i): x'' per unit generalised force
    if kind == "mechanical":
        RtT = np.array(model.input_map(pose), dtype=float)
        return RtT                                   # the joint torques act through R^T T (eq 10)
    Xg = np.concatenate([pose, np.zeros(i), np.zeros(m)])
    Ac, Bc, _ = (np.array(a, dtype=float) for a in model.global_linearization(Xg))
    A_MM, B_M = Ac[2 * i:, 2 * i:], Bc[2 * i:, :]
    A_vM = Ac[i:2 * i, 2 * i:]
    M_per_u = -np.linalg.solve(A_MM, B_M)             # steady drive torques per compensated volt
    return np.linalg.solve(force_to_accel, A_vM @ M_per_u)


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("kind", ["mechanical", "global"])
def test_force_walk_enters_as_the_input_that_produces_the_force(models, name, kind):
    model = models[name]
    pose = model.home
    Fmap = steady_force_map(model, kind, pose)
    P = force_to_input(model, kind, pose)
    ref = np.linalg.pinv(Fmap)
    # P is pinv of a product of well-scaled factors; the reference is built from other matrices
    # of the same model, so they agree to rounding amplified by the map's condition number
    tol = 1e3 * np.finfo(float).eps * np.linalg.cond(Fmap)
    assert np.max(np.abs(P - ref)) <= tol * np.max(np.abs(ref))
    np.testing.assert_allclose(Fmap @ P, np.eye(model.dof), atol=tol)  # the walk moves the force, all of it


def test_design_columns_and_standard_deviations(models):
    model = models["platform-4rrr"]
    i, m = model.dof, model.n_drives
    G, Sq = robot_process_noise(model, "global", model.home, 1e-6, 1e-3, [0.1, 0.1, 0.01], torque_std=0.5)
    nx = 2 * i + m
    assert G.shape == (nx + m, 2 * i + m + i) and Sq.shape == (2 * i + m + i,) * 2
    np.testing.assert_array_equal(G[: nx, : nx], np.eye(nx))          # pose, velocity, drive torque
    np.testing.assert_array_equal(G[nx:, nx:], force_to_input(model, "global", model.home))
    np.testing.assert_array_equal(np.diag(Sq), [1e-6] * i + [1e-3] * i + [0.5] * m + [0.1, 0.1, 0.01])
    G2, Sq2 = robot_process_noise(model, "mechanical", model.home, 1e-6, 1e-3, 0.1, incremental=False)
    np.testing.assert_array_equal(G2, np.eye(2 * i)) and np.testing.assert_array_equal(np.diag(Sq2), [1e-6] * i + [1e-3] * i)


def test_design_errors(models):
    model = models["fivebar"]
    with pytest.raises(RobotNoiseError, match="^kind:"):
        robot_process_noise(model, "hydraulic", model.home, 1e-6, 1e-3, 0.1)
    with pytest.raises(RobotNoiseError, match="^torque_std:"):
        robot_process_noise(model, "mechanical", model.home, 1e-6, 1e-3, 0.1, torque_std=1.0)
    with pytest.raises(RobotNoiseError, match="^noise:"):
        robot_process_noise(model, "mechanical", model.home, -1.0, 1e-3, 0.1)
