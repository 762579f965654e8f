"""``gpcgen bench export``: the exported controller's step times on the host and its sizes on the ARM targets.

The case is the global GPC of ``scenarios/robot-s-curve.toml`` (platform-4rrr with its DC drives,
incremental GPC, corrector-predictor, 1 kHz) at N = 10, Nu = 5, the horizons of the issue's RAM
target (:func:`scenario_variant`), exported with ``gpcgen export`` (:func:`export_folder`) in each
precision the loop builds (double; single once the loop has ``gpcgen_real``):

* host step time: median, 99th percentile and maximum of ``gpcgen_step`` over the exported
  example's closed-loop run, the first step included in the maximum and also reported on its own,
  from the example built with ``controllers/export/step_timer.c`` (every call of ``gpcgen_step`` timed,
  the example unchanged), pinned to one core with ``taskset -c 0`` when taskset is installed; the
  run with the smallest maximum of five (other processes share the cores);
* for each ARM target (:data:`controllers.export.embedded.TARGETS`): the linked program's ``text``,
  ``data``, ``bss`` and the library's heap references; bare metal: the firmware
  (``controllers/export/firmware_main.c`` on the folder's library) and its static RAM, the memory
  buffer of ``controller_config.c``; ARM Linux: the folder's example, run under qemu-arm, its log
  compared with the host build's;
* every log is the example's ``--harness-log`` (:data:`LOG_ARGS`: the loop's signals, the
  estimate included), the columns the deviations of ``docs/embedded.md`` section 5 were measured
  on; the robot's simulate log, the example's default, adds derived columns such as the tracking
  error, whose peak of tens of micrometres would weigh the single build's pose deviation against
  itself;
* the single build's largest deviation from the double build's log (per column, relative to the
  column's largest value: :func:`controllers.export.embedded.log_deviation`).

Targets, printed as met or SHORT (n/a when the figure is not measured): the first step within
:data:`FIRST_FACTOR` times the median; the maximum step within :data:`MAX_FACTOR` times the
median; the controller's static RAM within :data:`RAM_LIMIT` in single precision; the Cortex-M7
build's text within :data:`TEXT_LIMIT`; the constrained export of the constrained rows'
:data:`~controllers.bench.qp_peers.EXPORT_CASE` (``scenarios/robot-s-curve-limits.toml``'s
constrained global GPC, soft current bounds, exported in single precision,
:func:`constrained_firmware`): its controller memory within their
:data:`~controllers.bench.qp_peers.EXPORT_MEMORY`, and its Cortex-M4F firmware's RAM in all (the linked program's
``data`` plus ``bss``: the controller's buffer, the model's and the loop's static data, newlib's)
within :data:`M4F_RAM_LIMIT`. Times are figures, never asserted by a test.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from controllers.bench.qp_peers import EXPORT_CASE, EXPORT_MEMORY
from controllers.export import embedded as em

#: The arguments of every run of the example: the harness's log (``example/main.c``).
LOG_ARGS = ("--harness-log",)

__all__ = ["FIRST_FACTOR", "MAX_FACTOR", "RAM_LIMIT", "TEXT_LIMIT", "BUILDS", "TARGET_NAMES", "SCENARIO", "CONTROLLER",
           "HORIZONS", "M4F_RAM_LIMIT", "scenario_variant",
           "export_folder", "constrained_firmware", "host_run", "qemu_run", "run_export_bench", "evaluate_targets",
           "format_export_bench"]

FIRST_FACTOR = 3.0
MAX_FACTOR = 5.0
RAM_LIMIT = 64 * 1024
TEXT_LIMIT = 128 * 1024
#: (target, precision) of every cross build, in the table's order.
BUILDS = (("cortex-m7", "double"), ("cortex-m7", "single"), ("cortex-m4f", "single"),
          ("arm-linux", "double"), ("arm-linux", "single"))
#: The targets' names in the verdict block, in order.
TARGET_NAMES = ("first step", "max step", "static RAM", "M7 text", "constrained memory", "constrained M4F RAM")
#: The RAM limit (bytes) of the constrained export's Cortex-M4F firmware; the case and its controller
#: memory limit are the constrained rows' (:data:`~controllers.bench.qp_peers.EXPORT_CASE`, ``EXPORT_MEMORY``).
M4F_RAM_LIMIT = 96 * 1024


#: The scenario whose global GPC is exported, and the horizons of the RAM target.
SCENARIO = "robot-s-curve"
CONTROLLER = "gpc-global"
HORIZONS = (10, 5)


def scenario_variant(out: Path, N: int = HORIZONS[0], Nu: int = HORIZONS[1], quick: bool = False) -> Path:
    """``scenarios/robot-s-curve.toml`` with the global GPC's horizons ``N``, ``Nu``, written to ``out``.

    ``quick`` shortens the run to 0.8 s (the S-curve over 0.6 s). The plant's robot file is named
    by its absolute path, so the copy may live anywhere.
    """
    from controllers.experiments.scenario_file import SCENARIO_DIR

    source = Path(SCENARIO_DIR) / f"{SCENARIO}.toml"
    edits = {("scenario", "name"): f'"{SCENARIO}-n{N}-nu{Nu}"', ("gpc.global", "N"): str(N),
             ("gpc.global", "Nu"): str(Nu)}
    if quick:
        edits.update({("scenario", "duration"): "0.8", ("trajectory", "duration"): "0.6"})
    section, lines = "", []
    for line in source.read_text(encoding="utf-8").splitlines():
        stripped = line.strip()
        if stripped.startswith("[") and stripped.endswith("]"):
            section = stripped.strip("[]")
        key = stripped.split("=", 1)[0].strip() if "=" in stripped and not stripped.startswith("#") else None
        if (section, key) in edits:
            line = f"{key} = {edits.pop((section, key))}"
        elif section == "scenario" and key == "plant":
            value = stripped.split("=", 1)[1].strip().strip('"')
            line = f'plant = "{(source.parent / value).resolve().as_posix()}"'
        lines.append(line)
    if edits:
        raise em.EmbeddedError(f"{source.name}: expected the keys {sorted(edits)}, found no such lines")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


def export_folder(precision: str, quick: bool = False, build_dir: Path | None = None) -> Path:
    """The exported folder of :func:`scenario_variant`'s global GPC in ``precision`` (``gpcgen export``)."""
    from controllers.experiments.registry import export_case
    from controllers.export.folder import export
    from modelgen.cbuild import build_root

    build = Path(build_dir) if build_dir is not None else build_root() / "embedded"
    tag = f"{SCENARIO}-n{HORIZONS[0]}-nu{HORIZONS[1]}{'-quick' if quick else ''}"
    scenario = scenario_variant(build / "scenarios" / f"{tag}.toml", quick=quick)
    case = export_case(scenario, CONTROLLER, build / "export")
    return export(case, build / "exports" / f"{tag}-{precision}", precision=precision, force=True).folder


