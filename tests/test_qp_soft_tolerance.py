"""The active set's primal tolerance on soft rows at the default soft weight, both twins.

With ``soft_weight = 1e6`` the slacks' targets in ``||R x - c||^2`` are large (``c_s = -w / (2 rho)``,
about 5.5e3 here), and so is ``v = R x - c`` at the optimum, while a soft row's least-distance row
``M_i`` has a small slack entry (``1 / rho``). The magnitude that :data:`PRIMAL_RTOL` scales was
``||M_i|| ||v||`` (which needs no entry of ``M``), about 1e4 here, and cold solves stopped with soft
rows violated by up to 3e-8 and their sequences up to 2.4e-3 from quadprog's. A side within that
tolerance but violated beyond the one without the term is now measured with ``|M_i| |v|``, entry
by entry, the magnitude of the terms themselves (``controllers/gpc/qp.py``, ``abs_product`` in
``controllers/clib/qp.c``).

On the cold QPs of a closed loop of a random system with soft output bounds (the criterion, rows
and sides the numpy GPC gives its solver, recorded), numpy's and the C solver's minimisers:

* meet every row to the tolerance with ``|M_i| |v|`` (the promise; measured against ``A x`` here, a
  second evaluation whose rounding, ``eps`` times the terms, is far below the tolerance: a factor 2
  covers it);
* agree with quadprog (Goldfarb-Idnani on the explicit Hessian, its own code) to 1e-4. Measured:
  1.3e-5 at worst, at a sample where a soft row misses by 8.4e-10, inside the tolerance of its
  terms (about 60: the slack's part of ``M_i v``), which a small output coefficient turns into
  that difference of the sequence; 2.4e-3 before.
"""
from __future__ import annotations

import numpy as np
import pytest
import quadprog

from controllers.gpc import bounds as _bounds
from controllers.gpc.controller import GPC
from controllers.gpc.qp import PRIMAL_RTOL, ldp_matrix, solve_box_ls
from test_gpc_constraints import _system
from test_qp_degenerate import _c_solver, _harness

#: quadprog's minimiser against ours (see the module docstring: measured 1.3e-5, 2.4e-3 before)
AGREEMENT = 1e-4


def _cold_qps(monkeypatch):
    """The QPs the cold-started GPC solves over the loop: (R, c, A, lo, hi) each."""
    seen = []
    original = _bounds._qp.solve_rows

    def record(rows, c, lo, hi, **kw):
        seen.append((rows.R.copy(), c.copy(), rows.A.copy(), lo.copy(), hi.copy()))
        return original(rows, c, lo, hi, **kw)

    rng = np.random.default_rng(11)
    A, B, C = _system(rng, 4, 2, 2)
    g = GPC(A, B, C, N=12, Nu=6, N0=1, Qy=1.0, Qu=0.2, incremental=True, du_min=-0.3, du_max=0.3,
            z_min=-1.2, z_max=1.2)
    x, u = np.zeros(4), np.zeros(2)
    with monkeypatch.context() as mp:  # (solve_box_ls calls solve_rows too: recorded here only)
        mp.setattr(_bounds._qp, "solve_rows", record)
        for _ in range(10):
            g.reset_warm_start()
            s = g.solve(np.concatenate([x, u]), np.array([2.0, -1.5]), u_prev=u)
            x, u = A @ x + B @ s.u, s.u
    return seen


def _quadprog(R, c, A, lo, hi):
    fl, fh = np.isfinite(lo), np.isfinite(hi)
    Cq = np.vstack([A[fl], -A[fh]])
    return quadprog.solve_qp(R.T @ R, R.T @ c, Cq.T, np.concatenate([lo[fl], -hi[fh]]))[0]


@pytest.mark.parametrize("twin", ["numpy", "C double"])
def test_cold_solves_meet_the_soft_rows_to_their_terms(twin, build, monkeypatch):
    qps = _cold_qps(monkeypatch)
    assert len(qps) >= 8
    c_solve = _c_solver(_harness(build, False), False) if twin == "C double" else None
    worst = 0.0
    for R, c, A, lo, hi in qps:
        x = np.array(solve_box_ls(R, c, A, lo, hi).x) if c_solve is None else c_solve(R, c, A, lo, hi).x
        xu = np.linalg.solve(R, c)
        v = R @ x - c
        terms = np.abs(ldp_matrix(R, A)) @ np.abs(v)
        Ax, Axu = A @ x, A @ xu
        viol_lo = np.where(np.isfinite(lo), lo - Ax, -np.inf)
        viol_hi = np.where(np.isfinite(hi), Ax - hi, -np.inf)
        tol_lo = 2.0 * PRIMAL_RTOL * (np.abs(lo) + np.abs(Axu) + terms)
        tol_hi = 2.0 * PRIMAL_RTOL * (np.abs(hi) + np.abs(Axu) + terms)
        assert np.all(viol_lo <= tol_lo) and np.all(viol_hi <= tol_hi)
        worst = max(worst, float(np.max(np.abs(x - _quadprog(R, c, A, lo, hi)))))
    assert worst <= AGREEMENT, worst
