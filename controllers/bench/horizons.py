"""Long horizons in ``gpcgen bench controller --backend c``: step time against N, per solver, and acados.

On ``platform-4rrr``, global model (the robot case of :mod:`controllers.bench.robot_cases`:
incremental GPC, corrector-predictor, 1 kHz, the quintic move), at the prediction horizons
:data:`HORIZONS` (:data:`QUICK_HORIZONS` with ``--quick``) and the control horizons ``Nu = N - 1``
and ``Nu = 5``, for each solver of the compiled loop (:func:`solvers`: ``condensed`` always;
``riccati`` and ``auto`` when :class:`controllers.loop.model.LoopSettings` has a ``solver``
setting), without bounds and with the bounds of :data:`BOUNDS` (those of
:data:`controllers.bench.qp_peers.CASES` that bind at many samples), the C harness runs the closed loop
pinned to one core. A row reports the median, 99th percentile and maximum of ``gpcgen_step`` (the
least disturbed of a few runs without the phase clock; the first sample left out), the median GPC
phase (prediction, factorisation, QP: from a run with the phase clock) and ``gpcgen_memsize``. A
configuration whose memory exceeds :data:`MEMORY_LIMIT` is not run; its row says so.

The growth exponent of a solver is the least-squares slope of ``log time`` against ``log N`` over
its rows with ``Nu = N - 1`` (of the whole step and of the GPC phase). The solvers' runs of a
configuration are interleaved in rounds, so that the machine's slow spells hit them alike.

Peers, at one sample of each configuration (during the move without bounds; the sample with the
most active bounds among the first ones with them), recorded from the compiled loop
(:func:`controllers.bench.qp_peers._closed_loop`) with the condensed solver: acados
(:mod:`controllers.bench.peers.acados_peer`; its ``time_tot``, which includes building and condensing the
QP, so it compares with the whole step) and, with bounds, DAQP and OSQP on the condensed QP of the
numpy GPC (:func:`controllers.bench.qp_peers._peers`; DAQP up to :data:`PEER_QP_N`, OSQP up to
:data:`PEER_OSQP_N`, so that they add a minute, not ten). Their first moves are compared with the
loop's.

Targets, printed as met or SHORT: the GPC phase growing at most like ``N^1.2`` with the Riccati
solver (without bounds); at N = 100 / Nu = 99 the whole step faster than acados' ``time_tot`` on the
same problem, without and with bounds; the ``auto`` choice never slower than the better of the
two solvers by more than 10 %.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.experiments.scenario_file import MAX_HORIZON as SCENARIO_MAX_HORIZON
from modelgen.errors import GpcgenError

__all__ = ["HORIZONS", "QUICK_HORIZONS", "MAX_HORIZON", "MEMORY_LIMIT", "BOUNDS", "HorizonError", "HorizonRow",
           "PeerSample", "HorizonBench", "solvers", "control_horizons", "growth_exponent", "check_horizons",
           "run_horizon_benchmarks", "horizon_targets"]

HORIZONS = (10, 20, 40, 100, 200)
QUICK_HORIZONS = (10, 20)
#: The longest prediction horizon ``--horizons`` may ask for (samples): the scenarios' limit.
MAX_HORIZON = SCENARIO_MAX_HORIZON
#: A configuration that needs more memory (gpcgen_memsize) is not run: no embedded target has it.
MEMORY_LIMIT = 32 * 1024 * 1024
#: The bound case of :data:`controllers.bench.qp_peers.CASES` of the rows with bounds.
BOUNDS = "many"
GROWTH = 1.2
AUTO_FACTOR = 1.10
TARGET_SIZE = (100, 99)
AGREEMENT = 1e-6
#: DAQP takes the condensed QP up to this N (its solve grows like N^3: tens of ms at N = 100).
PEER_QP_N = 100
#: OSQP (ADMM to eps 1e-9, cold) takes it up to this N only: beyond, one solve takes seconds.
PEER_OSQP_N = 20


@dataclass
class HorizonRow:
    solver: str
    case: str               # "unconstrained" or "bounds"
    N: int
    Nu: int
    memory_bytes: int
    samples: int = 0
    median_us: float = float("nan")
    p99_us: float = float("nan")
    max_us: float = float("nan")
    gpc_us: float = float("nan")
    at_bound: int = 0       # samples whose applied input or increment sits on a bound
    skipped: str = ""       # why the row was not run
    takes: str = ""         # the solver the row's loop runs ("auto" resolved); "" when unknown


@dataclass
class PeerSample:
    """The peers on one recorded sample of a configuration (``nan``: not run; see ``note``)."""

    case: str
    N: int
    Nu: int
    sample: int
    active: int             # bounds active in the loop's QP at that sample
    acados_us: float = float("nan")
    acados_p99_us: float = float("nan")
    acados_iterations: float = float("nan")
    acados_diff: float = float("nan")
    acados_posing: str = ""
    daqp_us: float = float("nan")
    osqp_us: float = float("nan")
    daqp_diff: float = float("nan")
    osqp_diff: float = float("nan")
    note: str = ""


@dataclass
class HorizonBench:
    rows: list
    peers: list
    solvers: tuple
    exponents: dict = field(default_factory=dict)   # (solver, case, "step"|"gpc") -> slope
    targets: list = field(default_factory=list)     # (text, met, reason)
    acados_note: str = ""
    peers_note: str = ""


class HorizonError(GpcgenError, ValueError):
    """Horizons the benchmark refuses before it runs (or installs) anything: names ``--horizons``."""


def check_horizons(horizons) -> tuple[int, ...]:
    """``horizons`` as a tuple, refused (key ``--horizons``) when one is not an integer in ``2 .. MAX_HORIZON``.

    Decided before anything runs or is installed: a horizon of 100000 would otherwise build and
    time for hours before its row said anything.
    """
    out = tuple(horizons)
    for N in out:
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 2:
            raise HorizonError(f"--horizons: expected prediction horizons >= 2 (integers), got {N!r}")
        if N > MAX_HORIZON:
            raise HorizonError(f"--horizons: expected prediction horizons of at most {MAX_HORIZON:,} samples, "
                               f"got {N:,}")
    return out


def solvers() -> tuple[str, ...]:
    """The loop's solvers: ``condensed``, and ``riccati`` and ``auto`` when LoopSettings has ``solver``."""
    from controllers.loop.model import LoopSettings

    names = {f.name for f in dataclasses.fields(LoopSettings)}
    return ("condensed", "riccati", "auto") if "solver" in names else ("condensed",)