def constrained_firmware(build: Path) -> dict:
    """:data:`~controllers.bench.qp_peers.EXPORT_CASE` exported in single precision and linked as Cortex-M4F firmware.

    Returns ``{"scenario", "controller", "memsize", "program", "ram", "heap_references"}``: the
    manifest's controller memory, the firmware's ``text``, ``data``, ``bss`` and its RAM in all
    (``data + bss``), bytes.
    """
    from controllers.experiments.registry import export_case
    from controllers.experiments.scenario_file import scenario_path
    from controllers.export.folder import export

    name, controller = EXPORT_CASE
    case = export_case(scenario_path(name), controller, build / "export")
    folder = export(case, build / "exports" / f"{name}-{controller}-single", precision="single", force=True).folder
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    t = em.get_target("cortex-m4f")
    cross = em.cross_build(t, em.exported_sources(folder, firmware=True), "single", build)
    program = em.section_sizes(t, [cross.program])
    return {"scenario": name, "controller": controller, "memsize": int(manifest["memsize"]), "program": program,
            "ram": int(program["data"]) + int(program["bss"]),
            "heap_references": em.heap_references(t, cross.library_objects)}


def host_run(folder: Path, precision: str, workdir: Path, timing: bool = False, pin: bool = False):
    """Build the folder's example on the host (the targets' flags) and run it.

    Returns
    -------
    (ndarray, ndarray or None)
        The CSV log, and with ``timing`` the time of every ``gpcgen_step`` in seconds.
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    build = em.cross_build(em.HOST, em.exported_sources(folder, timing=timing), precision, workdir / "build")
    env, times = None, workdir / "step-times.txt"
    if timing:
        import os

        env = {**os.environ, "GPCGEN_STEP_TIMES": str(times)}
    prefix = ["taskset", "-c", "0"] if pin and shutil.which("taskset") else []
    proc = em.run_program(build, LOG_ARGS, env=env, prefix=prefix)
    if proc.returncode != 0:
        raise em.EmbeddedError(f"{folder.name}: the example exited {proc.returncode}: {proc.stderr.strip()}")
    _, log = em.read_log(proc.stdout)
    return log, (np.loadtxt(times, ndmin=1) if timing else None)


def _step_times(folder: Path, precision: str, workdir: Path, repeats: int) -> tuple[dict, np.ndarray]:
    """Step time figures (microseconds) of the least disturbed of ``repeats`` timed runs, and the log.

    Least disturbed: the smallest maximum step. The loop's work is the same every sample (no
    bounds, a fixed number of Kalman sweeps), so a larger maximum is another process's time slice.
    """
    pinned = bool(shutil.which("taskset"))
    runs = [host_run(folder, precision, workdir, timing=True, pin=True) for _ in range(repeats)]
    log, times = min(runs, key=lambda r: float(r[1].max()))
    total = times * 1e6
    return ({"samples": int(total.size), "median_us": float(np.median(total)),
             "p99_us": float(np.percentile(total, 99)), "max_us": float(total.max()), "first_us": float(total[0]),
             "pinned": pinned}, log)


def qemu_run(folder: Path, precision: str, build_dir: Path) -> tuple[em.CrossBuild, np.ndarray]:
    """The folder's example built for ARM Linux and run under qemu-arm: the build and its CSV log."""
    build = em.cross_build("arm-linux", em.exported_sources(folder), precision, build_dir)
    proc = em.run_program(build, LOG_ARGS)
    if proc.returncode != 0:
        raise em.EmbeddedError(f"{folder.name}: the example exited {proc.returncode} under qemu-arm: "
                               f"{proc.stderr.strip()}")
    return build, em.read_log(proc.stdout)[1]


