"""Every figure the README's "Reproductions" section and its robot-s-curve table quote, against a run.

Each paper experiment is rerun through the command line (``gpcgen reproduce NAME --out DIR``) and
the README's numbers are parsed out of its text and compared with the run's ``summary.json`` (or
its logs) rounded to the digits the README prints. These are the project's own figures, not the
papers': the README cannot drift from the code. The robot-s-curve table block must equal, line by
line, the table the run prints.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import cli

pytestmark = pytest.mark.slow

README = Path(__file__).resolve().parents[1] / "README.md"


def _section(text: str, title: str) -> str:
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end >= 0 else len(text)]


def _flat(text: str) -> str:
    return " ".join(text.split())


REPRODUCTIONS = _flat(_section(README.read_text(), "Reproductions"))


def quoted(pattern: str) -> tuple[str, ...]:
    """The numbers the README's Reproductions section prints in ``pattern`` (a regex, groups = numbers)."""
    m = re.search(pattern, REPRODUCTIONS)
    assert m is not None, f"the README's Reproductions section no longer says {pattern!r}"
    return m.groups()


def assert_as_printed(text: str, value: float) -> None:
    """``value`` rounded to the digits of ``text`` (fixed or exponent notation) equals it."""
    if "e" in text.lower():
        mantissa = text.lower().split("e")[0]
        digits = len(mantissa.split(".")[1]) if "." in mantissa else 0
        got = f"{value:.{digits}e}"
    else:
        digits = len(text.split(".")[1]) if "." in text else 0
        got = f"{value:.{digits}f}"
    assert float(got) == float(text), f"README prints {text}, the run gives {value!r} ({got})"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """``run(name)``: the experiment's output folder and its printed text, each run once."""
    done = {}

    def get(name):
        if name not in done:
            out = tmp_path_factory.mktemp(name)
            result = CliRunner().invoke(cli.main, ["reproduce", name, "--out", str(out)])
            assert result.exit_code == 0, result.output
            done[name] = (out, json.loads((out / "summary.json").read_text()), result.output)
        return done[name]

    return get


def _claim(summary, start):
    [c] = [c for c in summary["claims"] if c["claim"].startswith(start)]
    return c


def _of(count: str) -> tuple[int, int]:
    a, b = count.split(" of ")[:2]
    return int(a), int(b.split()[0])


# -- paper 000 ---------------------------------------------------------------------------------


def test_paper_000_offsets(run):
    _, siso, _ = run("siso-offset")
    _, mimo, _ = run("mimo-offset")
    incremental = [r for s in (siso, mimo) for r in s["runs"].values() if r["algorithm"] == "incremental"]
    bound, u_text = quoted(r"incremental algorithm reaches a steady-state error below (\S+) \(rounding\) and the input "
                           r"that cancels `d` \(([\d.]+)\)")
    assert max(np.abs(r["steady_state_error"]).max() for r in incremental) < float(bound)
    for r in (r for r in siso["runs"].values() if r["algorithm"] == "incremental"):
        assert_as_printed(u_text, r["steady_state_input"][0])
    pred, corr = quoted(r"keeps an error of (\S+) \(predictor\) or (\S+) \(corrector-predictor\)")
    for r in siso["runs"].values():
        if r["algorithm"] == "absolute":
            assert_as_printed(pred if r["observer"] == "predictor" else corr, r["steady_state_error"][0])
    N, Nu = quoted(r"needs a short control horizon \(N = (\d+), Nu = (\d+)\)")
    for c in mimo["controllers"].values():
        assert (c["N"], c["Nu"]) == (int(N), int(Nu))


# -- paper 001 ---------------------------------------------------------------------------------


def test_paper_001_figures(run):
    out, s, _ = run("robot-s-curve")
    ctrl = s["controllers"]
    assert len(s["claims"]) == 4 and all(c["reproduced"] is True for c in s["claims"])
    assert "all four claims of the paper hold" in REPRODUCTIONS
    [rating] = quoted(r"within the RE 25's ([\d.]+) A continuous rating")
    for m in ctrl.values():
        assert all(float(rating) == x for x in m["max_current_A"])
    assert ctrl["gpc-global"]["current_limit_exceeded"] is False
    mech, glob = quoted(r"GPC's antagonistic torque is ([\d.]+) % and ([\d.]+) % of PID's")
    conflict = _claim(s, "the model-based design avoids")["ratio_to_pid"]
    assert_as_printed(mech, 100 * conflict["gpc-mechanical"])
    assert_as_printed(glob, 100 * conflict["gpc-global"])
    assert "under a factor of three against the 1 % criterion" in REPRODUCTIONS
    assert 1.0 < 0.01 / max(conflict.values()) < 3.0
    pid_a, mech_a = quoted(r"PID \(([\d.]+) A\) and the ideal-drive GPC \(([\d.]+) A")
    assert_as_printed(pid_a, ctrl["pid"]["peak_current_A"])
    assert_as_printed(mech_a, ctrl["gpc-mechanical"]["peak_current_A"])
    assert ctrl["pid"]["current_limit_exceeded"] and ctrl["gpc-mechanical"]["current_limit_exceeded"]
    rms, rest = quoted(r"part of PID's ([\d.]+) mm RMS error \(it stays near ([\d.]+) mm at rest after the motion\)")
    assert_as_printed(rms, 1e3 * ctrl["pid"]["rms_error_m"])
    log = np.genfromtxt(out / "pid.csv", delimiter=",", names=True)
    error = np.hypot(log["x_x"] - log["w_x"], log["x_y"] - log["w_y"])
    at_rest = log["t"] >= s["trajectory"]["t_start"] + s["trajectory"]["duration"]
    assert at_rest.sum() > 100
    assert_as_printed(rest, 1e3 * error[at_rest].mean())
    [pole] = quoted(r"triple pole at (-[\d.]+) rad/s")
    assert float(pole) == -s["pid"]["w0"]
    [tol] = quoted(r"Kalman iteration stops when the filter gain changes by less than (\S+) relative")
    assert float(tol) == s["kalman"]["tol"]


