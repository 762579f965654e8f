"""The compiled loop's ``solver="auto"`` rule, scored and fitted on measured step times, without and with bounds.

:func:`controllers.bench.solver_times.measure` times the condensed and the riccati solver of the
compiled loop over a grid of sizes on random stable LTI models (incremental GPC, ``N0 = 1``), in
closed loop without bounds (as the rule of ``GPCGEN_RICCATI_RATIO`` was measured, docs/solvers.md
section 6) and with hard input and rate bounds at half the unconstrained run's peaks (so that they
bind at many samples). The rule (:func:`rule_picks`, by default that of
:attr:`controllers.loop.model.LoopSettings.gpc_solver`) is then scored per case (:func:`evaluate`:
at how many sizes it picks the faster solver, and the worst ratio of the chosen solver's time to the
better one's), and for the bounded case the simplest rule of the same form is fitted
(:func:`fit_rule`): the recursion when ``(Nu nu)^2 (N ny + Nu nu) >= ratio N (c^2 (c + ny) + stage)``,
``c = nx + 2 nu``, with its own ``ratio`` (``stage`` kept at ``RICCATI_STAGE``, and both fitted).

Run it as ``python -m controllers.bench.solver_rule [--quick] [--json FILE] [--no-bounds]
[--no-unconstrained]``; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from controllers.bench.solver_times import (
    CASES,
    HORIZONS,
    MOVE_RTOL,
    QUICK_HORIZONS,
    QUICK_ROUNDS,
    QUICK_SAMPLES,
    QUICK_SHAPES,
    ROUNDS,
    SAMPLES,
    SHAPES,
    RuleRow,
    grid,
    measure,
)

__all__ = ["CASES", "MOVE_RTOL", "STAGES", "RuleRow", "analyse", "evaluate", "features", "fit_ratio", "fit_rule",
           "format_report", "format_rows", "grid", "main", "measure", "rule_picks"]

# ---------------------------------------------------------------------------------------------
# the rule
# ---------------------------------------------------------------------------------------------


def features(N: int, Nu: int, nx: int, nu: int, ny: int, stage: float | None = None) -> tuple[float, float]:
    """The rule's work estimates: condensed ``(Nu nu)^2 (N ny + Nu nu)``, riccati ``N (c^2 (c + ny) + stage)``.

    ``c = nx + 2 nu`` (``nx`` the model's state, without the incremental input); ``stage`` default
    :data:`controllers.loop.model.RICCATI_STAGE`. Both are operation counts up to a constant (flops).
    """
    from controllers.loop.model import RICCATI_STAGE

    stage = RICCATI_STAGE if stage is None else stage
    n, c = Nu * nu, nx + 2 * nu
    return float(n * n * (N * ny + n)), float(N * (c * c * (c + ny) + stage))


def rule_picks(N: int, Nu: int, nx: int, nu: int, ny: int, constrained: bool, *, ratio: float | None = None,
               stage: float | None = None, bounded_ratio: float | None = None,
               bounded_stage: float | None = None) -> str:
    """The solver ``"auto"`` takes: ``"riccati"`` when condensed work ``>= ratio`` riccati work, else ``"condensed"``.

    By default the rule of :attr:`controllers.loop.model.LoopSettings.gpc_solver` (``ratio =
    RICCATI_RATIO``, ``stage = RICCATI_STAGE`` of :mod:`controllers.loop.model`; with hard bounds
    the ratio ``RICCATI_RATIO_BOUNDED``). ``bounded_ratio`` (and ``bounded_stage``, default
    ``stage``) replace the bounded case's (hard bounds only: soft ones take the condensed solver).

    Parameters
    ----------
    N, Nu : int
        Prediction and control horizons.
    nx, nu, ny : int
        The model's state (without the incremental input), input and output sizes.
    constrained : bool
        Whether hard bounds are given.
    """
    from controllers.loop.model import RICCATI_RATIO, RICCATI_RATIO_BOUNDED

    if constrained:
        bounded_ratio = RICCATI_RATIO_BOUNDED if bounded_ratio is None else bounded_ratio
        fc, fr = features(N, Nu, nx, nu, ny, stage if bounded_stage is None else bounded_stage)
        return "riccati" if fc >= bounded_ratio * fr else "condensed"
    fc, fr = features(N, Nu, nx, nu, ny, stage)
    return "riccati" if fc >= (RICCATI_RATIO if ratio is None else ratio) * fr else "condensed"


def evaluate(rows, rule=None, metric: str = "bound") -> dict:
    """How a rule does on measured rows: ``right`` of ``total`` sizes where it picks the faster solver.

    Parameters
    ----------
    rows : sequence of RuleRow
        One case's rows (``rule`` gets ``constrained = row.case == "bounds"``).
    rule : callable, optional
        ``rule(N, Nu, nx, nu, ny, constrained) -> str``; default :func:`rule_picks`.
    metric : {"bound", "all"}
        Which median decides the faster solver (:meth:`RuleRow.time`).

    Returns
    -------
    dict
        ``right``, ``total``, ``worst`` (the largest chosen / best time ratio, >= 1), ``where`` (its
        size as text), ``mean_log`` (mean of ``log(chosen / best)``) and ``picks`` (one per row).
    """
    rule = rule_picks if rule is None else rule
    right, worst, where, logs, picks = 0, 1.0, "", [], []
    for r in rows:
        pick = rule(r.N, r.Nu, r.nx, r.nu, r.ny, r.case == "bounds")
        best = min(r.time("condensed", metric), r.time("riccati", metric))
        ratio = r.time(pick, metric) / best
        picks.append(pick)
        right += pick == r.faster(metric)
        logs.append(math.log(ratio))
        if ratio > worst:
            worst, where = ratio, f"N={r.N} Nu={r.Nu} nx,nu,ny={r.nx},{r.nu},{r.ny}"
    return {"right": right, "total": len(picks), "worst": worst, "where": where,
            "mean_log": float(np.mean(logs)) if logs else 0.0, "picks": picks}


def fit_ratio(rows, stage: float | None = None, metric: str = "bound") -> dict:
    """The ratio threshold of the rule form that picks the faster solver at the most rows.

    The rule takes the recursion when ``q = condensed work / riccati work >= ratio``
    (:func:`features` with ``stage``), so only the order of ``ratio`` among the rows' ``q`` counts:
    the candidates are the geometric midpoints between consecutive distinct ``q`` (and beyond
    both ends: always one solver). The best has the most right picks, then the smallest worst
    chosen / best ratio, then the smallest mean log ratio.

    Parameters
    ----------
    rows : sequence of RuleRow
    stage : float, optional
        The riccati feature's per-stage constant (default ``RICCATI_STAGE``).
    metric : {"bound", "all"}

    Returns
    -------
    dict
        ``ratio``, ``stage`` and :func:`evaluate`'s figures of that rule (``interval``: the range
        of ratios that pick the same).
    """
    from controllers.loop.model import RICCATI_STAGE

    stage = RICCATI_STAGE if stage is None else stage
    if not rows:
        raise ValueError("rows: expected measured rows, got none")
    q = np.unique([np.divide(*features(r.N, r.Nu, r.nx, r.nu, r.ny, stage)) for r in rows])
    edges = np.concatenate([[q[0] / 4.0], q, [q[-1] * 4.0]])
    cands = [(float(np.sqrt(a * b)), (float(a), float(b))) for a, b in itertools.pairwise(edges)]
    best = None
    for ratio, interval in cands:
        def rule(N, Nu, nx, nu, ny, constrained, _r=ratio):
            fc, fr = features(N, Nu, nx, nu, ny, stage)
            return "riccati" if fc >= _r * fr else "condensed"

        ev = evaluate(rows, rule, metric)
        key = (-ev["right"], ev["worst"], ev["mean_log"])
        if best is None or key < best[0]:
            best = (key, dict(ev, ratio=ratio, stage=stage, interval=interval))
    return best[1]


#: Per-stage constants tried when :func:`fit_rule` fits the stage too.
STAGES = (0, 50, 100, 200, 400, 800, 1600, 3200, 6400)


def fit_rule(rows, metric: str = "bound", stages=STAGES) -> dict:
    """The simplest rule of the form for ``rows``: the ratio with ``RICCATI_STAGE`` kept, and (ratio, stage).

    Returns
    -------
    dict
        ``ratio_only``: :func:`fit_ratio` at ``stage = RICCATI_STAGE``; ``both``: the best over
        ``stages`` (the same key; a tie keeps ``RICCATI_STAGE``, then the smaller stage).
    """
    from controllers.loop.model import RICCATI_STAGE

    only = fit_ratio(rows, RICCATI_STAGE, metric)
    both = only
    for s in stages:
        f = fit_ratio(rows, s, metric)
        if (-f["right"], f["worst"], f["mean_log"]) < (-both["right"], both["worst"], both["mean_log"]):
            both = f
    return {"ratio_only": only, "both": both}



# ---------------------------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------------------------


def format_rows(rows) -> str:
    """The table of one case's rows (times in us, condensed / riccati)."""
    lines = []
    bounded = any(r.case == "bounds" for r in rows)
    head = f"{'N':>4} {'Nu':>4} {'nx':>3} {'nu':>3} {'ny':>3} {'all: cond':>10} {'ricc':>9}"
    if bounded:
        head += f" {'binding':>9} {'bind: cond':>10} {'ricc':>9} {'iter cond':>9} {'ricc':>6}"
    head += f" {'faster':>9} {'auto':>9} {'move diff':>10}"
    lines += [head, "-" * len(head)]
    for r in rows:
        pick = rule_picks(r.N, r.Nu, r.nx, r.nu, r.ny, r.case == "bounds")
        line = (f"{r.N:4d} {r.Nu:4d} {r.nx:3d} {r.nu:3d} {r.ny:3d} {r.condensed_us:10.1f} {r.riccati_us:9.1f}")
        if bounded:
            line += (f" {r.bound_samples:>4}/{r.samples:<4} {r.condensed_bound_us:10.1f} {r.riccati_bound_us:9.1f}"
                     f" {r.condensed_iterations:9.1f} {r.riccati_iterations:6.1f}")
        rel = r.move_diff / r.move_peak if r.move_peak > 0 else r.move_diff
        line += f" {r.faster():>9} {pick:>9} {rel:10.1e}"
        if r.warnings:
            line += f"  ({r.warnings} steps at qp_max_iter)"
        lines.append(line)
    return "\n".join(lines)


