"""The MAPC scenario kind: the four simulation examples of paper 002, run from their scenario files.

``gpcgen reproduce mapc-tracking | mapc-noise | mapc-load | mapc-mismatch`` reads
``scenarios/<name>.toml``, simulates every controller of the file for every seed, and writes to the
output folder (``out/<name>/`` by default):

* ``<name>.csv`` -- the run of seed 0: ``t, w`` and ``y_<controller>, u_<controller>``;
* ``<name>-runs.csv`` -- one row per seed with each controller's figures of merit;
* ``summary.json`` -- settings, the choices the file states, per controller the SAE (mean, standard
  deviation, min, max over the seeds, and seed 0), and for each claim of the paper whether the
  reproduction confirms it, with the numbers, their spread and the criterion used;
* ``fig<N>-<controller>.png`` -- one figure per paper figure (Figs 2-9), when matplotlib is
  available.

The criteria a claim is judged by are fixed before any run and written into the summary
(:mod:`controllers.experiments.mapc_claims`); the file format: :mod:`controllers.experiments.mapc_scenario`.
Every run goes through the one engine (:func:`controllers.engine.simulate.simulate`) with the plants
of :mod:`controllers.engine.plants` and the laws behind :class:`controllers.engine.control.ScalarController`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.engine.control import ScalarController
from controllers.engine.output import figures as draw_figures
from controllers.engine.output import finite_json, inside, save_figure, write_csv, write_json
from controllers.engine.plants import LagsPlant, PolynomialPlant
from controllers.engine.simulate import Progress, simulate
from controllers.adaptive.mapc import MAPC

from controllers.experiments.mapc_claims import (BOUND_FACTOR, CLAIMS, MATCH_RATIO, RUN_FRACTION, SETTLE_FRACTION, SETTLE_SAMPLES, Z95,
                          sae_of, stats)
from controllers.experiments.mapc_scenario import ControllerSpec, ExperimentError, ExperimentSpec, PlantSpec, load_experiment, make_controller

__all__ = ["RunLog", "ExperimentResult", "make_plant", "run_experiment", "format_report", "reproduce",
           "ExperimentError", "CLAIMS"]

#: A run is stopped (and the rest of its log set to NaN) when |y| exceeds this: the loop diverged.
DIVERGENCE = 1e12


def make_plant(spec: PlantSpec, samples: int, seed: int):
    """The experiment's process for one seed: its noise (and pulses) drawn from ``default_rng(seed)``."""
    if spec.kind == "lags":
        return LagsPlant(spec.gain, spec.time_constants, spec.Ts)
    rng = np.random.default_rng(seed)
    e = np.sqrt(spec.noise_variance) * rng.standard_normal(samples) if spec.noise_variance > 0 else np.zeros(samples)
    if spec.pulse_times:
        values = np.asarray(spec.pulse_values) if seed == 0 else spec.pulse_random_std * rng.standard_normal(len(spec.pulse_times))
        for t, v in zip(spec.pulse_times, values):
            e[t] += v
    return PolynomialPlant(spec.A, spec.B, spec.C, spec.D, spec.F, spec.delay, e)


# ------------------------------------------------------------------------------------------------
# running
# ------------------------------------------------------------------------------------------------


@dataclass
class RunLog:
    """One closed-loop run: signals (shape (samples,)) and counters.

    ``kalman_unconverged_samples``: MAPC case 2 with the steady-state gain, samples whose gain came
    from an iteration stopped at ``kalman_sweeps`` (:attr:`controllers.adaptive.mapc.MAPC.kalman_unconverged_samples`).
    """

    controller: str
    seed: int
    w: np.ndarray
    y: np.ndarray
    u: np.ndarray
    limit_samples: int = 0
    singular_samples: int = 0
    kalman_unconverged_samples: int = 0
    theta: list | None = None


