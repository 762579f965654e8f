"""The ``[constraints]`` table of a scenario's controller: bounds of the constrained GPC, checked.

One reader for both scenario kinds (``[controller.constraints]`` of an LTI scenario,
``[gpc.<name>.constraints]`` of a robot scenario); the format: ``docs/scenarios.md``. Keys::

    u_min, u_max      hard bounds on the inputs u(k+j) over the control horizon (one number for
                      every input, or one per input; inf / -inf: no bound)
    du_min, du_max    hard bounds on the increments du(k+j) (du_min <= 0 <= du_max)
    Cz                matrix (nz, nx) over the model state: the soft-bounded outputs z = Cz X
                      (default: the measured outputs C)
    z_min, z_max      soft bounds on z (one number or one per row of Cz)
    soft_weight       exact-penalty weight of the slacks (a positive number or one per z)
    max_iter          cap on the active-set changes per sample (>= 1)
    max_active        cap on the bounds the active set holds at once (>= 1; default: the unknowns,
                      a larger value is that default; the interior point has no working set)

An entry may also be a name (robot scenarios: ``"max_voltage"``, ``"-max_current"``, ...), kept
as text here and resolved with :func:`resolve` against the robot file's values; the checks of
:func:`check` then run on the numbers. These are the arguments of :class:`controllers.gpc.controller.GPC`
(``u_min, u_max, du_min, du_max, Cz, z_min, z_max, soft_weight, max_iter, max_active``) and of
:class:`controllers.loop.model.LoopSettings` (``qp_max_iter`` for ``max_iter``, ``qp_cap`` for
``max_active``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from modelgen.tomltable import TomlTable, typename

__all__ = ["BOUND_KEYS", "Constraints", "read_entries", "read_max_iter", "read_max_active", "read_constraints",
           "resolve", "check"]

#: The bound keys, in the order of :class:`controllers.gpc.controller.GPC`'s arguments.
BOUND_KEYS = ("u_min", "u_max", "du_min", "du_max", "z_min", "z_max")


@dataclass(frozen=True)
class Constraints:
    """Checked bounds of one controller (the arguments of :class:`controllers.gpc.controller.GPC`).

    ``u_min, u_max, du_min, du_max`` (nu,) or None (inputs in the model's units; ``+-inf``
    entries: no bound); ``u_out_min, u_out_max`` (nu,) or None, bounds on the applied input ``u +
    v0`` (the terminal voltage of a drive model); ``Cz`` (nz, nx) or None (then ``z`` is the measured output); ``z_min,
    z_max`` (nz,) or None; ``soft_weight`` (nz,) or None (the GPC's default 1e6);
    ``max_iter`` int or None (the default 1000); ``max_active`` int or None (the default: the
    unknowns); ``Dz`` (nz, nu) or None, the input's part of ``z``;
    ``z_output_offset``: the first ``nu`` rows of ``Cz`` add the output offset's state map (a
    drive model's terminal voltage, :mod:`controllers.experiments.limits_table`).
    """

    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    du_min: np.ndarray | None = None
    du_max: np.ndarray | None = None
    u_out_min: np.ndarray | None = None
    u_out_max: np.ndarray | None = None
    Cz: np.ndarray | None = None
    z_min: np.ndarray | None = None
    z_max: np.ndarray | None = None
    soft_weight: np.ndarray | None = None
    max_iter: int | None = None
    max_active: int | None = None
    z_applied: bool = False
    Dz: np.ndarray | None = None
    z_output_offset: bool = False

    @property
    def soft(self) -> bool:
        return self.z_min is not None or self.z_max is not None

    def gpc_kwargs(self) -> dict:
        """Keyword arguments of :class:`controllers.gpc.controller.GPC` (defaults where a key was not given)."""
        out = {k: getattr(self, k) for k in ("u_min", "u_max", "du_min", "du_max", "Cz", "z_min", "z_max")}
        out.update({k: getattr(self, k) for k in ("u_out_min", "u_out_max") if getattr(self, k) is not None})
        if self.soft_weight is not None:
            out["soft_weight"] = self.soft_weight
        if self.max_iter is not None:
            out["max_iter"] = self.max_iter
        if self.max_active is not None:
            out["max_active"] = self.max_active
        if self.z_applied:
            out["z_applied"] = True
        if self.Dz is not None:
            out["Dz"] = self.Dz
        if self.z_output_offset:  # the map is the compiled loop's and its twin's (controllers.loop)
            raise ValueError("z_output_offset: expected a controller of the loop (a robot scenario), not a GPC alone")
        return out

    def loop_settings(self, settings):
        """``settings`` (:class:`controllers.loop.model.LoopSettings`, unconstrained) with these bounds.

        The hard bounds and the cap go through ``LoopSettings.make``'s checks (the caller passes
        them there, see :meth:`make_kwargs`); the soft ones are set here.
        """
        if not self.soft:
            return settings
        return dataclasses.replace(settings, Cz=self.Cz, Dz=self.Dz, z_min=self.z_min, z_max=self.z_max,
                                   soft_weight=self.soft_weight, z_applied=self.z_applied,
                                   z_output_offset=self.z_output_offset)

    def make_kwargs(self) -> dict:
        """The keyword arguments of ``LoopSettings.make`` (hard bounds, ``qp_max_iter`` and ``qp_cap``)."""
        out = {k: getattr(self, k) for k in ("u_min", "u_max", "du_min", "du_max")}
        out.update({k: getattr(self, k) for k in ("u_out_min", "u_out_max") if getattr(self, k) is not None})
        if self.max_iter is not None:
            out["qp_max_iter"] = self.max_iter
        if self.max_active is not None:
            out["qp_cap"] = self.max_active
        return out


def _entry(t: TomlTable, key: str, x, names: tuple):
    if isinstance(x, str):
        if x not in names:
            choices = f"one of {list(names)}" if names else "no names in this scenario kind"
            raise t.error_class(t.file, key, f"expected a number (inf / -inf: no bound) or {choices}, got {x!r}")
        return x
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise t.error_class(t.file, key, f"expected a number (inf / -inf: no bound), got {typename(x)}")
    x = float(x)
    if math.isnan(x):
        raise t.error_class(t.file, key, "expected a number or inf / -inf, got nan")
    return x


def read_entries(t: TomlTable, name: str, size: int | None, names: tuple = ()):
    """A bound: one entry for all or one per entry; numbers (inf allowed) or ``names``.

    Returns None when the key is missing; else, with ``size`` given, a tuple of ``size`` floats and
    strings; without (the size is known only later, e.g. the drives of a robot file), a single
    entry (for every one) or a non-empty tuple, sized by :func:`resolve`.
    """
    value = t.raw(name, None)
    if value is None:
        return None
    if not isinstance(value, list):
        x = _entry(t, t.key(name), value, names)
        return x if size is None else (x,) * size
    if not value or (size is not None and len(value) != size):
        what = f"{size} entries (one per {'input' if 'u' in name else 'z'})" if size else "a non-empty array"
        raise t.error(name, f"expected one number or {what}, got {len(value)} entries")
    return tuple(_entry(t, f"{t.key(name)}[{j}]", x, names) for j, x in enumerate(value))


def resolve(file: str, key: str, entries, size: int, values: dict, error) -> np.ndarray | None:
    """Numbers for a bound read by :func:`read_entries`: one per entry, names looked up.

    Parameters
    ----------
    file, key : str
        The scenario file and the bound's full key (for errors).
    entries : float, str, tuple of them, or None
    size : int
        The number of entries wanted (a single entry is repeated).
    values : dict
        ``name -> ndarray (size,)`` with NaN where the robot file has no value for that entry.
    error : type
        The scenario kind's error class ``error(file, key, reason)``.
    """
    if entries is None:
        return None
    if not isinstance(entries, tuple):
        entries = (entries,) * size
    if len(entries) != size:
        raise error(file, key, f"expected one entry or {size} (one per drive), got {len(entries)}")
    out = np.empty(size)
    for j, x in enumerate(entries):
        if isinstance(x, str):
            v = float(values[x][j])
            if math.isnan(v):
                raise error(file, key, f"entry {j} is {x!r}, but drive {j + 1} of the robot file has no "
                                       f"{x.lstrip('-').replace('max_torque', 'max_current')}")
            out[j] = v
        else:
            out[j] = float(x)
    return out


def check(file: str, prefix: str, c: Constraints, nu: int, nx: int, ny: int, error, u0=None) -> Constraints:
    """Refuse contradictory bounds, naming the key (``prefix`` + key).

    ``u_min > u_max``, ``du_min > 0`` or ``du_max < 0`` (a zero increment must be allowed: the
    input is held after the control horizon), bounds no first input can meet (:func:`_check_first_input`,
    with ``u0`` the input before the first sample, ``u(-1)``, zeros by default as in every scenario
    kind), ``z_min > z_max``, ``+inf`` as a lower or ``-inf`` as an upper bound, a ``Cz`` of the
    wrong width or ``Cz`` / ``soft_weight`` without soft bounds.
    """
    nz = ny if c.Cz is None else c.Cz.shape[0]
    if c.Cz is not None and c.Cz.shape[1] != nx:
        raise error(file, prefix + "Cz", f"expected {nx} columns (one per model state), got {c.Cz.shape[1]}")
    for lo, hi in (("u_min", "u_max"), ("du_min", "du_max"), ("u_out_min", "u_out_max"), ("z_min", "z_max")):
        a, b = getattr(c, lo), getattr(c, hi)
        if a is not None and np.any(a == np.inf):
            raise error(file, prefix + lo, f"expected numbers or -inf (no bound), got {a.tolist()}")
        if b is not None and np.any(b == -np.inf):
            raise error(file, prefix + hi, f"expected numbers or inf (no bound), got {b.tolist()}")
        if a is not None and b is not None and np.any(a > b):
            j = int(np.flatnonzero(a > b)[0])
            raise error(file, prefix + hi, f"expected {lo} <= {hi}, got {lo}[{j}] = {a[j]:g} > {hi}[{j}] = {b[j]:g}")
    if c.du_min is not None and np.any(c.du_min > 0):
        raise error(file, prefix + "du_min", f"expected du_min <= 0 (a zero increment must be allowed: the input is "
                                             f"held after the control horizon), got {c.du_min.tolist()}")
    if c.du_max is not None and np.any(c.du_max < 0):
        raise error(file, prefix + "du_max", f"expected du_max >= 0 (a zero increment must be allowed: the input is "
                                             f"held after the control horizon), got {c.du_max.tolist()}")
    _check_first_input(file, prefix, c, np.zeros(nu) if u0 is None else np.asarray(u0, dtype=float), error)
    if not c.soft:
        for k in ("Cz", "soft_weight"):
            if getattr(c, k) is not None:
                raise error(file, prefix + k, "expected z_min or z_max with it (it only concerns the soft bounds)")
    if c.soft_weight is not None and c.soft_weight.shape != (nz,):
        raise error(file, prefix + "soft_weight", f"expected one number or {nz} (one per z), got "
                                                  f"{c.soft_weight.size}")
    for k in ("z_min", "z_max"):
        v = getattr(c, k)
        if v is not None and v.shape != (nz,):
            raise error(file, prefix + k, f"expected one number or {nz} entries (one per z), got {v.size}")
    return c


def _check_first_input(file: str, prefix: str, c: Constraints, u0: np.ndarray, error) -> None:
    """Refuse hard bounds that no first input ``u(0)`` meets: ``u_min <= u(0) <= u_max`` and
    ``du_min <= u(0) - u(-1) <= du_max`` with ``u(-1) = u0``, i.e. ``u_min > u0 + du_max`` or
    ``u_max < u0 + du_min``. Both loops would refuse the first sample (the C loop's
    ``GPCGEN_ERR_INFEASIBLE_INPUT``), after the runs before it had written their logs.
    """
    if c.du_min is None and c.du_max is None:
        return
    inf = np.full(u0.shape, np.inf)
    u_min = -inf if c.u_min is None else c.u_min
    u_max = inf if c.u_max is None else c.u_max
    reach_lo = u0 + (-inf if c.du_min is None else c.du_min)
    reach_hi = u0 + (inf if c.du_max is None else c.du_max)
    for key, bad, bound, edge, rate in (("u_min", u_min > reach_hi, u_min, reach_hi, "du_max"),
                                        ("u_max", u_max < reach_lo, u_max, reach_lo, "du_min")):
        if np.any(bad):
            j = int(np.flatnonzero(bad)[0])
            sign = ">" if key == "u_min" else "<"
            raise error(file, prefix + key, f"expected a bound the first input can meet from u(-1) = {u0[j]:g} in one "
                                            f"step of the rate bounds, got {key}[{j}] = {bound[j]:g} {sign} u(-1) + "
                                            f"{rate}[{j}] = {edge[j]:g}")


def read_max_iter(t: TomlTable) -> int | None:
    """``max_iter`` of a constraints table (None when missing): ``>= 1``, and a C ``int``."""
    from controllers.experiments.scenario_file import read_c_int

    return read_c_int(t, "max_iter", "active-set changes per sample")


def read_max_active(t: TomlTable) -> int | None:
    """``max_active`` of a constraints table (None when missing): ``>= 1``, and a C ``int``."""
    from controllers.experiments.scenario_file import read_c_int

    return read_c_int(t, "max_active", "bounds in the active set at once")


def read_constraints(t: TomlTable, nu: int, nx: int, ny: int) -> Constraints:
    """Read and check a numeric ``[constraints]`` table (LTI scenarios); unknown keys are errors.

    Parameters
    ----------
    t : TomlTable
        The ``constraints`` table.
    nu, nx, ny : int
        Inputs, model states and measured outputs of the controller's model.
    """
    vals = {k: read_entries(t, k, nu) for k in ("u_min", "u_max", "du_min", "du_max")}
    Cz = t.matrix("Cz") if t.has("Cz") else None
    nz = ny if Cz is None else Cz.shape[0]
    for k in ("z_min", "z_max"):
        vals[k] = read_entries(t, k, nz)
    sw = None
    if t.has("soft_weight"):
        sw = t.vector("soft_weight", nz, what=" (one per z)")
        if np.any(sw <= 0):
            raise t.error("soft_weight", f"expected positive weights, got {sw.tolist()}")
    max_iter = read_max_iter(t)
    max_active = read_max_active(t)
    t.done()
    arrays = {k: (None if v is None else np.array(v, dtype=float)) for k, v in vals.items()}
    c = Constraints(Cz=Cz, soft_weight=sw, max_iter=max_iter, max_active=max_active, **arrays)
    return check(t.file, f"{t.path}.", c, nu, nx, ny, t.error_class)
