"""The long-horizon rows of ``gpcgen bench controller --backend c`` print their table and verdicts (times unchecked).

A tiny real run (short horizons, few samples, acados left out) must print a row per (solver,
bounds, N, Nu), the growth exponents, and each target as met or SHORT, with a reason when it
cannot be judged (the Riccati targets while the loop has no ``solver`` setting). Made-up figures
check the verdicts' arithmetic, the skipped rows and the exponent. The slow test runs acados at a
small size: acados is not a required tool (a download of about 100 MB from PyPI into an
environment of its own), so it skips with the reason when it cannot be installed or loaded, even
under ``GPCGEN_REQUIRE_TOOLS``.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from controllers.bench.horizons import (AUTO_FACTOR, GROWTH, HorizonBench, HorizonRow, PeerSample,
                                         control_horizons, growth_exponent, horizon_targets, run_horizon_benchmarks,
                                         solvers)
from controllers.bench.horizon_report import format_horizon

_ROW = re.compile(r"^(condensed|riccati|auto)\s+(unconstrained|bounds)\s+(\d+)\s+(\d+)\s+(.*)$", re.M)
_VERDICT = re.compile(r"^  (.+): (met|SHORT|SHORT: .+)$", re.M)


def test_growth_exponent_and_control_horizons():
    N = np.array([10, 20, 40, 100])
    assert growth_exponent(N, 3.0 * N ** 1.5) == pytest.approx(1.5)
    assert math.isnan(growth_exponent([10], [1.0])) and math.isnan(growth_exponent([10, 20], [1.0, float("nan")]))
    assert control_horizons(100) == [5, 99] and control_horizons(6) == [5] and control_horizons(3) == [2]


def _made_up(names, step, gpc, acados_us) -> HorizonBench:
    rows = []
    for solver in names:
        for case in ("unconstrained", "bounds"):
            for N in (10, 100, 200):
                if case == "bounds" and N == 200:
                    rows.append(HorizonRow(solver, case, N, N - 1, 90 * 2**20, skipped="memory 90.0 MiB > 32 MiB"))
                    continue
                rows.append(HorizonRow(solver, case, N, N - 1, 1024, samples=100, median_us=step[solver] * N,
                                       p99_us=2 * step[solver] * N, max_us=3 * step[solver] * N,
                                       gpc_us=gpc[solver] * N ** (1.0 if solver != "condensed" else 3.0)))
    peers = [PeerSample(case, 100, 99, 10, 0, acados_us=acados_us, acados_p99_us=acados_us, acados_iterations=0,
                        acados_diff=1e-12, acados_posing="99 intervals")
             for case in ("unconstrained", "bounds")]
    b = HorizonBench(rows=rows, peers=peers, solvers=tuple(names))
    from controllers.bench.horizons import _exponents

    b.exponents = _exponents(b)
    b.targets = horizon_targets(b)
    return b


def test_verdicts_follow_the_figures():
    names = ("condensed", "riccati", "auto")
    b = _made_up(names, {"condensed": 10.0, "riccati": 5.0, "auto": 5.4}, {s: 1.0 for s in names}, acados_us=700.0)
    assert b.exponents[("riccati", "unconstrained", "gpc")] == pytest.approx(1.0)
    assert b.exponents[("condensed", "unconstrained", "gpc")] == pytest.approx(3.0)
    text = format_horizon(b)
    verdicts = dict(_VERDICT.findall(text[text.index("targets (long horizons"):]))
    growth = next(k for k in verdicts if k.startswith("GPC phase growth"))
    assert verdicts[growth] == "met" and "1.00" in growth and f"<= {GROWTH:g}" in growth
    for case in ("unconstrained", "bounds"):  # 1000 us, 500 us, 540 us against 700 us
        assert verdicts[f"N=100 Nu=99 {case}, condensed: whole step faster than acados time_tot (1000.0 us vs 700.0 us)"] \
            == "SHORT"
        assert verdicts[f"N=100 Nu=99 {case}, riccati: whole step faster than acados time_tot (500.0 us vs 700.0 us)"] \
            == "met"
    auto = next(k for k in verdicts if k.startswith("auto's choice within"))
    assert verdicts[auto] == "met" and "1.08 x" in auto and f"{AUTO_FACTOR:g} x" in auto
    assert re.search(r"^condensed\s+bounds\s+200\s+199 skipped: memory 90.0 MiB > 32 MiB$", text, re.M)
    slow = _made_up(names, {"condensed": 10.0, "riccati": 5.0, "auto": 5.6}, {s: 1.0 for s in names}, 700.0)
    assert "auto's choice within" in slow.targets[-1][0] and slow.targets[-1][1] is False


def test_the_auto_target_judges_the_solver_auto_takes():
    """auto's own row runs the code of the solver it resolves to; the target takes that solver's time,
    so two runs of one configuration differing by the machine's noise do not decide it."""
    names = ("condensed", "riccati", "auto")
    for takes, noisy, met, ratio in (("riccati", 6.0, True, "1.00 x"), ("condensed", 5.0, False, "2.00 x")):
        b = _made_up(names, {"condensed": 10.0, "riccati": 5.0, "auto": noisy}, {s: 1.0 for s in names}, 700.0)
        for r in b.rows:
            r.takes = takes if r.solver == "auto" else r.solver
        text, verdict, _ = horizon_targets(b)[-1]
        assert verdict is met and ratio in text and f"(takes {takes})" in text, text


