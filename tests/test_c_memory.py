"""Memory discipline of the compiled loop.

* The library's object code refers to no allocator, no stdio and no exit (``nm``), and exports only
  ``gpcgen_``-prefixed symbols.
* A count of heap allocations during ``gpcgen_step``: the harness linked with the loop as a shared
  library, run with an interposer (``LD_PRELOAD``) that wraps ``gpcgen_step`` and counts every
  ``malloc``/``calloc``/``realloc``/``free`` inside it; it must count zero, while the same counter
  sees the allocations of ``fopen``.
* The harness (library, generated model and plant) under ``-fsanitize=address,undefined`` and under
  valgrind memcheck: a robot run and a stretch of random inputs, zero errors, zero leaks.
* All of it again with input and rate bounds that the run's inputs reach and soft bounds on the
  pose (the constrained solver active on many samples, and stopped by a small iteration cap on
  some).

Runs are a few hundred steps; the long ones are in the slow set.
"""

from __future__ import annotations

import os
import re
import subprocess

import pytest

from controllers.loop import build as loopbuild
from controllers.engine import harness
from controllers.experiments import lti_c
from controllers.bench import robot_cases
from modelgen import cbuild

from conftest import require_tool
from conftest import shared_robot_setup

ROBOT = "fivebar-mechanical"
SHORT = 300  # samples of a checked run

INTERPOSER = r"""
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stddef.h>
#include <stdio.h>

extern void *__libc_malloc(size_t n);
extern void *__libc_calloc(size_t a, size_t b);
extern void *__libc_realloc(void *p, size_t n);
extern void *__libc_memalign(size_t a, size_t n);
extern void __libc_free(void *p);

static int where = 0; /* 0 elsewhere, 1 inside gpcgen_step, 2 inside fopen */
static long counts[3], steps, opens;

static void count(void) { ++counts[where]; }

void *malloc(size_t n) { count(); return __libc_malloc(n); }
void *calloc(size_t a, size_t b) { count(); return __libc_calloc(a, b); }
void *realloc(void *p, size_t n) { count(); return __libc_realloc(p, n); }
void free(void *p) { if (p != NULL) count(); __libc_free(p); }
void *aligned_alloc(size_t a, size_t n) { count(); return __libc_memalign(a, n); }
int posix_memalign(void **p, size_t a, size_t n)
{
    count();
    *p = __libc_memalign(a, n);
    return *p != NULL ? 0 : 12;
}

typedef int (*step_fn)(void *, const double *, const double *, double *);
int gpcgen_step(void *ctl, const double *y, const double *w, double *u)
{
    static step_fn real = NULL;
    int status;
    if (real == NULL) {
        *(void **)&real = dlsym(RTLD_NEXT, "gpcgen_step");
    }
    where = 1;
    status = real(ctl, y, w, u);
    where = 0;
    ++steps;
    return status;
}

typedef FILE *(*fopen_fn)(const char *, const char *);
FILE *fopen(const char *path, const char *mode)
{
    static fopen_fn real = NULL;
    FILE *f;
    if (real == NULL) {
        *(void **)&real = dlsym(RTLD_NEXT, "fopen");
    }
    where = 2;
    f = real(path, mode);
    where = 0;
    ++opens;
    return f;
}

__attribute__((destructor)) static void report(void)
{
    fprintf(stderr, "alloc-count steps %ld in-step %ld opens %ld in-fopen %ld elsewhere %ld\n",
            steps, counts[1], opens, counts[2], counts[0]);
}
"""

#: Library code may call these only (libm, and the compiler's memcpy/memset).
ALLOWED_UNDEFINED = {"sqrt", "hypot", "copysign", "log2", "ceil", "ldexp", "exp", "fabs", "memcpy", "memset", "memmove",
                     "_GLOBAL_OFFSET_TABLE_"}


@pytest.fixture(scope="session")
def robot(build):
    return shared_robot_setup(ROBOT, build)