def _score(text: str, ev: dict) -> str:
    return (f"{text}: faster solver at {ev['right']} of {ev['total']} sizes, worst chosen/best "
            f"{ev['worst']:.2f}" + (f" at {ev['where']}" if ev["where"] else ""))


def analyse(rows) -> dict:
    """The current rule per case and metric, and the fitted bounded rule (:func:`fit_rule`), as a dict."""
    out = {}
    unc = [r for r in rows if r.case == "unconstrained"]
    bnd = [r for r in rows if r.case == "bounds"]
    if unc:
        out["unconstrained"] = {"current": evaluate(unc, metric="all"), "fit": fit_rule(unc, "all")}
    if bnd:
        out["bounds"] = {"current": {m: evaluate(bnd, metric=m) for m in ("bound", "all")},
                         "fit": {m: fit_rule(bnd, m) for m in ("bound", "all")}}
    return out


def format_report(rows, info: dict) -> str:
    """Both cases' tables, the move agreement, the current rule's score and the fitted bounded rule."""
    from controllers.loop.model import (
        RICCATI_RATIO,
        RICCATI_RATIO_BOUNDED,
        RICCATI_STAGE,
    )

    an = analyse(rows)
    lines = []
    for case in CASES:
        cr = [r for r in rows if r.case == case]
        if not cr:
            continue
        lines += [f"== {case} ==", format_rows(cr)]
        worst = max(cr, key=lambda r: r.move_diff / r.move_peak if r.move_peak > 0 else r.move_diff)
        rel = worst.move_diff / worst.move_peak if worst.move_peak > 0 else worst.move_diff
        lines.append(f"first moves, condensed vs riccati: worst |difference| {worst.move_diff:.1e} = {rel:.1e} of the "
                     f"peak |du| (N={worst.N} Nu={worst.Nu} nx,nu,ny={worst.nx},{worst.nu},{worst.ny}; "
                     f"tolerance {MOVE_RTOL:g}: {'yes' if rel <= MOVE_RTOL else 'NO'})")
        lines.append("")
    lines += [(f"times: median us per gpcgen_step (ctypes call, {info['overhead_us']:.2f} us call cost subtracted, "
              f"first sample left out), least disturbed of {info['rounds']} interleaved rounds of "
              f"{info['samples']} samples, pinned to core {info['cpu']}; binding = samples whose QP ran (either "
              f"solver); iter = mean qp_iterations over those; bounds at {info['u_fraction']:g} x peak |u| and "
              f"{info['du_fraction']:g} x peak |du| of the unconstrained run; move diff relative to peak |du|; "
              f"auto = the current rule."), ""]
    form = "riccati when (Nu nu)^2 (N ny + Nu nu) >= ratio N (c^2 (c + ny) + stage), c = nx + 2 nu"
    lines.append(f"current rule ({form}; ratio {RICCATI_RATIO}, with hard bounds {RICCATI_RATIO_BOUNDED}, "
                 f"stage {RICCATI_STAGE}):")
    if "unconstrained" in an:
        lines.append("  " + _score("unconstrained", an["unconstrained"]["current"]))
        f = an["unconstrained"]["fit"]["ratio_only"]
        lines.append(f"  (refitted unconstrained ratio at stage {f['stage']:g}: {f['ratio']:.3g}, "
                     f"any in [{f['interval'][0]:.3g}, {f['interval'][1]:.3g}); "
                     + _score("it", f).split(": ", 1)[1] + ")")
    if "bounds" in an:
        b = an["bounds"]
        lines.append("  " + _score("bounds, median over binding samples", b["current"]["bound"]))
        lines.append("  " + _score("bounds, median over all samples", b["current"]["all"]))
        lines.append(f"fitted bounded rule ({form}):")
        for m, text in (("bound", "median over binding samples"), ("all", "median over all samples")):
            for key, label in (("ratio_only", f"own ratio, stage {RICCATI_STAGE} kept"),
                               ("both", "ratio and stage fitted")):
                f = b["fit"][m][key]
                lines.append(f"  {text}, {label}: ratio {f['ratio']:.3g} (any in [{f['interval'][0]:.3g}, "
                             f"{f['interval'][1]:.3g}]), stage {f['stage']:g}: " + _score("", f).split(": ", 1)[1])
    return "\n".join(lines)


