"""``gpcgen bench model``: build, generation and compile times, and per-call times of the model.

For each shipped robot: the time to build the symbolic model, to generate its C, to compile it
(``-O2``, strict flags), and the median time per call of ``exact_linearization``,
``global_linearization``, ``discretize_global`` and ``plant_step`` in compiled C (a small C driver
that calls the generated function in a loop and times batches with ``CLOCK_MONOTONIC``) and
through CasADi from Python (``Function.call``), with the ratio, and the time to print the
readable form of the projected mass matrix (``inspect --symbolic --what projected_mass_matrix``,
from the description, derivation included). Targets are printed as met or short; nothing here
is a test.
"""

from __future__ import annotations

import platform
import statistics
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from modelgen import codegen
from modelgen.cbuild import STRICT_FLAGS, compiler
from modelgen.description import load_description, shipped_robots
from modelgen.equations import equations
from modelgen.model import RobotModel, build

TIMED = ("exact_linearization", "global_linearization", "discretize_global", "plant_step")

TARGETS_US = {  # platform-4rrr, compiled C, median per call
    "exact_linearization": 2.0,
    "global_linearization+discretize_global": 15.0,
}
TARGET_GEN_COMPILE_S = 60.0
TARGET_EQUATIONS_S = 10.0  # platform-4rrr's projected mass matrix printed readable

_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{header}"

static double now(void) {{
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}}

static int cmp(const void *a, const void *b) {{
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}}

typedef int (*fun_t)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
typedef int (*work_t)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);

static double bench(fun_t f, work_t wk, const casadi_real **arg, int n_res, casadi_int res_len) {{
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  enum {{ BATCHES = 41 }};
  double t[BATCHES];
  long reps = 1, r;
  int b, k;
  casadi_real **res;
  casadi_int *iw;
  casadi_real *w, *out;
  const casadi_real **args;
  wk(&sz_arg, &sz_res, &sz_iw, &sz_w);
  args = (const casadi_real **)calloc((size_t)sz_arg + 1, sizeof(*args));
  res = (casadi_real **)calloc((size_t)sz_res + 1, sizeof(*res));
  iw = (casadi_int *)calloc((size_t)sz_iw + 1, sizeof(*iw));
  w = (casadi_real *)calloc((size_t)sz_w + 1, sizeof(*w));
  out = (casadi_real *)calloc((size_t)(res_len * n_res) + 1, sizeof(*out));
  for (k = 0; arg[k]; ++k) args[k] = arg[k];
  for (k = 0; k < n_res; ++k) res[k] = out + k * res_len;
  /* calibrate: a batch lasts at least 2 ms */
  for (;;) {{
    double t0 = now();
    for (r = 0; r < reps; ++r) f(args, res, iw, w, 0);
    if (now() - t0 > 2e-3) break;
    reps *= 2;
  }}
  for (b = 0; b < BATCHES; ++b) {{
    double t0 = now();
    for (r = 0; r < reps; ++r) f(args, res, iw, w, 0);
    t[b] = (now() - t0) / (double)reps;
  }}
  qsort(t, BATCHES, sizeof(double), cmp);
  free(args); free(res); free(iw); free(w); free(out);
  return t[BATCHES / 2];
}}

{data}

