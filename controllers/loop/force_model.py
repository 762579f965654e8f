"""The global robot model with the offset-free disturbance as a generalised-force state.

The robot's incremental GPC is made offset-free by a random walk that the Kalman filter estimates;
by default (:func:`controllers.robot.noise.robot_process_noise`) that walk lives on the input part
``u(k-1)`` of the augmented state, as the voltage that would produce a generalised force: the
estimate's input part is then ``u_r(k-1) + d``, not the voltage the drives get. The alternative
here keeps the disturbance where the model error acts, as a generalised force ``f`` (N, N, Nm) on
the acceleration equations, and the input part exact:

    X_f = [x; x'; M_k; f],   x'' = M_r^-1 (q + F_g + R^T T N M_k + f),   f' = 0

(paper 001, eqs 22-25 with ``f`` added; ``f`` enters through ``M_r^-1``, the model's
``input_matrix``). The state-dependent form stays exact: ``A_c`` gains the column block
``[0; M_r^-1(x); 0; 0]`` on ``f``, linear in ``f`` at a fixed pose. The back-EMF is that of
``X_f[:2i+m]``. The Kalman design puts the random walk on ``f`` (:func:`force_state_noise`) and
none on ``u(k-1)``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.loop.model import LoopError, ModelSpec, generate_functions

__all__ = ["force_disturbance_model", "force_state_noise"]


def force_disturbance_model(robot, out_dir: Path) -> ModelSpec:
    """The global model of ``robot`` with ``i`` generalised-force states, generated as C into ``out_dir``.

    Parameters
    ----------
    robot : modelgen.model.RobotModel
    out_dir : Path
        Where ``<prefix>_force.c`` and its header are written.

    Returns
    -------
    ModelSpec
        ``nx = 3 i + m`` (``[x; x'; M_k; f]``), ``nu = m`` (the compensated voltages), ``ny = i``,
        ``np = i``, affine, with the linearisation and the back-EMF as output offset.
    """
    import casadi as ca

    fn = robot.functions
    i, m = robot.dof, robot.n_drives
    ng = 2 * i + m
    Xf = ca.SX.sym("Xf", ng + i)
    Ac, Bc, c = fn["global_linearization"](Xf[:ng])
    Minv = fn["input_matrix"](Xf[: 2 * i])[i:, :]            # M_r^-1 (i x i)
    E = ca.vertcat(ca.SX.zeros(i, i), Minv, ca.SX.zeros(m, i))
    Af = ca.vertcat(ca.horzcat(Ac, E), ca.SX.zeros(i, ng + i))
    Bf = ca.vertcat(Bc, ca.SX.zeros(i, m))
    cf = ca.vertcat(c, ca.SX.zeros(i, 1))
    prefix = f"{robot.prefix}_force"
    lin = ca.Function(f"{prefix}_linearization", [Xf], [Af, Bf, cf], ["Xf"], ["Ac", "Bc", "c"])
    emf = ca.Function(f"{prefix}_back_emf", [Xf], [fn["back_emf"](Xf[:ng])], ["Xf"], ["ue"])
    source = generate_functions([lin, emf], prefix, Path(out_dir))
    C = np.hstack([np.eye(i), np.zeros((i, i + m + i))])
    return ModelSpec(name=f"{robot.name}-global-force", time="continuous", nx=ng + i, nu=m, ny=i, nf=m, np=i,
                     affine=True, C=C, linearization=lin, output_offset=emf, sources=(source,))


def force_state_noise(robot, position_std: float, velocity_std: float, force_std) -> tuple[np.ndarray, np.ndarray]:
    """``G`` and ``Sq`` of the incremental GPC on :func:`force_disturbance_model`'s state.

    Parameters
    ----------
    robot : modelgen.model.RobotModel
    position_std, velocity_std : float
        Std of the noise on each pose coordinate (m, rad) and each velocity (m/s, rad/s).
    force_std : float or array_like (i,)
        Std of the random walk on the generalised-force states (N, N, Nm per sample).

    Returns
    -------
    G : ndarray (3i + 2m, 3i)
        Columns: pose, velocity, force; none on the drive torques and on ``u(k-1)``.
    Sq : ndarray (3i, 3i)
        ``diag`` of the standard deviations in the same order.
    """
    i, m = robot.dof, robot.n_drives
    nxp = 3 * i + 2 * m
    eye = np.eye(nxp)
    G = np.hstack([eye[:, : 2 * i], eye[:, 2 * i + m: 3 * i + m]])
    sq = np.concatenate([np.full(i, float(position_std)), np.full(i, float(velocity_std)),
                         np.broadcast_to(np.asarray(force_std, dtype=float), (i,))])
    if not np.all(np.isfinite(sq)) or np.any(sq < 0):
        raise LoopError(f"noise: expected finite standard deviations >= 0, got {sq.tolist()}")
    return G, np.diag(sq)
