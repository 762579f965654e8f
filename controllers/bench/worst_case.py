"""The measured worst case of the constrained controllers: iterations, working set and step time beside the caps.

Over (a) every constrained controller (a ``[gpc.<name>]`` table with ``constraints`` or ``limits``) of
every shipped robot scenario, run on the compiled loop by the scenario's own run
(:func:`controllers.experiments.robot.run_controller`), and (b) the bounded rows of
``gpcgen bench controller --backend c --rows constrained`` (:func:`controllers.bench.qp_peers.run_qp_benchmarks`,
whose runs keep their per-sample figures), this module takes each run's per-sample
``gpcgen_stats`` (``qp_iterations``, ``qp_active``, ``qp_status``) and step times and reduces them:
the largest iteration count, the largest working set and the largest and 99th-percentile step
time, each with where it occurred, beside that controller's iteration cap (``qp_max_iter``) and
working-set cap (``gpcgen_dims.qp_cap``, the unknowns ``Nu nu + ns`` by default), and the samples at
which a cap ended the solve (``qp_status`` 1: the iteration cap, 3: the working-set cap; 2: no
feasible step, by rounding). At a cap the step is still made: the first move is projected onto
the first step's hard bounds (docs/solvers.md section 7).

The two sources time different things, so their step times are reduced apart: a bench row times
the ctypes call of ``gpcgen_step`` less the call's own cost; a scenario run times its controller's
whole step from Python (the ctypes call, the wrapper's copies and the read of the statistics), so
its times bound the C step from above. Both repeat their runs, which take the same steps (the
scenario runs are checked to), and take each sample's least time over the repeats: what the
step costs, without what other processes on the machine cost it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["QUICK_DURATION", "SCENARIO_REPEATS", "SampleStats", "Worst", "working_set_cap", "reduce_samples", "overall",
           "constrained_scenarios", "scenario_stats", "stats_from_runs", "bench_stats", "collect", "format_worst", "worst_as_dict"]

#: ``--quick``: each scenario runs this long (s) instead of its duration, once (a smoke run).
QUICK_DURATION = 0.4
#: Runs of each scenario controller; a sample's time is its least over them (the runs repeat the same steps).
SCENARIO_REPEATS = 3
#: ``qp_status`` codes (``gpcgen_stats``) that mean a cap ended the solve.
AT_ITERATION_CAP, INFEASIBLE, AT_WORKING_SET_CAP = 1, 2, 3


@dataclass
class SampleStats:
    """One constrained run's per-sample figures and its controller's caps.

    Attributes
    ----------
    where : str
        The run: ``"<scenario> gpc-<name>"`` or ``"bench N=<N> Nu=<Nu> <case>"``.
    source : {"scenario", "bench"}
        Which kind of step time ``times_us`` holds (module docstring).
    iterations, active, status : ndarray of int
        ``qp_iterations``, ``qp_active`` and ``qp_status`` of every sample.
    times_us : ndarray
        Step time of every sample (microseconds).
    iteration_cap, working_set_cap : int
        ``qp_max_iter`` and the active set's most bounds (0 when the solver has no working set).
    period_us : float
        The sampling period (microseconds).
    """

    where: str
    source: str
    iterations: np.ndarray
    active: np.ndarray
    status: np.ndarray
    times_us: np.ndarray
    iteration_cap: int
    working_set_cap: int
    period_us: float


@dataclass
class Worst:
    """The worst case of one run (:func:`reduce_samples`); ``*_at`` is the sample index of the largest."""

    where: str
    source: str
    samples: int
    iterations_max: int
    iterations_at: int
    active_max: int
    active_at: int
    time_max_us: float
    time_at: int
    time_p99_us: float
    iteration_cap: int
    working_set_cap: int
    period_us: float
    at_iteration_cap: int     # samples with qp_status 1
    at_working_set_cap: int   # samples with qp_status 3
    infeasible: int           # samples with qp_status 2
    warned: int               # samples with any qp_status but 0 (GPCGEN_WARN_QP_NOT_SOLVED)
    over_period: int          # samples whose step time exceeds the sampling period


def working_set_cap(settings) -> int:
    """The active set's most bounds of a loop of ``settings`` (:class:`controllers.loop.model.LoopSettings`).

    ``qp_cap`` when positive and below the unknowns ``Nu nu + ns`` (``ns`` the finite sides of the
    soft bounds), else the unknowns, as ``gpcgen_bounds_setup`` resolves it; 0 for the interior
    point (``solver`` riccati), which has no working set.
    """
    if settings.gpc_solver == "riccati":
        return 0
    nu = settings.Qu.shape[0]
    ns = 0
    if settings.soft:
        ns = sum(int(np.count_nonzero(np.isfinite(z))) for z in (settings.z_min, settings.z_max) if z is not None)
    nv = settings.Nu * nu + ns
    return int(settings.qp_cap) if 0 < settings.qp_cap < nv else int(nv)


def reduce_samples(s: SampleStats) -> Worst:
    """The largest iterations, working set and step time of one run, where they occurred, and the
    samples at a cap; the first sample when the largest value occurs more than once.

    Step times that are not finite (a run stopped early) are left out of the time figures.
    """
    its = np.asarray(s.iterations)
    act = np.asarray(s.active)
    st = np.asarray(s.status, dtype=int)
    t = np.asarray(s.times_us, dtype=float)
    if not (its.size == act.size == st.size == t.size) or its.size == 0:
        raise ValueError(f"{s.where}: expected per-sample arrays of one length >= 1, got {its.size}, {act.size}, "
                         f"{st.size}, {t.size}")
    finite = np.isfinite(t)
    tt = np.where(finite, t, -np.inf)
    k_t = int(np.argmax(tt))
    return Worst(where=s.where, source=s.source, samples=int(its.size),
                 iterations_max=int(np.max(its)), iterations_at=int(np.argmax(its)),
                 active_max=int(np.max(act)), active_at=int(np.argmax(act)),
                 time_max_us=float(tt[k_t]) if finite.any() else float("nan"), time_at=k_t,
                 time_p99_us=float(np.percentile(t[finite], 99)) if finite.any() else float("nan"),
                 iteration_cap=int(s.iteration_cap), working_set_cap=int(s.working_set_cap),
                 period_us=float(s.period_us),
                 at_iteration_cap=int(np.count_nonzero(st == AT_ITERATION_CAP)),
                 at_working_set_cap=int(np.count_nonzero(st == AT_WORKING_SET_CAP)),
                 infeasible=int(np.count_nonzero(st == INFEASIBLE)), warned=int(np.count_nonzero(st != 0)),
                 over_period=int(np.count_nonzero(t[finite] > s.period_us)))


def overall(worsts: list[Worst]) -> dict:
    """The worst over runs: the run of each largest figure (the first run on a tie; step times per
    source, since the sources time different things) and the samples at each cap, summed.

    Returns
    -------
    dict
        ``iterations``, ``active``: the :class:`Worst` holding the largest; ``time_max``, ``time_p99``:
        source -> the :class:`Worst` holding the largest; ``samples``, ``at_iteration_cap``,
        ``at_working_set_cap``, ``infeasible``, ``warned``: totals over the runs.
    """
    if not worsts:
        raise ValueError("expected at least one run")

    def first_max(ws, key):
        return max(ws, key=key)  # max keeps the first of equal keys

    out = {"iterations": first_max(worsts, lambda w: w.iterations_max),
           "active": first_max(worsts, lambda w: w.active_max), "time_max": {}, "time_p99": {}}
    for src in dict.fromkeys(w.source for w in worsts):
        ws = [w for w in worsts if w.source == src and np.isfinite(w.time_max_us)]
        if ws:
            out["time_max"][src] = first_max(ws, lambda w: w.time_max_us)
            out["time_p99"][src] = first_max(ws, lambda w: w.time_p99_us)
    for key in ("samples", "at_iteration_cap", "at_working_set_cap", "infeasible", "warned"):
        out[key] = sum(getattr(w, key) for w in worsts)
    return out


def constrained_scenarios() -> tuple[list[str], list[str]]:
    """The shipped robot scenarios with a constrained GPC, and the shipped scenarios of other kinds
    with a constrained controller (which this module does not run; none is shipped)."""
    from controllers.experiments.registry import load
    from controllers.experiments.scenario_file import shipped_scenarios

    robot, other = [], []
    for name in shipped_scenarios():
        kind, spec = load(name)
        if kind.name == "robot":
            if _constrained_gpcs(spec):
                robot.append(name)
        elif any(getattr(c, "constraints", None) is not None for c in getattr(spec, "controllers", ())):
            other.append(name)
    return robot, other


def _constrained_gpcs(sc) -> list[str]:
    return [n for n, g in sc.gpc.items() if g.constraints is not None or g.limits is not None]


def scenario_stats(name: str, quick: bool = False, progress=None, repeats: int | None = None) -> list[SampleStats]:
    """Run the constrained GPCs of the robot scenario ``name`` on the compiled loop (its own run
    function) ``repeats`` times each (default :data:`SCENARIO_REPEATS`, once with ``quick``) and return
    their per-sample figures (:func:`stats_from_runs`); ``quick`` runs :data:`QUICK_DURATION` seconds."""
    from controllers.experiments.robot import _spec, loop_settings, run_controller
    from controllers.experiments.robot_scenario import load_robot_scenario, prepare

    sc = load_robot_scenario(name)
    if quick:
        sc = dataclasses.replace(sc, duration=min(sc.duration, QUICK_DURATION))
    prep = prepare(sc)
    repeats = (1 if quick else SCENARIO_REPEATS) if repeats is None else repeats
    out = []
    for g in _constrained_gpcs(sc):
        settings = loop_settings(prep, g, _spec(prep, sc.gpc[g].model))
        if not settings.constrained:  # a table whose entries resolve to no bound
            continue
        runs = [run_controller(prep, f"gpc-{g}", "c", progress)[0] for _ in range(repeats)]
        out.append(stats_from_runs(f"{name} gpc-{g}", runs, settings))
    return out


def stats_from_runs(where: str, runs: list, settings) -> SampleStats:
    """:class:`SampleStats` of repeated runs of one constrained scenario GPC (``ControllerRun`` of the
    compiled loop) and its settings: the runs' statistics, and each sample's least step time.

    Raises
    ------
    RuntimeError
        The runs' iterations, active sets or statuses differ (the runs did not repeat the same steps).
    """
    keys = ("iterations", "active", "status")
    first = {k: np.asarray(runs[0].record[k]) for k in keys}
    for r in runs[1:]:
        if any(not np.array_equal(first[k], np.asarray(r.record[k]), equal_nan=True) for k in keys):
            raise RuntimeError(f"{where}: the repeated runs took different QP steps")
    t = np.min(np.array([np.asarray(r.step_times, dtype=float) for r in runs]), axis=0)
    return SampleStats(where=where, source="scenario", iterations=first["iterations"].astype(int),
                       active=first["active"].astype(int), status=first["status"].astype(int), times_us=1e6 * t,
                       iteration_cap=int(settings.qp_max_iter), working_set_cap=working_set_cap(settings),
                       period_us=1e6 * settings.Ts)


def bench_stats(qp) -> list[SampleStats]:
    """:class:`SampleStats` of the bounded rows of a constrained benchmark (``QPBench.samples``)."""
    out = []
    for (N, Nu, case), d in qp.samples.items():
        s = d["settings"]
        out.append(SampleStats(where=f"bench N={N} Nu={Nu} {case}", source="bench",
                               iterations=np.asarray(d["iterations"], dtype=int),
                               active=np.asarray(d["active"], dtype=int), status=np.asarray(d["status"], dtype=int),
                               times_us=np.asarray(d["times_us"], dtype=float), iteration_cap=int(s.qp_max_iter),
                               working_set_cap=working_set_cap(s), period_us=1e6 * s.Ts))
    return out


def collect(qp=None, quick: bool = False, progress=None) -> tuple[list[Worst], list[str]]:
    """The worst case of every constrained scenario's constrained GPCs and of ``qp``'s bounded rows
    (a ``QPBench``; None: the scenarios alone), and notes (scenarios not covered)."""
    robot, other = constrained_scenarios()
    stats = [] if qp is None else bench_stats(qp)
    for name in robot:
        if progress is not None:
            runs = f"the first {QUICK_DURATION:g} s, once" if quick else f"{SCENARIO_REPEATS} runs"
            progress(f"  worst case: {name} ({runs}) ...")
        stats += scenario_stats(name, quick, progress)
    notes = [f"not covered (not a robot scenario): {', '.join(other)}"] if other else []
    return [reduce_samples(s) for s in stats], notes


def _cap(v: int) -> str:
    return str(v) if v else "-"


def format_worst(worsts: list[Worst], notes: list[str] = (), quick: bool = False) -> str:
    """The per-run table and the worst case over all runs beside the caps (module docstring)."""
    n = max(len("run"), *(len(w.where) for w in worsts))
    head = (f"{'run':<{n}} {'samples':>7} {'iter max (k)':>13} {'iter cap':>8} {'active max (k)':>14} "
            f"{'ws cap':>6} {'at cap it/ws/inf':>16} {'max us (k)':>16} {'p99 us':>8}")
    lines = ["measured worst case of the constrained controllers (compiled loop, double precision)", head,
             "-" * len(head)]
    for w in worsts:
        lines.append(f"{w.where:<{n}} {w.samples:>7} {f'{w.iterations_max} ({w.iterations_at})':>13} "
                     f"{w.iteration_cap:>8} {f'{w.active_max} ({w.active_at})':>14} {_cap(w.working_set_cap):>6} "
                     f"{f'{w.at_iteration_cap}/{w.at_working_set_cap}/{w.infeasible}':>16} "
                     f"{f'{w.time_max_us:.1f} ({w.time_at})':>16} {w.time_p99_us:8.1f}")
    o = overall(worsts)
    it, ac = o["iterations"], o["active"]
    label = {"bench": "gpcgen_step, bench rows", "scenario": "step from Python, scenarios"}
    m = max([len("working set (active bounds)")] + [len(f"step time max us ({label[src]})") for src in o["time_max"]])
    head = f"{'worst case':<{m}} {'largest':>9} {'cap':>9} {'samples at it':>13}  where"
    lines += ["", head, "-" * (len(head) + n),
              f"{'QP iterations':<{m}} {it.iterations_max:>9} {it.iteration_cap:>9} {o['at_iteration_cap']:>13}  "
              f"{it.where}, sample {it.iterations_at}",
              f"{'working set (active bounds)':<{m}} {ac.active_max:>9} {_cap(ac.working_set_cap):>9} "
              f"{o['at_working_set_cap']:>13}  {ac.where}, sample {ac.active_at}"]
    for src, w in o["time_max"].items():
        over = sum(x.over_period for x in worsts if x.source == src)
        p = o["time_p99"][src]
        lines += [f"{f'step time max us ({label[src]})':<{m}} {w.time_max_us:>9.1f} {f'Ts {w.period_us:g}':>9} "
                  f"{over:>13}  {w.where}, sample {w.time_at}",
                  f"{f'step time p99 us ({label[src]})':<{m}} {p.time_p99_us:>9.1f} {f'Ts {p.period_us:g}':>9} "
                  f"{'':>13}  {p.where}"]
    lines += [
        "",
        f"{len(worsts)} runs, {o['samples']} samples; qp_status != 0 (GPCGEN_WARN_QP_NOT_SOLVED) at {o['warned']} "
        f"samples ({o['at_iteration_cap']} at the iteration cap, {o['at_working_set_cap']} at the working-set cap, "
        f"{o['infeasible']} without a feasible step);",
        "at a cap the step is made with the first move projected onto the first step's hard bounds "
        "(docs/solvers.md section 7).",
        "iter = active-set changes in a step, active = bounds in its final working set, (k) = the sample of the "
        "largest; ws cap = gpcgen_dims.qp_cap as resolved (the unknowns Nu nu + ns by default);",
        "the cap of a step time is the sampling period Ts (us), and 'samples at it' counts the steps above it;",
        "bench: the ctypes call less its own cost; scenarios: the controller's whole step timed from Python (an "
        f"upper bound of the C step), {1 if quick else SCENARIO_REPEATS} runs each; a sample's time is its least "
        "over the repeated runs (the bench's rounds).",
    ]
    if quick:
        lines.append(f"quick: each scenario's first {QUICK_DURATION:g} s and the bench's quick rows only (a smoke run, "
                     f"not the worst case).")
    lines += list(notes)
    return "\n".join(lines)


def worst_as_dict(worsts: list[Worst], notes: list[str] = ()) -> dict:
    """The ``--json`` payload of the worst case: each run's figures and the totals."""
    o = overall(worsts)
    return {"runs": [asdict(w) for w in worsts], "notes": list(notes),
            "largest": {"iterations": o["iterations"].where, "active": o["active"].where,
                        "time_max": {k: w.where for k, w in o["time_max"].items()},
                        "time_p99": {k: w.where for k, w in o["time_p99"].items()}},
            **{k: o[k] for k in ("samples", "at_iteration_cap", "at_working_set_cap", "infeasible", "warned")}}
