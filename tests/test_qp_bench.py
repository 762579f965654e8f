"""The constrained rows of ``gpcgen bench controller --backend c`` are printed (their times are not checked).

The quick mode of the constrained benchmark runs through the command line: the table of the
compiled loop's constrained steps (no, few and many active bounds), the peers' table (DAQP and
OSQP on the same QPs), the peers' agreement with our solution and the target verdicts must be
printed. Times are figures, never asserted; the agreement is checked, since it is not a time.
"""

from __future__ import annotations

import importlib.util
import re

import pytest
from click.testing import CliRunner

import cli
from controllers.bench.qp_peers import AGREEMENT, CASES, SIZES

missing = [name for name in ("daqp", "osqp") if importlib.util.find_spec(name) is None]
#: a real run of the benchmark (about 20 s): in test-slow, with the other benchmark runs
pytestmark = [pytest.mark.skipif(bool(missing), reason=f"{', '.join(missing)} not installed (the bench extra)"),
              pytest.mark.slow]

@pytest.fixture(scope="module")
def output() -> str:
    result = CliRunner().invoke(cli.main, ["bench", "controller", "--backend", "c", "--quick", "--no-robot",
                                           "--rows", "constrained"])
    assert result.exit_code == 0, result.output
    return result.output


def test_constrained_rows_are_printed(output):
    for N, Nu in SIZES:
        for case in ("unconstrained", *CASES):
            assert re.search(rf"^\s*{N}\s+{Nu}\s+{case}\s", output, re.M), f"no row N={N} Nu={Nu} {case}"
    assert "active med/max" in output and "iter med/max" in output


def test_active_set_sizes_match_the_case_names(output):
    """'none' never solves a QP; 'few' and 'many' do, 'many' at more samples."""
    ran = {}
    for m in re.finditer(r"^\s*(\d+)\s+(\d+)\s+(none|few|many)\s+\S+\s+\S+\s+(\d+)/(\d+)", output, re.M):
        ran[(int(m[1]), int(m[2]), m[3])] = int(m[4])
    for N, Nu in SIZES:
        assert ran[(N, Nu, "none")] == 0
        assert 0 < ran[(N, Nu, "few")] < ran[(N, Nu, "many")]


def test_peers_table_and_agreement(output):
    assert "DAQP own" in output and "OSQP own" in output
    lines = [ln for ln in output.splitlines() if ln.startswith("agreement ")]
    assert len(lines) == 2 * len(SIZES), output
    for ln in lines:
        diffs = [float(x) for x in re.findall(r"\| = ([0-9.e+-]+)", ln)]
        assert len(diffs) == 2 and max(diffs) <= AGREEMENT, ln
        assert f"(<= {AGREEMENT:g}: yes)" in ln


def test_target_verdicts(output):
    verdicts = re.findall(r"^  N=\d+ Nu=\d+ .*: (met|SHORT)$", output, re.M)
    text = output[output.index("targets (constrained):"):]
    assert "no bound active" in text and "bounds active" in text and "faster than DAQP" in text
    assert len(verdicts) == len(SIZES) + 2 + 2 * len(SIZES)