def test_without_riccati_its_targets_are_short_with_the_reason():
    b = _made_up(("condensed",), {"condensed": 1.0}, {"condensed": 1.0}, acados_us=700.0)
    text = format_horizon(b)
    verdicts = _VERDICT.findall(text[text.index("targets (long horizons"):])
    reasons = [v for _, v in verdicts if v.startswith("SHORT: ")]
    assert reasons == ["SHORT: riccati solver not available"] * 2, verdicts
    assert len(verdicts) == 1 + 2 + 1


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return run_horizon_benchmarks(horizons=(6, 12), samples=40, acados=False)


@pytest.mark.slow   # a real run of the benchmark; the default run checks its verdicts and options above and below
def test_a_tiny_run_prints_every_row_and_target(tiny):
    text = format_horizon(tiny)
    rows = _ROW.findall(text)
    expected = [(s, c, N, Nu) for N in (6, 12) for Nu in control_horizons(N) for c in ("unconstrained", "bounds")
                for s in solvers()]
    assert [(s, c, int(N), int(Nu)) for s, c, N, Nu, _ in rows] == expected
    for solver, case, _, _, rest in rows:  # every row runs: the recursion takes bounds by its interior point
        figures = re.fullmatch(r"\s*([0-9.]+)u\s+([0-9.]+)u\s+([0-9.]+)u\s+([0-9.]+)u\s+([0-9.]+)Ki\s+(\d+)/(\d+)\s*", rest)
        assert figures, rest
        median, p99, top = (float(figures[i]) for i in (1, 2, 3))
        assert median <= p99 <= top and int(figures[6]) <= int(figures[7]) == 39
    assert "growth exponent over N" in text
    assert "acados skipped: not asked for (--no-acados)" in text
    verdicts = _VERDICT.findall(text[text.index("targets (long horizons"):])
    assert len(verdicts) == 1 + 2 * len(solvers()) + 1
    if solvers() == ("condensed",):
        assert sum(v == "SHORT: riccati solver not available" for _, v in verdicts) == 2
    assert all(v == "SHORT: N=100 not run" for t, v in verdicts if t.startswith("N=100"))


@pytest.mark.slow
def test_acados_agrees_with_the_loop_at_a_small_size(tmp_path):
    from controllers.bench.peers.acados_peer import PeerUnavailable, acados_python

    try:
        acados_python()
    except PeerUnavailable as exc:  # not a required tool: a 100 MB download of its own
        pytest.skip(str(exc))
    b = run_horizon_benchmarks(horizons=(8,), samples=120, acados=True)
    assert not b.acados_note, b.acados_note
    assert {(p.case, p.N, p.Nu) for p in b.peers} == {(c, 8, Nu) for c in ("unconstrained", "bounds")
                                                      for Nu in control_horizons(8)}
    for p in b.peers:
        assert p.acados_us > 0 and p.acados_diff <= 1e-6, p
        assert not p.note, p.note
    assert p.active > 0  # the last one has bounds, and they bind at its sample
    text = format_horizon(b)
    assert "agreement bounds N=8 Nu=7" in text and "(<= 1e-06: yes)" in text and "NO" not in text


@pytest.mark.parametrize("args, message", [
    (["--horizons", "10,x"], "expected integers separated by commas"),
    (["--horizons", "10,1"], "expected distinct horizons >= 2"),
    (["--horizons", "10,10"], "expected distinct horizons >= 2"),
    (["--horizons", "10", "--rows", "constrained"], "only with --backend c and --rows horizons or all"),
])
def test_the_horizons_option_refuses_bad_values_in_one_line(args, message):
    from click.testing import CliRunner

    import cli

    res = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", *args])
    assert res.exit_code == 2 and message in res.output, res.output


def test_the_horizons_option_reaches_the_benchmark(monkeypatch):
    from click.testing import CliRunner

    import cli
    from controllers.bench import horizons as horizon_bench

    seen = {}

    def fake(**kw):
        seen.update(kw)
        raise SystemExit(0)  # the arguments are what is checked, not a run

    monkeypatch.setattr(horizon_bench, "run_horizon_benchmarks", fake)
    res = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--rows", "horizons",
                                        "--no-acados", "--horizons", "10,40,100"])
    assert res.exit_code == 0, res.output
    assert seen["horizons"] == (10, 40, 100) and seen["acados"] is False