def _as_json(rows, info) -> dict:
    an = analyse(rows)

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return clean({"info": info, "rows": [asdict(r) for r in rows], "analysis": an})


def main(argv=None) -> int:
    """``python -m controllers.bench.solver_rule``: measure, print the tables and the rules; 0 on success."""
    p = argparse.ArgumentParser(prog="python -m controllers.bench.solver_rule",
                                description="Step times of the compiled loop's condensed and riccati solvers over "
                                            "a grid of sizes, unconstrained and with binding hard bounds, and the "
                                            "solver rule of 'auto' scored and fitted on them.")
    p.add_argument("--quick", action="store_true", help="a tiny grid, fewer samples and rounds (well under a minute)")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the rows and the analysis as JSON")
    p.add_argument("--bounds", action=argparse.BooleanOptionalAction, default=True,
                   help="measure the case with hard input and rate bounds (default: yes)")
    p.add_argument("--unconstrained", action=argparse.BooleanOptionalAction, default=True,
                   help="measure the case without bounds (default: yes)")
    p.add_argument("--horizons", type=int, nargs="+", metavar="N", help=f"prediction horizons (default {HORIZONS})")
    p.add_argument("--samples", type=int, help=f"samples per run (default {SAMPLES}, quick {QUICK_SAMPLES})")
    p.add_argument("--rounds", type=int, help=f"interleaved rounds (default {ROUNDS}, quick {QUICK_ROUNDS})")
    p.add_argument("--seed", type=int, default=0, help="seed of the models and references (default 0)")
    a = p.parse_args(argv)
    cases = tuple(c for c, on in (("unconstrained", a.unconstrained), ("bounds", a.bounds)) if on)
    if not cases:
        p.error("nothing to measure: both --no-unconstrained and --no-bounds")
    if a.horizons is not None and min(a.horizons) < 2:
        p.error("--horizons: expected horizons >= 2")
    horizons = tuple(a.horizons) if a.horizons else (QUICK_HORIZONS if a.quick else HORIZONS)
    sizes = grid(horizons, QUICK_SHAPES if a.quick else SHAPES)
    samples = a.samples or (QUICK_SAMPLES if a.quick else SAMPLES)
    rounds = a.rounds or (QUICK_ROUNDS if a.quick else ROUNDS)
    t0 = time.perf_counter()
    rows, info = measure(sizes, cases, samples, rounds, a.seed,
                         progress=lambda s: print(f"{time.perf_counter() - t0:7.1f}s {s}", file=sys.stderr, flush=True))
    print(format_report(rows, info))
    if a.json is not None:
        a.json.write_text(json.dumps(_as_json(rows, info), indent=1) + "\n")
        print(f"written {a.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
