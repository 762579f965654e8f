"""The interior point's warm start a stage on (controllers/gpc/ipm.py, controllers/clib/ipm_rows.c).

A solve's stage ``j`` is the time step of the last solve's stage ``j + 1``; the kept ``t`` and
``lambda`` are taken a stage on (``_StageConstraints.shifted``) when that would have started the
last solve nearer the point it ended at than the kept point as it is (``shift_predicts``):

* ``shifted`` against the row layout written out here from the bounds' definition (hard rows at
  the ``Nu`` decision stages, soft rows at ``N0 < j <= N``, the slacks' rows at stage 0): a stage
  takes the next one's rows exactly where the two stages have rows of the same kinds;
* ``shift_predicts`` on end points made to agree with one start or the other;
* the C rule (``stage_offset`` and ``shift_predicts`` of ipm_rows.c, in a driver that includes it)
  against numpy's on hard, one-sided and soft layouts of both algorithms;
* on the stress rows' closed loop (platform-4rrr's global model, a 5 mm step at home,
  ``|u| <= 24 V``, ``|du| <= 8 V``, ``N = 10``, ``Nu = 5``), where the numpy twin takes both starts,
  the compiled loop takes the same iterations at every sample;
* a failed step of the numpy twin keeps the start of the last step that succeeded, as the
  compiled loop does.
"""
from __future__ import annotations

import numpy as np
import pytest

from controllers.bench import stress
from controllers.gpc import ipm
from controllers.gpc.controller import GPC
from controllers.loop import binding
from controllers.loop.build import build_library
from controllers.loop.reference import ReferenceLoop
from test_gpc_constraints import _system
from test_qp_inverse import _closed_loop


def _stage_rows(monkeypatch, iterate=True, **kw):
    """The stage rows of one bounded solve of a random system (nx = 4, nu = ny = 2; incremental
    unless said); with ``iterate`` the solve is checked to have iterated."""
    seen = []
    original = ipm._StageConstraints

    def record(*args):
        seen.append(original(*args))
        return seen[-1]

    monkeypatch.setattr(ipm, "_StageConstraints", record)
    A, B, C = _system(np.random.default_rng(3), 4, 2, 2)
    kw.setdefault("incremental", True)
    gpc = GPC(A, B, C, Qy=1.0, Qu=0.1, solver="riccati", **kw)
    X = np.zeros(6 if kw["incremental"] else 4)
    uses_prev = kw["incremental"] or "du_min" in kw or "du_max" in kw
    sol = gpc.solve(X, np.array([3.0, -2.0]), u_prev=np.zeros(2) if uses_prev else None)
    assert sol.iterations > 0 or not iterate
    return seen[-1]


def _expected(counts, kinds):
    """Row indices a stage on: stage j's block from stage j + 1 where both have the same kinds."""
    starts = np.concatenate([[0], np.cumsum(counts)])
    out = []
    for j, c in enumerate(counts):
        src = j + 1 if j + 1 < len(counts) and kinds[j] == kinds[j + 1] else j
        out.append(np.arange(starts[src], starts[src] + c))
    return np.concatenate(out)


def test_hard_rows_move_a_stage_on_but_the_last_decision_stage(monkeypatch):
    N, Nu = 8, 5
    rows = _stage_rows(monkeypatch, N=N, Nu=Nu, u_min=-0.5, u_max=0.5, du_min=-0.2, du_max=0.2)
    # both sides of a rate and an input bound per input (nu = 2) at each decision stage
    counts = [8] * Nu + [0] * (N + 1 - Nu)
    kinds = ["hard"] * Nu + ["none"] * (N + 1 - Nu)
    a = np.arange(rows.m, dtype=float)
    assert rows.m == 8 * Nu
    np.testing.assert_array_equal(rows.shifted(a), _expected(counts, kinds))
    np.testing.assert_array_equal(rows.shifted(a)[: 8 * (Nu - 1)], a[8 : 8 * Nu])
    np.testing.assert_array_equal(rows.shifted(a)[8 * (Nu - 1):], a[8 * (Nu - 1):])


