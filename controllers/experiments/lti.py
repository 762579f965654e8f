"""The LTI scenario kind (paper 000): every controller x observer x disturbance case, with logs,
figures of merit and figures in the style of paper 000, Figs 3-4.

Both backends run the same closed loop: ``python`` through the engine
(:func:`controllers.engine.simulate.simulate` of :class:`controllers.engine.control.ObservedGPC`
against :class:`controllers.engine.plants.LTIPlant`), ``c`` through the compiled harness
(:mod:`controllers.experiments.lti_c`), which gets the same plant, noise and disturbances.

Outputs in the output folder (``out/<scenario>/`` by default):

* ``<controller>-<observer>-<case>.csv``: the log of each run (:class:`controllers.engine.log.SimulationLog`);
* ``summary.json``: settings, Kalman gains and iterations, and per run the steady-state error and
  input, the error and output movement before the first disturbance (settled or not), and the
  transient difference between the two observer structures;
* ``<case>.png``: outputs and inputs over time, one column per controller, both observer
  structures overlaid (only when matplotlib can be imported; otherwise the reason is reported).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.engine.control import GPCController, Move, ObservedGPC, kalman_design
from controllers.engine.log import SimulationLog
from controllers.engine.output import figures as draw_figures
from controllers.engine.output import inside, save_figure, write_json
from controllers.engine.plants import LTIPlant, StepDisturbance, discretise_system
from controllers.engine.simulate import simulate
from controllers.gpc.controller import GPC, GPCError
from controllers.estimation.kalman import KalmanError

from controllers.experiments.lti_c import report_run_end
from controllers.experiments.lti_scenario import Case, ControllerSettings, Scenario, ScenarioError, load_scenario

__all__ = ["BACKENDS", "RunResult", "ScenarioResult", "run_scenario", "format_table", "build_controller",
           "case_plant", "metrics", "reproduce"]

#: The implementations an LTI scenario runs on.
BACKENDS = ("c", "python")
#: Relative closeness to the largest observer difference that counts as reaching it (the time of
#: the largest difference is the first sample within it): far above rounding, far below any change
#: of the signal itself.
PLATEAU_RTOL = 1e-9


@dataclass
class RunResult:
    name: str
    controller: str
    algorithm: str
    observer: str
    case: str
    log: SimulationLog
    metrics: dict
    csv: Path | None = None


@dataclass
class ScenarioResult:
    scenario: Scenario
    runs: list[RunResult]
    summary: dict
    out_dir: Path | None
    figures: list[Path] = field(default_factory=list)
    figure_note: str | None = None


def build_controller(scenario: Scenario, settings: ControllerSettings):
    """The GPC of a controller entry on the scenario's model, and its steady-state Kalman gain.

    Raises
    ------
    ScenarioError
        The GPC cannot be built from these settings (for example a rank-deficient criterion), or
        the square-root Kalman iteration does not converge (an undetectable noise-driven mode,
        such as a random walk on more inputs than there are outputs).
    """
    A, B, C = discretise_system(scenario.model.form, scenario.model.A, scenario.model.B, scenario.model.C, scenario.Ts)
    index = next(i for i, c in enumerate(scenario.controllers) if c is settings)
    try:
        gpc = GPC(
            A, B, C, N=settings.N, Nu=settings.Nu, N0=settings.N0, Qy=settings.Qy, Qu=settings.lam,
            incremental=settings.incremental, solver=settings.solver,
            **({} if settings.constraints is None else settings.constraints.gpc_kwargs()),
        )
    except GPCError as exc:
        key = f"controller[{index}]" + ("" if settings.constraints is None else " (or its constraints)")
        raise ScenarioError(scenario.file, key, str(exc)) from None
    k = scenario.kalman
    hint = ""
    if settings.incremental and gpc.nu > gpc.ny:
        hint = (f"; with more inputs ({gpc.nu}) than outputs ({gpc.ny}) a random walk on every u(k-1) is "
                "not detectable (nu - ny combinations of constant input disturbances do not show at the outputs)")
    try:
        gain = kalman_design(gpc, k.state_noise, k.input_noise, k.measurement_noise, k.tol, k.max_iter)
    except KalmanError as exc:
        raise ScenarioError(scenario.file, "kalman", f"controller {settings.name!r}: {exc}{hint}") from None
    if not gain.converged:
        raise ScenarioError(
            scenario.file, "kalman",
            f"the square-root Kalman iteration for controller {settings.name!r} did not converge in "
            f"{gain.iterations} iterations (relative change {gain.change:.2e} > tol {k.tol:g}): the model "
            f"with this noise may not be detectable, or raise max_iter{hint}",
        )
    return gpc, gain


class _RateBoundedLaw(GPCController):
    """The absolute GPC with rate bounds: ``du(k) = u(k) - u(k-1)`` needs the applied ``u(k-1)``,
    which the compiled loop passes as well (the incremental algorithm and the plain absolute
    one are :class:`controllers.engine.control.GPCController` itself)."""

    def step(self, X_hat, w, u_prev) -> Move:
        sol = self.gpc.solve(X_hat, w, u_prev=np.array(u_prev, dtype=float))
        u = np.array(sol.u)
        return Move(u=u, du=u - u_prev, observer_input=u, cost=sol.cost)


def observed_gpc(gpc: GPC, structure: str, gain, settings: ControllerSettings) -> ObservedGPC:
    """The controller of one run: the GPC with its observer (and, for an absolute GPC with
    rate bounds, the applied ``u(k-1)`` passed to every solve)."""
    controller = ObservedGPC(gpc, structure, gain)
    c = settings.constraints
    if not settings.incremental and c is not None and (c.du_min is not None or c.du_max is not None):
        controller.law = _RateBoundedLaw(gpc)
    return controller


def case_plant(scenario: Scenario, case: Case) -> LTIPlant:
    """The scenario's plant with the disturbances of ``case`` (a fresh noise generator)."""
    p = scenario.plant
    A, B, C = discretise_system(p.system.form, p.system.A, p.system.B, p.system.C, scenario.Ts)
    dists = [StepDisturbance(at=d.at, time=d.time, value=d.value) for d in case.disturbances]
    return LTIPlant(A, B, C, scenario.Ts, x0=p.x0, measurement_noise=p.measurement_noise, seed=p.seed,
                    disturbances=dists)


