"""Step times of the compiled loop's condensed and riccati solvers over a grid of sizes, without and with bounds.

For random stable discrete LTI models (seeded; one per ``(nx, nu, ny)`` of :data:`SHAPES`) and every
``(N, Nu)`` of the grid (:data:`HORIZONS`, ``Nu`` in 5 and ``N - 1``), incremental GPC with
``N0 = 1``, the compiled loop (:class:`controllers.loop.binding.CLoop`) runs a closed loop on the exact
plant (``X(k+1) = A X(k) + B u(k)``, ``y = C X``, no noise) that follows reference steps, once with
``solver="condensed"`` and once with ``solver="riccati"``, in two cases:

``unconstrained``
    no bounds, as the rule of ``GPCGEN_RICCATI_RATIO`` was measured (docs/solvers.md section 6);
``bounds``
    hard input and rate bounds that bind: the unconstrained run's peak ``|u|`` and ``|du|`` per
    input times :data:`U_FRACTION` and :data:`DU_FRACTION` (the condensed solver's active set and
    the recursion's interior-point method solve the same problem).

Only the ctypes call of ``gpcgen_step`` is timed (``time.perf_counter_ns``; one step, its
feedback part and the preparation of the next sample), with the call's own cost, measured on a
call that returns at once (``y = NULL``), subtracted; the first sample is left out. The process is
pinned to one core (``os.sched_setaffinity``) while it times, the two solvers' runs of a
configuration are interleaved in rounds (so that a slow spell of the machine hits both alike) and
each solver's least disturbed round (least median) is kept. A row (:class:`RuleRow`) reports the
median step time over all samples and over the samples where the bounds bind (the QP ran: the
unconstrained sequence broke a bound, ``qp_iterations > 0`` or ``qp_active > 0`` of either solver),
the mean ``qp_iterations`` over those samples, and the worst difference of the two solvers' first
moves. :mod:`controllers.bench.solver_rule` scores and fits the solver rule on these rows.
"""

from __future__ import annotations

import gc
import itertools
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["CASES", "DU_FRACTION", "HORIZONS", "MOVE_RTOL", "QUICK_HORIZONS", "QUICK_ROUNDS", "QUICK_SAMPLES",
           "QUICK_SHAPES", "ROUNDS", "SAMPLES", "SHAPES", "U_FRACTION", "RuleRow", "grid", "measure", "pin_one_core"]

#: Prediction horizons of the full grid.
HORIZONS = (10, 20, 40, 80, 100)
#: ``(nx, nu, ny)`` of the random models.
SHAPES = ((2, 1, 1), (6, 2, 2), (10, 3, 3), (14, 4, 4))
QUICK_HORIZONS = (10,)
QUICK_SHAPES = ((2, 1, 1), (6, 2, 2))
CASES = ("unconstrained", "bounds")
#: The bounds as fractions of the unconstrained run's peak ``|u|`` and ``|du|`` (per input).
U_FRACTION = 0.5
DU_FRACTION = 0.5
#: Samples per run and rounds per configuration (full, quick).
SAMPLES, QUICK_SAMPLES = 200, 60
ROUNDS, QUICK_ROUNDS = 3, 2
#: Weights of the GPC: per-step square roots (``Qu = lambda``).
QY, QU = 1.0, 0.1
#: The two solvers' first moves agree to ``MOVE_RTOL`` of the peak ``|du|`` of the run: the
#: agreement asked of the interior-point method with the active set (1e-7 relative). It stops at
#: scaled residuals below ``controllers.gpc.ipm.TOL = 1e-11``, and the move's error is that times the
#: conditioning of the step's QP: over the whole grid (40 sizes, 200 samples each) the worst was
#: 1.9e-8 of the peak, at one sample of N = 40, Nu = 5, nx = 2 (the closed loops of
#: tests/test_c_ipm.py: 2.8e-10).
MOVE_RTOL = 1e-7