def test_soft_rows_and_the_slacks_move_only_to_a_stage_of_their_kinds(monkeypatch):
    N, Nu, N0 = 7, 3, 0
    rows = _stage_rows(monkeypatch, N=N, Nu=Nu, N0=N0, u_min=-0.5, u_max=0.5, z_min=-0.3, z_max=0.3)
    # per stage: input bounds, 2 sides x 2 inputs (j < Nu); z rows, 2 sides x 2 outputs (j > N0);
    # the 4 slacks' s >= 0 at stage 0
    counts = [4 * (j < Nu) + 4 * (j > N0) + 4 * (j == 0) for j in range(N + 1)]
    kinds = [(j < Nu, j > N0, j == 0) for j in range(N + 1)]
    assert rows.m == sum(counts)
    got = rows.shifted(np.arange(rows.m, dtype=float))
    np.testing.assert_array_equal(got, _expected(counts, kinds))
    # stage 0 (the slacks' rows) and the last stage with input bounds keep their own
    assert got[0] == 0 and got[sum(counts[:Nu - 1])] == sum(counts[:Nu - 1])


def test_the_shift_is_chosen_when_it_predicts_the_end_point_better(monkeypatch):
    rows = _stage_rows(monkeypatch, N=8, Nu=5, u_min=-0.5, u_max=0.5, du_min=-0.2, du_max=0.2)
    big, small = np.full(rows.m, 2.0), np.full(rows.m, 1e-3)

    def end(flags):  # an end point whose bounds hold where flags says so
        return np.where(flags, small, big), np.where(flags, big, small)

    for seed in range(100):  # a start whose two readings differ on an even number of rows
        rng = np.random.default_rng(seed)
        start = (rng.uniform(0.1, 1.0, rows.m), rng.uniform(0.1, 1.0, rows.m))
        held = start[1] > start[0]
        moved = rows.shifted(start[1]) > rows.shifted(start[0])
        differ = np.flatnonzero(held != moved)
        if differ.size > 0 and differ.size % 2 == 0:
            break
    assert differ.size > 0 and differ.size % 2 == 0
    assert rows.shift_predicts(start, *end(moved))
    assert not rows.shift_predicts(start, *end(held))
    # a tie keeps the start as it is: the end agrees with the one start on half the rows where
    # the two differ, with the other on the other half
    tie = held.copy()
    tie[differ[: differ.size // 2]] = moved[differ[: differ.size // 2]]
    assert np.count_nonzero(tie != held) == np.count_nonzero(tie != moved)
    assert not rows.shift_predicts(start, *end(tie))
    # one row more on the shift's side decides for it
    tie[differ[differ.size // 2]] = moved[differ[differ.size // 2]]
    assert rows.shift_predicts(start, *end(tie))


@pytest.fixture(scope="module")
def stress_case(build):
    setup = stress._case(10, 5, build)
    setup.settings = stress._settings(setup, "riccati", True)
    return setup, binding.CLibrary(build_library([setup.spec], build))


def test_the_compiled_loop_takes_the_twin_s_starts_on_the_stress_step(stress_case):
    setup, lib = stress_case
    samples = int(round(stress.STEP_TIME / setup.scenario.Ts)) + 40   # through the binding samples
    c, _ = _closed_loop(binding.CLoop(lib, setup.spec, setup.settings), setup, samples)
    twin = ReferenceLoop(setup.spec, setup.settings)
    original = twin.step
    shifts = []

    def step(y, w):
        u = original(y, w)
        start = twin._prepared["gpc"].interior_start   # what the next sample starts from
        shifts.append(None if start is None else start[2])
        return u

    twin.step = step
    r, _ = _closed_loop(twin, setup, samples)
    # the twin takes both starts, the one a stage on at several samples
    assert shifts.count(True) >= 5 and shifts.count(False) >= 5
    assert np.count_nonzero(c["iterations"]) >= 20
    np.testing.assert_array_equal(c["iterations"], r["iterations"])


# ---------------------------------------------------------------------------------------------
# the C rule (controllers/clib/ipm_rows.c) against numpy's on the same layouts
# ---------------------------------------------------------------------------------------------

#: A driver that includes ipm_rows.c (its static helpers): reads a layout from stdin, lays out the
#: rows by gpcgen_ipm_rows, prints each stage's first row and offset a stage on, then reads t,
#: lambda and a kept start (m each) and prints shift_predicts' choice.
DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "ipm_rows.c"

static void get(int n, double *x) { int i; for (i = 0; i < n; ++i) if (scanf("%lf", x + i) != 1) exit(2); }

int main(void)
{
    int nx, nu, ny, N, Nu, N0, inc, has_u, has_du, nz, nlo, nhi, i, j;
    double u_min[8], u_max[8], du_min[8], du_max[8], z_min[8], z_max[8], rho[16], cs[16], X[64], base[8];
    int zlo[8], zhi[8];
    static double Cz[512], off[4096];
    gpcgen_ipm ip;
    gpcgen_ipm_soft sf;
    gpcgen_ipm_problem pb;
    void *work;
    if (scanf("%d %d %d %d %d %d %d %d %d %d %d %d", &nx, &nu, &ny, &N, &Nu, &N0, &inc, &has_u, &has_du,
              &nz, &nlo, &nhi) != 12) return 2;
    get(nu, u_min); get(nu, u_max); get(nu, du_min); get(nu, du_max); get(nz, z_min); get(nz, z_max);
    for (i = 0; i < nlo; ++i) if (scanf("%d", zlo + i) != 1) return 2;
    for (i = 0; i < nhi; ++i) if (scanf("%d", zhi + i) != 1) return 2;
    memset(X, 0, sizeof X); memset(base, 0, sizeof base); memset(rho, 0, sizeof rho); memset(cs, 0, sizeof cs);
    sf.nz = nz; sf.nlo = nlo; sf.nhi = nhi; sf.zlo = zlo; sf.zhi = zhi; sf.Cz = Cz; sf.Dz = NULL;
    sf.z_min = z_min; sf.z_max = z_max; sf.rho = rho; sf.cslack = cs; sf.off = off;
    memset(&pb, 0, sizeof pb);
    pb.u_min = u_min; pb.u_max = u_max; pb.du_min = du_min; pb.du_max = du_max;
    pb.has_u = has_u; pb.has_du = has_du; pb.soft = nlo + nhi > 0 ? &sf : NULL; pb.X = X; pb.base = base;
    work = malloc(gpcgen_ipm_worksize(nx, nu, ny, N, Nu, nz));
    if (work == NULL) return 3;
    gpcgen_ipm_init(&ip, work, nx, nu, ny, N, Nu, N0, inc, nlo + nhi);
    ip.soft = pb.soft;
    gpcgen_ipm_rows(&ip, &pb);
    printf("m %d\n", ip.m);
    for (j = 0; j <= N; ++j) printf("stage %d %d %d\n", j, ip.first[j], stage_offset(&ip, j, 1));
    fflush(stdout);
    get(ip.m, ip.t); get(ip.m, ip.lam); get(ip.m, ip.tk); get(ip.m, ip.lk);
    printf("shift %d\n", shift_predicts(&ip));
    free(work);
    return 0;
}
"""

#: Layouts (keyword arguments of GPC on a system with nx = 4, nu = ny = 2): hard rows of both
#: algorithms, one-sided and one-kind bounds, soft rows from stage N0 + 1 with the slacks' rows at
#: stage 0 (with N0 = 0 stage 0 has as many rows as stage 1, of other kinds), Nu = N.
LAYOUTS = {
    "incremental u du": dict(N=8, Nu=5, incremental=True, u_min=-0.5, u_max=0.5, du_min=-0.2, du_max=0.2),
    "absolute u du": dict(N=8, Nu=5, incremental=False, u_min=-0.5, u_max=0.5, du_min=-0.2, du_max=0.2),
    "one-sided u": dict(N=6, Nu=4, incremental=True, u_min=[-np.inf, -0.5], u_max=[0.5, np.inf]),
    "du only": dict(N=6, Nu=6, incremental=False, du_min=-0.2, du_max=0.2),
    "soft N0=0": dict(N=7, Nu=3, N0=0, incremental=True, u_min=-0.5, u_max=0.5, z_min=-0.3, z_max=0.3),
    "soft N0=2 Nu=N": dict(N=6, Nu=6, N0=2, incremental=True, du_min=-0.2, du_max=0.2, z_max=[0.3, np.inf]),
    "soft only": dict(N=5, Nu=2, N0=1, incremental=False, z_min=-0.3, z_max=0.3),
}


def _layout_input(kw, nx=4, nu=2, ny=2):
    N, Nu, N0 = kw["N"], kw["Nu"], kw.get("N0", 0)
    inf = np.inf

    def vec(key, fill):
        v = kw.get(key)
        return np.full(nu, fill) if v is None else np.broadcast_to(np.asarray(v, dtype=float), (nu,))

    bounds = [vec("u_min", -inf), vec("u_max", inf), vec("du_min", -inf), vec("du_max", inf)]
    z_min, z_max = vec("z_min", -inf), vec("z_max", inf)
    zlo, zhi = np.flatnonzero(np.isfinite(z_min)), np.flatnonzero(np.isfinite(z_max))
    nz = ny if zlo.size + zhi.size else 0
    has_u, has_du = ("u_min" in kw or "u_max" in kw), ("du_min" in kw or "du_max" in kw)
    head = [nx + nu, nu, ny, N, Nu, N0, int(kw["incremental"]), int(has_u), int(has_du), nz, zlo.size, zhi.size]
    words = [str(x) for x in head] + [repr(float(x)) for b in bounds for x in b]
    words += [repr(float(x)) for x in (list(z_min) + list(z_max) if nz else [])]
    words += [str(i) for i in zlo] + [str(i) for i in zhi]
    return " ".join(words)


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    from controllers.loop.build import C_DIR, LIBRARY_SOURCES
    from modelgen.cbuild import compile_program

    d = tmp_path_factory.mktemp("shift_driver")
    (d / "driver.c").write_text(DRIVER)
    others = [C_DIR / n for n in LIBRARY_SOURCES if n != "ipm_rows.c"]
    return compile_program([d / "driver.c", *others], d / "driver", include=[C_DIR])


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_the_c_rows_move_and_choose_as_the_numpy_ones(driver, monkeypatch, name):
    import subprocess

    kw = dict(LAYOUTS[name])
    rows = _stage_rows(monkeypatch, iterate=False, **kw)
    rng = np.random.default_rng(len(name))
    arrays = [rng.uniform(0.1, 1.0, rows.m) for _ in range(4)]   # t, lambda, and the kept start
    text = _layout_input(kw) + "\n" + "\n".join(" ".join(repr(float(x)) for x in a) for a in arrays) + "\n"
    out = subprocess.run([str(driver)], input=text, capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == f"m {rows.m}"
    stages = [tuple(int(x) for x in line.split()[1:]) for line in out if line.startswith("stage")]
    moved = rows.shifted(np.arange(rows.m, dtype=float))
    starts = np.concatenate([[0], np.cumsum(rows.sizes)])
    for j, first, offset in stages:
        assert first == starts[j]
        block = np.arange(starts[j], starts[j + 1])
        np.testing.assert_array_equal(moved[block], block + offset)
    assert any(off > 0 for _, _, off in stages) and any(off == 0 for _, _, off in stages)
    choice = int(out[-2].split()[1])
    assert choice == int(rows.shift_predicts((arrays[2], arrays[3]), arrays[0], arrays[1]))


def test_a_failed_step_of_the_twin_keeps_the_start_of_the_last_one_that_succeeded(stress_case, monkeypatch):
    """As the compiled loop keeps its start only with a step it commits (gpcgen_ipm_keep), the numpy
    twin's failed step leaves the start, and the choice of a stage on, as they were."""
    from controllers.loop.reference import LoopStepError
    from controllers.engine.harness import NoiseGenerator

    setup, _ = stress_case
    sc, spec, N = setup.scenario, setup.spec, setup.settings.N
    twins = ReferenceLoop(spec, setup.settings), ReferenceLoop(spec, setup.settings)
    noise = NoiseGenerator(sc.seed)
    X, u = setup.X0.copy(), np.zeros(spec.nu)
    fail_at = int(round(stress.STEP_TIME / sc.Ts)) + 5   # inside the samples that bind
    for k in range(fail_at + 10):
        if k > 0:
            X = np.array(setup.plant(X, u, sc.Ts), dtype=float).ravel()
        y = spec.C @ X + np.array([sc.plant_noise * noise.normal() for _ in range(spec.ny)])
        w = setup.W[k + 1:k + 1 + N]
        if k == fail_at:
            twin = twins[1]
            before = twin._prepared["gpc"].interior_start
            assert before is not None
            with monkeypatch.context() as m:
                def fail(*args):
                    raise LoopStepError("GPCGEN_ERR_KALMAN_NOT_CONVERGED", "made to fail")
                m.setattr(twin, "_prepare", fail)
                with pytest.raises(LoopStepError):
                    twin.step(y, w)
            after = twin._prepared["gpc"].interior_start
            np.testing.assert_array_equal(after[0], before[0])
            np.testing.assert_array_equal(after[1], before[1])
            assert after[2] == before[2]
        u = np.array(twins[0].step(y, w))
        np.testing.assert_array_equal(np.array(twins[1].step(y, w)), u)   # as if it had not failed
