"""The README's other claims, each checked by a run: the MIMO plant's divergence with Nu = N - 1,
the validation figures of every shipped robot, ``gpcgen demo`` (``--validate-only`` and
``--backend python``) and the benchmarks printing their tables and verdicts (not their times)."""

from __future__ import annotations

import json
import pathlib
import re

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from controllers.experiments.scenario_file import SCENARIO_DIR
from modelgen.validation import CHECKS, validate

from conftest import ROBOTS, slow_beyond

#: The validation figures the README prints are at most 2.3e-15 (relative); 1e-13 is within two
#: orders of them.
VALIDATION_BOUND = 1e-13


def _mimo(tmp_path, Nu):
    text = (SCENARIO_DIR / "mimo-offset.toml").read_text()
    assert text.count("Nu = 3\n") == 2
    path = tmp_path / f"mimo-nu{Nu}.toml"
    path.write_text(text.replace("Nu = 3\n", f"Nu = {Nu}\n"))
    out = tmp_path / f"out-nu{Nu}"
    result = CliRunner().invoke(cli.main, ["simulate", str(path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return json.loads((out / "summary.json").read_text())


def test_mimo_plant_diverges_with_a_long_control_horizon(tmp_path):
    """README: "The 2 x 2 plant with a zero at s = +0.5 needs a short control horizon (N = 30,
    Nu = 3); with Nu = N - 1 its incremental loop diverges." Same scenario, only Nu changed."""
    short, long_ = _mimo(tmp_path, 3), _mimo(tmp_path, 29)
    for name, r in short["runs"].items():
        assert np.isfinite(r["peak_input"]) and r["peak_input"] < 10.0, (name, r["peak_input"])
        if r["algorithm"] == "incremental":
            assert np.abs(r["steady_state_error"]).max() < 1e-9, name
    incremental = [r for r in long_["runs"].values() if r["algorithm"] == "incremental"]
    assert len(incremental) == 2
    for r in incremental:     # diverged: non-finite, or errors 1e6 times the disturbance (0.5)
        e = np.abs(r["steady_state_error"]).max()
        assert not np.isfinite(e) or e > 5e5, e


@pytest.mark.parametrize("robot", slow_beyond(ROBOTS, keep=["fivebar"]))   # the others in test-slow
def test_validation_figures_of_every_shipped_robot(robot):
    figures = validate(robot, samples=2)
    for key, _ in CHECKS:
        assert np.isfinite(figures[key]) and 0.0 <= figures[key] < VALIDATION_BOUND, (robot, key, figures[key])


@pytest.mark.slow
def test_demo_validate_only(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli.main, ["demo", "--validate-only"])
    assert result.exit_code == 0, result.output
    assert "largest error" in result.output
    for robot in ROBOTS:
        assert robot in result.output
    assert "robot-s-curve" not in result.output.split("largest error")[1]


# ---------------------------------------------------------------------------------------------
# the benchmarks print their tables and verdicts (their times are not checked, only that the
# printed figures are consistent with one another: a ratio with its two medians, a verdict with
# its figure and its target, to the digits printed)
# ---------------------------------------------------------------------------------------------

_NUMBER = r"[0-9]+(?:\.[0-9]*)?(?:e[-+]?[0-9]+)?"


def _printed_interval(text: str) -> tuple[float, float]:
    """The interval of values that print as ``text`` (half a unit of its last digit either side)."""
    mantissa = text.split("e")[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    exponent = int(text.split("e")[1]) if "e" in text else 0
    half = 0.5 * 10.0 ** (exponent - decimals)
    return float(text) - half, float(text) + half


def _ratio_agrees(ratio: str, numerator: str, denominator: str) -> bool:
    """A printed ratio is within the printed digits of the quotient of the printed figures."""
    lo_r, hi_r = _printed_interval(ratio)
    lo_n, hi_n = _printed_interval(numerator)
    lo_d, hi_d = _printed_interval(denominator)
    if lo_d <= 0.0:
        return True  # a denominator that prints as zero bounds nothing
    return lo_r <= hi_n / lo_d and lo_n / hi_d <= hi_r


def _verdict_agrees(value: str, limit: float, verdict: str, at_most: bool = True) -> bool:
    lo, hi = _printed_interval(value)
    if lo <= limit <= hi:
        return verdict in ("met", "SHORT")  # too close to the limit to tell from the printed digits
    return verdict == ("met" if (hi < limit) == at_most else "SHORT")


def test_printed_figure_helpers():
    assert _printed_interval("0.024") == pytest.approx((0.0235, 0.0245), rel=1e-12)
    assert _printed_interval("4.35") == pytest.approx((4.345, 4.355), rel=1e-12)
    assert _printed_interval("1.5e+03") == pytest.approx((1450.0, 1550.0), rel=1e-12)
    assert _ratio_agrees("4.1", "0.097", "0.024") and not _ratio_agrees("5.1", "0.097", "0.024")
    assert _verdict_agrees("4.35", 60.0, "met") and not _verdict_agrees("4.35", 60.0, "SHORT")
    assert _verdict_agrees("61", 60.0, "SHORT") and not _verdict_agrees("61", 60.0, "met")
    assert _verdict_agrees("60", 60.0, "met") and _verdict_agrees("60", 60.0, "SHORT")


def test_bench_model_prints_its_tables_and_verdicts():
    from controllers.bench.model import TARGET_GEN_COMPILE_S, TIMED

    result = CliRunner().invoke(cli.main, ["bench", "model", "fivebar"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()  # the progress messages go to stderr
    assert lines[0].startswith("machine: ")
    assert re.fullmatch(r"robot\s+build s\s+gen s\s+cc s\s+Mr printed s", lines[2]), lines[2]
    assert re.fullmatch(rf"fivebar\s+{_NUMBER}\s+{_NUMBER}\s+{_NUMBER}\s+{_NUMBER}", lines[3]), lines[3]
    head = lines.index(next(line for line in lines if line.startswith("robot") and "function" in line))
    assert re.fullmatch(r"robot\s+function\s+C us\s+CasADi us\s+ratio", lines[head]), lines[head]
    rows = lines[head + 1:head + 1 + len(TIMED)]
    for function, line in zip(TIMED, rows):  # a row per timed function, ratio = CasADi / C
        m = re.fullmatch(rf"fivebar\s+(\w+)\s+({_NUMBER})\s+({_NUMBER})\s+({_NUMBER})", line)
        assert m and m.group(1) == function, line
        assert _ratio_agrees(m.group(4), m.group(3), m.group(2)), line
    assert lines[head + 1 + len(TIMED)] == "" and lines[head + 2 + len(TIMED)] == "targets:"
    targets = lines[head + 3 + len(TIMED):]
    assert len(targets) == 1, targets  # fivebar alone: only the generation + compilation target
    m = re.fullmatch(rf"  generation \+ compilation of 1 robots: ({_NUMBER}) s \(target <= ({_NUMBER}) s\): (met|SHORT)",
                     targets[0])
    assert m, targets[0]
    assert float(m.group(2)) == TARGET_GEN_COMPILE_S
    assert _verdict_agrees(m.group(1), TARGET_GEN_COMPILE_S, m.group(3))


@pytest.mark.slow
def test_bench_controller_python_quick_prints_its_table_and_ratios():
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "python", "--quick", "--no-robot"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()  # the progress messages go to stderr
    assert lines[0] == "backend python (numpy reference); ratio = ours / reference"
    assert re.fullmatch(r"problem\s+operation\s+median\s+reference\s+ref median\s+ratio\s+note", lines[1]), lines[1]
    assert set(lines[2]) == {"-"} and len(lines[2]) == len(lines[1])
    try:
        import control  # noqa: F401
        per_problem = 5  # solve+observer, update, steady_state (scipy and python-control), warm start
    except ImportError:
        per_problem = 4
    problems = ["siso eq31 N=10"] + [f"nx14 nu4 ny3 N={N}" for N in (10, 20, 40)] + ["nx14 nu3 ny3 N=20"]
    rows = lines[3:3 + per_problem * len(problems)]
    seen = {}
    for line in rows:
        m = re.match(rf"(.{{20}}) (.{{21}})\s+({_NUMBER})ms (.{{32}})\s+(-|{_NUMBER}ms)\s+(-|{_NUMBER})  ", line + "  ")
        assert m, line
        problem, operation, reference = m.group(1).strip(), m.group(2).strip(), m.group(4).strip()
        seen.setdefault(problem, []).append(operation)
        if reference == "-":  # no reference: no ratio
            assert m.group(5) == "-" and m.group(6) == "-", line
        elif m.group(5) == "-":  # a peer that refused the problem: no time, no ratio, and the reason
            assert m.group(6) == "-" and "peer refused: " in line, line
            assert problem.startswith("nx14 nu4 ny3"), line   # the well-posed problems are solved everywhere
        else:
            assert m.group(6) != "-", line
            assert _ratio_agrees(m.group(6), m.group(3), m.group(5)[:-2]), line
    assert list(seen) == problems
    for ops in seen.values():
        assert ops[:2] == ["solve+observer", "update"] and ops[-1] == "steady_state warm x3", ops
        assert ops[2:-1] == ["steady_state"] * (per_problem - 3), ops
    assert all(not line.strip() or "python-control" in line for line in lines[3 + len(rows):])


@pytest.mark.slow
def test_bench_controller_c_quick_prints_its_table_and_verdicts():
    from controllers.bench.compiled_loop import (MEMORY, MODEL_SHARE, P99_FACTOR, SPEEDUP, STEP_CASE, STEP_SPEEDUP,
                                                 TARGETS)
    from modelgen.description import shipped_robots

    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--quick", "--no-robot",
                                           "--no-acados"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()  # the progress messages go to stderr
    start = lines.index("backend c (compiled GPC + square-root Kalman loop, incremental, corrector-predictor, 1 kHz)")
    head = lines[start + 1]
    assert re.fullmatch(r"robot\s+model\s+N\s+Nu\s+median\s+p99\s+max\s+model\s+zoh\s+kalman\s+gpc\s+memory"
                        r"\s+numpy\s+ratio", head), head
    assert set(lines[start + 2]) == {"-"}
    expected = [(r, k, N, Nu) for r in shipped_robots() for k in ("mechanical", "global") for N in (10, 20, 40)
                for Nu in sorted({N - 1, 5})]
    rows = lines[start + 3:start + 3 + len(expected)]
    marks = {}
    for key, line in zip(expected, rows):
        m = re.fullmatch(rf"(\S+)\s+(\w+)\s+(\d+)\s+(\d+)\s+({_NUMBER})u([ +!])\s+({_NUMBER})u([ +!])\s+({_NUMBER})u"
                         rf"\s+({_NUMBER})%\s+({_NUMBER})%\s+({_NUMBER})%\s+{_NUMBER}%\s+({_NUMBER})Ki([ +!])"
                         rf"\s+({_NUMBER})ms\s+({_NUMBER})x([ +!])", line)
        assert m, line
        assert (m.group(1), m.group(2), int(m.group(3)), int(m.group(4))) == key, line
        # ratio = numpy step / C step, the C median in us and the numpy one in ms
        assert _ratio_agrees(m.group(16), m.group(15) + "e3", m.group(5)), line
        flagged = {g for g, i in (("median", 6), ("p99", 8), ("memory", 14), ("speedup", 17)) if m.group(i) != " "}
        assert flagged == (set() if key not in TARGETS else {"median", "p99", "memory", "speedup"}), line
        marks[key] = {g: m.group(i) for g, i in (("median", 6), ("p99", 8), ("memory", 14), ("speedup", 17))}
        marks[key]["figures"] = m.group(5), m.group(7), m.group(13), m.group(16)
        marks[key]["shares"] = m.group(10), m.group(11), m.group(12)
    assert lines[start + 3 + len(expected)] == ""
    block = lines.index("targets (platform-4rrr, global model, N = 10, Nu = 5 and N = 20, Nu = 19):")
    verdicts = lines[block + 1:]
    assert len(verdicts) == 4 * len(TARGETS) + 2, verdicts
    for line in verdicts:
        m = re.fullmatch(r"  (\S+) (\w+) N=(\d+) Nu=(\d+) (median|p99|speedup|memory|model\+zoh\+kalman|speedup 150): "
                         r"(.+): (met|SHORT)", line)
        assert m, line
        key = (m.group(1), m.group(2), int(m.group(3)), int(m.group(4)))
        assert key in TARGETS, line
        what, verdict = m.group(5), m.group(7)
        median, p99, memory, ratio = marks[key]["figures"]
        if what in ("model+zoh+kalman", "speedup 150"):
            assert key == STEP_CASE, line
            if what == "speedup 150":
                assert m.group(6) == f">= {STEP_SPEEDUP:g} x numpy ({float(ratio):.0f} x)", line
                assert _verdict_agrees(ratio, STEP_SPEEDUP, verdict, at_most=False), line
            else:
                # the three printed shares carry 0.05 % of rounding each
                total = sum(float(v) for v in marks[key]["shares"])
                assert m.group(6).startswith(f"<= {100 * MODEL_SHARE:g} % of the step ("), line
                if abs(total - 100 * MODEL_SHARE) > 0.2:
                    assert verdict == ("met" if total < 100 * MODEL_SHARE else "SHORT"), line
            continue
        assert marks[key][what] == ("+" if verdict == "met" else "!"), (line, marks[key])  # table and block agree
        if what == "median":
            assert m.group(6) == f"<= {TARGETS[key] * 1e6:g} us"
            assert _verdict_agrees(median, TARGETS[key] * 1e6, verdict), line
        elif what == "p99":
            assert m.group(6) == f"<= {P99_FACTOR:g} x median"
            lo, hi = _printed_interval(p99)
            mlo, mhi = _printed_interval(median)
            if hi < P99_FACTOR * mlo or lo > P99_FACTOR * mhi:
                assert verdict == ("met" if hi < P99_FACTOR * mlo else "SHORT"), line
        elif what == "speedup":
            assert m.group(6) == f">= {SPEEDUP:g} x numpy"
            assert _verdict_agrees(ratio, SPEEDUP, verdict, at_most=False), line
        else:
            assert m.group(6) == f"<= {MEMORY // 1024} KiB"
            assert _verdict_agrees(memory, MEMORY / 1024, verdict), line


# ---------------------------------------------------------------------------------------------
# gpcgen demo --backend python
# ---------------------------------------------------------------------------------------------

#: The project's criterion for the two backends on robot runs: every logged signal within 1e-9 of
#: its peak over the run (the C loop and its numpy twin round differently, and a robot run carries
#: the differences through 2500 steps of a nonlinear plant).
BACKEND_PEAK_RTOL = 1e-9


def _summary_block(stdout: str) -> list[str]:
    """The robot-s-curve table, its legend and the verdicts: from the header to the first blank line."""
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("controller ") and "RMS err mm" in line)
    end = lines.index("", start)
    return lines[start:end]


@pytest.mark.slow
def test_demo_with_the_python_backend_matches_the_c_backend(tmp_path):
    import csv

    from modelgen.description import shipped_robots

    out = tmp_path / "demo"
    result = CliRunner().invoke(cli.main, ["demo", "--backend", "python", "--out", str(out)])
    assert result.exit_code == 0, result.output
    stdout = result.stdout
    # first part: the validation table, a column per shipped robot and a row per check
    lines = stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("largest error"))
    assert lines[head].split()[2:] == ["tolerance", *shipped_robots()], lines[head]
    n = len(shipped_robots())
    for (key, _), line in zip(CHECKS, lines[head + 1:head + 1 + len(CHECKS)]):
        cells = line.split()[-2 * n:]          # a figure and its verdict per robot
        figures, verdicts = cells[0::2], cells[1::2]
        assert all(0.0 <= float(f) < VALIDATION_BOUND for f in figures), (key, line)
        assert verdicts == ["ok"] * n, (key, line)
    validation = json.loads((out / "validation.json").read_text())
    assert [r["robot"] for r in validation] == list(shipped_robots())
    # second part: the robot-s-curve table, run on the numpy reference, and its files
    assert "backend python)" in stdout
    block = _summary_block(stdout)
    assert [line.split()[0] for line in block[1:4]] == ["pid", "gpc-mechanical", "gpc-global"], block
    assert sum(line.startswith("REPRODUCED") for line in block) == 4, block
    run = out / "robot-s-curve"
    controllers = ("pid", "gpc-mechanical", "gpc-global")
    for name in [f"{c}.csv" for c in controllers] + ["summary.json", "timing.json"]:
        assert (run / name).is_file(), name
    for line in lines:
        if line.startswith("wrote ") and line.endswith(".png"):
            assert (tmp_path / line[len("wrote "):]).is_file() or pathlib.Path(line[len("wrote "):]).is_file(), line
    assert json.loads((run / "summary.json").read_text())["backend"] == "python"

    # the same run on the compiled loop
    c_out = tmp_path / "c"
    c_result = CliRunner().invoke(cli.main, ["reproduce", "robot-s-curve", "--backend", "c", "--out", str(c_out)])
    assert c_result.exit_code == 0, c_result.output
    # the summaries' figures, to the digits they print (only the backend's name differs)
    assert [line.replace("backend python)", "backend c)") for line in block] == _summary_block(c_result.stdout)
    # every logged signal within BACKEND_PEAK_RTOL of its peak
    for c in controllers:
        with open(run / f"{c}.csv") as f:
            py_rows = list(csv.reader(f))
        with open(c_out / f"{c}.csv") as f:
            c_rows = list(csv.reader(f))
        assert py_rows[0] == c_rows[0] and len(py_rows) == len(c_rows), c
        py = np.array(py_rows[1:], dtype=float)
        cc = np.array(c_rows[1:], dtype=float)
        peak = np.abs(cc).max(axis=0)
        worst = np.abs(py - cc).max(axis=0)
        bad = [(name, w, p) for name, w, p in zip(c_rows[0], worst, peak) if not w <= BACKEND_PEAK_RTOL * p]
        assert not bad, (c, bad)
