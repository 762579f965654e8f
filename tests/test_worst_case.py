"""The measured worst case of the constrained controllers (``controllers.bench.worst_case``).

* the reduction of one run's per-sample statistics (largest iterations, working set and step time,
  where, the samples at each cap) against numpy on made-up arrays, and over runs;
* the working-set cap as the loop resolves it (``qp_cap``, else the unknowns ``Nu nu + ns``);
* a short real run of the compiled LTI loop with a working-set cap and an iteration cap that
  bind: the reduction of its ``gpcgen_stats`` against numpy, and the samples at a cap against the
  steps that returned ``GPCGEN_WARN_QP_NOT_SOLVED``;
* a short real run of a shipped constrained scenario through the collector;
* ``gpcgen bench controller --backend c --rows constrained`` prints the table (the benchmark's runs
  replaced by a made-up one here; the real quick run is marked slow).

No time is asserted: step times are figures, only their reduction is checked.
"""

from __future__ import annotations

import dataclasses
import re
import time
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from controllers.bench import worst_case as wc
from controllers.loop import binding

from tests.test_c_constraints import _plant, _settings, lti  # noqa: F401  (the fixture)
from controllers.experiments import lti_c


def _synthetic(seed: int, n: int = 500, where: str = "made-up", source: str = "bench") -> wc.SampleStats:
    rng = np.random.default_rng(seed)
    its = rng.integers(0, 30, n)
    its[[n // 3, 2 * n // 3]] = 41                      # a tie: the first is where
    act = rng.integers(0, 12, n)
    status = rng.choice([0, 0, 0, 0, 1, 2, 3], n)
    t = rng.gamma(3.0, 40.0, n)
    t[7] = np.nan                                       # a sample without a time
    return wc.SampleStats(where=where, source=source, iterations=its, active=act, status=status, times_us=t,
                          iteration_cap=1000, working_set_cap=12, period_us=100.0)


def _check_against_numpy(s: wc.SampleStats, w: wc.Worst) -> None:
    its, act, st, t = (np.asarray(a) for a in (s.iterations, s.active, s.status, s.times_us))
    ok = np.isfinite(t)
    assert w.samples == its.size
    assert w.iterations_max == its.max() and its[w.iterations_at] == its.max()
    assert w.iterations_at == np.flatnonzero(its == its.max())[0]
    assert w.active_max == act.max() and w.active_at == np.flatnonzero(act == act.max())[0]
    assert w.time_max_us == np.nanmax(t) and t[w.time_at] == np.nanmax(t)
    assert w.time_p99_us == pytest.approx(np.percentile(t[ok], 99), rel=1e-15)
    assert w.at_iteration_cap == np.sum(st == 1) and w.at_working_set_cap == np.sum(st == 3)
    assert w.infeasible == np.sum(st == 2) and w.warned == np.sum(st != 0)
    assert w.over_period == np.sum(t[ok] > s.period_us)


def test_one_run_is_reduced_as_numpy_reduces_it():
    s = _synthetic(0)
    w = wc.reduce_samples(s)
    _check_against_numpy(s, w)
    assert w.iterations_at == len(s.iterations) // 3    # the first of the tie
    assert (w.iteration_cap, w.working_set_cap, w.where) == (1000, 12, "made-up")
    with pytest.raises(ValueError, match="one length"):
        wc.reduce_samples(dataclasses.replace(s, status=s.status[:-1]))


def test_over_runs_the_largest_names_its_run_and_the_caps_are_summed():
    ss = [_synthetic(i, where=f"run {i}", source=("bench", "scenario")[i % 2]) for i in range(5)]
    ws = [wc.reduce_samples(s) for s in ss]
    o = wc.overall(ws)
    its = [int(np.max(s.iterations)) for s in ss]
    assert o["iterations"].where == f"run {int(np.argmax(its))}"
    acts = [int(np.max(s.active)) for s in ss]
    assert o["active"].where == f"run {int(np.argmax(acts))}"
    for src in ("bench", "scenario"):
        mine = [s for s in ss if s.source == src]
        peak = [np.nanmax(s.times_us) for s in mine]
        assert o["time_max"][src].where == mine[int(np.argmax(peak))].where
        p99 = [np.percentile(s.times_us[np.isfinite(s.times_us)], 99) for s in mine]
        assert o["time_p99"][src].where == mine[int(np.argmax(p99))].where
    assert o["at_iteration_cap"] == sum(int(np.sum(s.status == 1)) for s in ss)
    assert o["at_working_set_cap"] == sum(int(np.sum(s.status == 3)) for s in ss)
    assert o["warned"] == sum(int(np.sum(s.status != 0)) for s in ss)
    assert o["samples"] == sum(s.iterations.size for s in ss)
    text = wc.format_worst(ws)
    assert re.search(rf"^QP iterations\s+{max(its)}\s+1000\s+{o['at_iteration_cap']}\s+{o['iterations'].where}, ",
                     text, re.M), text
    assert re.search(rf"^working set \(active bounds\)\s+{max(acts)}\s+12\s+{o['at_working_set_cap']}\s", text, re.M)


def test_the_working_set_cap_is_qp_cap_or_the_unknowns():
    inf = np.inf
    s = SimpleNamespace(gpc_solver="condensed", Qu=np.eye(4), Nu=5, qp_cap=0, soft=True,
                        z_min=np.array([-1.0, -inf, -1.0, -1.0]), z_max=np.full(4, 2.0))
    assert wc.working_set_cap(s) == 5 * 4 + 3 + 4      # the decision entries and one slack per finite side
    assert wc.working_set_cap(SimpleNamespace(**{**vars(s), "qp_cap": 9})) == 9
    assert wc.working_set_cap(SimpleNamespace(**{**vars(s), "qp_cap": 99})) == 27
    assert wc.working_set_cap(SimpleNamespace(**{**vars(s), "soft": False, "z_min": None, "z_max": None})) == 20
    assert wc.working_set_cap(SimpleNamespace(**{**vars(s), "gpc_solver": "riccati"})) == 0


BOUNDS = dict(u_min=np.full(2, -0.3), u_max=np.full(2, 0.3), du_min=np.full(2, -0.05), du_max=np.full(2, 0.05))


@pytest.mark.parametrize("caps", [dict(qp_cap=1), dict(qp_max_iter=1)], ids=["working-set cap", "iteration cap"])
def test_a_real_run_at_its_caps_is_reduced_from_its_stats(lti, caps):  # noqa: F811
    lib, spec, sc, ctrl, settings = _settings(lti, **BOUNDS)
    s = dataclasses.replace(settings, **caps)
    loop = binding.CLoop(lib, spec, s)
    plant = _plant(sc, sc.cases[0])
    W = lti_c.scenario_reference(sc, ctrl.N)
    its, act, status, t, warned = [], [], [], [], []
    applied = None
    for k in range(60):
        y = plant.step(applied)
        t0 = time.perf_counter()
        applied = loop.step(y, W[k + 1:k + 1 + ctrl.N])
        t.append(1e6 * (time.perf_counter() - t0))
        st = loop.stats()
        its.append(st["qp_iterations"]), act.append(st["qp_active"]), status.append(st["qp_status"])
        warned.append(loop.last_status == binding.WARN_QP_NOT_SOLVED)
    samples = wc.SampleStats(where="lti", source="bench", iterations=np.array(its), active=np.array(act),
                             status=np.array(status), times_us=np.array(t), iteration_cap=s.qp_max_iter,
                             working_set_cap=wc.working_set_cap(s), period_us=1e6 * s.Ts)
    w = wc.reduce_samples(samples)
    _check_against_numpy(samples, w)
    assert w.warned == sum(warned) >= 5
    if "qp_cap" in caps:
        assert w.working_set_cap == 1 and w.at_working_set_cap == w.warned and w.active_max == 1
    else:
        assert w.working_set_cap == ctrl.Nu * 2 and w.at_iteration_cap == w.warned and w.iterations_max == 1


def test_a_shipped_constrained_scenario_is_collected_from_its_own_run():
    robot, other = wc.constrained_scenarios()
    assert "robot-s-curve-limits" in robot and "robot-s-curve" not in robot and not other
    ss = wc.scenario_stats("robot-s-curve-limits", quick=True)
    assert [s.where for s in ss] == ["robot-s-curve-limits gpc-global-constrained",
                                     "robot-s-curve-limits gpc-mechanical-constrained"]
    for s in ss:
        assert s.iterations.size == round(wc.QUICK_DURATION / 1e-3) and s.period_us == pytest.approx(1e3)
        assert s.iteration_cap == 1000
        _check_against_numpy(s, wc.reduce_samples(s))
    # the mechanical GPC has hard bounds only: its cap is Nu nu; the global one adds a slack per side of its 4 voltage rows
    assert ss[1].working_set_cap == 5 * 4 and ss[0].working_set_cap == 5 * 4 + 2 * 4


def _stub_bench(quick=False, progress=None, **_):
    from controllers.bench.qp_peers import QPBench

    s = SimpleNamespace(qp_max_iter=1000, qp_cap=0, gpc_solver="condensed", Qu=np.eye(4), Nu=5,
                        soft=False, z_min=None, z_max=None, Ts=1e-3)
    x = _synthetic(3, n=50)
    return QPBench(rows=[], peers=[], overhead_us=0.1, samples={(10, 5, "many"): {
        "times_us": x.times_us, "iterations": x.iterations, "active": x.active, "status": x.status, "settings": s}})


def test_the_constrained_bench_ends_with_the_worst_case_table(monkeypatch):
    from controllers.bench import qp_peers

    monkeypatch.setattr(qp_peers, "run_qp_benchmarks", _stub_bench)
    monkeypatch.setattr(wc, "constrained_scenarios", lambda: ([], []))
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--quick", "--no-robot",
                                           "--rows", "constrained"])
    assert result.exit_code == 0, result.output
    out = result.output
    assert out.index("targets (constrained):") < out.index("measured worst case of the constrained controllers")
    x = _synthetic(3, n=50)
    assert re.search(rf"^bench N=10 Nu=5 many\s+50\s+{np.max(x.iterations)} \(\d+\)\s+1000\s", out, re.M), out
    assert re.search(rf"^QP iterations\s+{np.max(x.iterations)}\s+1000\s+{np.sum(x.status == 1)}\s+bench N=10 Nu=5 "
                     rf"many, sample {np.argmax(x.iterations)}$", out, re.M), out
    assert "first move projected onto the first step's hard bounds" in out