def test_robot_s_curve_table_block(run):
    """The README's printed block equals what the run prints: the table line by line, the verdicts
    as the beginning of each printed verdict line (the run adds each claim's figures after it)."""
    _, _, printed = run("robot-s-curve")
    text = README.read_text()
    start = text.index("It prints (on the development machine):")
    block = text[text.index("```\n", start) + 4:text.index("\n```", text.index("```\n", start) + 4)].splitlines()
    lines = printed.splitlines()
    table = [b for b in block if not b.startswith(("REPRODUCED", "NOT REPRODUCED"))]
    verdicts = [b for b in block if b.startswith(("REPRODUCED", "NOT REPRODUCED"))]
    assert table[0].startswith("controller") and len(table) == 5 and len(verdicts) == 4
    i = lines.index(table[0])
    assert lines[i:i + len(table)] == table
    printed_verdicts = [line for line in lines if line.startswith(("REPRODUCED", "NOT REPRODUCED"))]
    assert len(printed_verdicts) == len(verdicts)
    for readme_line, line in zip(verdicts, printed_verdicts):
        assert line == readme_line or line.startswith(readme_line + ":"), (readme_line, line)


# -- identification ----------------------------------------------------------------------------


def test_identification_figures(run):
    _, s, _ = run("robot-identify")
    assert s["identification"]["estimator"] == "instrumental variables"
    assert "The fit is by instrumental variables" in REPRODUCTIONS
    base = s["base_parameters"]
    within, total = quoted(r"(All|\d+ of the) (\d+) base parameters are within three of their stated deviations")
    assert int(total) == len(base)
    inside = sum(abs(b["error_over_std"]) <= 3 for b in base)
    assert inside == (len(base) if within == "All" else int(within.split()[0]))
    name, z = quoted(r"the largest `(\w+)` at ([\d.]+)")
    worst = max(base, key=lambda b: abs(b["error_over_std"]))
    assert worst["name"] == name
    assert_as_printed(z, abs(worst["error_over_std"]))
    lo, hi = quoted(r"friction coefficients within ([\d.]+) to ([\d.]+) %")
    friction = [100 * abs(b["error"]) / b["plant"] for b in base if b["name"].startswith(("fv_", "fc_"))]
    assert_as_printed(lo, min(friction))
    assert_as_printed(hi, max(friction))
    n, i = s["gpc_global"]["nominal"], s["gpc_global"]["identified"]
    texts = quoted(r"RMS tracking error falls from ([\d.]+) mm to ([\d.]+) mm \(peak ([\d.]+) to ([\d.]+) mm\), "
                   r"while its peak orientation error rises from ([\d.]+) to ([\d.]+) mrad, at ([\d.]+) % more RMS "
                   r"current \(([\d.]+) to ([\d.]+) A; peak ([\d.]+) to ([\d.]+) A, within the ([\d.]+) A rating\) "
                   r"and ([\d.]+) % more copper loss \(([\d.]+) to ([\d.]+) J\)")
    values = (1e3 * n["rms_error_m"], 1e3 * i["rms_error_m"], 1e3 * n["peak_error_m"], 1e3 * i["peak_error_m"],
              1e3 * n["peak_orientation_error_rad"], 1e3 * i["peak_orientation_error_rad"],
              100 * (i["rms_current_A"] / n["rms_current_A"] - 1), n["rms_current_A"], i["rms_current_A"],
              n["peak_current_A"], i["peak_current_A"])
    for text, value in zip(texts, values):
        assert_as_printed(text, value)
    import modelgen

    rating = {j.drive.max_current for j in modelgen.load("platform-4rrr").description.driven_joints}
    assert rating == {float(texts[11])} and max(n["peak_current_A"], i["peak_current_A"]) <= float(texts[11])
    for text, value in zip(texts[12:], (100 * (i["copper_loss_J"] / n["copper_loss_J"] - 1), n["copper_loss_J"],
                                        i["copper_loss_J"])):
        assert_as_printed(text, value)
    (kept,) = quoted(r"The fit kept (\d+) of the log's samples")
    assert int(kept) == s["identification"]["samples"]
    held = s["identification"]["consistency_active"]
    assert ("held no body at its floor" in REPRODUCTIONS) == (not held)
    (cond,) = quoted(r"the excitation's condition number ([\d.]+)\)")
    assert_as_printed(cond, s["excitation"]["condition_number"])


