"""The stage-wise solve of the GPC (``solver="riccati"``); bounds are not handled yet."""

from __future__ import annotations

import numpy as np

from controllers import riccati as _ric
from controllers.gpc_checks import GPCError

__all__ = ["solve_stagewise"]


def solve_stagewise(g, arrays, X: np.ndarray, W: np.ndarray, base, given: bool, z_offset):
    """:meth:`controllers.gpc.GPC.solve` for ``solver="riccati"``: the recursion, and with bounds this method.

    Returns the decision vector ``(Nu*nu,)``, the criterion ``J`` at it (eq 9, without the slack
    penalty), the predicted outputs ``(N, ny)``, the projected first move (None without bounds)
    and the extra fields of :class:`controllers.gpc.GPCSolution`.
    """
    model, L, f = arrays.stage
    x0 = X if g._incremental else np.concatenate([X, base if base is not None else np.zeros(g._nu)])
    e = _ric.criterion_targets(model, g._Qy, W, g._N0)
    v, xs, _ = _ric.solve(f, e, x0)
    move_fix, extra = None, {}
    if g._con is not None:
        raise GPCError("solver: 'riccati' with bounds needs the interior-point method, not yet here; use 'condensed'")
    cost, y = _ric.criterion(model, g._Qy, g._Qu, g._N0, W, v, xs)
    return v.ravel(), cost, y, move_fix, extra
