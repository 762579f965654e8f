"""The stress rows of ``gpcgen bench controller --backend c``: a step that binds tens of bounds.

``platform-4rrr``, global model, the robot case of :mod:`controllers.bench.robot_cases` (incremental
GPC, corrector-predictor, 1 kHz) at home with a reference step of :data:`STEP` (m) reached within
one sample, no disturbance, and the bounds ``|u| <= 24 V``, ``|du| <= 8 V`` (:data:`U_BOUND`,
:data:`DU_BOUND`), at the sizes :data:`SIZES`. The bounds are far from the robot case's move, but
the step drives the voltages into them over most of the horizon for tens of samples. The step
comes at :data:`STEP_TIME`, after the longest horizon's preview.

Per size, each solver of the compiled loop (condensed active set, the Riccati recursion's
interior point, and ``auto``) runs the closed loop :data:`ROUNDS` times in this process (ctypes,
pinned to one core; its call overhead subtracted), and so does the unconstrained loop of the
condensed and the Riccati solver, the rounds of the five loops taken in turn. The sample compared
is the one with the most active bounds in the condensed loop's first round; its problem (model,
estimate, reference, last input) is given to the peers:

* acados (:mod:`controllers.bench.peers.acados_peer`; SQP-RTI, HPIPM) with partial and with full
  condensing, its ``time_tot`` (building and condensing the QP included), median of its repeats;
* DAQP on the condensed QP of the numpy GPC, its own setup + solve time
  (:func:`controllers.bench.qp_peers._peers`).

The peers are timed as the median of repeats on that one problem, so ours is too: each of the five
loops runs again up to the sample and steps it :data:`REPLAYS` times, each from the controller's
memory as it was before the sample (:class:`controllers.bench.qp_peers.Replay`); ours is the
median of the whole ``gpcgen_step`` per solver, its QP part that less the same solver's
unconstrained step at the sample, timed alike. In the closed loop the step runs once between the
simulation's own work (the plant's integration, the recording), which leaves the step's data and
branches cold: on the AMD EPYC machine the unconstrained step at the N = 10 sample took about
2.5 times as long there as replayed. Those figures are printed beside ours (``loop``: the step at
the sample, median over the rounds; ``loop part``: less the unconstrained loop's median step), and
the targets are judged on the figures timed as the peers are. The first moves are compared with
acados' and DAQP's.

Targets, printed as met or SHORT per size: the best gpcgen solver within :data:`ACADOS_FACTOR`
times the better of acados' two condensings, and its QP part no slower than DAQP's setup + solve.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["SIZES", "QUICK_SIZES", "STEP", "U_BOUND", "DU_BOUND", "ACADOS_FACTOR", "StressRow", "StressBench",
           "run_stress_benchmarks", "stress_targets", "format_stress", "stress_as_dict"]

SIZES = ((10, 5), (20, 19), (40, 39), (100, 99))
QUICK_SIZES = ((10, 5), (20, 19))
#: The reference step from home (x, y, phi: m, m, rad), reached within one sample.
STEP = (0.005, 0.0, 0.0)
#: The step's time (s): after the longest horizon's preview (100 samples), so that every loop starts
#: at rest and the sample compared is never the first, cold one.
STEP_TIME = 0.12
DURATION = 0.25
U_BOUND = 24.0
DU_BOUND = 8.0
ROUNDS = 5
#: The compared sample's step repeated this many times from its state (the median is ours); with --quick.
REPLAYS = 200
QUICK_REPLAYS = 20
ACADOS_FACTOR = 1.5
AGREEMENT = 1e-6


@dataclass
class StressRow:
    N: int
    Nu: int
    sample: int                  # the sample compared (most active bounds, condensed loop)
    active: int                  # bounds active there (condensed loop)
    binding: int                 # samples with a bound active (condensed loop)
    ours_us: dict = field(default_factory=dict)      # solver -> step at the sample, replayed (median)
    part_us: dict = field(default_factory=dict)      # solver -> that less its unconstrained step, replayed
    loop_us: dict = field(default_factory=dict)      # solver -> step at the sample in the loop (over rounds)
    loop_part_us: dict = field(default_factory=dict)  # solver -> that less its unconstrained median step
    iterations: dict = field(default_factory=dict)   # solver -> qp_iterations at the sample
    takes: str = ""                                  # the solver auto resolves to
    acados_us: dict = field(default_factory=dict)    # "partial"/"full" -> time_tot median
    acados_iterations: dict = field(default_factory=dict)
    acados_diff: dict = field(default_factory=dict)  # max |first move - the condensed loop's|
    daqp_us: float = float("nan")
    daqp_iterations: float = float("nan")
    daqp_diff: float = float("nan")
    note: str = ""


@dataclass
class StressBench:
    rows: list
    targets: list = field(default_factory=list)      # (text, met, reason)
    note: str = ""


def _case(N: int, Nu: int, build: Path):
    from controllers.bench.robot_cases import RobotCase, robot_setup

    case = RobotCase(name=f"stress-{N}-{Nu}", robot="platform-4rrr", kind="global", N=N, Nu=Nu, move=STEP,
                     move_start=STEP_TIME, move_time=1e-3, duration=DURATION, disturbance=0.0)
    return robot_setup(case, build)


def _settings(setup, solver: str, bounded: bool):
    nu = setup.spec.nu
    s = dataclasses.replace(setup.settings, solver=solver)
    if not bounded:
        return s
    return dataclasses.replace(s, u_min=np.full(nu, -U_BOUND), u_max=np.full(nu, U_BOUND),
                               du_min=np.full(nu, -DU_BOUND), du_max=np.full(nu, DU_BOUND))


#: The loops a row times: (solver, bounded).
CONFIGS = (("condensed", False), ("riccati", False), ("condensed", True), ("riccati", True), ("auto", True))


def _runs(lib, setup, samples: int, rounds: int, overhead_ns: float):
    """Per-sample median step time (us) over ``rounds`` closed loops of each of :data:`CONFIGS`, the
    rounds taken in turn (a drift of the machine's speed then falls on every loop alike, not on the
    bounded ones only), and round 0's iterations, active-set sizes and record of each (the record
    of the bounded condensed loop only)."""
    from controllers.bench.qp_peers import _closed_loop

    times = {c: [] for c in CONFIGS}
    first = {}
    for r in range(rounds):
        for c in CONFIGS:
            record = r == 0 and c == ("condensed", True)
            t, its, act, rec, _ = _closed_loop(lib, setup, _settings(setup, *c), samples, record=record)
            times[c].append(t)
            if r == 0:
                first[c] = (its, act, rec)
    return {c: (np.median(np.array(t), axis=0) - overhead_ns) / 1e3 for c, t in times.items()}, first


def _replayed(lib, setup, config, k: int, repeats: int, overhead_ns: float) -> float:
    """Median step time (us) of loop ``config`` at sample ``k``, stepped ``repeats`` times from its
    state before the sample (:class:`controllers.bench.qp_peers.Replay`), as the peers are timed."""
    from controllers.bench.qp_peers import Replay, _closed_loop

    replay = Replay(sample=k, repeats=repeats)
    _closed_loop(lib, setup, _settings(setup, *config), k + 1, record=False, replay=replay)
    return float(np.median(replay.ns) - overhead_ns) / 1e3


def _row(setup, N: int, Nu: int, lib, rounds: int, replays: int, acados_py, acados_repeats: int, qp_repeats: int,
         build: Path, daqp_ok: bool, cpu) -> StressRow:
    from controllers.bench.peers.acados_driver import QP_ITER_MAX
    from controllers.bench.peers.acados_peer import run_acados, sample_problem
    from controllers.bench.qp_peers import _export_qp, _peers, call_overhead_ns

    samples = setup.scenario.samples
    over = call_overhead_ns(lib, setup.spec, setup.settings, 5000)
    times, first = _runs(lib, setup, samples, rounds, over)
    free = {s: float(np.median(times[(s, False)][1:])) for s in ("condensed", "riccati")}
    its, act, rec = first[("condensed", True)]
    k = 1 + int(np.argmax(act[1:]))  # the first sample meets cold caches: never the one compared
    row = StressRow(N=N, Nu=Nu, sample=k, active=int(act[k]), binding=int(np.count_nonzero(act[1:])))
    again = {c: _replayed(lib, setup, c, k, replays, over) for c in CONFIGS}
    for s in ("condensed", "riccati", "auto"):
        row.loop_us[s], row.iterations[s] = float(times[(s, True)][k]), int(first[(s, True)][0][k])
        row.ours_us[s] = again[(s, True)]
    row.takes = _settings(setup, "auto", True).gpc_solver
    for s in ("condensed", "riccati"):
        row.loop_part_us[s] = row.loop_us[s] - free[s]
        row.part_us[s] = row.ours_us[s] - again[(s, False)]
    s_c = _settings(setup, "condensed", True)
    move_c = rec[k][6]
    if acados_py is not None:
        for cond in ("partial", "full"):
            res = run_acados(acados_py, sample_problem(setup.spec, s_c, rec[k], condensing=cond),
                             build / "peers" / f"acados-stress-{cond}-{N}-{Nu}", acados_repeats, cpu=cpu)
            if any(res.status):
                row.note += f"acados {cond}: status {sorted(set(res.status))}; "
            if np.max(res.qp_iter) >= QP_ITER_MAX:
                row.note += f"acados {cond}: HPIPM at its iteration cap ({QP_ITER_MAX}); "
            row.acados_us[cond] = res.median_us
            row.acados_iterations[cond] = float(np.median(res.qp_iter))
            row.acados_diff[cond] = float(np.max(np.abs(res.move - move_c)))
    if daqp_ok:
        p = _peers([(*_export_qp(setup, s_c, rec[k]), move_c)], qp_repeats, osqp_too=False)
        row.daqp_us, row.daqp_iterations, row.daqp_diff = p["daqp_own"], p["daqp_it"], p["diff_daqp"]
    return row


def run_stress_benchmarks(quick: bool = False, sizes=None, build_dir: Path | None = None, acados: bool = True,
                          rounds: int | None = None, progress=None) -> StressBench:
    """Time every size of :data:`SIZES` (:data:`QUICK_SIZES` with ``quick``) and its peers.

    ``acados`` false leaves acados out (its note says so); DAQP is left out when it is not installed.
    """
    from controllers.bench.peers.acados_peer import PeerUnavailable, acados_python
    from controllers.bench.qp_peers import peers_missing
    from controllers.bench.solver_times import pin_one_core
    from controllers.loop.binding import CLibrary
    from controllers.loop.build import build_library, default_build_dir

    build = Path(build_dir) if build_dir is not None else default_build_dir()
    sizes = tuple(sizes) if sizes is not None else (QUICK_SIZES if quick else SIZES)
    rounds = rounds if rounds is not None else (2 if quick else ROUNDS)
    bench = StressBench(rows=[])
    acados_py = None
    notes = []
    if acados:
        try:
            acados_py = acados_python(progress=progress)
        except PeerUnavailable as exc:
            notes.append(f"acados skipped: {exc}")
    else:
        notes.append("acados skipped: not asked for (--no-acados)")
    daqp_ok = "daqp" not in peers_missing()
    if not daqp_ok:
        notes.append("DAQP skipped: not installed (pip install -e '.[bench]')")
    bench.note = "; ".join(notes)
    old, cpu = pin_one_core()
    try:
        for N, Nu in sizes:
            setup = _case(N, Nu, build)
            lib = CLibrary(build_library([setup.spec], build))
            row = _row(setup, N, Nu, lib, rounds, QUICK_REPLAYS if quick else REPLAYS, acados_py, 20 if quick else 200,
                       5 if quick else 20, build, daqp_ok, cpu)
            bench.rows.append(row)
            if progress is not None:
                progress(f"  stress N={N} Nu={Nu}: " + ", ".join(f"{s} {t:.1f} us" for s, t in row.ours_us.items()))
    finally:
        if old is not None:
            os.sched_setaffinity(0, old)
    bench.targets = stress_targets(bench)
    return bench


def _best(row: StressRow) -> str:
    return min(("condensed", "riccati"), key=lambda s: row.ours_us.get(s, float("inf")))


def _in_loop(figures: dict, solver: str) -> str:
    """The closed loop's figure of ``solver`` for a target's line ('' without one)."""
    return f"; in the loop {figures[solver]:.1f} us" if solver in figures else ""


def stress_targets(b: StressBench) -> list:
    """``(text, met, reason)`` per size: within :data:`ACADOS_FACTOR` x the best acados; QP part vs DAQP."""
    out = []
    for r in b.rows:
        best = _best(r)
        text = f"stress N={r.N} Nu={r.Nu}: best gpcgen within {ACADOS_FACTOR:g} x the best acados"
        if not r.acados_us:
            out.append((text, False, b.note or "acados not run"))
        else:
            cond = min(r.acados_us, key=r.acados_us.get)
            a = r.acados_us[cond]
            out.append((f"{text} ({best} {r.ours_us[best]:.1f} us vs {cond} {a:.1f} us = "
                        f"{r.ours_us[best] / a:.2f} x{_in_loop(r.loop_us, best)})",
                        r.ours_us[best] <= ACADOS_FACTOR * a, ""))
        text = f"stress N={r.N} Nu={r.Nu}: QP part of the best gpcgen no slower than DAQP setup + solve"
        if not np.isfinite(r.daqp_us):
            out.append((text, False, b.note or "DAQP not run"))
        else:
            out.append((f"{text} ({best} {r.part_us[best]:.1f} us vs {r.daqp_us:.1f} us"
                        f"{_in_loop(r.loop_part_us, best)})", r.part_us[best] <= r.daqp_us, ""))
    return out


def format_stress(b: StressBench) -> str:
    """The table, the peers' agreement and the targets as met or SHORT."""
    head = (f"{'N':>3} {'Nu':>3} {'sample':>6} {'active':>6} {'bind':>4} {'condensed':>10} {'riccati':>9} "
            f"{'auto':>9} {'it c/r':>7} {'part c/r':>15} {'loop c/r':>17} {'loop part c/r':>15} {'acados PC':>10} "
            f"{'acados FC':>10} {'it PC/FC':>8} {'DAQP':>9} {'it':>4}")
    lines = [head, "-" * len(head)]
    for r in b.rows:
        o, a, ai = r.ours_us, r.acados_us, r.acados_iterations
        lines.append(
            f"{r.N:>3} {r.Nu:>3} {r.sample:>6} {r.active:>6} {r.binding:>4} {o['condensed']:9.1f}u "
            f"{o['riccati']:8.1f}u {o['auto']:8.1f}u {r.iterations['condensed']:>3}/{r.iterations['riccati']:<3} "
            f"{r.part_us['condensed']:7.1f}/{r.part_us['riccati']:<7.1f} "
            f"{r.loop_us['condensed']:8.1f}/{r.loop_us['riccati']:<8.1f} "
            f"{r.loop_part_us['condensed']:7.1f}/{r.loop_part_us['riccati']:<7.1f} "
            f"{a.get('partial', float('nan')):9.1f}u {a.get('full', float('nan')):9.1f}u "
            f"{ai.get('partial', float('nan')):3.0f}/{ai.get('full', float('nan')):<4.0f} "
            f"{r.daqp_us:8.1f}u {r.daqp_iterations:4.0f}")
    lines += [
        "",
        f"platform-4rrr global model at home, a {1e3 * STEP[0]:g} mm step of x at {STEP_TIME:g} s, "
        f"|u| <= {U_BOUND:g} V, |du| <= {DU_BOUND:g} V, 1 kHz, {DURATION:g} s;",
        "sample = the one with the most active bounds in the condensed loop (bind = samples with a bound active);",
        f"ours = gpcgen_step at that sample timed as the peers are: {REPLAYS} times ({QUICK_REPLAYS} with --quick)",
        "from the controller's memory as it was before the sample, restored before each, the median, pinned, call",
        "overhead subtracted; part = that less the same solver's unconstrained step at the sample, timed alike;",
        "loop = the step at the sample in the closed loop (median over the rounds; loop part: less the unconstrained",
        "loop's median step), once between the simulation's own work; it = QP iterations there (active-set changes",
        "/ interior-point iterations); acados = time_tot (SQP-RTI, HPIPM, partial / full condensing) and DAQP = its",
        "own setup + solve, both the median of repeats on that sample's problem. Targets on ours and part.",
    ]
    for r in b.rows:
        diffs = [f"acados {c} {d:.1e}" for c, d in r.acados_diff.items()]
        if np.isfinite(r.daqp_diff):
            diffs.append(f"DAQP {r.daqp_diff:.1e}")
        if diffs:
            ok = max([*r.acados_diff.values(), r.daqp_diff if np.isfinite(r.daqp_diff) else 0.0]) <= AGREEMENT
            lines.append(f"agreement N={r.N} Nu={r.Nu}: max |first move - ours| " + ", ".join(diffs)
                         + f" (<= {AGREEMENT:g}: {'yes' if ok else 'NO'})" + (f"; {r.note}" if r.note else ""))
    if b.note:
        lines.append(b.note)
    lines.append("targets (stress):")
    lines += [f"  {t}: {'met' if m else 'SHORT'}" + (f" ({why})" if why else "") for t, m, why in b.targets]
    return "\n".join(lines)


def stress_as_dict(b: StressBench) -> dict:
    return {"rows": [asdict(r) for r in b.rows], "note": b.note,
            "targets": [{"target": t, "met": m, "reason": why} for t, m, why in b.targets]}