def metrics(scenario: Scenario, log: SimulationLog, case: Case) -> dict:
    """Figures of merit of one run: steady-state error and input, IAE, and around the first disturbance."""
    Ts = scenario.Ts
    e = log.w - log.y
    tail = max(2, int(round(1.0 / Ts)))  # the last second
    out = {
        "steady_state_error": e[-1].tolist(),
        "steady_state_input": log.u[-1].tolist(),
        "final_output_movement": float(np.max(np.abs(log.y[-tail:] - log.y[-1]))),
        "iae": float(np.sum(np.abs(e)) * Ts),
        "peak_input": float(np.max(np.abs(log.u))),
    }
    if case.disturbances:
        t_d = min(d.time for d in case.disturbances)
        k_d = int(math.ceil(t_d / Ts - 1e-9))
        if k_d >= 1:
            before = slice(max(0, k_d - tail), k_d)
            out["disturbance_time"] = t_d
            out["error_before_disturbance"] = e[k_d - 1].tolist()
            out["output_movement_before_disturbance"] = float(np.max(np.abs(log.y[before] - log.y[k_d - 1])))
            out["peak_error_after_disturbance"] = float(np.max(np.abs(e[k_d:]))) if k_d < len(e) else 0.0
    return out


def run_scenario(scenario: Scenario, out_dir: str | Path | None = None, figures: bool = True, backend: str = "python",
                 build_dir: Path | None = None, kalman_sweeps: int = 0, progress=None) -> ScenarioResult:
    """Run every (controller, observer, case) of ``scenario``; write the outputs when ``out_dir`` is given.

    Parameters
    ----------
    scenario : Scenario
    out_dir : path, optional
        Output folder; nothing is written when None.
    figures : bool
        Write the PNG figures (when matplotlib is available).
    backend : {"python", "c"}
        The numpy reference through the engine, or the compiled loop in the C harness.
    build_dir : Path, optional
        The C backend's build folder.
    kalman_sweeps : int
        C backend: Kalman updates per sample (0 keeps the gain of the initial factor made at create,
        as the numpy reference keeps its steady-state gain).
    progress : callable ``str -> None``, optional
        Progress lines in the format of the robot kind's (:class:`controllers.engine.simulate.Progress`):
        once the scenario's runs have taken a few seconds, ``<run name>: 100 % (401/401 samples)``
        as each run ends, on both backends; a run that itself takes a few seconds also reports
        about every 10 % on the ``python`` backend (``<run name>:  20 % (81/401 samples)``; the
        ``c`` harness runs a whole run in one call).

    Returns
    -------
    ScenarioResult
        The runs with their logs and metrics, and the summary written as ``summary.json``.
    """
    if backend not in BACKENDS:
        raise ScenarioError(scenario.file, "(backend)", f"expected one of {', '.join(BACKENDS)}, got {backend!r}")
    started = time.perf_counter()
    designs = {c.name: build_controller(scenario, c) for c in scenario.controllers}  # refusals before any file
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    if backend == "c":
        from controllers.experiments.lti_c import run_logs_c

        logs = run_logs_c(scenario, build_dir=build_dir, kalman_sweeps=kalman_sweeps, progress=progress,
                          started=started)
    else:
        logs = {}
        for settings, structure, case in scenario.runs():
            gpc, gain = designs[settings.name]
            name = f"{settings.name}-{structure}-{case.name}"
            said: list[str] = []  # the lines this run gave (a long run reports every 10 %)

            def relay(line: str) -> None:
                said.append(line)
                progress(line)

            logs[name] = simulate(case_plant(scenario, case), observed_gpc(gpc, structure, gain, settings),
                                  lambda k: scenario.reference.at(k * scenario.Ts, scenario.Ts), scenario.samples,
                                  preview=scenario.preview, progress=None if progress is None else relay,
                                  label=name)
            report_run_end(progress, name, scenario.samples, started, said=bool(said) and " 100 % (" in said[-1])
    runs: list[RunResult] = []
    for settings, structure, case in scenario.runs():
        name = f"{settings.name}-{structure}-{case.name}"
        log = logs[name]
        run = RunResult(name=name, controller=settings.name, algorithm=settings.algorithm, observer=structure,
                        case=case.name, log=log, metrics=metrics(scenario, log, case))
        if out is not None:
            run.csv = log.write_csv(inside(out, f"{name}.csv"))
        runs.append(run)

    summary = _summary(scenario, designs, runs)
    summary["backend"] = backend
    result = ScenarioResult(scenario=scenario, runs=runs, summary=summary, out_dir=out)
    if out is not None:
        if figures:
            result.figures, result.figure_note = draw_figures(lambda plt: _figures(plt, scenario, runs, out))
        else:
            result.figure_note = "figures not requested"
        summary["figures"] = [p.name for p in result.figures]
        if result.figure_note:
            summary["figure_note"] = result.figure_note
        write_json(out / "summary.json", summary, strict=False)
    return result


