"""Command-line wiring that spans packages."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

import cli

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def test_simulate_runs_a_paper_002_experiment_file(tmp_path):
    result = CliRunner().invoke(cli.main, ["simulate", str(SCENARIOS / "mapc-tracking.toml"),
                                           "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary and "mapc-tracking.csv" in result.output


def test_simulate_of_a_missing_file_is_a_clear_error(tmp_path):
    result = CliRunner().invoke(cli.main, ["simulate", str(tmp_path / "nope.toml")])
    assert result.exit_code == 2
    assert "nope.toml" in result.output and "Traceback" not in result.output


def test_simulate_backends_write_the_same_summary(tmp_path):
    runner = CliRunner()
    summaries = {}
    for backend in ("python", "c"):
        out = tmp_path / backend
        result = runner.invoke(cli.main, ["simulate", str(SCENARIOS / "siso-offset.toml"),
                                          "--backend", backend, "--out", str(out)])
        assert result.exit_code == 0, result.output
        assert f"backend {backend}" in result.output
        summaries[backend] = json.loads((out / "summary.json").read_text())
    assert summaries["c"]["backend"] == "c"

    def numbers(tree, path=""):
        if isinstance(tree, dict):
            for k, v in tree.items():
                if k != "backend":
                    yield from numbers(v, f"{path}.{k}")
        elif isinstance(tree, list):
            for i, v in enumerate(tree):
                yield from numbers(v, f"{path}[{i}]")
        elif isinstance(tree, float):
            yield path, tree

    py = dict(numbers(summaries["python"]))
    c = dict(numbers(summaries["c"]))
    assert py and set(py) <= set(c)
    for key, value in py.items():
        if key.endswith("time_of_max_output_difference"):
            # the argmax of a difference that ends on a plateau: ties broken by rounding, so the
            # time may move by a sample; the maximum itself is compared below like every figure
            assert abs(c[key] - value) <= summaries["python"]["Ts"] + 1e-9, key
            continue
        assert abs(c[key] - value) <= 1e-8 * max(1.0, abs(value)), key


def test_paper_002_experiments_refuse_the_c_backend():
    result = CliRunner().invoke(cli.main, ["reproduce", "mapc-tracking", "--backend", "c"])
    assert result.exit_code == 2 and "no C backend" in result.output


def _every_command(group, path=()):
    """(path, command) of every leaf command of the CLI."""
    import click

    for name, command in sorted(group.commands.items()):
        if isinstance(command, click.Group):
            yield from _every_command(command, (*path, name))
        else:
            yield (*path, name), command


def test_usage_errors_are_one_line_with_status_2_on_every_command():
    runner = CliRunner()
    leaves = list(_every_command(cli.main))
    assert len(leaves) >= 10  # models, inspect, generate, validate, simulate, reproduce, demo, export, bench ...
    for path, _ in leaves:
        result = runner.invoke(cli.main, [*path, "--no-such-option"])
        assert result.exit_code == 2, (path, result.output)
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and "--no-such-option" in lines[0], (path, result.output)
        assert lines[0].startswith("error: ") and " ".join(path) in lines[0], (path, lines[0])
    unknown = runner.invoke(cli.main, ["no-such-command"])
    assert unknown.exit_code == 2 and len(unknown.output.strip().splitlines()) == 1, unknown.output


def test_help_and_version_still_exit_0():
    runner = CliRunner()
    assert runner.invoke(cli.main, ["--help"]).exit_code == 0
    assert runner.invoke(cli.main, ["export", "--help"]).exit_code == 0
    version = runner.invoke(cli.main, ["--version"])
    assert version.exit_code == 0 and "version" in version.output
