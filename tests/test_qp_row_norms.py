"""The norms of the condensed rows made at once from R_1^-1 (controllers/clib/bounds_rows.c,
``rows_norms``).

Once a step has made R_1^-1, the active set asks the rows for the norms ``||M_r||`` of
``M = A R^-1`` all at once instead of one least-distance row at a time: the rate and amplitude rows
of every move from the inverse's columns (incremental: a rate row is a row of the inverse and an
amplitude row the sum of its move's rows and those before it; absolute: the other way round, a rate
row the difference of two rows), the slack rows as ``1 / rho``. Compiled here with ``linalg.c``
behind a small harness, in double and in single precision, on random factors and on a graded one
(condition number about 1e6 in double, 1e3 in single), each layout:

* before the inverse exists the rows answer that they made nothing and leave the norms as they are;
* after it, every hard and slack row's norm matches ``||R^-T a_r||`` from numpy's solve with the
  rows written out from their definition (an independent reference: no shared formula), and the
  one the row's own ``ldrow`` gives; the rows between (the soft rows' place) keep their values.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from c_harness import build_c_harness

HARNESS = r"""
/* ctypes entry to bounds_rows.c's rows: their norms at once, before and after R_1^-1 is made,
 * and each hard and slack row's own least-distance row norm. */
#include <string.h>
#include "gpcgen_internal.h"

