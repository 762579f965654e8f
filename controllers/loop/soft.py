"""The soft output bounds of the compiled loop's settings, checked as ``gpcgen_create`` checks them.

``z(k+j) = Cz X(k+j) + Dz u(k+j-1)`` over the criterion steps (``gpcgen_settings.Cz``, ``Dz``,
``z_min``, ``z_max``, ``soft_weight``, ``z_applied``; docs/solvers.md section 5).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from controllers.loop.model import LoopError, _finite
from controllers.numerics.arrays import real_array

if TYPE_CHECKING:
    from controllers.loop.model import LoopSettings, ModelSpec

__all__ = ["check_soft"]


def check_soft(settings: "LoopSettings", model: "ModelSpec") -> None:
    """The soft output bounds of ``settings`` as ``gpcgen_create`` checks them, refused by key.

    They are not arguments of :meth:`LoopSettings.make` (a scenario sets them on its settings
    afterwards), so the binding calls this before the library sees them: ``Cz`` ``(nz, nx)`` of
    finite numbers (None: ``C``, ``nz = ny``); ``z_min``, ``z_max`` ``(nz,)`` of numbers, ``-inf``
    and ``+inf`` for no bound, ``z_min <= z_max``; ``soft_weight`` ``(nz,)`` positive and finite
    (None: 1e6); ``Dz`` ``(nz, nu)`` of finite numbers (None: none); ``Cz``, ``Dz``, ``z_applied`` or
    ``z_output_offset`` without ``z_min`` or ``z_max`` are refused (``z_applied`` on the absolute
    algorithm too; ``z_output_offset`` on a model without an output offset, or with fewer than
    ``nu`` soft outputs).
    """
    s = settings
    if not isinstance(s.z_applied, (bool, np.bool_)):
        raise LoopError(f"z_applied: expected True or False, got {s.z_applied!r}")
    if s.z_applied and not (s.soft and s.incremental):
        raise LoopError("z_applied: expected soft bounds (z_min or z_max) and the incremental algorithm with it")
    if not isinstance(s.z_output_offset, (bool, np.bool_)):
        raise LoopError(f"z_output_offset: expected True or False, got {s.z_output_offset!r}")
    if s.z_output_offset and (not s.soft or model.output_offset is None or model.np >= model.nx):
        raise LoopError("z_output_offset: expected soft bounds (z_min or z_max) and a model with an output offset "
                        f"and states beyond its pose (model {model.name!r})")
    if not s.soft:
        for name in ("Cz", "Dz"):
            if getattr(s, name) is not None:
                raise LoopError(f"{name}: expected none without z_min or z_max (no soft bound is given)")
        return
    if s.Cz is None:
        nz = model.ny
    else:
        Cz = _finite("Cz", s.Cz)
        if Cz.ndim != 2 or Cz.shape[1] != model.nx or Cz.shape[0] < 1:
            raise LoopError(f"Cz: expected shape (nz, {model.nx}) with nz >= 1, got {Cz.shape}")
        nz = Cz.shape[0]
    if s.z_output_offset and nz < s.Qu.shape[0]:
        raise LoopError(f"z_output_offset: expected at least nu = {s.Qu.shape[0]} soft outputs (its rows are the "
                        f"first nu), got nz = {nz}")
    if s.Dz is not None:
        Dz = _finite("Dz", s.Dz)
        nu = s.Qu.shape[0]
        if Dz.shape != (nz, nu):
            raise LoopError(f"Dz: expected shape ({nz}, {nu}) (soft outputs x inputs), got {Dz.shape}")
    lo = {}
    for name, wrong in (("z_min", np.inf), ("z_max", -np.inf)):
        value = getattr(s, name)
        if value is None:
            lo[name] = np.full(nz, -wrong)
            continue
        arr = real_array(name, value, LoopError, "numbers")
        if arr.shape != (nz,):
            raise LoopError(f"{name}: expected shape ({nz},) (one per soft output), got {arr.shape}")
        if np.any(np.isnan(arr)) or np.any(arr == wrong):
            raise LoopError(f"{name}: expected numbers or {-wrong:+} (no bound), got {arr.tolist()}")
        lo[name] = arr
    bad = np.flatnonzero(lo["z_min"] > lo["z_max"])
    if bad.size:
        j = int(bad[0])
        raise LoopError(f"z_min: expected z_min <= z_max, got z_min[{j}] = {lo['z_min'][j]} > z_max[{j}] = "
                        f"{lo['z_max'][j]}")
    if s.soft_weight is not None:
        w = _finite("soft_weight", s.soft_weight)
        if w.shape != (nz,):
            raise LoopError(f"soft_weight: expected shape ({nz},) (one per soft output), got {w.shape}")
        if np.any(w <= 0):
            raise LoopError(f"soft_weight: expected positive weights, got {w.tolist()}")
