"""DC drives and the global robot + drive model (paper 001, eqs 22-25; docs/conventions.md section 5).

Per driven joint, armature ``L i' + R_a i + k_e w_m = v``, motor torque ``M_k = k_t i``, joint torque
``tau = ratio * eta * M_k``, motor speed ``w_m = ratio * theta'``. With the back-EMF compensated input
``u_r = v - k_e w_m`` (eq 25) the drive is first order (eq 24):

``M_k' = -(R_a / L) M_k + (k_t / L) u_r``.

The rotor's own inertia is already in the mechanical model (reflected through the gear), so the
drive adds only this electrical state. The global model has state ``Xg = [x; x'; M_k]`` and input
``u_r``; with the mechanical exact linearisation it is exactly

``Xg' = Ac Xg + Bc u_r + c``,  ``Ac = [[0, I, 0], [0, A22, Mr^-1 R^T T N], [0, 0, -R_a/L]]``,
``Bc = [0; 0; k_t/L]``,  ``c = [0; Mr^-1 R^T g_r; 0]``,  ``N = diag(ratio * eta)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from modelgen.description import RobotDescription
from modelgen.kinematics import column


@dataclass(frozen=True)
class DriveParameters:
    """Per-drive constants as diagonal matrices (m x m) in driven-arm order.

    Attributes
    ----------
    pole : casadi.DM
        ``R_a / L`` (1/s).
    gain : casadi.DM
        ``k_t / L`` (Nm / (V s)).
    torque_ratio : casadi.DM
        ``N = ratio * eta``: joint torque per motor torque.
    back_emf : casadi.DM
        ``k_e * ratio`` (V s / rad): back-EMF per joint speed.
    """

    pole: ca.DM
    gain: ca.DM
    torque_ratio: ca.DM
    back_emf: ca.DM


def drive_parameters(desc: RobotDescription) -> DriveParameters:
    """Collect the datasheet values of the driven arms' drives (docs/robot-format.md section 2)."""
    drives = [j.drive for j in desc.driven_joints]
    return DriveParameters(
        pole=ca.diag(column([d.resistance / d.inductance for d in drives])),
        gain=ca.diag(column([d.torque_constant / d.inductance for d in drives])),
        torque_ratio=ca.diag(column([d.gear_ratio * d.efficiency for d in drives])),
        back_emf=ca.diag(column([d.speed_constant * d.gear_ratio for d in drives])),
    )
