"""Constrained rows of ``gpcgen bench controller --backend c``: the compiled loop's QP, and DAQP and OSQP on it.

On ``platform-4rrr``, global model (the robot case of :mod:`controllers.bench.robot_cases`:
incremental GPC, corrector-predictor, 1 kHz, the quintic move and the input disturbance), at
N = 10 / Nu = 5 and N = 20 / Nu = 19, the compiled loop (:class:`controllers.loop.binding.CLoop`) runs
the closed loop with the CasADi plant once without bounds and once per bound case of
:data:`CASES` (loose bounds that never bind, bounds on the increments that bind at a few samples,
tight bounds on inputs and increments that bind at many), in interleaved rounds. Only the ctypes
call of ``gpcgen_step`` is timed (``time.perf_counter_ns``); the call's own cost, measured on a
call that returns at once (``y = NULL``), is subtracted. Every step's ``qp_iterations``,
``qp_active`` and ``qp_status`` come from ``gpcgen_stats``; the active-set sizes measured are printed,
and each bounded run's per-sample figures are kept (:attr:`QPBench.samples`) for the worst case of
:mod:`controllers.bench.worst_case`. A step that returns ``GPCGEN_WARN_QP_NOT_SOLVED`` (a cap reached)
is made and counted, not an error.

The QP part (everything the bounds add after the QR factor the unconstrained law computes anyway:
the least-distance rows, the bound vectors, the feasibility check, the solve) is measured as the
paired difference of step times: at sample ``k``, the constrained step's time minus the
unconstrained step's, each the least over the rounds. The two loops do the same model, ZOH, Kalman
and QR work (dense, data-independent operation counts), so the difference is the QP's.

At samples where the loop's QP ran, the same QP is exported from the numpy GPC
(:class:`controllers.gpc.controller.GPC` built with the loop's model of that sample, solved at its estimate
with its ``u(k-1)``): the dense condensed Hessian ``H = M^T M`` (``M = [Qy G; Qu]`` over the
criterion rows), the gradient, the increments as simple bounds and the cumulative-input rows. DAQP
(``daqp.solve``, cold) and OSQP (``eps 1e-9``, polished with 20 refinement steps, cold) solve it many times: the median of
their setup plus solve measured around the call, and of the times they report themselves. Their
solutions are compared with the numpy GPC's sequence, and that with the compiled loop's move.

Targets, printed as met or short: no bound active, the median step within 10 % of the
unconstrained one; bounds active at N = 20 / Nu = 19, the median over the samples whose QP ran
at most twice the unconstrained median; the QP part faster than DAQP's own setup plus solve at
both sizes. Memory targets (``gpcgen_memsize``, no time): the loop with the bounds at N = 20 /
Nu = 19 within :data:`MEMORY_FACTOR` times the unconstrained loop's, and the constrained global GPC
of :data:`EXPORT_CASE` as ``gpcgen export --precision single`` sizes it within
:data:`EXPORT_MEMORY` bytes.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["CASES", "SIZES", "QPBenchRow", "PeerRow", "Replay", "run_qp_benchmarks", "format_qp_rows"]

#: Bound cases: name -> (|u| bound in V, |du| bound in V); the unconstrained run peaks near 2.7 V and 2.3 V.
CASES = {"none": (24.0, 8.0), "few": (24.0, 1.5), "many": (2.0, 0.5)}
#: (N, Nu) of the constrained rows.
SIZES = ((10, 5), (20, 19))
INACTIVE_FACTOR = 1.10
ACTIVE_FACTOR = 2.0
AGREEMENT = 1e-6
#: The loop's memory with bounds at most this times the unconstrained loop's (N = 20, Nu = 19).
MEMORY_FACTOR = 1.5
#: (scenario, controller) exported in single precision, and its controller memory's limit (bytes).
EXPORT_CASE = ("robot-s-curve-limits", "gpc-global-constrained")
EXPORT_MEMORY = 64 * 1024


@dataclass
class QPBenchRow:
    N: int
    Nu: int
    case: str
    u_bound: float
    du_bound: float
    samples: int            # timed samples (the first left out)
    qp_samples: int         # samples whose QP ran (the unconstrained sequence broke a bound)
    median_us: float        # over the samples whose QP ran (all samples for "none"/unconstrained)
    p99_us: float
    max_us: float
    all_median_us: float    # over all samples
    iterations_median: float
    iterations_max: int
    active_median: float
    active_max: int
    qp_part_us: float       # median paired difference at the samples whose QP ran (all for "none")
    ratio: float            # median_us / unconstrained median


@dataclass
class PeerRow:
    N: int
    Nu: int
    case: str
    qps: int
    ours_us: float          # our QP part at the same samples (paired difference, median)
    daqp_call_us: float
    daqp_own_us: float      # DAQP's reported setup + solve
    daqp_iterations: float
    osqp_call_us: float
    osqp_own_us: float      # OSQP's reported setup + solve
    osqp_solve_us: float    # OSQP's reported solve
    diff_daqp: float        # max |x_daqp - x_ours|
    diff_osqp: float
    diff_c: float           # max |first move of the numpy GPC - the compiled loop's move|


@dataclass
class QPBench:
    rows: list
    peers: list
    overhead_us: float
    targets: list = field(default_factory=list)
    note: str = ""
    memory: list = field(default_factory=list)  # (N, Nu, unconstrained bytes, with the bounds' bytes)
    export_memory: int = 0                       # gpcgen_memsize of EXPORT_CASE in single precision
    #: (N, Nu, case) of each bounded run -> its per-sample figures: ``times_us`` (each sample's least
    #: over the rounds, which repeat the same steps), ``iterations``, ``active``, ``status``
    #: (``gpcgen_stats.qp_status``) and the loop's ``settings``
    samples: dict = field(default_factory=dict)


def peers_missing() -> str:
    """Empty when DAQP and OSQP can be imported, else the names of those that cannot."""
    import importlib.util

    return ", ".join(name for name in ("daqp", "osqp") if importlib.util.find_spec(name) is None)


@dataclass
class Replay:
    """One sample of a closed loop stepped ``repeats`` more times, each from the controller's memory
    as it was before the sample (the memory is the caller's, so a copy of it is the whole state):
    the step timed as the peers are, again and again on one problem, where the closed loop times it
    once between the simulation's own work. Every repeat must give the loop's input to the bit."""

    sample: int
    repeats: int
    ns: np.ndarray | None = None    # the repeats' step times (ns), filled by the run


def _replay(lib, ctl, cl, saved, args, u, replay: Replay):
    """The repeats of ``replay`` after the loop's step at its sample (``u`` its input, ``args`` the
    step's pointers, ``saved`` the memory before the step); the memory ends as the loop's step left
    it."""
    import ctypes

    step, size, kept = lib.lib.gpcgen_step, cl.memsize, u.copy()
    after = ctypes.create_string_buffer(size)
    ctypes.memmove(after, cl._mem, size)
    ns = np.zeros(replay.repeats, dtype=np.int64)
    clock = time.perf_counter_ns
    for r in range(replay.repeats):
        ctypes.memmove(cl._mem, saved, size)
        t0 = clock()
        step(ctl, *args)
        ns[r] = clock() - t0
        if not np.array_equal(u, kept):
            raise RuntimeError(f"replay of sample {replay.sample}: repeat {r} gave another input")
    ctypes.memmove(cl._mem, after, size)
    replay.ns = ns


def _closed_loop(lib, setup, settings, samples: int, record: bool, replay: Replay | None = None):
    """One closed-loop run with the compiled loop: step times (ns), iterations, active-set sizes, with
    ``record`` the QP data, and each step's ``qp_status`` (a step at a cap is made, not an error);
    with ``replay``, its sample also stepped again from its state (:class:`Replay`)."""
    import ctypes

    from controllers.loop.binding import WARN_QP_NOT_SOLVED, CLoop, _ptr
    from controllers.engine.harness import NoiseGenerator

    sc, spec, N = setup.scenario, setup.spec, settings.N
    cl = CLoop(lib, spec, settings)
    step = lib.lib.gpcgen_step
    ctl = cl._ctl
    noise = NoiseGenerator(sc.seed)
    k_d, d = setup.dist_input[0]
    X = setup.X0.copy()
    y = np.zeros(spec.ny)
    u = np.zeros(spec.nu)
    W = np.ascontiguousarray(setup.W, dtype=float)
    yp, up = _ptr(y), _ptr(u)
    times = np.zeros(samples, dtype=np.int64)
    its = np.zeros(samples, dtype=int)
    act = np.zeros(samples, dtype=int)
    qs = np.zeros(samples, dtype=int)
    rec = []
    clock = time.perf_counter_ns
    for k in range(samples):
        if k > 0:
            X = np.array(setup.plant(X, u + (d if k - 1 >= k_d else 0.0), sc.Ts), dtype=float).ravel()
        y[:] = spec.C @ X + np.array([sc.plant_noise * noise.normal() for _ in range(spec.ny)])
        wk = W[k + 1:k + 1 + N]
        wp = _ptr(wk)
        if record:
            A, B, e = cl.model_matrices()
            before = (A, B, e, cl.input)
        replaying = replay is not None and k == replay.sample
        if replaying:
            saved = ctypes.create_string_buffer(cl.memsize)
            ctypes.memmove(saved, cl._mem, cl.memsize)
        t0 = clock()
        status = step(ctl, yp, wp, up)
        times[k] = clock() - t0
        if status not in (0, WARN_QP_NOT_SOLVED):
            raise RuntimeError(f"gpcgen_step at sample {k}: {lib.status_name(status)}")
        if replaying:
            _replay(lib, ctl, cl, saved, (yp, wp, up), u, replay)
        st = cl.stats()
        its[k], act[k], qs[k] = st["qp_iterations"], st["qp_active"], st["qp_status"]
        if record:
            rec.append((*before, cl.estimate, wk.copy(), cl.move))
    return times, its, act, rec, qs


def _call_overhead(lib, setup, settings, calls: int = 20000) -> float:
    """Median ns of a ``gpcgen_step`` call that returns at once (``y = NULL``): the ctypes cost."""
    return call_overhead_ns(lib, setup.spec, settings, calls)


def call_overhead_ns(lib, spec, settings, calls: int) -> float:
    """Median ns of ``calls`` calls of ``gpcgen_step`` that return at once (``y = NULL``) on a loop of
    ``spec`` and ``settings``: the cost of a ctypes call, subtracted from measured step times."""
    from controllers.loop.binding import CLoop, _ptr

    cl = CLoop(lib, spec, settings)
    w = np.zeros((settings.N, spec.ny))
    u = np.zeros(spec.nu)
    step, ctl, wp, up = lib.lib.gpcgen_step, cl._ctl, _ptr(w), _ptr(u)
    clock = time.perf_counter_ns
    t = np.zeros(calls, dtype=np.int64)
    for i in range(calls):
        t0 = clock()
        step(ctl, None, wp, up)
        t[i] = clock() - t0
    return float(np.median(t))


def _settings(setup, case: str | None):
    import dataclasses

    if case is None:
        return setup.settings
    ub, dub = CASES[case]
    nu = setup.spec.nu
    return dataclasses.replace(setup.settings, u_min=np.full(nu, -ub), u_max=np.full(nu, ub),
                               du_min=np.full(nu, -dub), du_max=np.full(nu, dub))


def _export_qp(setup, settings, sample):
    """The QP of one sample from the numpy GPC: ``(H, f, A, lo, hi, ours, first)``, simple bounds first."""
    from controllers.gpc.controller import GPC

    A, B, e, u_prev, xhat, w, _ = sample
    s, C = settings, setup.spec.C
    g = GPC(A, B, C, N=s.N, Nu=s.Nu, N0=s.N0, Qy=s.Qy, Qu=s.Qu, incremental=s.incremental, u_min=s.u_min,
            u_max=s.u_max, du_min=s.du_min, du_max=s.du_max, max_iter=s.qp_max_iter)
    fe = np.zeros((s.N, C.shape[0]))  # the affine term's free response, as the loop shifts the reference
    x = np.zeros(A.shape[0])
    for i in range(s.N):
        x = A @ x + e
        fe[i] = C @ x
    ref = w - fe
    sol = g.solve(xhat, ref, u_prev=u_prev)
    ny, nu, n = C.shape[0], B.shape[1], s.Nu * B.shape[1]
    f = g.F @ xhat
    rows = [g.Qy_step @ g.G[i * ny:(i + 1) * ny] for i in range(s.N0, s.N)]
    b = [g.Qy_step @ (ref[i] - f[i * ny:(i + 1) * ny]) for i in range(s.N0, s.N)]
    M = np.vstack(rows + [np.kron(np.eye(s.Nu), g.Qu_step)])
    rhs = np.concatenate(b + [np.zeros(n)])
    H = M.T @ M
    grad = -M.T @ rhs
    L = np.kron(np.tril(np.ones((s.Nu, s.Nu))), np.eye(nu))  # u(k+j) - u(k-1) = sum of the increments
    lo = np.concatenate([np.tile(s.du_min, s.Nu), np.tile(s.u_min - u_prev, s.Nu)])
    hi = np.concatenate([np.tile(s.du_max, s.Nu), np.tile(s.u_max - u_prev, s.Nu)])
    return H, grad, L, lo, hi, np.array(sol.sequence).ravel(), np.array(sol.move)


def _median_time(fn, repeats: int) -> tuple[float, list]:
    out, ts = [], []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        out.append(fn())
        ts.append(time.perf_counter_ns() - t0)
    return statistics.median(ts) / 1e3, out


def _peers(qps, repeats: int, osqp_too: bool = True) -> dict:
    """DAQP and OSQP on each exported QP: median times (us), iterations, the largest disagreement.

    ``osqp_too`` false runs DAQP alone (OSQP's figures are then nan).
    """
    import daqp
    import osqp
    from scipy import sparse

    res = {k: [] for k in ("daqp_call", "daqp_own", "daqp_it", "osqp_call", "osqp_own", "osqp_solve")}
    diff_d = diff_o = diff_c = 0.0
    for H, f, L, lo, hi, ours, first, move_c in qps:
        n = H.shape[0]
        Hc, fc, Lc = np.ascontiguousarray(H), np.ascontiguousarray(f), np.ascontiguousarray(L)
        hic, loc = np.ascontiguousarray(hi), np.ascontiguousarray(lo)
        sense = np.zeros(hi.size, dtype=np.int32)

        def run_daqp():
            return daqp.solve(Hc, fc, Lc, hic, loc, sense.copy())

        t, out = _median_time(run_daqp, repeats)
        x, _, flag, info = out[-1]
        if flag < 1:
            raise RuntimeError(f"daqp: exit flag {flag}")
        res["daqp_call"].append(t)
        res["daqp_own"].append(statistics.median((o[3]["setup_time"] + o[3]["solve_time"]) * 1e6 for o in out))
        res["daqp_it"].append(info["iterations"])
        diff_d = max(diff_d, float(np.max(np.abs(np.asarray(x) - ours))))
        diff_c = max(diff_c, float(np.max(np.abs(first - move_c))))
        if not osqp_too:
            for k in ("osqp_call", "osqp_own", "osqp_solve"):
                res[k].append(float("nan"))
            diff_o = float("nan")
            continue
        P = sparse.triu(sparse.csc_matrix(H), format="csc")
        Aos = sparse.csc_matrix(np.vstack([np.eye(n), L]))

        def run_osqp():
            prob = osqp.OSQP()
            prob.setup(P, f, Aos, lo, hi, eps_abs=1e-9, eps_rel=1e-9, polishing=True, polish_refine_iter=20,
                       max_iter=1_000_000, verbose=False)
            return prob.solve()

        t, out = _median_time(run_osqp, repeats)
        r = out[-1]
        res["osqp_call"].append(t)
        res["osqp_own"].append(statistics.median((o.info.setup_time + o.info.solve_time) * 1e6 for o in out))
        res["osqp_solve"].append(statistics.median(o.info.solve_time * 1e6 for o in out))
        diff_o = max(diff_o, float(np.max(np.abs(np.asarray(r.x) - ours))))
    out = {k: float(statistics.median(v)) for k, v in res.items()}
    out.update(diff_daqp=diff_d, diff_osqp=diff_o, diff_c=diff_c)
    return out


def export_memory() -> int:
    """``gpcgen_memsize`` of :data:`EXPORT_CASE`'s controller in single precision, as ``gpcgen export`` sizes it."""
    from controllers.experiments.registry import export_case
    from controllers.experiments.scenario_file import scenario_path
    from controllers.export.folder import _loop_memory
    from controllers.loop.build import default_build_dir

    case = export_case(scenario_path(EXPORT_CASE[0]), EXPORT_CASE[1], default_build_dir() / "export")
    return _loop_memory(case, True)[0]


def _row(N, Nu, case, t_best, its, act, qp_part, unc_median):
    solved = (its > 0) | (act > 0)
    ran = solved if case not in (None, "none") else np.ones(its.size, dtype=bool)
    t = t_best[ran] if ran.any() else t_best
    ub, dub = CASES[case] if case is not None else (np.inf, np.inf)
    med = float(np.median(t))
    return QPBenchRow(N=N, Nu=Nu, case=case or "unconstrained", u_bound=ub, du_bound=dub, samples=int(t_best.size),
                      qp_samples=int(np.count_nonzero(solved)), median_us=med,
                      p99_us=float(np.percentile(t, 99)), max_us=float(t.max()),
                      all_median_us=float(np.median(t_best)),
                      iterations_median=float(np.median(its[ran])) if ran.any() else 0.0,
                      iterations_max=int(its.max()), active_median=float(np.median(act[ran])) if ran.any() else 0.0,
                      active_max=int(act.max()),
                      qp_part_us=float(np.median(qp_part[ran])) if qp_part is not None and ran.any() else 0.0,
                      ratio=med / unc_median if unc_median else 1.0)


def run_qp_benchmarks(quick: bool = False, build_dir: Path | None = None, progress=None) -> QPBench:
    """The constrained rows and the peers; ``quick`` runs fewer samples, rounds and peer repeats."""
    from controllers.bench.compiled_loop import _setup
    from controllers.loop.binding import CLibrary, CLoop
    from controllers.loop.build import build_library, default_build_dir

    build = Path(build_dir) if build_dir is not None else default_build_dir()
    samples = 400 if quick else 2001
    rounds = 1 if quick else 5
    n_qps = 3 if quick else 20
    repeats = 20 if quick else 200
    rows, peers, overhead, memory = [], [], [], []
    samples_of = {}
    missing = peers_missing()
    for N, Nu in SIZES:
        setup = _setup("platform-4rrr", "global", N, Nu, build)
        lib = CLibrary(build_library([setup.spec], build))
        overhead.append(_call_overhead(lib, setup, setup.settings, 2000 if quick else 20000))
        memory.append((N, Nu, CLoop(lib, setup.spec, setup.settings).memsize,
                       CLoop(lib, setup.spec, _settings(setup, "many")).memsize))  # every case: the same
        cases = (None, *CASES)
        times = {c: [] for c in cases}
        stats, recs, status = {}, {}, {}
        for r in range(rounds):
            for c in cases:
                t, its, act, rec, qs = _closed_loop(lib, setup, _settings(setup, c), samples, record=(r == 0))
                times[c].append(t[1:])
                if r == 0:
                    stats[c], recs[c], status[c] = (its[1:], act[1:]), rec[1:], qs[1:]
                elif not np.array_equal(its[1:], stats[c][0]):  # the per-sample least time needs the same steps
                    raise RuntimeError(f"N={N} Nu={Nu} {c}: round {r} took other QP steps than round 0")
        o = statistics.median(overhead[-1:])
        best = {c: (np.min(np.array(times[c]), axis=0) - o) / 1e3 for c in cases}
        least = {c: (min(times[c], key=lambda a: float(np.median(a))) - o) / 1e3 for c in cases}
        unc = float(np.median(least[None]))
        for c in cases:
            its, act = stats[c]
            part = None if c is None else best[c] - best[None]
            row = _row(N, Nu, c, least[c], its, act, part, unc)
            rows.append(row)
            if c is not None:
                samples_of[(N, Nu, c)] = {"times_us": best[c], "iterations": its, "active": act,
                                          "status": status[c], "settings": _settings(setup, c)}
            if progress is not None:
                progress(row)
        for c in ("few", "many") if not missing else ():
            its, act = stats[c]
            idx = np.flatnonzero((its > 0) | (act > 0))
            if idx.size == 0:
                continue
            pick = idx[np.unique(np.linspace(0, idx.size - 1, min(n_qps, idx.size)).astype(int))]
            qps = [(*_export_qp(setup, _settings(setup, c), recs[c][k]), recs[c][k][6]) for k in pick]
            p = _peers(qps, repeats)
            ours = float(np.median((best[c] - best[None])[pick]))
            peers.append(PeerRow(N=N, Nu=Nu, case=c, qps=len(qps), ours_us=ours, daqp_call_us=p["daqp_call"],
                                 daqp_own_us=p["daqp_own"], daqp_iterations=p["daqp_it"],
                                 osqp_call_us=p["osqp_call"], osqp_own_us=p["osqp_own"],
                                 osqp_solve_us=p["osqp_solve"], diff_daqp=p["diff_daqp"],
                                 diff_osqp=p["diff_osqp"], diff_c=p["diff_c"]))
    bench = QPBench(rows=rows, peers=peers, overhead_us=float(np.median(overhead)) / 1e3,
                    note=f"peers not run: {missing} not installed (pip install -e '.[bench]')" if missing else "",
                    memory=memory, export_memory=export_memory(), samples=samples_of)
    bench.targets = _targets(bench)
    return bench


def _targets(b: QPBench) -> list:
    out = []
    by = {(r.N, r.Nu, r.case): r for r in b.rows}
    for N, Nu in SIZES:
        r = by.get((N, Nu, "none"))
        if r is not None:
            out.append((f"N={N} Nu={Nu} no bound active: median <= {INACTIVE_FACTOR:g} x unconstrained "
                        f"({r.median_us:.1f} us = {r.ratio:.2f} x)", r.ratio <= INACTIVE_FACTOR))
    for c in ("few", "many"):
        r = by.get((20, 19, c))
        if r is not None and r.qp_samples:
            out.append((f"N=20 Nu=19 bounds active ({c}): median <= {ACTIVE_FACTOR:g} x unconstrained "
                        f"({r.median_us:.1f} us = {r.ratio:.2f} x)", r.ratio <= ACTIVE_FACTOR))
    for N, Nu in SIZES:
        ps = [p for p in b.peers if (p.N, p.Nu) == (N, Nu)]
        for p in ps:
            out.append((f"N={N} Nu={Nu} ({p.case}): QP part faster than DAQP setup + solve "
                        f"({p.ours_us:.1f} us vs {p.daqp_own_us:.1f} us)", p.ours_us < p.daqp_own_us))
    for N, Nu, free, bounded in b.memory:
        if (N, Nu) == (20, 19):
            out.append((f"memory N={N} Nu={Nu} with the bounds: <= {MEMORY_FACTOR:g} x unconstrained "
                        f"({bounded} B = {bounded / free:.2f} x {free} B)", bounded <= MEMORY_FACTOR * free))
    if b.export_memory:
        v = b.export_memory
        out.append((f"memory {EXPORT_CASE[0]} {EXPORT_CASE[1]}, exported in single precision: "
                    f"<= {EXPORT_MEMORY // 1024} KiB ({v} B = {v / 1024:.1f} KiB)", v <= EXPORT_MEMORY))
    return out


def format_qp_rows(b: QPBench) -> str:
    """The constrained rows, the peers' table, their agreement and the targets as met or SHORT."""
    head = (f"{'N':>3} {'Nu':>3} {'bounds':<13} {'|u|':>5} {'|du|':>5} {'QP ran':>9} {'median':>8} {'p99':>8} "
            f"{'max':>8} {'ratio':>6} {'QP part':>8} {'iter med/max':>12} {'active med/max':>14}")
    lines = [head, "-" * len(head)]
    for r in b.rows:
        lines.append(
            f"{r.N:>3} {r.Nu:>3} {r.case:<13} {r.u_bound:5g} {r.du_bound:5g} {r.qp_samples:>4}/{r.samples:<4} "
            f"{r.median_us:7.1f}u {r.p99_us:7.1f}u {r.max_us:7.1f}u {r.ratio:5.2f}x {r.qp_part_us:7.1f}u "
            f"{r.iterations_median:6.0f}/{r.iterations_max:<5} {r.active_median:7.0f}/{r.active_max:<6}")
    lines += [
        "",
        "platform-4rrr global model, the robot case's closed loop at 1 kHz (CasADi plant, CLoop); times per",
        "gpcgen_step in microseconds, the ctypes call timed (its own cost, "
        f"{b.overhead_us:.2f} us on a call that returns at once, subtracted);",
        "median/p99/max over the samples whose QP ran (all samples for 'none' and 'unconstrained'), from the least",
        "disturbed round; ratio = median / unconstrained median; QP part = median of the paired per-sample",
        "difference constrained - unconstrained step (each the least over the rounds); active = bounds in the",
        "final working set (of 2 Nu nu), iterations = active-set changes, over the samples whose QP ran.",
        "memory (gpcgen_memsize, double): " + ", ".join(f"N={N} Nu={Nu} {free} B unconstrained, {bounded} B with "
                                                         f"the bounds" for N, Nu, free, bounded in b.memory),
        "",
    ]
    head = (f"{'N':>3} {'Nu':>3} {'bounds':<6} {'QPs':>4} {'ours':>8} {'DAQP call':>10} {'DAQP own':>9} {'it':>4} "
            f"{'OSQP call':>10} {'OSQP own':>9} {'OSQP slv':>9} {'DAQP/ours':>9} {'OSQP/ours':>9}")
    lines += [head, "-" * len(head)]
    for p in b.peers:
        lines.append(
            f"{p.N:>3} {p.Nu:>3} {p.case:<6} {p.qps:>4} {p.ours_us:7.1f}u {p.daqp_call_us:9.1f}u {p.daqp_own_us:8.1f}u "
            f"{p.daqp_iterations:4.0f} {p.osqp_call_us:9.1f}u {p.osqp_own_us:8.1f}u {p.osqp_solve_us:8.1f}u "
            f"{p.daqp_own_us / p.ours_us if p.ours_us > 0 else float('inf'):8.1f}x "
            f"{p.osqp_own_us / p.ours_us if p.ours_us > 0 else float('inf'):8.1f}x")
    lines += [
        "",
        "the same QPs (exported from the numpy GPC at samples whose QP ran, evenly spread), solved cold; medians",
        "over the QPs of the median over repeats; call = setup + solve timed around the Python call, own = the",
        "setup + solve times the solver reports (OSQP slv: its solve alone); ours = our QP part at those samples",
        "(warm-started in the loop); ratios use the peers' own times.",
    ]
    for p in b.peers:
        ok = max(p.diff_daqp, p.diff_osqp) <= AGREEMENT
        lines.append(f"agreement N={p.N} Nu={p.Nu} ({p.case}): max |x_DAQP - x_ours| = {p.diff_daqp:.1e}, "
                     f"max |x_OSQP - x_ours| = {p.diff_osqp:.1e} (<= {AGREEMENT:g}: {'yes' if ok else 'NO'}); "
                     f"numpy GPC move vs the compiled loop's: {p.diff_c:.1e}")
    if b.note:
        lines.append(b.note)
    lines.append("targets (constrained):")
    lines += [f"  {text}: {'met' if met else 'SHORT'}" for text, met in b.targets]
    return "\n".join(lines)


def qp_as_dict(b: QPBench) -> dict:
    return {"rows": [asdict(r) for r in b.rows], "peers": [asdict(p) for p in b.peers],
            "overhead_us": b.overhead_us, "note": b.note, "targets": [{"target": t, "met": m} for t, m in b.targets],
            "memory": [{"N": N, "Nu": Nu, "unconstrained": f, "bounded": c} for N, Nu, f, c in b.memory],
            "export_memory": b.export_memory}