@dataclass
class ExperimentResult:
    spec: ExperimentSpec
    runs: dict  # controller name -> list[RunLog] (index = seed)
    summary: dict
    out_dir: Path | None
    files: list = field(default_factory=list)
    figure_note: str | None = None


def _run(spec: ExperimentSpec, c: ControllerSpec, seed: int) -> RunLog:
    controller = ScalarController(lambda: make_controller(c, seed))
    plant = make_plant(spec.plant, spec.samples, seed)
    n = spec.samples
    w = np.array([spec.setpoint.at(t) for t in range(n)])
    log = simulate(plant, controller, w[:, None], n, preview=False, label=f"{c.name} seed {seed}",
                   divergence=DIVERGENCE)
    run = RunLog(c.name, seed, w, log.y[:, 0].copy(), log.u[:, 0].copy())
    law = controller.law
    if isinstance(law, MAPC):
        run.limit_samples = law.limit_samples
        run.singular_samples = law.singular_samples
        run.kalman_unconverged_samples = law.kalman_unconverged_samples
        if law.identifier is not None:
            run.theta = law.identifier.theta.tolist()
    return run


def run_experiment(
    name_or_path,
    out_dir: str | Path | None = None,
    seeds: int | None = None,
    figures: bool = True,
    progress: Callable[[str], None] | None = None,
) -> ExperimentResult:
    """Run a paper-002 experiment and write its CSV, JSON summary and figures.

    Parameters
    ----------
    name_or_path : str, Path or ExperimentSpec
        ``mapc-tracking``, ``mapc-noise``, ``mapc-load``, ``mapc-mismatch``, a scenario file, or
        an experiment already read.
    out_dir : path, optional
        Output folder; ``None`` writes nothing (the result is still returned).
    seeds : int, optional
        Number of seeds instead of the file's (fewer for a quick look; the claims then rest on
        fewer runs, which the summary states).
    figures : bool
        Write the PNG figures (needs matplotlib).
    progress : callable ``str -> None``, optional
        A line after each controller's seeds when the experiment takes more than a few seconds.
    """
    spec = name_or_path if isinstance(name_or_path, ExperimentSpec) else load_experiment(name_or_path)
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
            raise ExperimentError(spec.file, "seeds", f"expected a positive integer, got {seeds!r}")
        spec = ExperimentSpec(**{**spec.__dict__, "seeds": seeds})
    report = Progress(progress, spec.name, len(spec.controllers))
    runs = {}
    for j, c in enumerate(spec.controllers):
        runs[c.name] = [_run(spec, c, seed) for seed in range(spec.seeds)]
        report(j)
    summary = _summary(spec, runs)
    result = ExperimentResult(spec, runs, summary, Path(out_dir) if out_dir is not None else None)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        result.files += _write_csv(spec, runs, out)
        if figures:
            figs, note = draw_figures(lambda plt: _figures(plt, spec, runs, out))
            result.files += figs
            result.figure_note = note
        summary["files"] = [p.name for p in result.files] + ["summary.json"]
        write_json(out / "summary.json", summary)
        result.files.append(out / "summary.json")
    return result


def _summary(spec: ExperimentSpec, runs: dict) -> dict:
    controllers = {}
    for c in spec.controllers:
        logs = runs[c.name]
        sae = [sae_of(spec, log) for log in logs]
        entry = dict(
            label=c.label, figure=c.figure, kind=c.kind,
            sae=dict(**stats([s for s in sae if math.isfinite(s)] or [float("nan")]), seed0=sae[0],
                     diverged=int(sum(not math.isfinite(s) for s in sae))),
            limit_samples=int(sum(log.limit_samples for log in logs)),
            singular_samples=int(sum(log.singular_samples for log in logs)),
            kalman_unconverged_samples=int(sum(log.kalman_unconverged_samples for log in logs)),
        )
        if logs[0].theta is not None:
            entry["theta_seed0"] = logs[0].theta
        controllers[c.name] = entry
    claims = CLAIMS.get(spec.name, lambda s, r, c: [])(spec, runs, controllers)
    return finite_json(dict(
        experiment=spec.name,
        paper="002: Sripada & Fisher, A state space model based multistep adaptive predictive controller (MAPC), 1999",
        title=spec.title,
        samples=spec.samples,
        seeds=spec.seeds,
        sae_window=list(spec.sae_window),
        notes=list(spec.notes),
        criteria=dict(z95=Z95, match_ratio=MATCH_RATIO, settle_samples=SETTLE_SAMPLES,
                      settle_fraction=SETTLE_FRACTION, bound_factor=BOUND_FACTOR, run_fraction=RUN_FRACTION),
        controllers=controllers,
        claims=claims,
        settings=spec.raw,
    ))


