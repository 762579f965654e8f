"""What an export is made of: one closed-loop run of a scenario, as the C harness would run it.

An :class:`ExportCase` is built by the scenario kind (``controllers.experiments.export_cases``,
registered in :mod:`controllers.experiments.registry`) from the same values its C backend hands
to the harness (:func:`controllers.engine.harness.harness_config`), so the exported example and
``gpcgen simulate --backend c`` run the same loop on the same data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.loop.model import LoopSettings, ModelSpec
from modelgen.errors import GpcgenError

__all__ = ["ExportError", "RobotColumns", "ExportCase", "choose"]


class ExportError(GpcgenError, ValueError):
    """A scenario, controller or output folder that cannot be exported (the message names it)."""


@dataclass(frozen=True)
class RobotColumns:
    """What a robot scenario's simulate log adds to the loop's signals, for the example to compute.

    ``gpcgen simulate --backend c`` of a robot GPC writes ``t, w_*, x_*, ymeas_*, u{j}_<unit>,
    tau{j}, i{j}, v{j}, antagonistic, error`` and, for a constrained GPC, ``cmd{j}_<unit>,
    ur{j}_<unit>, qp_iterations, qp_active, qp_capped``
    (:func:`controllers.experiments.robot_report.write_run_csv`); the example computes the same
    signals from the plant's state with these functions and constants.

    Attributes
    ----------
    drive_plant : bool
        The plant with DC drives (terminal voltages in, unit ``V``); else the mechanical plant
        with ideal drives (joint torques in, unit ``Nm``).
    input_map : casadi.Function
        The plant's ``x (i) -> R^T T (i x m)``, named for the example (not the loop's model's name).
    null_space : casadi.Function or None
        The plant's ``x (i) -> R (joints x i)``; the mechanical plant's static voltage needs the
        driven joints' velocities ``(R xd)[driven]``. None for the drive plant.
    driven : tuple of int
        The rows of ``R`` that are the driven joints, in drive order.
    gear, kt, ke_ratio, resistance : ndarray (m,)
        Per drive: ratio eta, torque constant, speed constant times ratio, armature resistance
        (:func:`controllers.experiments.robot_report.drive_arrays`).
    record : bool
        A constrained GPC: the solver's record columns follow.
    """

    drive_plant: bool
    input_map: object
    null_space: object
    driven: tuple
    gear: np.ndarray
    kt: np.ndarray
    ke_ratio: np.ndarray
    resistance: np.ndarray
    record: bool


@dataclass(frozen=True)
class ExportCase:
    """One controller of a scenario, ready to be written as a firmware folder.

    Attributes
    ----------
    scenario : str
        The scenario's name.
    file : str
        The scenario file (only its name goes into the folder).
    kind : str
        The scenario kind (``"lti"``, ``"robot"``).
    name : str
        The controller as the scenario's summary names it (an LTI run
        ``<controller>-<observer>-<case>``, a robot GPC ``gpc-<name>``).
    model : ModelSpec
        The loop's model: the generated functions the controller calls.
    settings : LoopSettings
        Horizons, weights, noise factors, ``Ts``, bounds, initial estimate.
    plant : casadi.Function
        The example's plant ``(X (npx), u (nu), Ts (1)) -> X_next (npx)``.
    entries : dict of str to ndarray
        The harness configuration of the run: ``samples``, ``w`` ((samples + N) x ny setpoints),
        ``preview``, ``plant_x0`` (npx x 1), ``plant_C`` (ny x npx), ``noise`` (samples x ny,
        optional), ``dist_input`` / ``dist_output`` (rows ``[k_start, value..]``, optional).
    about : str
        One line on what the run is.
    robot : RobotColumns or None
        A robot scenario's log columns (None: an LTI scenario, whose simulate log is the
        harness's ``t, w, y, u, du, xhat``).
    """

    scenario: str
    file: str
    kind: str
    name: str
    model: ModelSpec
    settings: LoopSettings
    plant: object
    entries: dict
    about: str
    robot: RobotColumns | None = None

    @property
    def samples(self) -> int:
        """Samples of the example's run."""
        return int(np.asarray(self.entries["samples"]).ravel()[0])

    @property
    def nxp(self) -> int:
        """Length of the estimated state (``nx + nu`` incremental, ``nx`` absolute)."""
        return self.model.nx + (self.model.nu if self.settings.incremental else 0)


def choose(file, names: list[str], controller: str | None, exportable: dict[str, str | None]) -> str:
    """The controller to export: ``controller``, or the only exportable one when it is None.

    Parameters
    ----------
    file : str
        The scenario file (for the messages).
    names : list of str
        The scenario's controllers as its summary names them, in order.
    controller : str or None
        ``--controller``.
    exportable : dict of str to (str or None)
        Per name, None when it can be exported, else why not.

    Raises
    ------
    ExportError
        ``controller`` is missing although there are several, unknown, or cannot be exported;
        the message lists the names that can.
    """
    ok = [n for n in names if exportable.get(n) is None]
    listed = ", ".join(ok) if ok else "none"
    if controller is None:
        if len(ok) == 1:
            return ok[0]
        if not ok:
            why = "; ".join(f"{n}: {r}" for n, r in exportable.items())
            raise ExportError(f"{file}: no controller of this scenario can be exported ({why})")
        raise ExportError(f"{file}: --controller is required: the scenario has {len(ok)} controllers to export: "
                          f"{listed}")
    if controller not in names:
        raise ExportError(f"{file}: --controller {controller!r}: no such controller; expected one of {listed}")
    reason = exportable.get(controller)
    if reason is not None:
        raise ExportError(f"{file}: --controller {controller!r}: cannot be exported ({reason}); expected one of "
                          f"{listed}")
    return controller