def control_horizons(N: int) -> list[int]:
    """``N - 1`` and 5 (at most ``N - 1``; ``N`` itself when ``N = 1``)."""
    return sorted({max(N - 1, 1), max(min(5, N - 1), 1)})


def growth_exponent(N, t) -> float:
    """Least-squares slope of ``log t`` against ``log N`` (nan with fewer than two finite points)."""
    N, t = np.asarray(N, dtype=float), np.asarray(t, dtype=float)
    ok = np.isfinite(t) & (t > 0)
    if np.count_nonzero(ok) < 2:
        return float("nan")
    return float(np.polyfit(np.log(N[ok]), np.log(t[ok]), 1)[0])


def _cpu() -> int | None:
    if not hasattr(os, "sched_getaffinity"):
        return None
    return max(os.sched_getaffinity(0))


def _settings(setup, solver: str, case: str):
    from controllers.bench.qp_peers import _settings as bounded

    s = bounded(setup, BOUNDS if case == "bounds" else None)
    if solver != "condensed" or "solver" in {f.name for f in dataclasses.fields(s)}:
        s = dataclasses.replace(s, solver=solver)
    return s


def _memsize(setup, settings, build: Path) -> int:
    from controllers.bench.compiled_loop import _memsize as memsize

    return memsize(dataclasses.replace(setup, settings=settings), build)