def _short_config(setup, samples=SHORT):
    sc = setup.scenario
    import numpy as np

    return harness.harness_config(setup.spec, setup.settings, samples=samples, W=setup.W[:samples + setup.settings.N],
                                   preview=True, plant_x0=setup.X0, plant_C=setup.spec.C,
                                   noise_std=np.full(setup.spec.ny, sc.plant_noise), noise_seed=sc.seed,
                                   dist_input=[(samples // 2, setup.dist_input[0][1])])


@pytest.fixture(scope="session")
def bounded(build, robot, tmp_path_factory):
    """The short run's config with bounds at half its peak input and a quarter of its peak step."""
    import numpy as np

    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build)
    free = harness.run_harness(exe, _short_config(robot), tmp_path_factory.mktemp("free"))
    assert free.returncode == 0, free.stderr
    u = free.column_block("u")
    du = np.diff(np.vstack([np.zeros(u.shape[1]), u]), axis=0)
    u_max = 0.5 * np.max(np.abs(u), axis=0)
    du_max = 0.25 * np.max(np.abs(du), axis=0)
    cfg = _short_config(robot)
    cfg.update(u_min=-u_max.reshape(-1, 1), u_max=u_max.reshape(-1, 1), du_min=-du_max.reshape(-1, 1),
               du_max=np.full((u.shape[1], 1), np.inf), qp_max_iter=np.array([[3.0]]))
    # and soft bounds on the pose, a tenth of its range inside the run's (z = C X, Cz absent)
    y = free.column_block("y")
    span = np.ptp(y, axis=0)
    cfg.update(z_min=(np.min(y, axis=0) + 0.1 * span).reshape(-1, 1),
               z_max=(np.max(y, axis=0) - 0.1 * span).reshape(-1, 1))
    return cfg, u_max


def _binds(res, u_max):
    """The bounded run's inputs reach the bounds on many samples (the solver was active)."""
    import numpy as np

    u = res.column_block("u")
    at = np.isclose(np.abs(u), u_max, rtol=1e-9, atol=0.0)
    return int(np.count_nonzero(at.any(axis=1)))


def test_library_objects_allocate_print_and_exit_nothing(tmp_path):
    nm = require_tool("nm")
    for src in loopbuild.library_sources():
        obj = tmp_path / (src.stem + ".o")
        subprocess.run([*cbuild.compiler(), *cbuild.STRICT_FLAGS, "-O2", "-fPIC", "-c", str(src), "-o", str(obj)],
                       check=True)
        undefined = {name for name in subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True,
                                                     check=True).stdout.split()
                     if name != "U" and not name.startswith("gpcgen_")}  # the library's own, across files
        assert undefined <= ALLOWED_UNDEFINED, (src.name, sorted(undefined - ALLOWED_UNDEFINED))
        defined = subprocess.run([nm, "-g", "--defined-only", str(obj)], capture_output=True, text=True,
                                 check=True).stdout.split()
        exported = [name for kind, name in zip(defined[1::3], defined[2::3]) if kind in "TDBR"]
        assert exported and all(n.startswith("gpcgen_") for n in exported), (src.name, exported)


def test_no_heap_allocation_during_step(build, robot, tmp_path):
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, shared=True)
    src = tmp_path / "count_alloc.c"
    src.write_text(INTERPOSER)
    lib = tmp_path / "libcountalloc.so"
    subprocess.run([*cbuild.compiler(), "-O2", "-fPIC", "-shared", str(src), "-o", str(lib), "-ldl"], check=True)
    env = dict(os.environ, LD_PRELOAD=str(lib))
    res = harness.run_harness(exe, _short_config(robot), tmp_path, env=env)
    assert res.returncode == 0, res.stderr
    m = re.search(r"alloc-count steps (\d+) in-step (\d+) opens (\d+) in-fopen (\d+) elsewhere (\d+)", res.stderr)
    assert m, res.stderr
    steps, in_step, opens, in_fopen, elsewhere = map(int, m.groups())
    assert steps == SHORT
    assert in_step == 0
    assert opens >= 2 and in_fopen > 0 and elsewhere > 0  # the counter does see allocations


def counted_run(robot, build, cfg, tmp_path):
    """The harness run of ``cfg`` with the allocation counter preloaded: the result and its counts
    (steps, allocations inside a step, fopen calls, allocations inside fopen)."""
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, shared=True)
    src = tmp_path / "count_alloc.c"
    src.write_text(INTERPOSER)
    lib = tmp_path / "libcountalloc.so"
    subprocess.run([*cbuild.compiler(), "-O2", "-fPIC", "-shared", str(src), "-o", str(lib), "-ldl"], check=True)
    res = harness.run_harness(exe, cfg, tmp_path, env=dict(os.environ, LD_PRELOAD=str(lib)))
    assert res.returncode == 0, res.stderr
    m = re.search(r"alloc-count steps (\d+) in-step (\d+) opens (\d+) in-fopen (\d+)", res.stderr)
    assert m, res.stderr
    return res, tuple(int(g) for g in m.groups())


def test_no_heap_allocation_during_a_constrained_step(build, robot, bounded, tmp_path):
    cfg, u_max = bounded
    res, (steps, in_step, _, _) = counted_run(robot, build, cfg, tmp_path)
    assert steps == SHORT and in_step == 0, res.stderr
    assert _binds(res, u_max) >= 20


def _sanitizer_env():
    return dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1",
                UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")


SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g"]