int main(void) {{
{calls}
  return 0;
}}
"""


@dataclass
class ModelBench:
    """Figures of one robot (seconds for build/generate/compile, microseconds per call)."""

    robot: str
    build_s: float
    generate_s: float
    compile_s: float
    c_us: dict
    casadi_us: dict
    equations_s: float

    def ratio(self, quantity: str) -> float:
        return self.casadi_us[quantity] / self.c_us[quantity]


def _c_array(name: str, values) -> str:
    vals = ", ".join(repr(float(v)) for v in np.asarray(values, dtype=float).ravel(order="F"))
    return f"static const casadi_real {name}[] = {{{vals}}};"


def _inputs(model: RobotModel):
    """Representative inputs at a moving state near home (by Function)."""
    rng = np.random.default_rng(0)
    X = np.concatenate([model.home, 0.2 * rng.standard_normal(model.dof)])
    Xg = np.concatenate([X, 0.01 * rng.standard_normal(model.n_drives)])
    Ag, Bg, cg = (np.asarray(v) for v in model.global_linearization(Xg))
    return {
        "exact_linearization": [X],
        "global_linearization": [Xg],
        "discretize_global": [Ag, Bg, cg.ravel(), np.array([1e-3])],
        "plant_step": [X, 0.01 * rng.standard_normal(model.n_drives), np.array([1e-3])],
    }


def _time_casadi(f, args, min_time=0.2) -> float:
    reps, samples = 0, []
    start = time.perf_counter()
    while time.perf_counter() - start < min_time or reps < 20:
        t0 = time.perf_counter()
        f.call(args)
        samples.append(time.perf_counter() - t0)
        reps += 1
    return statistics.median(samples)


def _time_c(model: RobotModel, directory: Path, inputs) -> tuple[dict, float]:
    """Compile the generated source with a timing driver; returns per-call medians and compile time."""
    prefix = model.prefix
    data, calls = [], []
    for quantity in TIMED:
        f = model.functions[quantity]
        names = []
        for k, value in enumerate(inputs[quantity]):
            names.append(f"{quantity}_in{k}")
            data.append(_c_array(names[-1], value))
        data.append(f"static const casadi_real *{quantity}_args[] = {{{', '.join(names)}, 0}};")
        res_len = max(f.numel_out(k) for k in range(f.n_out()))
        calls.append(f'  printf("{quantity} %.6e\\n", bench({prefix}_{quantity}, {prefix}_{quantity}_work, '
                     f"{quantity}_args, {f.n_out()}, {res_len}));")
    driver = directory / "bench_driver.c"
    driver.write_text(_DRIVER.format(header=f"{prefix}.h", data="\n".join(data), calls="\n".join(calls)))
    exe = directory / "bench_driver"
    t0 = time.perf_counter()
    subprocess.run([*compiler(), *STRICT_FLAGS, "-O2", "-c", str(directory / f"{prefix}.c"), "-o",
                    str(directory / f"{prefix}.o")], check=True, capture_output=True)
    compile_s = time.perf_counter() - t0
    subprocess.run([*compiler(), *STRICT_FLAGS, "-O2", "-I", str(directory), str(driver),
                    str(directory / f"{prefix}.o"), "-o", str(exe), "-lm"], check=True, capture_output=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    times = {line.split()[0]: float(line.split()[1]) * 1e6 for line in out.splitlines()}
    return times, compile_s


def bench_robot(name: str, progress=None) -> ModelBench:
    desc = load_description(name)
    t0 = time.perf_counter()
    model = build(desc)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        directory = codegen.write(model, Path(tmp))
        generate_s = time.perf_counter() - t0
        if progress:
            progress(f"{name}: built in {build_s:.2f} s, generated in {generate_s:.2f} s; compiling and timing")
        inputs = _inputs(model)
        c_us, compile_s = _time_c(model, directory, inputs)
    casadi_us = {q: _time_casadi(model.functions[q], inputs[q]) * 1e6 for q in TIMED}
    t0 = time.perf_counter()
    equations(desc, "projected_mass_matrix")
    equations_s = time.perf_counter() - t0
    return ModelBench(name, build_s, generate_s, compile_s, c_us, casadi_us, equations_s)


def run(robots=None, progress=None) -> list[ModelBench]:
    """Benchmark the given (default: all shipped) robots."""
    return [bench_robot(name, progress) for name in (robots or shipped_robots())]


def machine() -> str:
    """One line describing this machine (processor, cores, compiler), for the printed report."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    cc = subprocess.run([*compiler(), "--version"], capture_output=True, text=True).stdout.splitlines()
    return f"{cpu}, {os.cpu_count()} cores, {cc[0] if cc else 'unknown compiler'}"


def report(results: list[ModelBench]) -> list[str]:
    """The printed table and the targets, as lines."""
    lines = [f"machine: {machine()}", ""]
    lines.append(f"{'robot':<20}{'build s':>9}{'gen s':>8}{'cc s':>8}{'Mr printed s':>14}")
    for r in results:
        lines.append(f"{r.robot:<20}{r.build_s:>9.2f}{r.generate_s:>8.2f}{r.compile_s:>8.2f}{r.equations_s:>14.2f}")
    lines.append("")
    lines.append(f"{'robot':<20}{'function':<24}{'C us':>10}{'CasADi us':>12}{'ratio':>9}")
    for r in results:
        for q in TIMED:
            lines.append(f"{r.robot:<20}{q:<24}{r.c_us[q]:>10.3f}{r.casadi_us[q]:>12.2f}{r.ratio(q):>9.1f}")
    lines.append("")
    lines.append("targets:")
    by_name = {r.robot: r for r in results}
    if "platform-4rrr" in by_name:
        r = by_name["platform-4rrr"]
        value = r.c_us["exact_linearization"]
        lines.append(_target("platform-4rrr exact_linearization in C", value, TARGETS_US["exact_linearization"], "us"))
        value = r.c_us["global_linearization"] + r.c_us["discretize_global"]
        lines.append(_target("platform-4rrr global_linearization + discretisation in C", value,
                             TARGETS_US["global_linearization+discretize_global"], "us"))
        lines.append(_target("platform-4rrr projected mass matrix printed readable", r.equations_s,
                             TARGET_EQUATIONS_S, "s"))
    total = sum(r.generate_s + r.compile_s for r in results)
    lines.append(_target(f"generation + compilation of {len(results)} robots", total, TARGET_GEN_COMPILE_S, "s"))
    return lines


def _target(what: str, value: float, limit: float, unit: str) -> str:
    verdict = "met" if value <= limit else "SHORT"
    return f"  {what}: {value:.3g} {unit} (target <= {limit:g} {unit}): {verdict}"


def as_json(results: list[ModelBench]) -> dict:
    return {"machine": machine(), "robots": [asdict(r) for r in results]}