def _at_bound(table, columns, settings) -> int:
    """Samples whose applied input or increment is on one of its bounds (from the harness log)."""
    u = table[:, [i for i, c in enumerate(columns) if c.rstrip("0123456789") == "u" and c != "u"]]
    du = table[:, [i for i, c in enumerate(columns) if c.rstrip("0123456789") == "du" and c != "du"]]
    hit = np.zeros(table.shape[0], dtype=bool)
    for x, lo, hi in ((u, settings.u_min, settings.u_max), (du, settings.du_min, settings.du_max)):
        if lo is not None and x.size:
            hit |= np.any((x <= lo + 1e-9) | (x >= hi - 1e-9), axis=1)
    return int(np.count_nonzero(hit[1:]))


def _new_row(setup, solver, case, N, Nu, build) -> tuple[HorizonRow, object]:
    """The row and settings of one configuration; a row already ``skipped`` when it is refused or too big."""
    from controllers.loop.model import LoopError

    s = _settings(setup, solver, case)
    try:
        mem = _memsize(setup, s, build)
    except LoopError as exc:  # a combination the loop refuses (riccati with bounds): a row that says so
        status = re.search(r"got (GPCGEN_\w+)", str(exc))
        why = " (the loop's riccati solver takes no bounds)" if solver == "riccati" and case == "bounds" else ""
        return HorizonRow(solver=solver, case=case, N=N, Nu=Nu, memory_bytes=0,
                          skipped=f"refused by gpcgen_create: {status[1] if status else str(exc)[:80]}{why}"), s
    row = HorizonRow(solver=solver, case=case, N=N, Nu=Nu, memory_bytes=mem,
                     takes=getattr(s, "gpc_solver", "condensed"))
    if mem > MEMORY_LIMIT:
        row.skipped = f"memory {mem / 2**20:.1f} MiB > {MEMORY_LIMIT / 2**20:g} MiB"
    return row, s


def _time_rows(setup, case, N, Nu, build, samples, repeats, names) -> list[HorizonRow]:
    """One row per solver; their runs interleaved in rounds, so that a slow spell of the machine hits all alike."""
    from controllers.bench.robot_cases import run_robot_c

    made = [_new_row(setup, solver, case, N, Nu, build) for solver in names]
    live = [(row, s) for row, s in made if not row.skipped]
    sc = dataclasses.replace(setup.scenario, duration=(samples - 1) * setup.scenario.Ts)
    cpu = _cpu()
    prefix = ["taskset", "-c", str(cpu)] if cpu is not None and shutil.which("taskset") else []

    def run(row, s, profile):
        r = run_robot_c(dataclasses.replace(setup, scenario=sc, settings=s), build / "bench", build_dir=build,
                        timing=True, profile=profile, prefix=prefix)
        if r.returncode != 0:
            raise RuntimeError(f"{row.solver} {case} N={N} Nu={Nu}: the harness failed: {r.stderr.strip()}")
        return r

    plain = {id(row): [] for row, _ in live}
    for _ in range(repeats):
        for row, s in live:
            plain[id(row)].append(run(row, s, False))
    for row, s in live:
        prof = run(row, s, True)
        best = min(plain[id(row)], key=lambda r: float(np.median(r.times[1:, 6])))
        total = best.times[1:, 6]
        row.samples = int(total.size)
        row.median_us = float(np.median(total)) * 1e6
        row.p99_us = float(np.percentile(total, 99)) * 1e6
        row.max_us = float(total.max()) * 1e6
        row.gpc_us = float(np.median(prof.times[1:, 4])) * 1e6
        row.at_bound = _at_bound(best.table, best.columns, s)
    return [row for row, _ in made]


