"""The stress rows of ``gpcgen bench controller --backend c`` (their times are figures, never asserted).

The default run checks the verdicts' arithmetic on made-up rows and the refusal of an unknown row
family; the slow test runs the quick stress rows through the command line (without acados) and
checks the table, DAQP's agreement with the compiled loop's first move (not a time) and that
every target is printed as met or SHORT.
"""

from __future__ import annotations

import importlib.util
import re

import pytest
from click.testing import CliRunner

import cli
from controllers.bench.stress import ACADOS_FACTOR, AGREEMENT, QUICK_SIZES, StressBench, StressRow, stress_targets


def _row(N, Nu, cond, ric, pc, fc, daqp, free=10.0):
    return StressRow(N=N, Nu=Nu, sample=3, active=12, binding=40, ours_us={"condensed": cond, "riccati": ric,
                     "auto": cond}, part_us={"condensed": cond - free, "riccati": ric - free},
                     iterations={"condensed": 9, "riccati": 8, "auto": 9}, acados_us={"partial": pc, "full": fc},
                     daqp_us=daqp)


def test_the_verdicts_take_the_best_of_each_side():
    b = StressBench(rows=[_row(10, 5, 60.0, 400.0, 80.0, 41.0, 60.0),    # 60 <= 1.5 x 41; part 50 <= 60
                          _row(100, 99, 9000.0, 5000.0, 3000.0, 20000.0, 4000.0)])  # 5000 > 4500; 4990 > 4000
    t = stress_targets(b)
    assert [m for _, m, _ in t] == [True, True, False, False]
    assert "condensed 60.0 us vs full 41.0 us = 1.46 x" in t[0][0]
    assert "riccati 5000.0 us vs partial 3000.0 us" in t[2][0]
    assert "riccati 4990.0 us vs 4000.0 us" in t[3][0]
    edge = stress_targets(StressBench(rows=[_row(20, 19, ACADOS_FACTOR * 100.0, 1e9, 100.0, 200.0, 1.0)]))
    assert edge[0][1] is True  # at the factor exactly: within


def test_the_verdicts_are_on_the_replayed_figures_with_the_loops_beside_them():
    r = _row(10, 5, 30.0, 400.0, 80.0, 41.0, 25.0, free=15.0)         # replayed: part 15 <= 25
    r.loop_us, r.loop_part_us = {"condensed": 70.0, "riccati": 450.0}, {"condensed": 40.0, "riccati": 430.0}
    t = stress_targets(StressBench(rows=[r]))
    assert [m for _, m, _ in t] == [True, True]                        # the loop's 40 > 25 does not count
    assert "condensed 30.0 us vs full 41.0 us = 0.73 x; in the loop 70.0 us" in t[0][0]
    assert "condensed 15.0 us vs 25.0 us; in the loop 40.0 us" in t[1][0]


def test_a_row_without_its_peers_says_why():
    r = _row(10, 5, 60.0, 400.0, 80.0, 41.0, float("nan"))
    r.acados_us = {}
    t = stress_targets(StressBench(rows=[r], note="acados skipped: not asked for (--no-acados)"))
    assert [(m, why) for _, m, why in t] == [(False, "acados skipped: not asked for (--no-acados)")] * 2


def test_an_unknown_row_family_is_refused():
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--rows", "stres"])
    assert result.exit_code == 2 and "--rows" in result.output


@pytest.mark.slow  # a real run of the benchmark (about a minute)
@pytest.mark.skipif(importlib.util.find_spec("daqp") is None, reason="daqp not installed (the bench extra)")
def test_the_quick_stress_rows_are_printed_and_daqp_agrees():
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--quick", "--no-robot",
                                           "--no-acados", "--rows", "stress"])
    assert result.exit_code == 0, result.output
    out = result.output
    for N, Nu in QUICK_SIZES:
        row = re.search(rf"^\s*{N}\s+{Nu}\s+\d+\s+(\d+)\s+(\d+)\s", out, re.M)
        assert row is not None, out
        assert int(row[1]) >= 5 and int(row[2]) >= 5, row[0]  # tens of bounds bind, over many samples
        m = re.search(rf"agreement N={N} Nu={Nu}: .*DAQP ([0-9.e+-]+)", out)
        assert m is not None and float(m[1]) <= AGREEMENT, out
        assert re.search(rf"stress N={N} Nu={Nu}: best gpcgen .*: (met|SHORT)", out), out
        assert re.search(rf"stress N={N} Nu={Nu}: QP part .*: (met|SHORT)", out), out
