"""The paper-002 claims and the criteria they are judged by, fixed before any run.

* ``mapc-noise``: "MAPC performs better than GPC with C estimated" is confirmed when the upper end
  of the 95 % interval (normal approximation, ``mean +- 1.96 sd / sqrt(n)``) of the per-seed ratio
  ``SAE_MAPC / SAE_GPC`` is below 1; the paper's ratio ``29.4 / 40.15 = 0.73`` is reproduced when
  it lies inside that interval.
* ``mapc-load``: "residual modelling gives the performance of exact knowledge" is confirmed when the
  ratio ``SAE_residual / SAE_exact`` is at most 1.10 in the nominal run and the upper end of its
  95 % interval over the seeds is at most 1.10.
* ``mapc-mismatch`` and ``mapc-tracking``: control is "satisfactory" when, after the initial period
  (mismatch: the open-loop commissioning; tracking: the first 100 samples of initial adaptation),
  the loop stays bounded (``max |y| <= 10 max |w|``) and every setpoint plateau ends settled: mean
  ``|w - y|`` over its last 10 samples at most 5 % of the setpoint step. Confirmed when at least
  95 % of the runs are satisfactory.

:data:`CLAIMS` maps an experiment's name to the evaluation of its claims; an experiment of
another name has none.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from controllers.experiments.mapc_scenario import ExperimentSpec

__all__ = ["CLAIMS", "sae_of", "stats", "plateau_report", "Z95", "MATCH_RATIO", "SETTLE_SAMPLES", "SETTLE_FRACTION",
           "BOUND_FACTOR", "RUN_FRACTION", "TRACKING_ADAPTATION", "PAPER_SAE_MAPC", "PAPER_SAE_GPC"]

#: Relative half-width of the 95 % normal interval: mean +- Z95 * sd / sqrt(n).
Z95 = 1.96
#: mapc-load: residual modelling "matches" exact knowledge when SAE_residual / SAE_exact <= this.
MATCH_RATIO = 1.10
#: Satisfactory control: plateau settled when mean |w - y| over its last SETTLE_SAMPLES samples is
#: at most SETTLE_FRACTION of the setpoint step; bounded when max |y| <= BOUND_FACTOR max |w|.
SETTLE_SAMPLES = 10
SETTLE_FRACTION = 0.05
BOUND_FACTOR = 10.0
#: A claim about "satisfactory" runs is confirmed when at least this fraction of the runs is.
RUN_FRACTION = 0.95
#: mapc-tracking: the plateaus judged are those starting after this initial adaptation period.
TRACKING_ADAPTATION = 100
#: mapc-noise: the paper's sums of absolute errors (samples 50 to 200).
PAPER_SAE_MAPC = 29.4
PAPER_SAE_GPC = 40.15


def sae_of(spec: ExperimentSpec, log) -> float:
    """Sum of absolute errors ``|w - y|`` over the experiment's window (NaN for a diverged run)."""
    a, b = spec.sae_window
    return float(np.sum(np.abs(log.w[a : b + 1] - log.y[a : b + 1])))


def plateau_report(spec: ExperimentSpec, log, first: int) -> dict:
    """Settling of the setpoint plateaus that start at or after sample ``first``, and boundedness
    (finite throughout, ``max |y| <= BOUND_FACTOR max |w|`` from ``first`` on)."""
    plateaus = []
    for start, end, step in spec.setpoint.plateaus(spec.samples):
        if start < first or end - start < SETTLE_SAMPLES or step == 0.0:
            continue
        seg = log.y[start:end]
        if not np.all(np.isfinite(seg)):  # the run diverged on this plateau
            plateaus.append(dict(start=start, end=end, step=step, final_error=float("inf"),
                                 overshoot=float("inf"), settled=False))
            continue
        err = float(np.mean(np.abs(log.w[end - SETTLE_SAMPLES : end] - seg[-SETTLE_SAMPLES:])))
        level = log.w[start]
        direction = np.sign(level - (log.w[start - 1] if start else 0.0))
        overshoot = float(np.max(direction * (seg - level)) / step)
        plateaus.append(dict(start=start, end=end, step=step, final_error=err, overshoot=max(overshoot, 0.0),
                             settled=bool(err <= SETTLE_FRACTION * step)))
    bounded = bool(np.all(np.isfinite(log.y)) and np.max(np.abs(log.y[first:])) <= BOUND_FACTOR * np.max(np.abs(log.w)))
    return dict(bounded=bounded, plateaus=plateaus,
                satisfactory=bool(bounded and plateaus and all(p["settled"] for p in plateaus)))


def stats(values) -> dict:
    """``n, mean, std, min, max`` and the 95 % interval of the mean (normal approximation)."""
    v = np.asarray(values, dtype=float)
    n = int(v.size)
    sd = float(np.std(v, ddof=1)) if n > 1 else 0.0
    mean = float(np.mean(v))
    half = Z95 * sd / math.sqrt(n) if n > 1 else float("nan")
    return dict(n=n, mean=mean, std=sd, min=float(np.min(v)), max=float(np.max(v)),
                ci95=[mean - half, mean + half] if n > 1 else None)