# -- paper 002 ---------------------------------------------------------------------------------


def test_paper_002_noise(run):
    _, s, _ = run("mapc-noise")
    assert "50 noise seeds where stated" in REPRODUCTIONS and s["seeds"] == 50
    c = _claim(s, "MAPC (non-adaptive")
    assert c["confirmed"] is True
    m_mean, m_sd, g_mean, g_sd, ratio, better, seeds = quoted(
        r"confirmed: MAPC beats GPC with C estimated under noise, but with a sum of absolute errors "
        r"\(samples 50-200\) of ([\d.]+) \+- ([\d.]+) against ([\d.]+) \+- ([\d.]+), a ratio of ([\d.]+) "
        r"\(MAPC better in (\d+) of (\d+) seeds\)")
    r = c["reproduction"]
    assert s["sae_window"] == [50, 200]
    for text, value in ((m_mean, r["sae_mapc"]["mean"]), (m_sd, r["sae_mapc"]["std"]),
                        (g_mean, r["sae_gpc"]["mean"]), (g_sd, r["sae_gpc"]["std"]), (ratio, r["ratio"]["mean"])):
        assert_as_printed(text, value)
    assert _of(r["mapc_better_in"]) == (int(better), int(seeds))
    assert _claim(s, "the SAE ratio MAPC / GPC is 0.73")["confirmed"] is False
    [sens] = quoted(r"with `P\(0\) = 100 I` instead of `I` it is ([\d.]+) \(shipped as a sensitivity run")
    assert_as_printed(sens, _claim(s, "MAPC performs better under noise than GPC with C estimated, RELS P(0) = 100 I")
                      ["reproduction"]["ratio"]["mean"])


def test_paper_002_tracking(run):
    out, s, _ = run("mapc-tracking")
    assert "confirmed: exact knowledge of the load model cancels the disturbance; adaptive tracking settles" \
        in REPRODUCTIONS
    [c] = s["claims"]
    assert c["confirmed"] is True
    [peak] = quoted(r"\|y\| reaches ([\d.]+) in the first 100 samples")
    log = np.genfromtxt(out / "mapc-tracking.csv", delimiter=",", names=True)
    assert log["t"][99] == 99.0
    assert_as_printed(peak, np.abs(log["y_mapc"][:100]).max())


def test_paper_002_load(run):
    _, s, _ = run("mapc-load")
    assert _claim(s, "exact knowledge of the load model")["confirmed"] is True
    c = _claim(s, "residual modelling")
    assert c["confirmed"] is False and "not reproduced: residual modelling matching exact" in REPRODUCTIONS
    none, exact, resid, gap, ratio, mean, sd = quoted(
        r"Sum of absolute errors ([\d.]+) \(no prior information\), ([\d.]+) \(exact\), ([\d.]+) \(residual "
        r"modelling\): it closes (\d+) % of the gap, ratio ([\d.]+) to exact \(([\d.]+) \+- ([\d.]+) over random")
    r = c["reproduction"]
    for text, value in ((none, r["sae_nominal"]["no-prior"]), (exact, r["sae_nominal"]["exact"]),
                        (resid, r["sae_nominal"]["residual"]), (gap, 100 * r["gap_closed_nominal"]),
                        (ratio, r["ratio_residual_to_exact_nominal"]),
                        (mean, r["ratio_residual_to_exact_over_seeds"]["mean"]),
                        (sd, r["ratio_residual_to_exact_over_seeds"]["std"])):
        assert_as_printed(text, value)


def test_paper_002_mismatch(run):
    """Also the README's claim that the loop fails on differenced identification data."""
    _, s, _ = run("mapc-mismatch")
    raw = _claim(s, "satisfactory control under model-process mismatch (adaptive MAPC, raw data)")
    diff = _claim(s, "satisfactory control under model-process mismatch (adaptive MAPC, differenced data)")
    assert raw["confirmed"] is False and "not confirmed: satisfactory control under model-process mismatch" \
        in REPRODUCTIONS
    bounded, runs, overshoot, settled, of = quoted(
        r"The loop stays bounded in (\d+) of (\d+) runs and every later plateau settles, but the first "
        r"closed-loop plateau after commissioning oscillates \(overshoot up to (\d+) %\) and settles in (\d+) of "
        r"(\d+) runs")
    r = raw["reproduction"]
    assert _of(r["bounded_runs"]) == (int(bounded), int(runs))
    first, *later = r["by_plateau"]
    assert all(_of(p["settled_runs"]) == (int(runs), int(runs)) for p in later)
    assert_as_printed(overshoot, 100 * r["overshoot"]["max"])
    assert _of(first["settled_runs"]) == (int(settled), int(of))
    # "on differenced instead of raw identification data the loop fails": no run is satisfactory
    assert "on differenced instead of raw identification data the loop fails" in REPRODUCTIONS
    assert diff["confirmed"] is False
    assert _of(diff["reproduction"]["satisfactory_runs"])[0] == 0