def _summary(scenario: Scenario, designs: dict, runs: list[RunResult]) -> dict:
    kalman = {}
    for c in scenario.controllers:
        gpc, gain = designs[c.name]
        kalman[c.name] = {
            "model": "augmented X_g = [X; u(k-1)] (eq 5)" if gpc.incremental else "X (eq 3)",
            "iterations": gain.iterations,
            "converged": gain.converged,
            "relative_change": gain.change,
            "filter_gain": np.asarray(gain.filter_gain).tolist(),
            "predictor_gain": np.asarray(gain.predictor_gain).tolist(),
        }
    differences = {}
    by_key = {(r.controller, r.case, r.observer): r for r in runs}
    for c in scenario.controllers:
        for case in scenario.cases:
            obs = [by_key[(c.name, case.name, o)] for o in scenario.kalman.observers]
            if len(obs) < 2:
                continue
            a, b = obs[0], obs[1]
            dy = np.abs(a.log.y - b.log.y)
            du = np.abs(a.log.u - b.log.u)
            # the first sample within rounding of the largest difference: the difference often ends
            # on a plateau, where the plain argmax is decided by the last digits
            peak = np.max(dy, axis=1)
            k = int(np.argmax(peak >= peak.max() * (1.0 - PLATEAU_RTOL)))
            differences[f"{c.name}-{case.name}"] = {
                "observers": [a.observer, b.observer],
                "max_output_difference": float(dy.max()),
                "time_of_max_output_difference": float(a.log.t[k]),
                "max_input_difference": float(du.max()),
                "final_output_difference": float(dy[-1].max()),
                "iae": {a.observer: a.metrics["iae"], b.observer: b.metrics["iae"]},
            }
    return {
        "scenario": scenario.name,
        "title": scenario.title,
        "file": Path(scenario.file).name,
        "Ts": scenario.Ts,
        "duration": scenario.duration,
        "samples": scenario.samples,
        "preview": scenario.preview,
        "controllers": {
            c.name: {"algorithm": c.algorithm, "N": c.N, "Nu": c.Nu, "N0": c.N0, "lambda": c.lam, "Qy": c.Qy.tolist(),
                     "solver": c.solver}
            for c in scenario.controllers
        },
        "cases": {
            case.name: [{"at": d.at, "time": d.time, "value": d.value.tolist()} for d in case.disturbances]
            for case in scenario.cases
        },
        "kalman": kalman,
        "runs": {
            r.name: {"controller": r.controller, "algorithm": r.algorithm, "observer": r.observer, "case": r.case,
                     "csv": r.csv.name if r.csv else None, **r.metrics}
            for r in runs
        },
        "observer_difference": differences,
    }