# ------------------------------------------------------------------------------------------------
# the paper's claims
# ------------------------------------------------------------------------------------------------


def _claims_noise(spec: ExperimentSpec, runs: dict, table: dict) -> list[dict]:
    mapc = np.array([sae_of(spec, r) for r in runs["mapc"]])
    gpc = np.array([sae_of(spec, r) for r in runs["gpc"]])
    ratio = stats(mapc / gpc)
    ci = ratio["ci95"] or [ratio["mean"], ratio["mean"]]
    paper_ratio = PAPER_SAE_MAPC / PAPER_SAE_GPC
    claims = [
        dict(
            claim="MAPC (non-adaptive, Rw = Rv = 0.01) performs better under noise than GPC with C estimated",
            paper=dict(sae_mapc=PAPER_SAE_MAPC, sae_gpc=PAPER_SAE_GPC),
            reproduction=dict(sae_mapc=table["mapc"]["sae"], sae_gpc=table["gpc"]["sae"], ratio=ratio,
                              mapc_better_in=f"{int(np.sum(mapc < gpc))} of {mapc.size} seeds"),
            criterion=f"upper end of the 95 % interval of the per-seed ratio SAE_MAPC / SAE_GPC below 1",
            confirmed=bool(ci[1] < 1.0),
        ),
        dict(
            claim="the SAE ratio MAPC / GPC is 0.73 (29.4 / 40.15)",
            paper=dict(ratio=paper_ratio),
            reproduction=dict(ratio=ratio),
            criterion="the paper's ratio lies inside the 95 % interval of the per-seed ratio",
            confirmed=bool(ci[0] <= paper_ratio <= ci[1]),
        ),
    ]
    for c in spec.controllers:  # sensitivity runs of the baseline: the same comparison against each
        if c.kind != "gpc" or c.name == "gpc":
            continue
        other = np.array([sae_of(spec, r) for r in runs[c.name]])
        r = stats(mapc / other)
        claims.append(dict(
            claim=f"MAPC performs better under noise than {c.label}",
            paper=dict(sae_mapc=PAPER_SAE_MAPC, sae_gpc=PAPER_SAE_GPC),
            reproduction=dict(sae_mapc=table["mapc"]["sae"], sae_gpc=table[c.name]["sae"], ratio=r,
                              mapc_better_in=f"{int(np.sum(mapc < other))} of {mapc.size} seeds"),
            criterion="upper end of the 95 % interval of the per-seed ratio below 1 (a sensitivity run, not the paper's stated setting)",
            confirmed=bool((r["ci95"] or [r["mean"]] * 2)[1] < 1.0),
        ))
    if "adaptive-mapc" in runs:
        amapc = np.array([sae_of(spec, r) for r in runs["adaptive-mapc"]])
        r = stats(amapc / gpc)
        claims.append(dict(
            claim="adaptive MAPC (A and B estimated) also performs better than GPC with C estimated (Fig 5, not quantified in the paper)",
            paper=None,
            reproduction=dict(sae_adaptive_mapc=table["adaptive-mapc"]["sae"], ratio_to_gpc=r,
                              better_in=f"{int(np.sum(amapc < gpc))} of {amapc.size} seeds"),
            criterion="upper end of the 95 % interval of SAE_adaptive / SAE_GPC below 1",
            confirmed=bool((r["ci95"] or [r["mean"]] * 2)[1] < 1.0),
        ))
    return claims


def _claims_load(spec: ExperimentSpec, runs: dict, table: dict) -> list[dict]:
    sae = {k: np.array([sae_of(spec, r) for r in runs[k]]) for k in ("no-prior", "exact", "residual")}
    nominal = float(sae["residual"][0] / sae["exact"][0])
    gap = float((sae["no-prior"][0] - sae["residual"][0]) / (sae["no-prior"][0] - sae["exact"][0]))
    ratio = stats(sae["residual"] / sae["exact"]) if sae["exact"].size > 1 else None
    upper = ratio["ci95"][1] if ratio and ratio["ci95"] else nominal
    return [
        dict(
            claim="residual modelling and two-stage identification give the performance of exact disturbance knowledge",
            paper=dict(statement="in this case the performance is the same as the one obtained with exact knowledge"),
            reproduction=dict(
                sae_nominal={k: float(v[0]) for k, v in sae.items()},
                ratio_residual_to_exact_nominal=nominal,
                gap_closed_nominal=gap,
                ratio_residual_to_exact_over_seeds=ratio,
                sae_over_seeds={k: table[k]["sae"] for k in sae},
            ),
            criterion=f"SAE_residual / SAE_exact <= {MATCH_RATIO} in the nominal run and at the upper end of its 95 % interval over the seeds",
            confirmed=bool(nominal <= MATCH_RATIO and upper <= MATCH_RATIO),
        ),
        dict(
            claim="exact knowledge of the load model cancels the disturbance (error only at the pulse instants)",
            paper=dict(statement="If an exact internal model of the load-disturbances is used, then exact cancellation of the disturbance occurs"),
            reproduction=dict(max_abs_error_outside_pulses_nominal=_outside_pulses(spec, runs["exact"][0])),
            criterion="max |w - y| outside the pulse instants below 1e-9 (nominal run)",
            confirmed=bool(_outside_pulses(spec, runs["exact"][0]) < 1e-9),
        ),
    ]