@dataclass
class RuleRow:
    """One size and case: times in microseconds per ``gpcgen_step``, the call's cost subtracted.

    ``*_us`` are medians over all timed samples, ``*_bound_us`` over the samples where the bounds
    bind (``nan`` when none do; the unconstrained case has none), ``*_iterations`` the mean
    ``qp_iterations`` over those samples (active-set changes, or interior-point iterations).
    ``move_diff`` is the largest ``|du_condensed - du_riccati|`` over samples and inputs, ``move_peak``
    the largest ``|du|`` of the condensed run (both in the input's unit).
    """

    case: str
    N: int
    Nu: int
    nx: int
    nu: int
    ny: int
    samples: int = 0
    bound_samples: int = 0
    condensed_us: float = float("nan")
    riccati_us: float = float("nan")
    condensed_bound_us: float = float("nan")
    riccati_bound_us: float = float("nan")
    condensed_iterations: float = float("nan")
    riccati_iterations: float = float("nan")
    move_diff: float = float("nan")
    move_peak: float = float("nan")
    warnings: int = 0       # steps of either solver that stopped at qp_max_iter (GPCGEN_WARN_QP_NOT_SOLVED)

    def time(self, solver: str, metric: str = "bound") -> float:
        """Median step time (us) of ``solver``: over the binding samples (``metric="bound"``, the
        median over all samples when none bind) or over all samples (``"all"``)."""
        t_all = getattr(self, f"{solver}_us")
        if metric == "all" or self.case == "unconstrained" or self.bound_samples == 0:
            return t_all
        return getattr(self, f"{solver}_bound_us")

    def faster(self, metric: str = "bound") -> str:
        """The solver of the smaller :meth:`time` (``"condensed"`` on a tie)."""
        return "riccati" if self.time("riccati", metric) < self.time("condensed", metric) else "condensed"


def grid(horizons=HORIZONS, shapes=SHAPES) -> list[tuple[int, int, int, int, int]]:
    """``(N, Nu, nx, nu, ny)`` of the measurement: every horizon, ``Nu`` in 5 and ``N - 1``, every shape."""
    return [(N, Nu, *shape) for N, shape in itertools.product(horizons, shapes)
            for Nu in sorted({max(min(5, N - 1), 1), max(N - 1, 1)})]


# ---------------------------------------------------------------------------------------------
# the measurement
# ---------------------------------------------------------------------------------------------


def _random_model(rng, nx: int, nu: int, ny: int):
    """A stable discrete ``(A, B, C)``: a Gaussian ``A`` scaled to spectral radius 0.9, Gaussian ``B``, ``C``."""
    A = rng.standard_normal((nx, nx))
    A *= 0.9 / max(float(np.max(np.abs(np.linalg.eigvals(A)))), 1e-3)
    return A, rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))