def _record(setup, case, build, samples):
    """The compiled loop (condensed) over ``samples`` samples: the sample to give the peers, and its record."""
    from controllers.loop.binding import CLibrary
    from controllers.loop.build import build_library
    from controllers.bench.qp_peers import _closed_loop

    s = _settings(setup, "condensed", case)
    lib = CLibrary(build_library([setup.spec], build))
    _, _, act, rec, _ = _closed_loop(lib, setup, s, samples, record=True)
    k = int(np.argmax(act)) if case == "bounds" else int(0.75 * (samples - 1))
    return k, int(act[k]), rec[k], s


def _peer_sample(setup, case, N, Nu, build, samples, acados_py, acados_repeats, qp_repeats, peers_ok) -> PeerSample:
    from controllers.bench.peers.acados_peer import run_acados, sample_problem

    k, active, rec, s = _record(setup, case, build, samples)
    move_c = rec[6]
    out = PeerSample(case=case, N=N, Nu=Nu, sample=k, active=active)
    if acados_py is not None:
        res = run_acados(acados_py, sample_problem(setup.spec, s, rec), build / "peers" / f"acados-{case}-{N}-{Nu}",
                         acados_repeats, cpu=_cpu())
        if any(res.status):
            out.note = f"acados status {sorted(set(res.status))}"
        out.acados_us = res.median_us
        out.acados_p99_us = float(np.percentile(res.time_tot_us, 99))
        out.acados_iterations = float(np.median(res.qp_iter))
        out.acados_diff = float(np.max(np.abs(res.move - move_c)))
        out.acados_posing = res.posing
    if case == "bounds" and peers_ok and N <= PEER_QP_N:
        from controllers.bench.qp_peers import _export_qp, _peers

        p = _peers([(*_export_qp(setup, s, rec), move_c)], qp_repeats, osqp_too=N <= PEER_OSQP_N)
        out.daqp_us, out.osqp_us = p["daqp_own"], p["osqp_own"]
        out.daqp_diff, out.osqp_diff = p["diff_daqp"], p["diff_osqp"]
    return out


def run_horizon_benchmarks(quick: bool = False, horizons=None, build_dir: Path | None = None, acados: bool = True,
                           samples: int | None = None, progress=None) -> HorizonBench:
    """Time every (solver, case, N, Nu); ``quick`` runs :data:`QUICK_HORIZONS` with fewer samples.

    ``horizons`` replaces the horizons (checked first, :func:`check_horizons`), ``samples`` the
    samples per run (tests use tiny ones); ``acados`` false leaves acados out (its note says so).
    """
    from controllers.bench.compiled_loop import _setup
    from controllers.loop.build import default_build_dir
    from controllers.bench.qp_peers import peers_missing
    from controllers.bench.peers.acados_peer import PeerUnavailable, acados_python

    build = Path(build_dir) if build_dir is not None else default_build_dir()
    horizons = check_horizons(horizons) if horizons is not None else (QUICK_HORIZONS if quick else HORIZONS)
    repeats = 1 if quick else 3
    names = solvers()
    bench = HorizonBench(rows=[], peers=[], solvers=names)
    acados_py = None
    if acados:
        try:
            acados_py = acados_python(progress=progress)
        except PeerUnavailable as exc:
            bench.acados_note = f"acados skipped: {exc}"
    else:
        bench.acados_note = "acados skipped: not asked for (--no-acados)"
    missing = peers_missing()
    if missing:
        bench.peers_note = f"DAQP/OSQP skipped: {missing} not installed (pip install -e '.[bench]')"
    for N in horizons:
        n = samples if samples is not None else (300 if quick else (2001 if N <= 40 else (601 if N <= 100 else 301)))
        for Nu in control_horizons(N):
            setup = _setup("platform-4rrr", "global", N, Nu, build)
            for case in ("unconstrained", "bounds"):
                for row in _time_rows(setup, case, N, Nu, build, n, repeats, names):
                    bench.rows.append(row)
                    if progress is not None:
                        progress(f"  {row.solver} {case} N={N} Nu={Nu}: "
                                 + (row.skipped or f"median {row.median_us:.1f} us, GPC {row.gpc_us:.1f} us"))
                ran = [r for r in bench.rows if (r.case, r.N, r.Nu) == (case, N, Nu) and not r.skipped]
                if not ran or (acados_py is None and (case != "bounds" or missing)):
                    continue
                rec_n = min(n, 200 if quick else 400)
                bench.peers.append(_peer_sample(setup, case, N, Nu, build, rec_n, acados_py, 20 if quick else 200,
                                                5 if quick else 20, not missing))
    bench.exponents = _exponents(bench)
    bench.targets = horizon_targets(bench)
    return bench