@pytest.fixture(scope="session")
def asan_exe(build, robot):
    exe = harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, opt="-O1",
                                 extra=SANITIZE)
    nm = require_tool("nm")
    if nm:  # the instrumentation is really there
        symbols = subprocess.run([nm, str(exe)], capture_output=True, text=True, check=True).stdout
        assert "__asan_report" in symbols and "__ubsan_handle" in symbols
    return exe


def test_sanitizers_on_a_robot_run(asan_exe, robot, tmp_path):
    res = harness.run_harness(asan_exe, _short_config(robot), tmp_path, env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr
    assert res.table.shape[0] == SHORT


def test_sanitizers_on_random_inputs(asan_exe, robot, tmp_path):
    res = harness.run_fuzz(asan_exe, _short_config(robot), tmp_path, steps=3000, seed=11, env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.nonfinite == 0
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr
    assert res.counts["GPCGEN_OK"] > 0 and sum(res.counts.values()) == 3000


def test_sanitizers_on_a_constrained_robot_run(asan_exe, robot, bounded, tmp_path):
    cfg, u_max = bounded
    res = harness.run_harness(asan_exe, cfg, tmp_path, env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr
    assert res.table.shape[0] == SHORT and _binds(res, u_max) >= 20


def test_sanitizers_on_random_inputs_with_bounds(asan_exe, robot, bounded, tmp_path):
    cfg, _ = bounded
    res = harness.run_fuzz(asan_exe, cfg, tmp_path, steps=3000, seed=12, env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.nonfinite == 0
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr
    assert res.counts["GPCGEN_OK"] > 0 and sum(res.counts.values()) == 3000


def test_sanitizers_on_an_lti_scenario(build, tmp_path):
    from controllers.experiments.lti_scenario import load_scenario
    from controllers.experiments.scenario_file import scenario_path

    sc = load_scenario(scenario_path("siso-offset"))
    spec = lti_c.scenario_model(sc, build / "lti")
    plant, plant_src, plant_C = lti_c.scenario_plant(sc, build / "lti")
    exe = harness.build_harness(spec, plant, [plant_src], out_dir=build, opt="-O1", extra=SANITIZE)
    for settings, structure, case in sc.runs()[:4]:
        cfg = lti_c.scenario_case_config(sc, spec, lti_c.scenario_settings(sc, spec, settings, structure, 1),
                                            case, plant_C)
        res = harness.run_harness(exe, cfg, tmp_path, env=_sanitizer_env())
        assert res.returncode == 0, res.stderr[-3000:]
        assert "runtime error" not in res.stderr


def _valgrind():
    exe = require_tool("valgrind")
    return [exe, "--tool=memcheck", "--error-exitcode=99", "--leak-check=full", "--show-leak-kinds=all",
            "--errors-for-leak-kinds=all", "--track-origins=yes", "-q"]


@pytest.fixture(scope="session")
def plain_exe(build, robot):
    return harness.build_harness(robot.spec, robot.plant, robot.plant_sources, out_dir=build, extra=["-g"])


def test_valgrind_on_a_robot_run(plain_exe, robot, tmp_path):
    res = harness.run_harness(plain_exe, _short_config(robot), tmp_path, prefix=_valgrind())
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.table.shape[0] == SHORT
    assert "ERROR SUMMARY" not in res.stderr or "ERROR SUMMARY: 0 errors" in res.stderr


def test_valgrind_on_a_constrained_robot_run(plain_exe, robot, bounded, tmp_path):
    cfg, u_max = bounded
    res = harness.run_harness(plain_exe, cfg, tmp_path, prefix=_valgrind())
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.table.shape[0] == SHORT and _binds(res, u_max) >= 20
    assert "ERROR SUMMARY" not in res.stderr or "ERROR SUMMARY: 0 errors" in res.stderr


def test_valgrind_on_random_inputs(plain_exe, robot, tmp_path):
    res = harness.run_fuzz(plain_exe, _short_config(robot), tmp_path, steps=400, seed=5, prefix=_valgrind())
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.nonfinite == 0


@pytest.mark.slow
def test_sanitizers_on_a_full_robot_run(asan_exe, robot, tmp_path):
    res = harness.run_harness(asan_exe, _short_config(robot, robot.scenario.samples), tmp_path, env=_sanitizer_env())
    assert res.returncode == 0, res.stderr[-3000:]
    assert "runtime error" not in res.stderr


@pytest.mark.slow
def test_valgrind_on_many_random_inputs(plain_exe, robot, tmp_path):
    res = harness.run_fuzz(plain_exe, _short_config(robot), tmp_path, steps=20000, seed=6, prefix=_valgrind())
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.nonfinite == 0