int norms_harness(int nu, int Nu, int incremental, int gap, int ns, const gpcgen_real *R1, const size_t *off,
                  gpcgen_real *rho, gpcgen_real *room, gpcgen_real *before, gpcgen_real *batch,
                  gpcgen_real *each, gpcgen_real *scratch)
{
    gpcgen_bounds b;
    gpcgen_step_rows sr;
    gpcgen_qp_rows ops;
    int solves = 0, r, k;
    memset(&b, 0, sizeof(b));
    b.nu = nu;
    b.Nu = Nu;
    b.n = nu * Nu;
    b.incremental = incremental;
    b.ns = ns;
    b.nv = b.n + ns;
    b.mq = 2 * b.n + gap + ns; /* gap rows where the soft rows would be: never read here */
    b.rho = rho;
    gpcgen_step_rows_init(&sr, &ops, &b, NULL, R1, off, room);
    if (ops.norms(ops.ctx, before)) {
        return -1; /* made norms without the inverse */
    }
    while (sr.inv == NULL && solves <= b.n) { /* full solves until the rule makes the inverse */
        for (k = 0; k < b.nv; ++k) {
            scratch[k] = 1.0;
        }
        (void)ops.solve(ops.ctx, scratch);
        ++solves;
    }
    if (sr.inv == NULL || !ops.norms(ops.ctx, batch)) {
        return -2;
    }
    for (r = 0; r < b.mq; ++r) {
        if (r < 2 * b.n || r >= b.mq - ns) {
            ops.ldrow(ops.ctx, r, scratch);
            each[r] = gpcgen_la_nrm2(b.nv, scratch);
        }
    }
    return solves;
}
"""

# The rounding estimate of a row of R^-1 and of its sums is n eps kappa(R_1); measured at most 0.38
# of it over every case below, double and single. SAFETY is the order of magnitude above.
SAFETY = 10.0
GAP = 3
LAYOUTS = [(1, 1), (1, 5), (2, 3), (4, 5), (3, 7)]   # (nu, Nu)


def _harness(build: Path, single: bool) -> ctypes.CDLL:
    out = build_c_harness(build, "norms-harness", HARNESS, ["bounds_rows.c", "linalg.c"], single)
    out.norms_harness.restype = ctypes.c_int
    out.norms_harness.argtypes = [ctypes.c_int] * 5 + [ctypes.c_void_p] * 8
    return out


@pytest.fixture(scope="module", params=[False, True], ids=["double", "single"])
def lib(request, tmp_path_factory):
    return request.param, _harness(tmp_path_factory.mktemp("norms"), request.param)


def _rows(nu: int, Nu: int, incremental: bool, ns: int) -> np.ndarray:
    """The hard rows (rates, then amplitudes, move j's input l at row j nu + l) and the slack rows,
    over the unknowns [moves in the stack's order, move j at columns (Nu - 1 - j) nu | slacks]."""
    n = nu * Nu
    col = lambda j, l: (Nu - 1 - j) * nu + l  # noqa: E731
    rate, amp = np.zeros((n, n + ns)), np.zeros((n, n + ns))
    for j in range(Nu):
        for l in range(nu):
            r = j * nu + l
            if incremental:  # du(k+j) itself; u(k+j) = u(k-1) + du(k) + ... + du(k+j)
                rate[r, col(j, l)] = 1.0
                amp[r, [col(i, l) for i in range(j + 1)]] = 1.0
            else:            # du(k+j) = u(k+j) - u(k+j-1) (the first: u(k) less the constant u(k-1))
                rate[r, col(j, l)] = 1.0
                if j > 0:
                    rate[r, col(j - 1, l)] = -1.0
                amp[r, col(j, l)] = 1.0
    return np.vstack([rate, amp, np.eye(ns, n + ns, n)])


def _factor(rng, n: int, graded: bool, single: bool) -> np.ndarray:
    """An upper triangular R_1 with a positive diagonal: random, or graded so that its condition
    number is about 1e6 (1e3 in single)."""
    R = np.triu(rng.standard_normal((n, n))) / np.sqrt(n) + np.diag(1.0 + rng.random(n))
    if graded:
        R = R * np.logspace(0.0, -3.0 if single else -6.0, n)[None, :]
    return R


CASES = [(nu, Nu, inc, graded) for nu, Nu in LAYOUTS for inc in (True, False) for graded in (False, True)]


@pytest.mark.parametrize("nu,Nu,incremental,graded", CASES)
def test_norms_at_once_match_each_row_and_an_independent_solve(lib, nu, Nu, incremental, graded):
    single, h = lib
    real = np.float32 if single else np.float64
    eps = float(np.finfo(real).eps)
    rng = np.random.default_rng(100 * nu + Nu + 7 * incremental + 3 * graded)
    n, ns = nu * Nu, 2
    m = 2 * n + GAP + ns
    R1 = _factor(rng, n, graded, single)
    rho = 0.5 + rng.random(ns)
    packed = np.concatenate([R1[:k + 1, k] for k in range(n)]).astype(real)
    off = np.array([k * (k + 1) // 2 for k in range(n)], dtype=np.uintp)
    rho_c = rho.astype(real)
    room = np.zeros(n * (n + 3) // 2, dtype=real)
    sentinel = -7.0
    before, batch, each = (np.full(m, sentinel, dtype=real) for _ in range(3))
    scratch = np.zeros(n + ns, dtype=real)
    solves = h.norms_harness(nu, Nu, int(incremental), GAP, ns, *(a.ctypes.data for a in
                             (packed, off, rho_c, room, before, batch, each, scratch)))
    assert solves > 0, f"harness status {solves}"
    assert np.all(before == sentinel), "norms made before the inverse existed"
    # the reference: R = blockdiag(R_1, diag(rho)) in double, M_r = R^-T a_r by numpy's solve
    R = np.zeros((n + ns, n + ns))
    R[:n, :n] = R1.astype(real).astype(float)  # the factor as the C reads it
    R[n:, n:] = np.diag(rho_c.astype(float))
    A = _rows(nu, Nu, incremental, ns)
    ref = np.linalg.norm(np.linalg.solve(R.T, A.T), axis=0)
    hard = np.r_[np.arange(2 * n), np.arange(m - ns, m)]
    kappa = np.linalg.cond(R1)
    tol = SAFETY * n * eps * kappa
    got, own = batch[hard].astype(float), each[hard].astype(float)
    assert np.max(np.abs(got - ref) / ref) <= tol, (np.max(np.abs(got - ref) / ref), tol)
    assert np.max(np.abs(got - own) / own) <= tol, (np.max(np.abs(got - own) / own), tol)
    assert np.all(batch[2 * n:m - ns] == sentinel), "the soft rows' norms were touched"