def _outside_pulses(spec: ExperimentSpec, log) -> float:
    mask = np.ones(spec.samples, dtype=bool)
    mask[list(spec.plant.pulse_times)] = False
    return float(np.max(np.abs(log.w[mask] - log.y[mask])))


def _satisfactory(spec: ExperimentSpec, runs: list, first: int) -> dict:
    reports = [plateau_report(spec, log, first) for log in runs]
    ok = [r["satisfactory"] for r in reports]
    errors = [p["final_error"] / p["step"] for r in reports for p in r["plateaus"] if math.isfinite(p["final_error"])]
    overs = [p["overshoot"] for r in reports for p in r["plateaus"] if math.isfinite(p["overshoot"])]
    by_plateau = []
    for i, p0 in enumerate(reports[0]["plateaus"]):
        ps = [r["plateaus"][i] for r in reports]
        fin = [p["final_error"] / p["step"] for p in ps if math.isfinite(p["final_error"])]
        ovs = [p["overshoot"] for p in ps if math.isfinite(p["overshoot"])]
        by_plateau.append(dict(
            start=p0["start"], end=p0["end"], settled_runs=f"{sum(p['settled'] for p in ps)} of {len(ps)}",
            final_error_over_step_mean=float(np.mean(fin)) if fin else None,
            overshoot_max=float(np.max(ovs)) if ovs else None,
        ))
    return dict(
        satisfactory_runs=f"{sum(ok)} of {len(ok)}",
        by_plateau=by_plateau,
        fraction=sum(ok) / len(ok),
        bounded_runs=f"{sum(r['bounded'] for r in reports)} of {len(reports)}",
        diverged_runs=int(sum(not np.all(np.isfinite(log.y)) for log in runs)),
        final_error_over_step=stats(errors) if errors else None,
        overshoot=stats(overs) if overs else None,
        seed0_plateaus=reports[0]["plateaus"],
    )


def _claims_mismatch(spec: ExperimentSpec, runs: dict, table: dict) -> list[dict]:
    first = max((c.commissioning or {}).get("samples", 0) for c in spec.controllers)
    claims = []
    for c in spec.controllers:
        s = _satisfactory(spec, runs[c.name], first)
        claims.append(dict(
            claim=f"satisfactory control under model-process mismatch ({c.label})",
            paper=dict(statement="The performance is satisfactory ... and illustrates the robustness of the controller"),
            reproduction=s,
            criterion=(f"bounded (max |y| <= {BOUND_FACTOR:g} max |w|) and every closed-loop plateau settled (mean |w - y| "
                       f"over its last {SETTLE_SAMPLES} samples <= {SETTLE_FRACTION:.0%} of the step) in at least "
                       f"{RUN_FRACTION:.0%} of the runs"),
            confirmed=bool(s["fraction"] >= RUN_FRACTION),
        ))
    return claims


def _claims_tracking(spec: ExperimentSpec, runs: dict, table: dict) -> list[dict]:
    log = runs["mapc"][0]
    s = _satisfactory(spec, runs["mapc"], TRACKING_ADAPTATION)
    early = float(np.max(np.abs(log.y[:TRACKING_ADAPTATION])))
    late = float(np.max(np.abs(log.y[TRACKING_ADAPTATION:])))
    return [dict(
        claim="after a period of initial adaptation with bumpy control the response settles down to normal",
        paper=dict(statement="The response has settled down to normal one after a period of initial adaptation where the control was bumpy"),
        reproduction=dict(**s, peak_abs_y_first_100=early, peak_abs_y_after_100=late, theta_final=log.theta),
        criterion=(f"bounded and every plateau starting after sample {TRACKING_ADAPTATION} settled (mean |w - y| over its last "
                   f"{SETTLE_SAMPLES} samples <= {SETTLE_FRACTION:.0%} of the step)"),
        confirmed=bool(s["fraction"] >= RUN_FRACTION),
    )]


#: The paper-002 experiments: name -> evaluation of the paper's claims for it.
CLAIMS: dict[str, Callable] = {
    "mapc-tracking": _claims_tracking,
    "mapc-noise": _claims_noise,
    "mapc-load": _claims_load,
    "mapc-mismatch": _claims_mismatch,
}