# ------------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------------


def _write_csv(spec: ExperimentSpec, runs: dict, out: Path) -> list[Path]:
    """``<name>.csv`` (seed 0: ``t, w, y_<c>, u_<c>``) and ``<name>-runs.csv`` (the SAE of every seed)."""
    names = [c.name for c in spec.controllers]
    w = runs[names[0]][0].w
    rows = [[t, w[t], *[v for n in names for v in (runs[n][0].y[t], runs[n][0].u[t])]] for t in range(spec.samples)]
    p = write_csv(inside(out, f"{spec.name}.csv"), ["t", "w"] + [f"{k}_{n}" for n in names for k in ("y", "u")], rows)
    q = write_csv(inside(out, f"{spec.name}-runs.csv"), ["seed"] + [f"sae_{n}" for n in names],
                  [[seed] + [sae_of(spec, runs[n][seed]) for n in names] for seed in range(spec.seeds)])
    return [p, q]


def _figures(plt, spec: ExperimentSpec, runs: dict, out: Path) -> list[Path]:
    """One figure per controller that has a paper figure: ``fig<N>-<controller>.png``."""
    files = []
    for c in spec.controllers:
        if c.figure is None:
            continue
        log = runs[c.name][0]
        t = np.arange(spec.samples)
        rows = 2 if c.plot_input else 1
        fig, axes = plt.subplots(rows, 1, figsize=(6.4, 2.6 * rows + 0.6), sharex=True, squeeze=False)
        ax = axes[0, 0]
        ax.plot(t, log.y, "-", color="k", lw=1.0, label="y")
        ax.plot(t, log.w, "--", color="0.4", lw=1.0, label="setpoint")
        ax.set_ylabel("y")
        ax.legend(loc="best", fontsize=8)
        ax.set_title(f"Fig {c.figure}: {c.label}", fontsize=10)
        if c.plot_input:
            axes[1, 0].step(t, log.u, where="post", color="k", lw=1.0)
            axes[1, 0].set_ylabel("u")
        axes[-1, 0].set_xlabel("t (samples)")
        a, b = spec.sae_window
        ax.text(0.99, 0.02, f"SAE {a}-{b}: {sae_of(spec, log):.2f} (seed 0)", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=8)
        fig.tight_layout()
        files.append(save_figure(fig, inside(out, f"fig{c.figure}-{c.name}.png")))
    return files


def format_report(result: ExperimentResult) -> str:
    """A plain-text table of the SAE per controller and the verdict on each claim."""
    s = result.summary
    a, b = s["sae_window"]
    lines = [f"{s['title']}  ({s['samples']} samples, {s['seeds']} seed(s), SAE over samples {a}..{b})", ""]
    lines.append(f"{'controller':<18} {'fig':>3}  {'SAE mean':>9} {'sd':>7} {'min':>8} {'max':>8} {'seed 0':>8}")
    for name, c in s["controllers"].items():
        sae = c["sae"]
        fig = str(c["figure"]) if c["figure"] else "-"
        lines.append(f"{name:<18} {fig:>3}  {_fmt(sae['mean']):>9} {_fmt(sae['std']):>7} {_fmt(sae['min']):>8} "
                     f"{_fmt(sae['max']):>8} {_fmt(sae['seed0']):>8}"
                     + (f"  ({sae['diverged']} diverged)" if sae.get("diverged") else ""))
    lines.append("")
    for c in s["claims"]:
        verdict = "confirmed" if c["confirmed"] else "NOT confirmed"
        lines.append(f"[{verdict}] {c['claim']}")
        lines.append(f"    criterion: {c['criterion']}")
        lines.append("    " + _claim_numbers(c))
    return "\n".join(lines)


