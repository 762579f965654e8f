"""Fuzz of the robot and scenario loaders: random mutations of the shipped files.

Keys deleted, duplicated and retyped, numbers made extreme (1e308, -0.0, 1e-320, huge integers,
inf, nan), values swapped for tables or strings, and random bytes spliced into the text. Every
outcome must be a successful load (for a robot, a model finite at rest at home) or one of the
project's errors (:class:`modelgen.errors.GpcgenError`) with a one-line message. No other
exception, no multi-line message. A seeded generator keeps every case reproducible.
"""

from __future__ import annotations

import random
import tomllib

import numpy as np
import pytest

from controllers.experiments import registry
from controllers.experiments.scenario_file import SCENARIO_DIR
from modelgen.description import ROBOTS_DIR, parse_description
from modelgen.errors import GpcgenError
from modelgen.model import build

EXTREMES = ["1e308", "-1e308", "-0.0", "1e-320", "0", "-1", "123456789012345678901234567890", "inf", "-inf",
            "nan", "true", '"x"', "[]", "{}", "[1e308, 1e308]", "1.5"]


def _mutate_text(text: str, rng: random.Random) -> str:
    lines = text.splitlines()
    kind = rng.randrange(6)
    i = rng.randrange(len(lines))
    if kind == 0:                                   # delete a line (a key or a table header)
        del lines[i]
    elif kind == 1:                                 # duplicate a line
        lines.insert(i, lines[i])
    elif kind == 2 and "=" in lines[i]:             # retype or make a value extreme
        key = lines[i].split("=", 1)[0]
        lines[i] = f"{key}= {rng.choice(EXTREMES)}"
    elif kind == 3:                                 # random bytes spliced in
        pos = rng.randrange(len(text))
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 6))).decode("latin-1")
        return text[:pos] + junk + text[pos:]
    elif kind == 4 and "=" in lines[i]:             # a number scaled far away
        key, value = lines[i].split("=", 1)
        try:
            x = float(value.split("#")[0])
            lines[i] = f"{key}= {x * rng.choice([1e300, 1e-300, -1.0, 0.0])!r}"
        except ValueError:
            lines[i] = f"{key}= {rng.choice(EXTREMES)}"
    else:                                           # an unknown key in some table
        lines.insert(i, f"unknown_{rng.randrange(100)} = 1")
    return "\n".join(lines) + "\n"


def _one_line(exc: BaseException) -> bool:
    return "\n" not in str(exc).strip() and bool(str(exc).strip())


@pytest.mark.slow
def test_robot_loader_fuzz():
    rng = random.Random(20261214)
    texts = [p.read_text(encoding="utf-8") for p in sorted(ROBOTS_DIR.glob("*.toml"))]
    loaded = built = 0
    for case in range(1500):
        text = _mutate_text(rng.choice(texts), rng)
        try:
            desc = parse_description(text, file=f"case{case}.toml")
        except GpcgenError as exc:
            assert _one_line(exc), (case, str(exc))
            continue
        loaded += 1
        if built >= 150:                            # building is slow: the first 150 that load
            continue
        try:
            model = build(desc)
        except GpcgenError as exc:
            assert _one_line(exc), (case, str(exc))
            continue
        built += 1
        X = np.concatenate([model.home, np.zeros(model.dof)])
        assert all(np.all(np.isfinite(np.array(a, dtype=float))) for a in model.exact_linearization(X)), case
    assert loaded > 50 and built > 20  # the mutations leave many files valid: the success path is exercised


@pytest.mark.slow
def test_scenario_loader_fuzz(tmp_path):
    import shutil

    rng = random.Random(1214)
    shutil.copytree(SCENARIO_DIR / "robots", tmp_path / "robots")
    texts = [p.read_text(encoding="utf-8") for p in sorted(SCENARIO_DIR.glob("*.toml"))]
    loaded = 0
    for case in range(1500):
        path = tmp_path / f"case{case % 10}.toml"
        path.write_bytes(_mutate_text(rng.choice(texts), rng).encode("utf-8", "surrogateescape")
                         if rng.random() < 0.9 else bytes(rng.randrange(256) for _ in range(200)))
        try:
            registry.load(path)
            loaded += 1
        except GpcgenError as exc:
            assert _one_line(exc), (case, str(exc))
    assert loaded > 50


def test_mutations_are_not_all_syntax_errors():
    """The generator really produces loadable mutations (a control for the fuzz tests above)."""
    rng = random.Random(0)
    text = (ROBOTS_DIR / "fivebar.toml").read_text(encoding="utf-8")
    parsed = sum(1 for _ in range(200) if _parses(_mutate_text(text, rng)))
    assert 20 < parsed < 200


def _parses(text: str) -> bool:
    try:
        tomllib.loads(text)
        return True
    except tomllib.TOMLDecodeError:
        return False


@pytest.mark.slow
def test_cli_refusals_of_fuzzed_files_are_one_line(tmp_path, monkeypatch):
    """Through the command line: a fuzzed robot file is shown or refused in one line (exit 2, no traceback)."""
    from click.testing import CliRunner

    import cli

    monkeypatch.chdir(tmp_path)
    rng = random.Random(7)
    texts = [p.read_text(encoding="utf-8") for p in sorted(ROBOTS_DIR.glob("*.toml"))]
    refusals = 0
    for case in range(50):
        path = tmp_path / "robot.toml"
        path.write_text(_mutate_text(rng.choice(texts), rng), encoding="utf-8", errors="surrogateescape")
        res = CliRunner().invoke(cli.main, ["inspect", str(path), "--no-model"])
        assert res.exit_code in (0, 2) and "Traceback" not in res.output, (case, res.output)
        if res.exit_code == 2:
            refusals += 1
            assert len([ln for ln in res.output.splitlines() if ln.strip()]) == 1, (case, res.output)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.toml"]  # nothing written
    assert 0 < refusals < 50