def run_export_bench(quick: bool = False, build_dir: Path | None = None, progress=None) -> dict:
    """Measure every figure of the module docstring; returns them as a JSON-ready dict.

    Parameters
    ----------
    quick : bool
        A shorter run (0.8 s instead of 2.5 s) and one timing run instead of five (noisier times).
    build_dir : Path, optional
        Default ``build/embedded``.
    progress : callable, optional
        Called with a line of text before each long step.

    Raises
    ------
    EmbeddedError
        A missing toolchain (every ARM target is needed), a failed run.
    """
    from modelgen.cbuild import build_root

    say = progress or (lambda _msg: None)
    build = Path(build_dir) if build_dir is not None else build_root() / "embedded"
    from controllers.export.case import ExportError

    out = {"case": {}, "precisions": [], "host": {}, "builds": [], "qemu": {}, "single_deviation": None,
           "not_measured": {}}
    logs, folders = {}, {}
    for precision in ("double", "single"):
        if precision == "single" and not em.single_supported(_gpcgen_header()):
            out["not_measured"][precision] = "the loop has no single-precision build (gpcgen_real)"
            continue
        say(f"{precision}: gpcgen export {SCENARIO} --controller {CONTROLLER} (N, Nu = {HORIZONS}) ...")
        try:
            folders[precision] = export_folder(precision, quick, build)
        except ExportError as exc:
            if precision == "double" or "--precision single" not in str(exc):
                raise
            out["not_measured"][precision] = f"gpcgen export refuses it ({exc})"
            continue
        out["precisions"].append(precision)
        say(f"host {precision}: timing the exported example ...")
        out["host"][precision], logs[precision] = _step_times(folders[precision], precision,
                                                              build / "bench" / precision, 1 if quick else 5)
    manifest = json.loads((folders["double"] / "manifest.json").read_text(encoding="utf-8"))
    out["case"] = {"scenario": SCENARIO, "controller": CONTROLLER, "N": HORIZONS[0], "Nu": HORIZONS[1],
                   "samples": int(manifest["samples"]), "memsize": int(manifest["memsize"])}
    if "single" in logs:
        out["single_deviation"] = em.log_deviation(logs["single"], logs["double"])
    for target, precision in BUILDS:
        if precision not in out["precisions"]:
            continue
        t = em.get_target(target)
        if t.bare_metal:
            say(f"{target} {precision}: cross-compiling the firmware ...")
            cross = em.cross_build(t, em.exported_sources(folders[precision], firmware=True), precision, build)
        else:
            say(f"{target} {precision}: cross-compiling the example, running it under {t.runner[0]} ...")
            cross, log = qemu_run(folders[precision], precision, build)
            out["qemu"][precision] = em.log_deviation(log, logs[precision])
        entry = {"target": target, "precision": precision, "program": em.section_sizes(t, [cross.program]),
                 "heap_references": em.heap_references(t, cross.library_objects)}
        if t.bare_metal:
            entry["static_ram"] = em.symbol_size(t, cross.program, cross.memory_symbol)
        out["builds"].append(entry)
    say(f"cortex-m4f single: gpcgen export {EXPORT_CASE[0]} --controller {EXPORT_CASE[1]}, the firmware ...")
    out["constrained"] = constrained_firmware(build)
    out["targets"] = evaluate_targets(out)
    return out


