"""controllers/bench/solver_rule.py: the measurement behind the compiled loop's ``solver="auto"``.

* A tiny grid runs, unconstrained and with binding bounds: finite positive times for both solvers,
  bounds binding at some samples, the two solvers' first moves agreeing.
* The default :func:`rule_picks` is :attr:`controllers.loop.model.LoopSettings.gpc_solver`.
* The fit recovers a known threshold from synthetic rows; the report and the CLI run, unknown
  options are refused.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from controllers.bench import solver_rule as sr
from controllers.loop.model import LoopSettings, ModelSpec

TINY = [(10, 5, 2, 1, 1), (10, 9, 6, 2, 2)]


@pytest.fixture(scope="module")
def measured():
    return sr.measure(TINY, samples=40, rounds=1, seed=3)


def test_a_tiny_grid_gives_finite_times_and_agreeing_moves(measured):
    rows, info = measured
    assert [(r.case, r.N, r.Nu, r.nx) for r in rows] == \
        [(c, N, Nu, nx) for c in sr.CASES for N, Nu, nx, _, _ in TINY]
    assert info["overhead_us"] > 0 and info["samples"] == 40
    for r in rows:
        assert r.samples == 39  # the first sample is not timed
        for t in (r.condensed_us, r.riccati_us):
            assert math.isfinite(t) and t > 0, r
        # MOVE_RTOL: the interior-point method stops at scaled residuals below 1e-11
        # (controllers.gpc.ipm.TOL); MOVE_RTOL is the agreement asked of it with the active set
        assert r.move_peak > 0 and r.move_diff <= sr.MOVE_RTOL * r.move_peak, r
        assert r.warnings == 0
        if r.case == "unconstrained":
            assert r.bound_samples == 0 and math.isnan(r.condensed_bound_us)
        else:  # bounds at half the unconstrained peaks: they bind, and both methods iterated
            assert r.bound_samples >= 5, r
            assert r.condensed_bound_us > 0 and r.riccati_bound_us > 0
            assert r.riccati_iterations >= 1 and r.condensed_iterations >= 0


def test_the_report_prints_both_cases(measured):
    rows, info = measured
    text = sr.format_report(rows, info)
    assert "== unconstrained ==" in text and "== bounds ==" in text
    assert "fitted bounded rule" in text and "NO" not in text
    data = sr._as_json(rows, info)
    json.dumps(data, allow_nan=False)  # nan written as null
    assert len(data["rows"]) == len(rows) and set(data["analysis"]) == {"unconstrained", "bounds"}


def _spec(nx, nu, ny):
    return ModelSpec(name="m", time="discrete", nx=nx, nu=nu, ny=ny, nf=nu, np=0, affine=False,
                     C=np.zeros((ny, nx)), linearization=None)


@pytest.mark.parametrize("incremental", [True, False])
def test_the_default_rule_is_the_loop_settings_rule(incremental):
    picked = set()
    for N, Nu, nx, nu, ny in sr.grid((3, 10, 40, 80, 200), ((1, 1, 1), *sr.SHAPES, (14, 4, 2))):
        spec = _spec(nx, nu, ny)
        nxp = nx + (nu if incremental else 0)
        for bounds in ({}, {"u_max": 1.0}, {"du_min": -0.5}):
            s = LoopSettings.make(spec, N=N, Nu=Nu, N0=1, incremental=incremental, Ts=1.0, Sq=np.eye(nxp),
                                  Sr=np.eye(ny), solver="auto", **bounds)
            pick = sr.rule_picks(N, Nu, nx, nu, ny, s.constrained)
            assert pick == s.gpc_solver, (N, Nu, nx, nu, ny, bounds)
            picked.add((pick, bool(bounds)))
    # each rule takes each solver somewhere on this grid (the bounded one from longer horizons on)
    assert picked == {("condensed", False), ("riccati", False), ("condensed", True), ("riccati", True)}


def _synthetic(ratio, stage, case="bounds"):
    """Rows whose faster solver is the recursion exactly when condensed work >= ratio riccati work."""
    rows = []
    for N, Nu, nx, nu, ny in sr.grid():
        fc, fr = sr.features(N, Nu, nx, nu, ny, stage)
        tc, tr = 1e-3 * fc, 1e-3 * ratio * fr  # times proportional to the work
        rows.append(sr.RuleRow(case=case, N=N, Nu=Nu, nx=nx, nu=nu, ny=ny, samples=10, bound_samples=5,
                               condensed_us=1.0, riccati_us=1.0, condensed_bound_us=tc, riccati_bound_us=tr))
    return rows


def test_the_fit_recovers_a_known_threshold():
    rows = _synthetic(37.0, 200)
    f = sr.fit_ratio(rows)
    assert f["right"] == f["total"] == len(rows) and f["worst"] == 1.0
    assert f["stage"] == 200 and f["interval"][0] < 37.0 <= f["interval"][1]
    assert 0 < sum(p == "riccati" for p in f["picks"]) < len(rows)  # a threshold inside the grid
    # the fitted ratio as the bounded rule of rule_picks does as well
    ev = sr.evaluate(rows, lambda *a: sr.rule_picks(*a, bounded_ratio=f["ratio"]))
    assert ev["right"] == len(rows)
    # a rule that takes the condensed solver whenever there are bounds misses every row where the
    # recursion wins
    cur = sr.evaluate(rows, lambda *a: sr.rule_picks(*a, bounded_ratio=1e300))
    assert cur["right"] == len(rows) - sum(p == "riccati" for p in f["picks"]) and cur["worst"] > 1.0
    # on all samples every row is a tie (1.0 / 1.0): condensed is "faster" (not strictly slower)
    assert sr.evaluate(rows, lambda *a: sr.rule_picks(*a, bounded_ratio=1e300), metric="all")["right"] == len(rows)


def test_the_fit_of_ratio_and_stage_recovers_another_stage():
    # at stage 0 and ratio 0.3 no ratio with the stage kept at 200 separates the grid's rows
    rows = _synthetic(0.3, 0)
    fit = sr.fit_rule(rows)
    assert fit["both"]["stage"] == 0 and fit["both"]["right"] == len(rows)
    assert fit["both"]["interval"][0] < 0.3 <= fit["both"]["interval"][1]
    assert fit["ratio_only"]["stage"] == 200 and fit["ratio_only"]["right"] < len(rows)


def test_rule_picks_with_a_bounded_ratio():
    # the measured crossover with bounds: condensed over the whole grid (N <= 100), the recursion
    # beyond it (N = 200, Nu = 199: 395 times the recursion's work)
    assert sr.rule_picks(40, 39, 14, 4, 4, True) == "condensed"
    assert sr.rule_picks(100, 99, 14, 4, 4, True) == "condensed"
    assert sr.rule_picks(200, 199, 14, 4, 4, True) == "riccati"
    assert sr.rule_picks(40, 39, 14, 4, 4, True, bounded_ratio=0.5) == "riccati"
    assert sr.rule_picks(80, 79, 14, 4, 4, True, bounded_ratio=1e3) == "condensed"
    assert sr.rule_picks(10, 5, 2, 1, 1, True, bounded_ratio=0.5) == "condensed"
    assert sr.rule_picks(80, 79, 14, 4, 4, False, ratio=1e9) == "condensed"


@pytest.mark.parametrize("argv", [["--bogus"], ["--quick", "--samples"], ["--no-bounds", "--no-unconstrained"],
                                  ["--horizons", "1"]])
def test_bad_command_lines_exit_nonzero(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        sr.main(argv)
    assert exc.value.code != 0
    assert "usage:" in capsys.readouterr().err


def test_the_command_line_runs_quick_and_writes_json(tmp_path, capsys):
    out = tmp_path / "rule.json"
    assert sr.main(["--quick", "--no-unconstrained", "--samples", "20", "--rounds", "1", "--json", str(out)]) == 0
    text = capsys.readouterr()
    assert "== bounds ==" in text.out and "== unconstrained ==" not in text.out
    assert "[1/" in text.err  # progress on stderr
    data = json.loads(out.read_text())
    assert {r["case"] for r in data["rows"]} == {"bounds"}
    assert len(data["rows"]) == len(sr.grid(sr.QUICK_HORIZONS, sr.QUICK_SHAPES))