def _claim_numbers(c: dict) -> str:
    r = c["reproduction"]
    if "ratio" in r and isinstance(r["ratio"], dict):
        q = r["ratio"]
        ci = q["ci95"] or [q["mean"], q["mean"]]
        txt = f"ratio {q['mean']:.3f} (sd {q['std']:.3f}, 95 % interval {ci[0]:.3f}..{ci[1]:.3f}, n = {q['n']})"
        if c.get("paper") and "ratio" in c["paper"]:
            txt += f"; paper {c['paper']['ratio']:.3f}"
        if "sae_mapc" in r:
            txt += (f"; SAE MAPC {r['sae_mapc']['mean']:.2f} +- {r['sae_mapc']['std']:.2f}, GPC {r['sae_gpc']['mean']:.2f} "
                    f"+- {r['sae_gpc']['std']:.2f} (paper 29.4, 40.15); MAPC better in {r['mapc_better_in']}")
        return txt
    if "ratio_to_gpc" in r:
        q = r["ratio_to_gpc"]
        return f"ratio to GPC {q['mean']:.3f} (sd {q['std']:.3f}); better in {r['better_in']}"
    if "ratio_residual_to_exact_nominal" in r:
        n = r["sae_nominal"]
        txt = (f"nominal SAE no prior {n['no-prior']:.2f}, exact {n['exact']:.2f}, residual {n['residual']:.2f}: ratio "
               f"{r['ratio_residual_to_exact_nominal']:.3f}, gap closed {r['gap_closed_nominal']:.0%}")
        q = r["ratio_residual_to_exact_over_seeds"]
        if q:
            ci = q["ci95"] or [q["mean"], q["mean"]]
            txt += f"; over {q['n']} seeds ratio {q['mean']:.3f} (sd {q['std']:.3f}, 95 % interval {ci[0]:.3f}..{ci[1]:.3f})"
        return txt
    if "satisfactory_runs" in r:
        e = r["final_error_over_step"]
        txt = f"satisfactory in {r['satisfactory_runs']} runs, bounded in {r['bounded_runs']}"
        if e:
            txt += f"; final error / step mean {e['mean']:.3g}, max {e['max']:.3g}"
        if r.get("overshoot"):
            txt += f"; overshoot mean {r['overshoot']['mean']:.0%}, max {r['overshoot']['max']:.0%}"
        txt += "; settled per plateau: " + ", ".join(
            f"{p['start']}-{p['end'] - 1}: {p['settled_runs'].replace(' of ', '/')}" for p in r["by_plateau"])
        return txt
    if "max_abs_error_outside_pulses_nominal" in r:
        return f"max |w - y| outside the pulses {r['max_abs_error_outside_pulses_nominal']:.2e}"
    return json.dumps(r)


def _fmt(x) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.2f}"


def reproduce(name, out: str | Path | None = None, seeds: int | None = None, echo: Callable[[str], None] = print,
              progress: Callable[[str], None] | None = None) -> ExperimentResult:
    """What ``gpcgen reproduce <mapc-...>`` does: run, write to ``out`` (default ``out/<name>/``), print."""
    spec = name if isinstance(name, ExperimentSpec) else load_experiment(name)
    out_dir = Path(out) if out is not None else Path("out") / spec.name
    result = run_experiment(spec, out_dir, seeds=seeds, progress=progress)
    echo(format_report(result))
    echo("")
    echo(f"wrote {', '.join(p.name for p in result.files)} to {out_dir}")
    if result.figure_note:
        echo(result.figure_note)
    return result