def _gpcgen_header() -> Path:
    from controllers.loop.build import C_DIR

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
                         "value": f"not measured (no single-precision export){note}", "met": None})
    m7 = _build(result, "cortex-m7", "double")
    verdicts.append({"name": "M7 text", "precision": "double", "want": f"<= {TEXT_LIMIT // 1024} KiB",
                     "value": "not measured" if m7 is None else
                     f"{m7['program']['text']} B = {m7['program']['text'] / 1024:.1f} KiB",
                     "met": None if m7 is None else m7["program"]["text"] <= TEXT_LIMIT})
    c = result.get("constrained")
    for name, key, limit in (("constrained memory", "memsize", EXPORT_MEMORY),
                             ("constrained M4F RAM", "ram", M4F_RAM_LIMIT)):
        verdicts.append({"name": name, "precision": "single", "want": f"<= {limit // 1024} KiB",
                         "value": "not measured" if c is None else f"{c[key]} B = {c[key] / 1024:.1f} KiB",
                         "met": None if c is None else c[key] <= limit})
    return verdicts


def _verdict(met) -> str:
    return "n/a" if met is None else ("met" if met else "SHORT")


def format_export_bench(result: dict) -> str:
    """The tables (host times, ARM sizes), the deviations and the verdicts, as printed by the command."""
    c = result["case"]
    lines = [f"exported controller: {c['scenario']} {c['controller']}, N = {c['N']}, Nu = {c['Nu']}, "
             f"{c['samples']} samples, memory {c['memsize']} bytes"]
    head = f"{'precision':<9} {'median':>9} {'p99':>9} {'max':>9} {'first':>9}"
    lines += ["", "host step time of the exported example (gpcgen_step, us, first step included in max)", head,
              "-" * len(head)]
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
    c = result.get("constrained")
    if c is not None:
        p = c["program"]
        lines += ["", f"constrained export: {c['scenario']} {c['controller']}, single, memory {c['memsize']} bytes; "
                  f"cortex-m4f firmware text {p['text']}, data {p['data']}, bss {p['bss']}, RAM in all {c['ram']} "
                  f"bytes, heap {'none' if not c['heap_references'] else 'USED'}"]
    lines += ["", "deviations (largest per sample, relative to each column's largest value)"]
    for precision, dev in result["qemu"].items():
        lines.append(f"  arm-linux under qemu-arm vs host, {precision}: {dev:.3g}")
    dev = result["single_deviation"]
    lines.append(f"  single vs double (host): {'not measured' if dev is None else f'{dev:.3g}'}")
    for precision, why in result.get("not_measured", {}).items():
        lines.append(f"  {precision} not measured: {why}")
    lines += ["", "targets:"]
    for v in result["targets"]:
        lines.append(f"  {v['name']} ({v['precision']}): {v['want']}: {v['value']}: {_verdict(v['met'])}")
    return "\n".join(lines)