def _exponents(b: HorizonBench) -> dict:
    out = {}
    for solver in b.solvers:
        for case in ("unconstrained", "bounds"):
            rows = [r for r in b.rows if (r.solver, r.case) == (solver, case) and r.Nu == r.N - 1 and not r.skipped]
            for what in ("step", "gpc"):
                t = [r.median_us if what == "step" else r.gpc_us for r in rows]
                out[(solver, case, what)] = growth_exponent([r.N for r in rows], t)
    return out


def horizon_targets(b: HorizonBench) -> list:
    """``(text, met, reason)``: ``met`` None when the target cannot be judged (``reason`` says why)."""
    out = []
    have_riccati = "riccati" in b.solvers
    Ns = sorted({r.N for r in b.rows if r.Nu == r.N - 1 and not r.skipped and r.solver == "riccati"})
    text = f"GPC phase growth with the riccati solver, no bounds, Nu = N - 1: exponent <= {GROWTH:g}"
    if not have_riccati:
        out.append((text, False, "riccati solver not available"))
    else:
        e = b.exponents.get(("riccati", "unconstrained", "gpc"), float("nan"))
        if np.isfinite(e):
            out.append((f"{text} (N = {', '.join(map(str, Ns))}: {e:.2f})", bool(e <= GROWTH), ""))
        else:
            out.append((text, False, "fewer than two horizons ran"))
    N, Nu = TARGET_SIZE
    for case in ("unconstrained", "bounds"):
        peer = next((p for p in b.peers if (p.case, p.N, p.Nu) == (case, N, Nu)), None)
        for solver in b.solvers:
            text = f"N={N} Nu={Nu} {case}, {solver}: whole step faster than acados time_tot"
            row = next((r for r in b.rows if (r.solver, r.case, r.N, r.Nu) == (solver, case, N, Nu)), None)
            if row is None or row.skipped:
                out.append((text, False, row.skipped if row is not None else f"N={N} not run"))
            elif peer is None or not np.isfinite(peer.acados_us):
                out.append((text, False, b.acados_note or "acados not run"))
            else:
                out.append((f"{text} ({row.median_us:.1f} us vs {peer.acados_us:.1f} us)",
                            row.median_us < peer.acados_us, ""))
    # the choice is judged: the time of the solver auto resolves to (its own row runs the same code,
    # and the difference of two runs of one configuration is the machine's, not the rule's)
    text = f"auto's choice within {AUTO_FACTOR:g} x the better of condensed and riccati"
    if not have_riccati:
        out.append((text, False, "riccati solver not available"))
    else:
        worst, where = 0.0, ""
        by = {(r.solver, r.case, r.N, r.Nu): r for r in b.rows if not r.skipped}
        for (solver, case, n, nu), r in by.items():
            if solver != "auto" or ("condensed", case, n, nu) not in by or ("riccati", case, n, nu) not in by:
                continue
            best = min(by[("condensed", case, n, nu)].median_us, by[("riccati", case, n, nu)].median_us)
            chosen = by[(r.takes, case, n, nu)].median_us if r.takes in ("condensed", "riccati") else r.median_us
            if chosen / best > worst:
                worst, where = chosen / best, f"{case} N={n} Nu={nu}" + (f" (takes {r.takes})" if r.takes else "")
        out.append((f"{text} (worst {worst:.2f} x at {where})", worst <= AUTO_FACTOR, "") if where else
                   (text, False, "no configuration ran with all three solvers"))
    return out
