"""The Kalman noise design of a robot's GPC: one formula for every robot run.

The estimated state of the incremental GPC is ``X_g = [X; u(k-1)]`` (paper 000, eq 5) with ``X``
the mechanical state ``[x; x']`` or the global state ``[x; x'; M_k]`` (paper 001, eqs 22-25). The
process noise enters through ``G`` with square-root covariance ``Sq = diag(std)``:

* position and velocity noise, std ``position_std`` on each pose coordinate and ``velocity_std``
  on each velocity, directly on those states;
* drive-torque noise on ``M_k`` (global model only), std ``torque_std``, when it is given; none
  otherwise (the electrical model is the datasheet's);
* the disturbance model that makes the loop offset-free: a random walk on the *generalised force*
  ``F_w`` (N, N, Nm; std ``force_std`` per coordinate), entering the input part of the state as
  the input that produces that force at the design pose ``x``. With ideal drives (mechanical
  model, input the joint torques ``tau``) that input is ``P F_w`` with ``P = pinv(R^T T)``, since
  ``F = R^T T tau`` (paper 001, eq 10). With the DC drives (global model, input the back-EMF
  compensated voltage ``u_r``) a constant ``u_r`` settles at ``i = u_r / R_a``,
  ``M_k = k_t i`` and ``tau = N eta M_k``, so ``F = R^T T diag(N eta k_t / R_a) u_r`` and
  ``P = pinv(R^T T diag(N eta k_t / R_a))``.

The random walk lives in force space because a robot with more drives than degrees of freedom
has input directions (internal forces) that move nothing: a random walk on every input would
not be detectable and its covariance would grow without bound. The force-space walk has rank
``i = ny``, detectable from the pose.

An earlier design of the project's test scenarios used ``pinv(R^T T diag(N eta))`` for the global
model, which maps a force to a *motor torque* and used it as a voltage: off by ``k_t / R_a`` per
drive (for the RE 25 of the shipped robots k_t / R_a = 0.0234 / 2.32, a voltage noise 99 times too
small); this module replaces it.
"""

from __future__ import annotations

import numpy as np

from modelgen.errors import GpcgenError

__all__ = ["RobotNoiseError", "force_to_input", "robot_process_noise"]


class RobotNoiseError(GpcgenError, ValueError):
    """A noise design argument that cannot be used (the message names it)."""


def _drives(model):
    return [joint.drive for joint in model.description.driven_joints]


def force_to_input(model, kind: str, pose) -> np.ndarray:
    """``P`` (m, i): the input of the model ``kind`` that produces the generalised force ``F`` at ``pose``.

    Parameters
    ----------
    model : modelgen.model.RobotModel
    kind : {"mechanical", "global"}
        Input the joint torques (Nm) or the compensated drive voltages (V).
    pose : array_like (i,)
        The design pose ``x`` (m, m[, rad]).

    Returns
    -------
    ndarray (m, i)
        ``pinv(R^T T)`` or ``pinv(R^T T diag(N eta k_t / R_a))`` (module docstring).
    """
    RtT = np.array(model.input_map(np.asarray(pose, dtype=float)), dtype=float)
    if kind == "mechanical":
        return np.linalg.pinv(RtT)
    if kind == "global":
        gain = np.array([d.gear_ratio * d.efficiency * d.torque_constant / d.resistance for d in _drives(model)])
        return np.linalg.pinv(RtT @ np.diag(gain))
    raise RobotNoiseError(f"kind: expected 'mechanical' or 'global', got {kind!r}")


def robot_process_noise(model, kind: str, pose, position_std: float, velocity_std: float, force_std,
                        incremental: bool = True, torque_std: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``G`` and ``Sq`` of the robot's GPC (module docstring).

    Parameters
    ----------
    model : modelgen.model.RobotModel
    kind : {"mechanical", "global"}
    pose : array_like (i,)
        Where ``P`` is evaluated (the start or home pose).
    position_std, velocity_std : float
        Std of the noise on each pose coordinate (m, rad) and each velocity (m/s, rad/s).
    force_std : float or array_like (i,)
        Std of the random walk on the generalised force (N, N, Nm), incremental algorithm only.
    incremental : bool
        Whether the state is augmented with ``u(k-1)``.
    torque_std : float, optional
        Std of the noise on each drive torque ``M_k`` (Nm, global model); no such column when None.

    Returns
    -------
    G : ndarray (nxp, nw)
        Columns: pose, velocity, [drive torque,] force (the last ``i`` only when incremental).
    Sq : ndarray (nw, nw)
        ``diag`` of the standard deviations in the same order.
    """
    i, m = model.dof, model.n_drives
    if kind not in ("mechanical", "global"):
        raise RobotNoiseError(f"kind: expected 'mechanical' or 'global', got {kind!r}")
    if torque_std is not None and kind != "global":
        raise RobotNoiseError("torque_std: the mechanical model has no drive-torque state")
    nx = 2 * i + (m if kind == "global" else 0)
    nxp = nx + (m if incremental else 0)
    cols = [np.eye(nxp)[:, : 2 * i]]
    std = [np.full(i, float(position_std)), np.full(i, float(velocity_std))]
    if torque_std is not None:
        cols.append(np.eye(nxp)[:, 2 * i: nx])
        std.append(np.full(m, float(torque_std)))
    if incremental:
        walk = np.zeros((nxp, i))
        walk[nx:, :] = force_to_input(model, kind, pose)
        cols.append(walk)
        std.append(np.broadcast_to(np.asarray(force_std, dtype=float), (i,)))
    sq = np.concatenate(std)
    if not np.all(np.isfinite(sq)) or np.any(sq < 0):
        raise RobotNoiseError(f"noise: expected finite standard deviations >= 0, got {sq.tolist()}")
    return np.hstack(cols), np.diag(sq)
