"""The settings of a single-precision build of the compiled loop.

A microcontroller with a single-precision FPU only (Cortex-M4F) runs the loop built with
``-DGPCGEN_SINGLE`` (``gpcgen_real`` = float, the model functions generated for ``casadi_real``
float). Such a loop cannot meet a double tolerance of the Kalman iteration: its tolerance is raised
to :data:`SINGLE_KALMAN_TOL` when the settings ask for less (:func:`single_settings`). The
measurement of single against double on a closed loop is
:func:`controllers.bench.precision.compare_precisions`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers.loop.model import LoopSettings

__all__ = ["SINGLE_KALMAN_TOL", "single_settings"]

#: ``GPCGEN_DEFAULT_KALMAN_TOL`` of a single-precision build: 40 float epsilons (gpcgen.h).
SINGLE_KALMAN_TOL = 40.0 * float(np.finfo(np.float32).eps)


def single_settings(settings: LoopSettings) -> LoopSettings:
    """``settings`` for a single-precision loop: ``kalman_tol`` at least :data:`SINGLE_KALMAN_TOL`.

    The Kalman iteration's relative change carries a rounding of a few float epsilons, so a
    tolerance below about 40 of them is never met and the iteration at create would end in
    ``GPCGEN_ERR_KALMAN_NOT_CONVERGED``.
    """
    return dataclasses.replace(settings, kalman_tol=max(settings.kalman_tol, SINGLE_KALMAN_TOL))
