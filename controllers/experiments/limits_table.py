"""The ``[gpc.<name>.limits]`` table of a robot scenario: the drives' physical limits, as bounds of the GPC.

A user states which limits of the robot file's drives a controller respects, in the drives' own
quantities, and the margin it keeps below them::

    [gpc.<name>.limits]
    current = "max_current"     # armature current, A: the name, or numbers (one, or one per drive)
    voltage = "max_voltage"     # terminal voltage, V (global model only)
    margin = 0.01               # the controller's bounds are the limits times (1 - margin); default 0
    voltage_horizon = true      # the voltage over the horizon too (soft rows); false: first step only

What each becomes (:func:`resolve_limits`; docs/scenarios.md has the reasoning):

* **current, global model.** The armature equation ``L di/dt = v - R_a i - k_e N theta'`` with the
  back-EMF compensated input ``v = u_r + k_e N theta'_est`` settles within a sample to
  ``i = u_r / R_a`` when the electrical time constant ``L / R_a`` is short against ``Ts``: after
  one sample the transient has ``exp(-Ts R_a / L)`` of its start left. When that share is at most
  :data:`SETTLED` for every drive, the current of a sample is the sample's input over ``R_a``
  (up to the back-EMF compensation's error), and within a sample it moves monotonically from the
  last current to that value, so the hard bound ``|u_r| <= R_a I_max (1 - margin)`` on every
  step keeps the current. It is always feasible (``u_r = 0`` lowers the current). Otherwise the
  currents are soft-bounded as states of the model (``z = M_k / k_t``).
* **current, mechanical model** (ideal drives, joint torques in): ``|tau| <= ratio eta k_t I_max
  (1 - margin)``, the torque at the current limit.
* **voltage, global model.** The terminal voltage ``v = u_r + v0`` with ``v0`` the back-EMF
  compensation the loop adds: ``|u_r + v0| <= V_max (1 - margin)``, a hard bound at the first step
  (``gpcgen_settings.u_out_min``, ``v0`` of the estimate known) and soft rows over the horizon,
  ``u_r(k+j-1) + Cv X(k+j)`` with ``Cv`` the back-EMF's map from the predicted velocity at the
  estimate's pose (:func:`voltage_rows`, ``gpcgen_settings.z_output_offset``). The mechanical model
  has no voltage.

:func:`resolve_limits` returns the bounds and one sentence per limit saying which form was taken
and why, with the numbers; the run's summary carries them.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.experiments.limits_report import per_drive

__all__ = ["LIMIT_KEYS", "SETTLED", "current_selector", "drive_limits", "read_limits", "resolve_limits", "voltage_rows"]

#: The keys of a limits table.
LIMIT_KEYS = ("current", "voltage", "margin", "voltage_horizon")
#: A drive's current is a function of its sample's input when the transient of one sample has at
#: most this share of its start left, ``exp(-Ts R_a / L) <= SETTLED`` (``Ts >= 6.9 L / R_a``).
SETTLED = 1e-3
#: The margin a table may ask for: below half the limit the bound is no longer the limit's.
MAX_MARGIN = 0.5


def drive_limits(model) -> dict:
    """The names a constraints entry may take, per drive of ``model`` (NaN where the file has none).

    ``max_voltage`` (V), ``max_current`` (A), ``max_torque = ratio eta k_t max_current`` (Nm, the
    joint torque at the current limit), and their negatives ``-max_...``.
    """
    from controllers.experiments.robot_report import drive_arrays

    d = drive_arrays(model)
    pos = {"max_voltage": d["vmax"], "max_current": d["imax"], "max_torque": d["N"] * d["kt"] * d["imax"]}
    return {**pos, **{f"-{k}": -v for k, v in pos.items()}}


def current_selector(model) -> np.ndarray:
    """``Cz`` (m, 2i + m) of the global model's state ``[x; x'; M_k]``: the drive currents ``M_k / k_t``."""
    from controllers.experiments.robot_report import drive_arrays

    i, m = model.dof, model.n_drives
    Cz = np.zeros((m, 2 * i + m))
    Cz[:, 2 * i:] = np.diag(1.0 / drive_arrays(model)["kt"])
    return Cz


def read_limits(t, model: str) -> dict:
    """The entries of ``[gpc.<name>.limits]`` as read (names or numbers, not yet per drive).

    Parameters
    ----------
    t : modelgen.tomltable.TomlTable
        The limits table; unknown keys are errors.
    model : {"mechanical", "global"}
        The GPC's model.

    Returns
    -------
    dict
        ``current``, ``voltage`` (None, a number, a name or a tuple of them) and ``margin`` (float).
    """
    from controllers.experiments.constraints_table import read_entries

    out = {"current": read_entries(t, "current", None, ("max_current",)),
           "voltage": read_entries(t, "voltage", None, ("max_voltage",))}
    for key in ("current", "voltage"):
        for x in np.atleast_1d(np.array(out[key], dtype=object)):
            if x is not None and not isinstance(x, str) and not (math.isfinite(x) and x > 0):
                raise t.error(key, f"expected {'max_' + key!r} or positive finite numbers, got {x!r}")
    if out["voltage"] is not None and model != "global":
        raise t.error("voltage", f"expected no voltage for the {model} model: its inputs are joint torques "
                                 "(ideal drives), it has no terminal voltage")
    if out["current"] is None and out["voltage"] is None:
        raise t.error("", "expected current or voltage (the limits the controller respects)")
    margin = t.number("margin", default=0.0, nonnegative=True)
    if margin >= MAX_MARGIN:
        raise t.error("margin", f"expected a share of the limit below {MAX_MARGIN}, got {margin:g}")
    out["margin"] = margin
    out["voltage_horizon"] = t.boolean("voltage_horizon", default=True)
    if t.has("voltage_horizon") and out["voltage"] is None:
        raise t.error("voltage_horizon", "expected a voltage limit with it (it says how the voltage is bounded)")
    t.done()
    return out


def resolve_limits(file: str, prefix: str, limits: dict, kind: str, model, Ts: float,
                   error) -> tuple[dict, list, dict]:
    """The bounds of a limits table on the controllers' robot ``model`` and the sentences saying how.

    Parameters
    ----------
    file, prefix : str
        The scenario file and ``gpc.<name>.limits.`` (for errors).
    limits : dict
        As :func:`read_limits` gives it.
    kind : {"mechanical", "global"}
    model : modelgen.model.RobotModel
    Ts : float
        Sampling period (s).
    error : type
        The scenario kind's error class ``error(file, key, reason)``.

    Returns
    -------
    bounds : dict
        Keyword arguments of :class:`~controllers.experiments.constraints_table.Constraints`
        (``u_min``, ``u_max``, ``u_out_min``, ``u_out_max``, ``Cz``, ``z_min``, ``z_max``), each
        (m,) or (m, nx) or absent.
    notes : list of str
        One sentence per limit.
    stated : dict
        The limits as the table states them, before the margin: ``current`` (A) and ``voltage``
        (V), each (m,) or None (what the plant is judged against).
    """
    from controllers.experiments.constraints_table import resolve
    from controllers.experiments.robot_report import drive_arrays

    m = model.n_drives
    keep = 1.0 - limits["margin"]
    values = drive_limits(model)
    d = drive_arrays(model)
    bounds: dict = {}
    notes: list = []
    stated: dict = {"current": None, "voltage": None}
    pct = f"{100 * limits['margin']:g} %"
    if limits["current"] is not None:
        stated["current"] = resolve(file, prefix + "current", limits["current"], m, values, error)
        imax = stated["current"] * keep
        if kind == "mechanical":
            t_max = d["N"] * d["kt"] * imax
            bounds.update(u_min=-t_max, u_max=t_max)
            notes.append(f"current: hard bounds on the joint torques at ratio eta k_t I_max (1 - {pct}) = "
                         f"{per_drive(t_max)} Nm (ideal drives: the torque is the current's)")
        else:
            tau_e = d["L"] / d["R"]
            left = np.exp(-Ts / tau_e)
            if np.all(left <= SETTLED):
                u_max = d["R"] * imax
                bounds.update(u_min=-u_max, u_max=u_max)
                notes.append(f"current: hard bounds |u_r| <= R_a I_max (1 - {pct}) = {per_drive(u_max)} V, since the "
                             f"electrical time constants L / R_a = {per_drive(1e3 * tau_e)} ms leave at most "
                             f"{np.max(left):.2g} of a transient after one sample of {1e3 * Ts:g} ms (at most "
                             f"{SETTLED:g}): the current of a sample is its input over R_a")
            else:
                bounds.update(Cz=current_selector(model), z_min=-imax, z_max=imax, z_applied=True)
                notes.append(f"current: soft bounds on the model's drive currents at I_max (1 - {pct}) = "
                             f"{per_drive(imax)} A, predicted from the input applied (not the estimate's input "
                             f"part, which carries the offset-free disturbance), since the electrical time constants L / R_a = {per_drive(1e3 * tau_e)} ms "
                             f"leave {np.max(left):.2g} of a transient after one sample (more than {SETTLED:g})")
    if limits["voltage"] is not None:
        stated["voltage"] = resolve(file, prefix + "voltage", limits["voltage"], m, values, error)
        vmax = stated["voltage"] * keep
        bounds.update(u_out_min=-vmax, u_out_max=vmax)
        first = (f"voltage: the terminal voltage |u_r + back-EMF| <= V_max (1 - {pct}) = {per_drive(vmax)} V, "
                 "a hard bound at the first step (the back-EMF of the estimate, which the loop adds, is known)")
        if limits.get("voltage_horizon", True):
            bounds.update(voltage_rows(model, vmax, bounds))
            notes.append(first + " and soft rows u_r(k+j-1) + back-EMF(k+j) over the horizon, the back-EMF from "
                                 "the predicted velocity through the drives' map at the estimate's pose")
        else:
            notes.append(first + ", the back-EMF held over the later steps (voltage_horizon = false)")
    return bounds, notes, stated


def voltage_rows(model, vmax: np.ndarray, bounds: dict) -> dict:
    """Soft rows of the terminal voltage over the horizon, before any soft current rows in ``bounds``.

    ``z(k+j) = Cv X(k+j) + u_r(k+j-1)``, ``Cv`` the back-EMF's state map at the prepared pose
    (``z_output_offset``; ``Cz`` rows zero, ``Dz = I``): the voltage the loop would apply to
    compensate the back-EMF at the end of each sample. The one applied over the sample compensates
    the back-EMF at its start; the two differ by one sample's change of the back-EMF, which the
    margin covers (docs/scenarios.md gives the measured size).

    Returns
    -------
    dict
        ``Cz`` (m + nz, nx), ``Dz`` (m + nz, m), ``z_min``, ``z_max`` (m + nz,) and ``z_output_offset``.
    """
    m, nx = model.n_drives, 2 * model.dof + model.n_drives
    Cz, Dz = np.zeros((m, nx)), np.eye(m)
    z_min, z_max = -vmax, vmax
    if "Cz" in bounds:  # soft current rows follow
        Cz = np.vstack([Cz, bounds["Cz"]])
        Dz = np.vstack([Dz, np.zeros((bounds["Cz"].shape[0], m))])
        z_min, z_max = np.concatenate([z_min, bounds["z_min"]]), np.concatenate([z_max, bounds["z_max"]])
    return {"Cz": Cz, "Dz": Dz, "z_min": z_min, "z_max": z_max, "z_output_offset": True}
