"""The active set's warm start a step on (controllers/gpc/bounds.py ``Constraints.ahead`` and
``shift_predicts``, controllers/clib/bounds.c ``ahead`` and ``shift_predicts``).

A solve's move ``j`` and output step ``j`` are the time steps of the last solve's ``j + 1``; the
next solve starts from the last one's final working set read a step on when that reading of the
set the last solve started from would have missed fewer rows of the set it ended at (a tie keeps
the last choice):

* ``ahead`` against the row layout written out here from the bounds' definition (rates, then
  amplitudes, then lower and upper soft rows per output step, then the slacks), on layouts with
  and without each kind of row;
* ``shift_predicts`` on sets made to agree with one reading or the other, and on ties;
* ``warm_start`` carries the choice from one controller to another, and refuses a malformed one;
* on closed loops of random systems (incremental and absolute), the chosen start gives the answer
  of the start as it is, to rounding, in fewer iterations.

The compiled loop reads its working set and chooses the same way: tests/test_c_constraints.py and
tests/test_qp_inverse.py hold it to the numpy twin's iteration count at every sample.
"""
from __future__ import annotations

import numpy as np
import pytest

from controllers.gpc.bounds import shift_predicts
from controllers.gpc.controller import GPC, GPCError
from test_gpc_constraints import _system


def _labels(con, Nu, nu, steps):
    """Each row's (kind, block, index) in the documented order."""
    out = []
    if con.has_du:
        out += [("du", j, l) for j in range(Nu) for l in range(nu)]
    if con.has_u:
        out += [("u", j, l) for j in range(Nu) for l in range(nu)]
    out += [("zlo", i, a) for i in range(steps) for a in range(con.zlo.size)]
    out += [("zhi", i, a) for i in range(steps) for a in range(con.zhi.size)]
    out += [("s", 0, a) for a in range(con.ns)]
    return out


LAYOUTS = {
    "all kinds": dict(u_min=-1.0, u_max=1.0, du_min=-0.2, du_max=0.3, z_min=[-2.0, -np.inf], z_max=[1.5, 2.0]),
    "amplitudes only": dict(u_min=-1.0, u_max=1.0),
    "rates only": dict(du_min=-0.2, du_max=0.2),
    "upper soft only": dict(z_max=[np.inf, 2.0]),
}


@pytest.mark.parametrize("incremental", [True, False])
@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_ahead_takes_the_next_blocks_row_from_the_layout(name, incremental):
    rng = np.random.default_rng(5)
    A, B, C = _system(rng, 3, 2, 2)
    N, Nu, N0 = 7, 4, 1
    g = GPC(A, B, C, N=N, Nu=Nu, N0=N0, Qy=1.0, Qu=0.1, incremental=incremental, **LAYOUTS[name])
    con = g._problem.constraints
    labels = _labels(con, Nu, 2, N - N0)
    assert len(labels) == con.m
    where = {lab: r for r, lab in enumerate(labels)}
    expected = [where.get((kind, j + 1, i), r) if kind != "s" else r for r, (kind, j, i) in enumerate(labels)]
    np.testing.assert_array_equal(con.ahead, expected)


def _controller(**bounds):
    rng = np.random.default_rng(5)
    A, B, C = _system(rng, 3, 2, 2)
    return GPC(A, B, C, N=7, Nu=4, N0=1, Qy=1.0, Qu=0.1, incremental=True, **bounds)


def test_shift_predicts_the_reading_that_misses_fewer_rows():
    con = _controller(**LAYOUTS["all kinds"])._problem.constraints
    rng = np.random.default_rng(2)
    for _ in range(20):
        kept = rng.integers(-1, 2, con.m).astype(np.int8)
        on = kept[con.ahead]
        assert not np.array_equal(on, kept)
        for last in (False, True):
            assert shift_predicts(con, kept, on, last)          # the set a step on: no miss that way
            assert not shift_predicts(con, kept, kept, last)    # the set as it is
        # a tie: the rows the readings differ on, half as each reads them (an odd one as neither)
        tie = on.copy()
        differ = np.flatnonzero(on != kept)
        tie[differ[1::2]] = kept[differ[1::2]]
        if differ.size % 2:
            r = differ[-1]
            tie[r] = ({-1, 0, 1} - {int(on[r]), int(kept[r])}).pop()
        assert np.count_nonzero(tie != on) == np.count_nonzero(tie != kept)
        assert not shift_predicts(con, kept, tie, False)
        assert shift_predicts(con, kept, tie, True)             # a tie keeps the last choice


def test_warm_start_carries_the_choice_and_refuses_a_malformed_one():
    a, b = _controller(u_min=-0.2, u_max=0.2), _controller(u_min=-0.2, u_max=0.2)
    m = a._problem.constraints.m
    assert a.warm_start is None
    working = np.zeros(m, dtype=np.int8)
    working[3] = 1
    a.warm_start = (working, True)
    b.warm_start = a.warm_start
    got, shift = b.warm_start
    np.testing.assert_array_equal(got, working)
    assert shift is True
    b.warm_start = working                                      # a set alone: as it is
    assert b.warm_start[1] is False
    b.warm_start = tuple(int(w) for w in working)               # a tuple of sides is a set too
    np.testing.assert_array_equal(b.warm_start[0], working)
    for bad in ((working, 1), (working, True, False), np.zeros(m + 1)):
        with pytest.raises(GPCError, match="warm_start"):
            b.warm_start = bad
    b.reset_warm_start()
    assert b.warm_start is None


CASES = {
    "incremental": dict(incremental=True, u_min=-0.4, u_max=0.4, du_min=-0.15, du_max=0.15),
    "absolute": dict(incremental=False, u_min=-0.4, u_max=0.4, du_min=-0.15, du_max=0.15),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_chosen_start_keeps_the_answer_and_saves_iterations(case):
    rng = np.random.default_rng(11)
    A, B, C = _system(rng, 4, 2, 2)
    kw = dict(N=12, Nu=6, N0=1, Qy=1.0, Qu=0.2, **CASES[case])
    on, as_is = GPC(A, B, C, **kw), GPC(A, B, C, **kw)
    con = as_is._problem.constraints
    con.ahead = np.arange(con.m)  # this controller starts from the last working set as it is
    x, u = np.zeros(4), np.zeros(2)
    it_on = it_as_is = solved = 0
    for k in range(60):
        w = np.array([2.0, -1.5]) if k < 30 else np.array([-1.0, 1.0])
        Xg = np.concatenate([x, u]) if kw["incremental"] else x
        s_on = on.solve(Xg, w, u_prev=u)
        s_as = as_is.solve(Xg, w, u_prev=u)
        assert s_on.status == s_as.status == "optimal"
        # both are the unique minimiser; rounding of different operation sequences only
        scale = max(1.0, np.max(np.abs(s_as.sequence)))
        np.testing.assert_allclose(s_on.sequence, s_as.sequence, rtol=0, atol=1e-12 * scale)
        it_on += s_on.iterations
        it_as_is += s_as.iterations
        solved += s_on.iterations > 0
        x, u = A @ x + B @ s_on.u, s_on.u
    assert solved >= 10  # the bounds bind over much of the run
    assert it_on < it_as_is, (it_on, it_as_is)
