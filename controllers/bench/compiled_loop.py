"""Timing of the compiled loop (``gpcgen bench controller --backend c``): figures, never asserted.

For each shipped robot, its mechanical and its global model, the prediction horizons N = 10, 20, 40
and the control horizons Nu = N - 1 and 5, the robot cases of :mod:`controllers.bench.robot_cases`
(incremental GPC, corrector-predictor, one Kalman sweep per sample, 1 kHz) runs on the C harness
with a clock, and the benchmark reports for ``gpcgen_step``:

* the median, 99th percentile and maximum time in microseconds (the first sample, which meets
  cold caches, is left out and reported apart; its work is that of every other step, the
  initial covariance factor being made at create), from the least disturbed of
  five runs without the phase clock: other processes share the two cores, and a disturbed run
  shows their load, not the loop's;
* the median share of the model functions, the zero-order hold, the Kalman sweeps and the GPC
  (prediction matrices, QR, back substitution), and the median of the feedback part alone (from
  the call to ``u(k)``);
* the controller's memory (``gpcgen_memsize``);
* the ratio to the numpy reference step (:class:`controllers.loop.reference.ReferenceLoop`) timed in the
  same run on the same closed loop.

Targets (platform-4rrr, global model, at N = 10, Nu = 5 and at N = 20, Nu = 19), printed beside the
figures as met (+) or short (!): a median of at most 20 us and 150 us; the 99th percentile within
twice the median; at least 50 times faster than the numpy step; memory at most 256 KiB. At N = 10,
Nu = 5 also the unconstrained step's targets of the constrained-controller work: the model, ZOH and
Kalman together at most 40 % of the step, and at least 150 times faster than the numpy step.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

__all__ = ["CBenchRow", "run_c_benchmarks", "format_c_rows", "TARGETS"]

#: (robot, kind, N, Nu) -> target median step time (s)
TARGETS = {("platform-4rrr", "global", 10, 5): 20e-6, ("platform-4rrr", "global", 20, 19): 150e-6}
P99_FACTOR = 2.0
SPEEDUP = 50.0
MEMORY = 256 * 1024
#: (robot, kind, N, Nu) of the step's own targets: the model + ZOH + Kalman share, the ratio to numpy
STEP_CASE = ("platform-4rrr", "global", 10, 5)
MODEL_SHARE = 0.40
STEP_SPEEDUP = 150.0


@dataclass
class CBenchRow:
    robot: str
    kind: str
    N: int
    Nu: int
    samples: int
    median_us: float
    p99_us: float
    max_us: float
    first_us: float
    feedback_us: float
    share_model: float
    share_discretize: float
    share_kalman: float
    share_gpc: float
    memory_bytes: int
    numpy_median_us: float
    ratio: float
    targets: dict


def _setup(robot: str, kind: str, N: int, Nu: int, build: Path):
    from controllers.bench.robot_cases import RobotCase, robot_setup

    base = RobotCase(name=f"bench-{robot}-{kind}", robot=robot, kind=kind, N=N, Nu=Nu,
                     disturbance=0.5 if kind == "global" else 0.05)
    return robot_setup(base, build)


def _numpy_step_time(setup, steps: int) -> float:
    """Median time of :meth:`ReferenceLoop.step` in the scenario's closed loop (after the first)."""
    from controllers.engine.harness import NoiseGenerator
    from controllers.loop.reference import ReferenceLoop

    sc, spec, N = setup.scenario, setup.spec, setup.settings.N
    loop = ReferenceLoop(spec, setup.settings)
    noise = NoiseGenerator(sc.seed)
    X = setup.X0.copy()
    u = np.zeros(spec.nu)
    times = []
    for k in range(steps + 1):
        if k > 0:
            X = np.array(setup.plant(X, u, sc.Ts), dtype=float).ravel()
        y = spec.C @ X + np.array([sc.plant_noise * noise.normal() for _ in range(spec.ny)])
        t0 = time.perf_counter()
        u = loop.step(y, setup.W[k + 1:k + 1 + N])
        if k > 0:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _memsize(setup, build: Path) -> int:
    from controllers.loop.binding import CLibrary, CLoop
    from controllers.loop.build import build_library

    lib = CLibrary(build_library([setup.spec], build))
    return CLoop(lib, setup.spec, setup.settings).memsize


