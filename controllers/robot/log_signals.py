"""What a log may hold instead of the pose and the currents: driven joints' angles and terminal voltages.

Identification (:mod:`controllers.robot.identification`) fits ``Y_b(x, x', x'') theta_b = R^T T tau``.
It needs the platform pose ``x`` and the driven joints' torques ``tau``. A robot without a pose sensor
logs its encoders, and a drive without a current sensor logs the voltage it applied; both are turned
into what the regression needs with the robot file's geometry and drive data:

* **The pose from the driven joints' angles** (:func:`pose_from_joints`): the driven angles are
  ``theta_a(x)``, the driven rows of the closed-form inverse kinematics, with Jacobian
  ``d theta_a / dx = (R^T T)^T`` (the input map's transpose: ``R`` maps ``x'`` to the physical speeds,
  ``T`` selects the driven ones). Gauss-Newton, ``x <- x + (J^T J)^-1 J^T (theta_meas - theta_a(x))``,
  from the robot's home pose for every sample at once; with redundant actuation (more driven joints
  than pose coordinates) it is the least-squares pose, which averages the encoders' noise. It stops
  when the largest step is below :data:`POSE_STEP_TOL`, and refuses after :data:`POSE_ITERATIONS`,
  or when the angles of the pose found miss the measured ones by more than
  :data:`POSE_RESIDUAL_TOL` (angles of arms that cannot meet at one pose). Every sample starts
  from the home pose: a robot whose motion leaves home's assembly mode needs its pose logged.
* **The currents from the terminal voltages** (:func:`current_from_voltage`): the armature
  ``L i' + R_a i = v - k_e ratio w`` (``w`` the driven joint's speed) with ``v`` held over each
  sample interval. Its electrical time constant ``L / R_a`` is far below the sample time on the
  shipped drives (0.10 ms against 1 ms), so the current at ``t_k`` has settled to the voltage
  applied over ``[t_{k-1}, t_k)``: ``i_k = (v_{k-1} - e_k + (L / R_a) e_k') / R_a`` with the back-EMF
  ``e = k_e ratio w``, plus a remainder ``exp(-Ts R_a / L)`` of the previous step's (4.5e-5 here),
  which is neglected. The filtered current is the filtered right-hand side, with ``w`` and ``w'``
  from the filtered pose. The drive file's ``R_a``, ``L`` and ``k_e`` enter the torques: their
  errors (the winding's temperature) are the user's to state.
"""

from __future__ import annotations

import numpy as np

from modelgen.errors import GpcgenError

__all__ = ["SignalError", "POSE_ITERATIONS", "POSE_STEP_TOL", "POSE_RESIDUAL_TOL", "pose_from_joints",
           "current_from_voltage"]

#: Gauss-Newton iterations before :func:`pose_from_joints` gives up.
POSE_ITERATIONS = 30
#: The pose is converged when its largest step is below this (m, rad): far below any pose sensor's noise.
POSE_STEP_TOL = 1e-12
#: A pose whose driven angles miss the measured ones by more than this (rad) is refused: ten times
#: an encoder's noise in the shipped scenarios (0.1 mrad), far above what redundant arms' noise leaves.
POSE_RESIDUAL_TOL = 1e-3


class SignalError(GpcgenError, ValueError):
    """Joint angles that no pose explains (the message names the sample)."""


def _driven_angles(model, x) -> np.ndarray:
    """``theta_a`` (n, m) at poses ``x`` (n, i)."""
    k = x.shape[0]
    idx = list(model.description.driven_joint_indices)
    s = np.asarray(model.inverse_kinematics.map(k)(x.T)).T              # (n, physical coordinates)
    return s[:, idx]


def pose_from_joints(model, joints, start=None) -> np.ndarray:
    """The poses whose driven joints' angles are ``joints``, by Gauss-Newton (module docstring).

    Parameters
    ----------
    model : modelgen.model.RobotModel
    joints : numpy.ndarray
        (n, m) rad: the driven joints' angles, in driven-arm order.
    start : numpy.ndarray, optional
        (i,) the first guess for every sample (default: the robot's home pose).

    Returns
    -------
    numpy.ndarray
        (n, i) m and rad.

    Raises
    ------
    SignalError
        A sample whose iteration does not converge (unreachable angles, a singular pose).
    """
    q = np.asarray(joints, dtype=float)
    n, i = q.shape[0], model.dof
    x = np.tile(model.home if start is None else np.asarray(start, dtype=float), (n, 1))
    active = np.ones(n, dtype=bool)
    for _ in range(POSE_ITERATIONS):
        idx = np.nonzero(active)[0]
        if idx.size == 0:
            break
        xa = x[idx]
        r = q[idx] - _driven_angles(model, xa)
        r = (r + np.pi) % (2 * np.pi) - np.pi                            # the same angle on any branch
        J = np.asarray(model.input_map.map(idx.size)(xa.T)).reshape(i, idx.size, -1).transpose(1, 2, 0)
        lost = ~(np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(J), axis=(1, 2)))
        if np.any(lost):
            bad = int(idx[np.nonzero(lost)[0][0]])
            raise SignalError(f"joint angles of sample {bad}: no pose gives them (the iteration left the workspace)")
        step = np.einsum("kij,kj->ki", np.linalg.pinv(J), r)
        x[idx] = xa + step
        active[idx] = np.max(np.abs(step), axis=1) >= POSE_STEP_TOL
    if np.any(active):
        bad = int(np.nonzero(active)[0][0])
        raise SignalError(f"joint angles of sample {bad}: the pose did not converge in {POSE_ITERATIONS} "
                          f"Gauss-Newton steps (unreachable angles or a singular pose)")
    miss = np.max(np.abs((q - _driven_angles(model, x) + np.pi) % (2 * np.pi) - np.pi), axis=1)
    if np.any(miss > POSE_RESIDUAL_TOL):
        bad = int(np.argmax(miss > POSE_RESIDUAL_TOL))
        raise SignalError(f"joint angles of sample {bad}: the nearest pose misses them by {miss[bad]:.3g} rad "
                          f"(more than {POSE_RESIDUAL_TOL:g}): the arms cannot meet at one pose")
    return x


def current_from_voltage(model, voltage_f, w, wd) -> np.ndarray:
    """The filtered currents from the filtered voltages applied over the previous intervals (module docstring).

    Parameters
    ----------
    model : modelgen.model.RobotModel
    voltage_f : numpy.ndarray
        (n, m) V: the filtered terminal voltages, each sample's the one applied over the interval
        that ends at it.
    w, wd : numpy.ndarray
        (n, m): the driven joints' filtered speeds (rad/s) and their rates (rad/s^2).

    Returns
    -------
    numpy.ndarray
        (n, m) A.
    """
    from modelgen.drives import drive_parameters

    dp = drive_parameters(model.description)
    Ra = np.array([j.drive.resistance for j in model.description.driven_joints])
    tau_e = 1.0 / np.diag(np.asarray(dp.pole))                  # L / R_a
    ke = np.diag(np.asarray(dp.back_emf))                       # k_e ratio
    return (np.asarray(voltage_f, dtype=float) - ke * (np.asarray(w) - tau_e * np.asarray(wd))) / Ra
