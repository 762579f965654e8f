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

__all__ = ["ExportError", "ExportCase", "choose"]


class ExportError(GpcgenError, ValueError):
    """A scenario, controller or output folder that cannot be exported (the message names it)."""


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