def _figures(plt, scenario: Scenario, runs: list[RunResult], out: Path) -> list[Path]:
    paths = []
    styles = {"predictor": dict(ls="-", lw=1.4), "corrector-predictor": dict(ls="--", lw=1.4)}
    for case in scenario.cases:
        ncol = len(scenario.controllers)
        fig, axes = plt.subplots(2, ncol, figsize=(5.0 * ncol, 6.0), sharex=True, squeeze=False)
        for j, c in enumerate(scenario.controllers):
            ax_y, ax_u = axes[0, j], axes[1, j]
            for r in runs:
                if r.controller != c.name or r.case != case.name:
                    continue
                st = styles.get(r.observer, {})
                for i in range(r.log.y.shape[1]):
                    ax_y.plot(r.log.t, r.log.y[:, i], label=f"y{i} ({r.observer})", **st)
                for i in range(r.log.u.shape[1]):
                    ax_u.step(r.log.t, r.log.u[:, i], where="post", label=f"u{i} ({r.observer})", **st)
                w_log = r.log
            for i in range(w_log.w.shape[1]):
                ax_y.step(w_log.t, w_log.w[:, i], where="post", color=("k", "0.5")[i % 2], lw=0.8, label=f"w{i}")
            for d in case.disturbances:
                for ax in (ax_y, ax_u):
                    ax.axvline(d.time, color="grey", ls=":", lw=0.8)
            ax_y.set_title(f"{c.name}: N={c.N}, N0={c.N0}, Nu={c.Nu}, lambda={c.lam:g}", fontsize=9)
            ax_y.set_ylabel("output y")
            ax_u.set_ylabel("input u")
            ax_u.set_xlabel("t (s)")
            for ax in (ax_y, ax_u):
                ax.grid(True, lw=0.3)
                ax.legend(fontsize=7, loc="best")
        where = ", ".join(f"d = {d.value.tolist()} at the {d.at} from t = {d.time:g} s" for d in case.disturbances)
        fig.suptitle(f"{scenario.title} - case '{case.name}'" + (f": {where}" if where else ""), fontsize=10)
        fig.tight_layout()
        paths.append(save_figure(fig, inside(out, f"{case.name}.png")))
    return paths


def format_table(result: ScenarioResult) -> str:
    """A plain-text table of the runs: steady-state error and input, and the Kalman iterations."""
    kal = result.summary["kalman"]
    head = f"{'run':<44} {'ss error':>12} {'ss input':>12} {'err before d':>13} {'Kalman it':>9}"
    lines = [head, "-" * len(head)]
    for r in result.runs:
        m = r.metrics
        err = max(m["steady_state_error"], key=abs)
        u = max(m["steady_state_input"], key=abs)
        before = m.get("error_before_disturbance")
        before_s = f"{max(before, key=abs):13.3e}" if before is not None else f"{'-':>13}"
        lines.append(f"{r.name:<44} {err:12.3e} {u:12.5f} {before_s} {kal[r.controller]['iterations']:9d}")
    diffs = result.summary["observer_difference"]
    if diffs:
        lines.append("")
        lines.append("observer structures (predictor vs corrector-predictor): max |y difference| over the run")
        for key, d in diffs.items():
            lines.append(f"  {key:<40} {d['max_output_difference']:.3e} at t = {d['time_of_max_output_difference']:g} s"
                         f", final {d['final_output_difference']:.1e}")
    return "\n".join(lines)


def echo_result(result: ScenarioResult, out_dir: Path, echo=print) -> None:
    """Print what ``gpcgen simulate`` prints for an LTI scenario: the title line, the table, the files."""
    scenario = result.scenario
    backend = result.summary.get("backend", "python")
    echo(f"{scenario.title}  (Ts = {scenario.Ts:g} s, {scenario.samples} samples, "
         f"backend {backend}, file {Path(scenario.file).name})")
    echo(format_table(result))
    echo("")
    echo(f"wrote {len(result.runs)} CSV logs and summary.json to {out_dir}")
    for fig in result.figures:
        echo(f"wrote {fig}")
    if result.figure_note:
        echo(result.figure_note)


def reproduce(path, out: str | Path | None = None, backend: str = "c", echo=print, progress=None) -> ScenarioResult:
    """Run an LTI scenario file (or shipped name), write its files and print its table."""
    scenario = load_scenario(path)
    out_dir = Path(out) if out is not None else Path("out") / scenario.name
    if backend == "c" and progress is not None:
        progress("building and running the C harness ...")
    result = run_scenario(scenario, out_dir, backend=backend, progress=progress)
    echo_result(result, out_dir, echo)
    return result
