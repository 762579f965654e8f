"""The printed tables of the long-horizon rows (:mod:`controllers.bench.horizons`) and their JSON form."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from controllers.bench.horizons import (AGREEMENT, AUTO_FACTOR, BOUNDS, GROWTH, MEMORY_LIMIT, PEER_OSQP_N,
                                         PEER_QP_N, TARGET_SIZE, HorizonBench)
from controllers.bench.qp_peers import CASES

__all__ = ["format_horizon", "horizon_as_dict", "verdict"]


def verdict(met: bool, reason: str = "") -> str:
    """``met``, ``SHORT``, or ``SHORT: <reason>`` when the target could not be judged."""
    if reason:
        return f"SHORT: {reason}"
    return "met" if met else "SHORT"


def _us(x: float, width: int = 9) -> str:
    return f"{x:{width - 1}.1f}u" if np.isfinite(x) else f"{'-':>{width}}"


def _e(x: float) -> str:
    return f"{x:.1e}" if np.isfinite(x) else "-"


def format_horizon(b: HorizonBench) -> str:
    """The rows, the growth exponents, the peers' table and agreement, and the targets."""
    ub, dub = CASES[BOUNDS]
    head = (f"{'solver':<10} {'bounds':<13} {'N':>3} {'Nu':>3} {'median':>10} {'p99':>10} {'max':>10} "
            f"{'GPC':>10} {'memory':>10} {'at bound':>9}")
    lines = [head, "-" * len(head)]
    for r in b.rows:
        start = f"{r.solver:<10} {r.case:<13} {r.N:>3} {r.Nu:>3} "
        if r.skipped:
            lines.append(f"{start}skipped: {r.skipped}")
            continue
        lines.append(f"{start}{_us(r.median_us, 10)} {_us(r.p99_us, 10)} {_us(r.max_us, 10)} {_us(r.gpc_us, 10)} "
                     f"{r.memory_bytes / 1024:8.1f}Ki {r.at_bound:>4}/{r.samples:<4}")
    lines += [
        "",
        "platform-4rrr global model, the robot case's closed loop at 1 kHz on the C harness pinned to one core;",
        "times per gpcgen_step in microseconds (the first sample left out), the least disturbed of the runs",
        "without the phase clock; GPC = median GPC phase (prediction, factorisation, QP) from a run with it;",
        f"bounds: |u| <= {ub:g} V, |du| <= {dub:g} V (the '{BOUNDS}' case); at bound = samples whose applied input",
        f"or increment is on a bound; a configuration over {MEMORY_LIMIT / 2**20:g} MiB (gpcgen_memsize) is not run.",
        "",
        "growth exponent over N (least-squares slope of log time against log N, rows with Nu = N - 1):",
    ]
    for (solver, case, what), e in b.exponents.items():
        Ns = sorted({r.N for r in b.rows if (r.solver, r.case) == (solver, case) and r.Nu == r.N - 1
                     and not r.skipped})
        shown = f"{e:.2f}" if np.isfinite(e) else "-"
        over = f"N = {', '.join(map(str, Ns))}" if Ns else "no row ran"
        lines.append(f"  {solver:<10} {case:<13} {what + ':':<5} {shown:>5}  ({over})")
    lines.append("")
    head = (f"{'bounds':<13} {'N':>3} {'Nu':>3} {'sample':>6} {'active':>6} {'acados':>10} {'p99':>10} {'it':>4} "
            f"{'DAQP own':>10} {'OSQP own':>10} {'step/acados':>11}")
    lines += [head, "-" * len(head)]
    mine = "auto" if "auto" in b.solvers else b.solvers[0]  # what a user of the loop gets
    first = {(r.case, r.N, r.Nu): r for r in b.rows if r.solver == mine and not r.skipped}
    for p in b.peers:
        r = first.get((p.case, p.N, p.Nu))
        ratio = r.median_us / p.acados_us if r is not None and np.isfinite(p.acados_us) else float("nan")
        it = f"{p.acados_iterations:4.0f}" if np.isfinite(p.acados_iterations) else f"{'-':>4}"
        lines.append(f"{p.case:<13} {p.N:>3} {p.Nu:>3} {p.sample:>6} {p.active:>6} {_us(p.acados_us, 10)} "
                     f"{_us(p.acados_p99_us, 10)} {it} {_us(p.daqp_us, 10)} {_us(p.osqp_us, 10)} "
                     + (f"{ratio:10.2f}x" if np.isfinite(ratio) else f"{'-':>11}"))
    lines += [
        "",
        "the peers on one sample of each configuration, recorded from the compiled loop (condensed solver): during",
        "the move without bounds, the sample with the most active bounds with them; acados = median time_tot",
        "(SQP_RTI, one QP: building, partial condensing and HPIPM with the classical Riccati recursion, tolerances",
        "1e-10, from a zero iterate), it = its QP iterations; DAQP/OSQP own = their reported setup + solve of the",
        f"condensed QP (built in numpy, not timed), cold, DAQP up to N = {PEER_QP_N}, OSQP up to N = {PEER_OSQP_N} (beyond, a",
        f"solve to eps 1e-9 takes seconds); step/acados = the whole step of the {mine} solver / acados.",
    ]
    if any(p.acados_posing for p in b.peers):
        lines.append("acados has no control horizon shorter than its horizon in one phase: it is given the same QP with")
        lines.append("the zero increments after Nu eliminated, Nu shooting intervals of 1 and the outputs k+Nu..k+N of the")
        lines.append("held input as the terminal least-squares cost (no bound added: the unconstrained rows stay Riccati).")
    for p in b.peers:
        diffs = [(name, d) for name, d in (("acados", p.acados_diff), ("DAQP", p.daqp_diff), ("OSQP", p.osqp_diff))
                 if np.isfinite(d)]
        if not diffs:
            continue
        ok = max(d for _, d in diffs) <= AGREEMENT
        text = ", ".join(f"max |{name} - ours| = {_e(d)}" for name, d in diffs)
        lines.append(f"agreement {p.case} N={p.N} Nu={p.Nu}: {text} (<= {AGREEMENT:g}: {'yes' if ok else 'NO'})"
                     + (f"; {p.note}" if p.note else ""))
    for note in (b.acados_note, b.peers_note):
        if note:
            lines.append(note)
    N, Nu = TARGET_SIZE
    lines.append(f"targets (long horizons: growth <= N^{GROWTH:g} with riccati; N = {N}, Nu = {Nu} faster than acados; "
                 f"auto within {AUTO_FACTOR:g} x):")
    lines += [f"  {text}: {verdict(met, reason)}" for text, met, reason in b.targets]
    return "\n".join(lines)


def horizon_as_dict(b: HorizonBench) -> dict:
    def clean(d: dict) -> dict:
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}

    return {"solvers": list(b.solvers), "rows": [clean(asdict(r)) for r in b.rows],
            "peers": [clean(asdict(p)) for p in b.peers],
            "exponents": [{"solver": s, "bounds": c, "of": w, "exponent": None if not np.isfinite(e) else e}
                          for (s, c, w), e in b.exponents.items()],
            "targets": [{"target": t, "met": m, "reason": r} for t, m, r in b.targets],
            "acados_note": b.acados_note, "peers_note": b.peers_note}