def run_c_benchmarks(quick: bool = False, robots=None, build_dir: Path | None = None, progress=None) -> list[CBenchRow]:
    """Time every configuration; ``quick`` runs fewer samples (noisier figures)."""
    from controllers.loop.build import default_build_dir
    from controllers.bench.robot_cases import run_robot_c
    from modelgen.description import shipped_robots

    build = Path(build_dir) if build_dir is not None else default_build_dir()
    samples = 300 if quick else 2001
    numpy_steps = 5 if quick else 30
    repeats = 1 if quick else 5
    rows = []
    for robot in robots or shipped_robots():
        for kind in ("mechanical", "global"):
            for N in (10, 20, 40):
                for Nu in sorted({N - 1, 5}):
                    setup = _setup(robot, kind, N, Nu, build)
                    sc = dataclasses.replace(setup.scenario, duration=(samples - 1) * setup.scenario.Ts)
                    setup.scenario = sc
                    runs = [run_robot_c(setup, build / "bench", build_dir=build, timing=True, profile=False)
                            for _ in range(repeats)]
                    res = run_robot_c(setup, build / "bench", build_dir=build, timing=True)
                    for r in (*runs, res):
                        if r.returncode != 0:
                            raise RuntimeError(f"{robot} {kind} N={N} Nu={Nu}: the harness failed: {r.stderr.strip()}")
                    # the least disturbed of the repeated runs (other processes share the cores)
                    plain = min(runs, key=lambda r: float(np.median(r.times[1:, 6])))
                    t = plain.times  # step, model, discretize, kalman, gpc, feedback, total
                    total = t[1:, 6]
                    med = float(np.median(total))
                    prof = res.times[1:]  # the phases, from a run with the clock on
                    shares = [float(np.median(prof[:, c] / prof[:, 6])) for c in (1, 2, 3, 4)]
                    steady = prof
                    numpy_t = _numpy_step_time(setup, numpy_steps)
                    mem = _memsize(setup, build)
                    row = CBenchRow(robot=robot, kind=kind, N=N, Nu=Nu, samples=len(total), median_us=med * 1e6,
                                    p99_us=float(np.percentile(total, 99)) * 1e6, max_us=float(total.max()) * 1e6,
                                    first_us=float(t[0, 6]) * 1e6, feedback_us=float(np.median(steady[:, 5])) * 1e6,
                                    share_model=shares[0], share_discretize=shares[1], share_kalman=shares[2],
                                    share_gpc=shares[3], memory_bytes=mem, numpy_median_us=numpy_t * 1e6,
                                    ratio=numpy_t / med, targets={})
                    row.targets = _targets(row)
                    rows.append(row)
                    if progress is not None:
                        progress(row)
    return rows


def _targets(row: CBenchRow) -> dict:
    out = {}
    key = (row.robot, row.kind, row.N, row.Nu)
    if key in TARGETS:
        limit = TARGETS[key]
        out["median"] = {"target_us": limit * 1e6, "met": row.median_us <= limit * 1e6}
    if key in TARGETS:
        out["p99"] = {"target": f"<= {P99_FACTOR:g} x median", "met": row.p99_us <= P99_FACTOR * row.median_us}
        out["speedup"] = {"target": f">= {SPEEDUP:g} x numpy", "met": row.ratio >= SPEEDUP}
        out["memory"] = {"target_bytes": MEMORY, "met": row.memory_bytes <= MEMORY}
    if key == STEP_CASE:
        share = row.share_model + row.share_discretize + row.share_kalman
        out["model+zoh+kalman"] = {"target": f"<= {100 * MODEL_SHARE:g} % of the step ({100 * share:.1f} %)",
                                   "met": share <= MODEL_SHARE}
        out["speedup 150"] = {"target": f">= {STEP_SPEEDUP:g} x numpy ({row.ratio:.0f} x)",
                              "met": row.ratio >= STEP_SPEEDUP}
    return out


def _mark(targets: dict, key: str) -> str:
    if key not in targets:
        return " "
    return "+" if targets[key]["met"] else "!"


def format_c_rows(rows: list[CBenchRow]) -> str:
    """A table; after a figure, '+' marks a target met and '!' one missed (platform-4rrr, global)."""
    head = (f"{'robot':<18} {'model':<10} {'N':>3} {'Nu':>3} {'median':>9}  {'p99':>9}  {'max':>9} "
            f"{'model':>6} {'zoh':>6} {'kalman':>6} {'gpc':>6} {'memory':>9}  {'numpy':>9} {'ratio':>7}")
    lines = [head, "-" * len(head)]
    for r in rows:
        t = r.targets
        lines.append(
            f"{r.robot:<18} {r.kind:<10} {r.N:>3} {r.Nu:>3} {r.median_us:8.1f}u{_mark(t, 'median')} "
            f"{r.p99_us:8.1f}u{_mark(t, 'p99')} {r.max_us:8.1f}u "
            f"{100 * r.share_model:5.1f}% {100 * r.share_discretize:5.1f}% {100 * r.share_kalman:5.1f}% "
            f"{100 * r.share_gpc:5.1f}% {r.memory_bytes / 1024:7.1f}Ki{_mark(t, 'memory')} "
            f"{r.numpy_median_us / 1e3:7.2f}ms {r.ratio:6.0f}x{_mark(t, 'speedup')}")
    lines.append("")
    lines.append("times per gpcgen_step in microseconds over a 2 s closed-loop run at 1 kHz (the first sample, with")
    lines.append("cold caches, left out; the least disturbed of 5 runs, without the phase")
    lines.append("clock); shares are medians per step from a run with it; memory is gpcgen_memsize; ratio = numpy")
    lines.append("reference step (controllers.loop.reference.ReferenceLoop) / C step, both medians. '+' target met, '!' short.")
    summary = []
    for r in rows:
        for key, v in r.targets.items():
            want = v.get("target") or (f"<= {v['target_us']:g} us" if "target_us" in v else f"<= {v['target_bytes'] // 1024} KiB")
            summary.append(f"  {r.robot} {r.kind} N={r.N} Nu={r.Nu} {key}: {want}: {'met' if v['met'] else 'SHORT'}")
    if summary:
        lines.append("targets (platform-4rrr, global model, N = 10, Nu = 5 and N = 20, Nu = 19):")
        lines += summary
    return "\n".join(lines)


def rows_as_dicts(rows: list[CBenchRow]) -> list[dict]:
    return [asdict(r) for r in rows]
