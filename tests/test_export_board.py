"""``gpcgen export --target``: the controller's memory against a board class's RAM."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

import cli
from controllers.export import board as board_module
from controllers.export.board import BoardError, board, board_fit
from controllers.export.embedded import TARGETS

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "siso-offset.toml"
RUN = "incremental-corrector-predictor-input"


def _export(tmp_path, *extra):
    return CliRunner().invoke(cli.main, ["export", str(SCENARIO), "--out", str(tmp_path / "out"),
                                                         "--controller", RUN, *extra])


def test_board_classes_are_the_bare_metal_targets_with_their_ram():
    assert board("cortex-m4f", "single").ram == 128 * 1024
    assert board("cortex-m7", "double").ram == 320 * 1024
    with pytest.raises(BoardError, match=r"^--target: unknown board class 'arm-linux'; valid: cortex-m7, cortex-m4f$"):
        board("arm-linux", "double")
    with pytest.raises(BoardError, match=r"^--target cortex-m4f: builds single precision only, not double"):
        board("cortex-m4f", "double")


@pytest.mark.parametrize("memsize, fits", [(100, True), (128 * 1024, True), (128 * 1024 + 1, False)])
def test_the_warning_line_comes_exactly_when_the_memory_exceeds_the_ram(memsize, fits):
    fit = board_fit("cortex-m4f", "single", memsize)
    lines = fit.lines()
    assert fit.fits is fits and len(lines) == (1 if fits else 2)
    assert lines[0].startswith("  target cortex-m4f: 131072 bytes of RAM (the STM32F405's")
    if not fits:
        assert lines[1] == (f"warning: the controller memory ({memsize} bytes) exceeds a cortex-m4f's RAM "
                            "(131072 bytes) by 1 bytes")


def test_export_states_the_share_and_records_it_in_the_manifest(tmp_path):
    result = _export(tmp_path, "--target", "cortex-m7")
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    ram = TARGETS["cortex-m7"].ram
    assert manifest["target"] == {"name": "cortex-m7", "ram": ram, "share": round(manifest["memsize"] / ram, 4),
                                  "fits": manifest["memsize"] <= ram}
    assert f"  target cortex-m7: {ram} bytes of RAM" in result.stdout and "warning" not in result.stderr


def test_export_warns_when_the_controller_exceeds_the_class_ram(tmp_path, monkeypatch):
    small = dataclasses.replace(TARGETS["cortex-m4f"], ram=1024)     # any controller exceeds 1 KiB
    monkeypatch.setitem(board_module.BOARDS, "cortex-m4f", small)
    result = _export(tmp_path, "--target", "cortex-m4f", "--precision", "single")
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["target"]["fits"] is False and manifest["target"]["ram"] == 1024
    excess = manifest["memsize"] - 1024
    assert f"exceeds a cortex-m4f's RAM (1024 bytes) by {excess} bytes" in result.stderr


@pytest.mark.parametrize("args, message", [
    (["--target", "cortex-m0"], "--target: unknown board class 'cortex-m0'; valid: cortex-m7, cortex-m4f"),
    (["--target", "cortex-m4f"], "--target cortex-m4f: builds single precision only, not double"),
])
def test_a_bad_target_is_refused_before_any_work(tmp_path, args, message):
    result = _export(tmp_path, *args)
    assert result.exit_code == 2 and message in result.output and not (tmp_path / "out").exists()
