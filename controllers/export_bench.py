"""``gpcgen bench export``: the exported controller's step times on the host and its sizes on the ARM targets.

The case is :func:`controllers.embedded.embedded_case`: platform-4rrr, global model (the DC drives),
N = 10, Nu = 5, incremental GPC, corrector-predictor, 1 kHz, the horizon of the issue's RAM target.
For each precision the loop builds in (double; single once the loop has ``gpcgen_real``):

* host step time: median, 99th percentile and maximum of ``gpcgen_step`` over the closed-loop run,
  the first step (which iterates the Kalman filter from ``S = 0``) included in the maximum and also
  reported on its own, from the C harness built with its step clock, pinned to one core with
  ``taskset -c 0`` when taskset is installed; the run with the smallest maximum of five (other
  processes share the cores);
* for each ARM target (:data:`controllers.embedded.TARGETS`): the linked program's ``text``,
  ``data``, ``bss``, the controller's static RAM (its memory buffer) and the library's heap
  references (bare metal: ``controllers/c/embedded_main.c``; ARM Linux: the harness, run under
  qemu-arm and its log compared with the host's);
* the single build's largest deviation from the double build's log (per column, relative to the
  column's largest value: :func:`controllers.embedded.log_deviation`).

Targets, printed as met or SHORT (n/a when the figure is not measured): the first step within
:data:`FIRST_FACTOR` times the median; the maximum step within :data:`MAX_FACTOR` times the
median; the controller's static RAM within :data:`RAM_LIMIT` in single precision; the Cortex-M7
build's text within :data:`TEXT_LIMIT`. Times are figures, never asserted by a test.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from controllers import embedded as em

__all__ = ["FIRST_FACTOR", "MAX_FACTOR", "RAM_LIMIT", "TEXT_LIMIT", "BUILDS", "TARGET_NAMES", "run_export_bench",
           "evaluate_targets", "format_export_bench"]

FIRST_FACTOR = 3.0
MAX_FACTOR = 5.0
RAM_LIMIT = 64 * 1024
TEXT_LIMIT = 128 * 1024
#: (target, precision) of every cross build, in the table's order.
BUILDS = (("cortex-m7", "double"), ("cortex-m7", "single"), ("cortex-m4f", "single"),
          ("arm-linux", "double"), ("arm-linux", "single"))
#: The targets' names in the verdict block, in order.
TARGET_NAMES = ("first step", "max step", "static RAM", "M7 text")


def _step_times(setup, workdir: Path, precision: str, repeats: int) -> tuple[dict, np.ndarray]:
    """Step time figures (microseconds) of the least disturbed of ``repeats`` harness runs, and its log.

    Least disturbed: the smallest maximum step. The loop's work is the same every sample (no
    bounds, a fixed number of Kalman sweeps), so a larger maximum is another process's time slice.
    """
    from controllers.experiments.robot_cases import run_robot_c

    prefix = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    extra = ["-DGPCGEN_SINGLE"] if precision == "single" else []
    runs = []
    for _ in range(repeats):
        r = run_robot_c(setup, workdir, timing=True, profile=False, prefix=prefix, extra=extra)
        if r.returncode != 0:
            raise em.EmbeddedError(f"{setup.scenario.name} {precision}: the harness failed: {r.stderr.strip()}")
        runs.append(r)
    best = min(runs, key=lambda r: float(r.times[:, 6].max()))  # a preempted step shows in the maximum
    total = best.times[:, 6] * 1e6  # step, model, discretize, kalman, gpc, feedback, total (s)
    return ({"samples": int(total.size), "median_us": float(np.median(total)),
             "p99_us": float(np.percentile(total, 99)), "max_us": float(total.max()), "first_us": float(total[0]),
             "pinned": bool(prefix)}, best.table)


def _qemu_deviation(setup, build: em.CrossBuild, host_log: np.ndarray, workdir: Path) -> float:
    from controllers.c.harness import harness_config

    sc = setup.scenario
    entries = harness_config(setup.spec, setup.settings, samples=sc.samples, W=setup.W[:sc.samples + setup.settings.N],
                             preview=True, plant_x0=setup.X0, plant_C=setup.spec.C,
                             noise_std=np.full(setup.spec.ny, sc.plant_noise), noise_seed=sc.seed,
                             dist_input=setup.dist_input)
    _, table = em.run_harness_qemu(build, entries, workdir, name=f"{sc.name}-{build.precision}")
    return em.log_deviation(table, host_log)


def run_export_bench(quick: bool = False, build_dir: Path | None = None, progress=None) -> dict:
    """Measure every figure of the module docstring; returns them as a JSON-ready dict.

    Parameters
    ----------
    quick : bool
        A shorter run (0.8 s instead of 2 s) and one timing run instead of five (noisier times).
    build_dir : Path, optional
        Default ``build/embedded``.
    progress : callable, optional
        Called with a line of text before each long step.

    Raises
    ------
    EmbeddedError
        A missing toolchain (every ARM target is needed), a failed run.
    """
    from controllers.experiments.robot_cases import robot_setup
    from modelgen.cbuild import build_root

    say = progress or (lambda _msg: None)
    build = Path(build_dir) if build_dir is not None else build_root() / "embedded"
    case = em.embedded_case(duration=0.8 if quick else 2.0)
    setup = robot_setup(case, build)
    single = em.single_supported(_gpcgen_header())
    precisions = ("double", "single") if single else ("double",)
    memsize = em.host_memsize(setup)
    out = {"case": {"robot": case.robot, "kind": case.kind, "N": case.N, "Nu": case.Nu, "samples": case.samples,
                    "Ts": case.Ts},
           "precisions": list(precisions), "host": {}, "builds": [], "qemu": {}, "single_deviation": None}
    logs = {}
    for precision in precisions:
        say(f"host {precision}: timing the closed loop ...")
        out["host"][precision], logs[precision] = _step_times(setup, build / "bench", precision, 1 if quick else 5)
    if single:
        out["single_deviation"] = em.log_deviation(logs["single"], logs["double"])
    for target, precision in BUILDS:
        if precision not in precisions:
            continue
        say(f"{target} {precision}: cross-compiling ...")
        t = em.get_target(target)
        sources = em.harness_sources(setup) if t.runner else em.bare_metal_sources(setup, memsize)
        cross = em.cross_build(t, sources, precision, build)
        entry = {"target": target, "precision": precision, "program": em.section_sizes(t, [cross.program]),
                 "heap_references": em.heap_references(t, cross.library_objects)}
        if t.runner:
            say(f"{target} {precision}: running under {t.runner[0]} ...")
            out["qemu"][precision] = _qemu_deviation(setup, cross, logs[precision], build / "bench")
        else:
            entry["static_ram"] = em.symbol_size(t, cross.program, cross.memory_symbol)
        out["builds"].append(entry)
    out["targets"] = evaluate_targets(out)
    return out


def _gpcgen_header() -> Path:
    from controllers.c.build import C_DIR

    return C_DIR / "gpcgen.h"


def _build(result: dict, target: str, precision: str) -> dict | None:
    return next((b for b in result["builds"] if b["target"] == target and b["precision"] == precision), None)


def evaluate_targets(result: dict) -> list[dict]:
    """The verdicts: ``{"name", "want", "value", "met"}`` per target, ``met`` None when not measured."""
    verdicts = []
    for name in ("first step", "max step"):
        factor = FIRST_FACTOR if name == "first step" else MAX_FACTOR
        key = "first_us" if name == "first step" else "max_us"
        for precision, h in result["host"].items():
            verdicts.append({"name": name, "precision": precision, "want": f"<= {factor:g} x median",
                             "value": f"{h[key]:.1f} us = {h[key] / h['median_us']:.2f} x median {h['median_us']:.1f} us",
                             "met": h[key] <= factor * h["median_us"]})
    ram = [b for b in result["builds"] if b["precision"] == "single" and "static_ram" in b]
    if ram:
        value = max(b["static_ram"] for b in ram)
        verdicts.append({"name": "static RAM", "precision": "single", "want": f"<= {RAM_LIMIT // 1024} KiB",
                         "value": f"{value} B = {value / 1024:.1f} KiB", "met": value <= RAM_LIMIT})
    else:
        double = [b["static_ram"] for b in result["builds"] if "static_ram" in b]
        note = f"; double: {max(double)} B = {max(double) / 1024:.1f} KiB" if double else ""
        verdicts.append({"name": "static RAM", "precision": "single", "want": f"<= {RAM_LIMIT // 1024} KiB",
                         "value": f"not measured (no single-precision build){note}", "met": None})
    m7 = _build(result, "cortex-m7", "double")
    verdicts.append({"name": "M7 text", "precision": "double", "want": f"<= {TEXT_LIMIT // 1024} KiB",
                     "value": "not measured" if m7 is None else
                     f"{m7['program']['text']} B = {m7['program']['text'] / 1024:.1f} KiB",
                     "met": None if m7 is None else m7["program"]["text"] <= TEXT_LIMIT})
    return verdicts


def _verdict(met) -> str:
    return "n/a" if met is None else ("met" if met else "SHORT")


def format_export_bench(result: dict) -> str:
    """The tables (host times, ARM sizes), the deviations and the verdicts, as printed by the command."""
    c = result["case"]
    lines = [f"exported controller: {c['robot']} {c['kind']} model, N = {c['N']}, Nu = {c['Nu']}, "
             f"{c['samples']} samples at Ts = {1e3 * c['Ts']:g} ms"]
    head = f"{'precision':<9} {'median':>9} {'p99':>9} {'max':>9} {'first':>9}"
    lines += ["", "host step time (gpcgen_step, us, first step included in max)", head, "-" * len(head)]
    for precision, h in result["host"].items():
        lines.append(f"{precision:<9} {h['median_us']:8.1f}u {h['p99_us']:8.1f}u {h['max_us']:8.1f}u "
                     f"{h['first_us']:8.1f}u")
    pinned = all(h["pinned"] for h in result["host"].values())
    lines.append("pinned to core 0 (taskset)" if pinned else "not pinned (taskset is not installed)")
    head = f"{'target':<11} {'precision':<9} {'text':>9} {'data':>9} {'bss':>9} {'static RAM':>11} {'heap':>5}"
    lines += ["", "ARM builds (linked program, bytes)", head, "-" * len(head)]
    for b in result["builds"]:
        p = b["program"]
        ram = f"{b['static_ram']:>11}" if "static_ram" in b else f"{'-':>11}"
        heap = "none" if not b["heap_references"] else "USED"
        lines.append(f"{b['target']:<11} {b['precision']:<9} {p['text']:>9} {p['data']:>9} {p['bss']:>9} {ram} "
                     f"{heap:>5}")
    lines += ["", "deviations (largest per sample, relative to each column's largest value)"]
    for precision, dev in result["qemu"].items():
        lines.append(f"  arm-linux under qemu-arm vs host, {precision}: {dev:.3g}")
    dev = result["single_deviation"]
    lines.append(f"  single vs double (host): {'not measured (no single-precision build)' if dev is None else f'{dev:.3g}'}")
    lines += ["", "targets:"]
    for v in result["targets"]:
        lines.append(f"  {v['name']} ({v['precision']}): {v['want']}: {v['value']}: {_verdict(v['met'])}")
    return "\n".join(lines)