@pytest.mark.slow
def test_the_quick_constrained_bench_prints_every_constrained_run():
    """The real quick run (about 20 s): a line per bounded bench row and per constrained scenario GPC."""
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--quick", "--no-robot",
                                           "--rows", "constrained"])
    assert result.exit_code == 0, result.output
    out = result.output[result.output.index("measured worst case"):]
    from controllers.bench.qp_peers import CASES, SIZES

    for N, Nu in SIZES:
        for case in CASES:
            assert re.search(rf"^bench N={N} Nu={Nu} {case}\s", out, re.M), (N, Nu, case)
    robot, _ = wc.constrained_scenarios()
    for name in robot:
        assert re.search(rf"^{name} gpc-\S+\s", out, re.M), name
    lines = re.findall(r"^\S.*?\s+\d+\s+(\d+) \(\d+\)\s+(\d+)\s+(\d+) \(\d+\)", out, re.M)
    largest = int(re.search(r"^QP iterations\s+(\d+)", out, re.M)[1])
    assert largest == max(int(it) for it, _, _ in lines)


def _fake_run(times, its, status):
    return SimpleNamespace(step_times=np.array(times), record={"iterations": np.array(its, dtype=float),
                                                               "active": np.array(its, dtype=float),
                                                               "status": np.array(status)})


def test_repeated_scenario_runs_keep_each_samples_least_time():
    s = SimpleNamespace(qp_max_iter=7, qp_cap=0, gpc_solver="condensed", Qu=np.eye(2), Nu=3, soft=False, z_min=None,
                        z_max=None, Ts=1e-3)
    runs = [_fake_run([3e-6, 1e-6, 5e-6], [0, 2, 1], [0, 0, 1]), _fake_run([2e-6, 4e-6, 6e-6], [0, 2, 1], [0, 0, 1])]
    x = wc.stats_from_runs("r", runs, s)
    np.testing.assert_allclose(x.times_us, [2.0, 1.0, 5.0])
    np.testing.assert_array_equal(x.iterations, [0, 2, 1])
    assert (x.iteration_cap, x.working_set_cap, x.period_us) == (7, 6, 1e3)
    with pytest.raises(RuntimeError, match="different QP steps"):
        wc.stats_from_runs("r", [runs[0], _fake_run([1e-6] * 3, [0, 3, 1], [0, 0, 1])], s)