def _reference(rng, samples: int, N: int, ny: int) -> np.ndarray:
    """Setpoints ``w(k)`` (samples + N + 1, ny): steps to levels in [-1, 1], at 5 and every quarter of the run."""
    w = np.zeros((samples + N + 1, ny))
    period = max(samples // 4, 1)
    for k0 in range(5, w.shape[0], period):
        w[k0:] = rng.uniform(-1.0, 1.0, ny)
    return w


def _settings(spec, N: int, Nu: int, solver: str, bounds=None):
    from controllers.loop.model import LoopSettings

    nxp = spec.nx + spec.nu
    return LoopSettings.make(spec, N=N, Nu=Nu, N0=1, incremental=True, Ts=1.0, Qy=QY, Qu=QU,
                             Sq=0.1 * np.eye(nxp), Sr=0.01 * np.eye(spec.ny), solver=solver, **(bounds or {}))


def _closed_loop(lib, spec, plant, settings, w: np.ndarray, samples: int) -> dict:
    """One closed-loop run: step times (ns, the ctypes call only), stats, applied inputs and moves per sample."""
    from controllers.loop.binding import WARN_QP_NOT_SOLVED, CLoop, _ptr

    A, B, C = plant
    N = settings.N
    cl = CLoop(lib, spec, settings)
    step, ctl = lib.lib.gpcgen_step, cl._ctl
    X = np.zeros(spec.nx)
    y, u = np.zeros(spec.ny), np.zeros(spec.nu)
    yp, up = _ptr(y), _ptr(u)
    out = {"t": np.zeros(samples, dtype=np.int64), "its": np.zeros(samples, dtype=int),
           "act": np.zeros(samples, dtype=int), "u": np.zeros((samples, spec.nu)),
           "move": np.zeros((samples, spec.nu)), "warn": 0}
    clock = time.perf_counter_ns
    enabled = gc.isenabled()
    gc.disable()
    try:
        for k in range(samples):
            if k > 0:
                X = A @ X + B @ u
            y[:] = C @ X
            wk = np.ascontiguousarray(w[k + 1:k + 1 + N])
            wp = _ptr(wk)
            t0 = clock()
            status = step(ctl, yp, wp, up)
            out["t"][k] = clock() - t0
            if status == WARN_QP_NOT_SOLVED:
                out["warn"] += 1
            elif status != 0:
                raise RuntimeError(f"{settings.solver} N={N} Nu={settings.Nu}: gpcgen_step at sample {k}: "
                                   f"{lib.status_name(status)}")
            st = cl.stats()
            out["its"][k], out["act"][k] = st["qp_iterations"], st["qp_active"]
            out["u"][k] = u
            out["move"][k] = cl.move
    finally:
        if enabled:
            gc.enable()
    return out


def _call_overhead(lib, spec, calls: int = 5000) -> float:
    """Median ns of a ``gpcgen_step`` call that returns at once (``y = NULL``): the ctypes cost."""
    from controllers.bench.qp_peers import call_overhead_ns

    return call_overhead_ns(lib, spec, _settings(spec, 2, 1, "condensed"), calls)


def pin_one_core() -> tuple[set | None, int | None]:
    """Pin this process to one core (the highest it may use); returns the old affinity and the core."""
    if not hasattr(os, "sched_setaffinity"):
        return None, None
    old = os.sched_getaffinity(0)
    cpu = max(old)
    os.sched_setaffinity(0, {cpu})
    return old, cpu


def _rounds(lib, spec, plant, N, Nu, bounds, w, samples, rounds, overhead_ns) -> dict:
    """Both solvers' runs interleaved in ``rounds``; per solver the round of least median, times in us."""
    runs = {"condensed": [], "riccati": []}
    for _ in range(rounds):
        for solver, rs in runs.items():
            rs.append(_closed_loop(lib, spec, plant, _settings(spec, N, Nu, solver, bounds), w, samples))
    best = {}
    for solver, rs in runs.items():
        r = min(rs, key=lambda x: float(np.median(x["t"][1:])))
        best[solver] = dict(r, us=(r["t"][1:] - overhead_ns) / 1e3, warn=max(x["warn"] for x in rs))
    return best


def _row(case, size, best) -> RuleRow:
    N, Nu, nx, nu, ny = size
    c, r = best["condensed"], best["riccati"]
    ran = np.zeros(c["us"].size, dtype=bool)
    if case == "bounds":
        for x in (c, r):
            ran |= (x["its"][1:] > 0) | (x["act"][1:] > 0)
    row = RuleRow(case=case, N=N, Nu=Nu, nx=nx, nu=nu, ny=ny, samples=int(c["us"].size),
                  bound_samples=int(np.count_nonzero(ran)), condensed_us=float(np.median(c["us"])),
                  riccati_us=float(np.median(r["us"])),
                  move_diff=float(np.max(np.abs(c["move"] - r["move"]))),
                  move_peak=float(np.max(np.abs(c["move"]))), warnings=int(c["warn"] + r["warn"]))
    if ran.any():
        row.condensed_bound_us = float(np.median(c["us"][ran]))
        row.riccati_bound_us = float(np.median(r["us"][ran]))
        row.condensed_iterations = float(np.mean(c["its"][1:][ran]))
        row.riccati_iterations = float(np.mean(r["its"][1:][ran]))
    return row


def measure(sizes=None, cases=CASES, samples: int = SAMPLES, rounds: int = ROUNDS, seed: int = 0,
            build_dir: Path | None = None, progress=None) -> tuple[list[RuleRow], dict]:
    """Time both solvers at every size in every case.

    Parameters
    ----------
    sizes : sequence of (N, Nu, nx, nu, ny), optional
        Default :func:`grid` (the full one). One random model per ``(nx, nu, ny)``, drawn in the
        order of first appearance from ``numpy.random.default_rng(seed)``.
    cases : sequence of {"unconstrained", "bounds"}
        The bounded case needs the unconstrained run of each size for its bounds; that run is made
        (untimed) when ``"unconstrained"`` is not asked for.
    samples : int
        Samples per closed-loop run (the first is not timed).
    rounds : int
        Runs per solver and configuration, interleaved; the least disturbed is kept.
    seed : int
        Seed of the models and references.
    build_dir : Path, optional
        Where the models are generated and the library is built (default ``<build root>/solver_rule``).
    progress : callable, optional
        Called with a line of text per configuration.

    Returns
    -------
    rows : list of RuleRow
        The unconstrained rows then the bounded ones, each in the order of ``sizes``.
    info : dict
        ``overhead_us`` (the ctypes call's cost, subtracted), ``cpu`` (the core the runs were pinned
        to, or None), ``samples``, ``rounds``, ``seed``, ``u_fraction``, ``du_fraction``.
    """
    from controllers.loop.binding import CLibrary
    from controllers.loop.build import build_library
    from controllers.loop.model import lti_model
    from modelgen.cbuild import build_root

    sizes = list(sizes) if sizes is not None else grid()
    for case in cases:
        if case not in CASES:
            raise ValueError(f"cases: expected some of {CASES}, got {case!r}")
    if samples < 3:
        raise ValueError(f"samples: expected at least 3, got {samples}")
    build = Path(build_dir) if build_dir is not None else build_root() / "solver_rule"
    rng = np.random.default_rng(seed)
    models = {}
    for _, _, nx, nu, ny in sizes:
        if (nx, nu, ny) not in models:
            A, B, C = _random_model(rng, nx, nu, ny)
            spec = lti_model(f"rule_s{seed}_{nx}_{nu}_{ny}", A, B, C, "discrete", build / "generated")
            models[(nx, nu, ny)] = (spec, (A, B, C))
    lib = CLibrary(build_library([m[0] for m in models.values()], build))
    rows = {case: [] for case in CASES}
    old, cpu = pin_one_core()
    try:
        overhead = _call_overhead(lib, next(iter(models.values()))[0])
        for i, size in enumerate(sizes):
            N, Nu, nx, nu, ny = size
            spec, plant = models[(nx, nu, ny)]
            w = _reference(np.random.default_rng([seed, N, Nu, nx, nu, ny]), samples, N, ny)
            if "unconstrained" in cases:
                best = _rounds(lib, spec, plant, N, Nu, None, w, samples, rounds, overhead)
                free = best["condensed"]
                rows["unconstrained"].append(_row("unconstrained", size, best))
                _report(progress, i, len(sizes), rows["unconstrained"][-1])
            else:
                free = _closed_loop(lib, spec, plant, _settings(spec, N, Nu, "condensed"), w, samples)
            if "bounds" in cases:
                du = np.diff(np.vstack([np.zeros(spec.nu), free["u"]]), axis=0)
                u_max = np.maximum(U_FRACTION * np.max(np.abs(free["u"]), axis=0), 1e-9)
                du_max = np.maximum(DU_FRACTION * np.max(np.abs(du), axis=0), 1e-9)
                bounds = {"u_min": -u_max, "u_max": u_max, "du_min": -du_max, "du_max": du_max}
                best = _rounds(lib, spec, plant, N, Nu, bounds, w, samples, rounds, overhead)
                rows["bounds"].append(_row("bounds", size, best))
                _report(progress, i, len(sizes), rows["bounds"][-1])
    finally:
        if old is not None:
            os.sched_setaffinity(0, old)
    info = {"overhead_us": overhead / 1e3, "cpu": cpu, "samples": samples, "rounds": rounds, "seed": seed,
            "u_fraction": U_FRACTION, "du_fraction": DU_FRACTION}
    return rows["unconstrained"] + rows["bounds"], info


def _report(progress, i, n, r: RuleRow) -> None:
    if progress is None:
        return
    extra = "" if r.case == "unconstrained" else (f", binding {r.bound_samples}/{r.samples}: "
                                                   f"{r.condensed_bound_us:.1f} / {r.riccati_bound_us:.1f} us")
    progress(f"[{i + 1}/{n}] {r.case} N={r.N} Nu={r.Nu} nx,nu,ny={r.nx},{r.nu},{r.ny}: condensed "
             f"{r.condensed_us:.1f} us, riccati {r.riccati_us:.1f} us{extra}")

