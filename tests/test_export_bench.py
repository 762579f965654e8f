"""``gpcgen bench export`` prints its tables and verdicts (its times are figures, never checked).

The format is checked fast on made-up figures (a case that meets every target and one short of
them); the command itself, which needs the ARM toolchains and qemu-arm, runs in the embedded set.
"""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

import cli
from controllers.bench import export_folder as eb
from controllers.bench.qp_peers import EXPORT_CASE, EXPORT_MEMORY

_NUMBER = r"\d+(?:\.\d+)?"


def _result(median=15.0, first=40.0, peak=60.0, ram=40_000, text=70_000, single=True,
            constrained=(50_000, 60_000)) -> dict:
    precisions = ["double", "single"] if single else ["double"]
    host = {p: {"samples": 801, "median_us": median, "p99_us": 1.2 * median, "max_us": peak, "first_us": first,
                "pinned": True} for p in precisions}
    builds = []
    for target, precision in eb.BUILDS:
        if precision not in precisions:
            continue
        b = {"target": target, "precision": precision, "program": {"text": text, "data": 1000, "bss": ram + 2000},
             "heap_references": {}}
        if target != "arm-linux":
            b["static_ram"] = ram if precision == "single" else 2 * ram
        builds.append(b)
    out = {"case": {"scenario": "robot-s-curve", "controller": "gpc-global", "N": 10, "Nu": 5, "samples": 801,
                    "memsize": 2 * ram},
           "precisions": precisions, "host": host, "builds": builds,
           "qemu": {p: 1e-12 for p in precisions}, "single_deviation": 1e-5 if single else None}
    if constrained is not None:
        memsize, total = constrained
        out["constrained"] = {"scenario": EXPORT_CASE[0], "controller": EXPORT_CASE[1], "memsize": memsize,
                              "program": {"text": text, "data": 1000, "bss": total - 1000}, "ram": total,
                              "heap_references": {}}
    out["targets"] = eb.evaluate_targets(out)
    return out


def check_format(text: str) -> dict:
    """Parse the printed report; returns ``{(target name, precision): verdict}`` after checking every line."""
    lines = text.splitlines()
    assert re.fullmatch(r"exported controller: \S+ \S+, N = \d+, Nu = \d+, \d+ samples, memory \d+ bytes",
                        lines[0]), lines[0]
    start = lines.index("host step time of the exported example (gpcgen_step, us, first step included in max)")
    assert re.fullmatch(r"precision\s+median\s+p99\s+max\s+first", lines[start + 1])
    i = start + 3
    while lines[i].startswith(("double", "single")):
        assert re.fullmatch(rf"(double|single)(\s+{_NUMBER}u){{4}}", lines[i]), lines[i]
        i += 1
    assert lines[i] in ("pinned to core 0 (taskset)", "not pinned (taskset is not installed)")
    start = lines.index("ARM builds (linked program, bytes)")
    assert re.fullmatch(r"target\s+precision\s+text\s+data\s+bss\s+static RAM\s+heap", lines[start + 1])
    i = start + 3
    seen = []
    while lines[i]:
        m = re.fullmatch(r"(cortex-m7|cortex-m4f|arm-linux)\s+(double|single)(\s+\d+){3}\s+(\d+|-)\s+(none|USED)",
                         lines[i])
        assert m, lines[i]
        seen.append((m.group(1), m.group(2)))
        i += 1
    assert seen == [b for b in eb.BUILDS if b in seen]
    constrained = [line for line in lines if line.startswith("constrained export: ")]
    for line in constrained:
        assert re.fullmatch(r"constrained export: \S+ \S+, single, memory \d+ bytes; cortex-m4f firmware text \d+, "
                            r"data \d+, bss \d+, RAM in all \d+ bytes, heap (none|USED)", line), line
    block = lines.index("targets:")
    verdicts = {}
    for line in lines[block + 1:]:
        m = re.fullmatch(r"  (first step|max step|static RAM|M7 text|constrained memory|constrained M4F RAM) "
                         r"\((double|single)\): (<= .+?): (.+): "
                         r"(met|SHORT|n/a)", line)
        assert m, line
        verdicts[(m.group(1), m.group(2))] = m.group(5)
    assert {name for name, _ in verdicts} == set(eb.TARGET_NAMES)
    return verdicts


def test_report_of_a_case_that_meets_every_target():
    verdicts = check_format(eb.format_export_bench(_result()))
    assert set(verdicts.values()) == {"met"}, verdicts
    assert len(verdicts) == 2 * 2 + 2 + 2  # first and max step per precision, RAM, text, the constrained two


def test_report_of_a_case_short_of_every_target():
    r = _result(first=eb.FIRST_FACTOR * 15.0 + 1, peak=eb.MAX_FACTOR * 15.0 + 1, ram=eb.RAM_LIMIT + 1,
                text=eb.TEXT_LIMIT + 1, constrained=(EXPORT_MEMORY + 1, eb.M4F_RAM_LIMIT + 1))
    verdicts = check_format(eb.format_export_bench(r))
    assert set(verdicts.values()) == {"SHORT"}, verdicts


def test_report_without_a_single_build_says_what_is_not_measured():
    text = eb.format_export_bench(_result(single=False))
    verdicts = check_format(text)
    assert verdicts[("static RAM", "single")] == "n/a"
    assert "single vs double (host): not measured" in text


@pytest.mark.embedded
def test_bench_export_quick_prints_its_tables_and_verdicts():
    from conftest import require_tool
    from controllers.export import embedded as em

    for target in em.TARGETS.values():
        for tool in target.tools():
            require_tool(tool)
    result = CliRunner().invoke(cli.main, ["bench", "export", "--quick"])
    assert result.exit_code == 0, result.output
    verdicts = check_format(result.stdout)
    assert verdicts[("M7 text", "double")] in ("met", "SHORT")
    assert verdicts[("constrained M4F RAM", "single")] in ("met", "SHORT")  # the firmware was linked and sized


def test_report_without_the_constrained_firmware_says_it_is_not_measured():
    text = eb.format_export_bench(_result(constrained=None))
    verdicts = check_format(text)
    assert verdicts[("constrained memory", "single")] == verdicts[("constrained M4F RAM", "single")] == "n/a"
    assert "constrained export: " not in text


def test_the_constrained_limits_are_inclusive():
    verdicts = check_format(eb.format_export_bench(_result(constrained=(EXPORT_MEMORY,
                                                                         eb.M4F_RAM_LIMIT + 1))))
    assert verdicts[("constrained memory", "single")] == "met"
    assert verdicts[("constrained M4F RAM", "single")] == "SHORT"
