"""One reader for every file: robot files and scenario files of each kind are refused alike.

A file that is not text (a byte-order mark, a NUL byte, Latin-1 bytes) or not TOML is refused
through the command line with exit status 2 and one line on stderr naming the file, the key
(``(encoding)``, ``(syntax)``) and the reason, in the same words for a robot file
(``gpcgen inspect``) as for a scenario file (``gpcgen simulate``). The byte offsets the messages
name are computed here from the bytes the test writes. An unknown key in a scenario of any kind
gets the "did you mean" hint and the keys its table takes.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from click.testing import CliRunner

import cli
from controllers.experiments.scenario_file import read_scenario_file
from modelgen.description import RobotFileError, load_description, parse_description
from modelgen.tomltable import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
ROBOT = ROOT / "modelgen" / "robots" / "fivebar.toml"
SCENARIOS = {kind: ROOT / "scenarios" / f"{name}.toml"
             for kind, name in (("lti", "siso-offset"), ("robot", "robot-s-curve"), ("mapc", "mapc-tracking"))}


def with_bom(data: bytes) -> tuple[bytes, str]:
    return b"\xef\xbb\xbf" + data, r"the file starts with a UTF-8 byte-order mark; save it as UTF-8 without one"


def with_nul(data: bytes) -> tuple[bytes, str]:
    at = data.index(b"\n") + 1          # the start of the second line
    return data[:at] + b"\x00" + data[at:], rf"not a text file: a NUL byte at byte {at}"


def with_latin1(data: bytes) -> tuple[bytes, str]:
    comment = "# M\u00fcller's robot\n".encode("latin-1")
    bad = data.index(b"\n") + 1 + comment.index(b"\xfc")
    at = data.index(b"\n") + 1
    return data[:at] + comment + data[at:], rf"not UTF-8 text \(byte {bad} is 0xfc\)"


def with_bad_syntax(data: bytes) -> tuple[bytes, str]:
    line = data.count(b"\n", 0, data.index(b"\n[")) + 2   # the first table header's line
    return data.replace(b"\n[", b"\n[[", 1), rf"not valid TOML: .*\(at line {line}, column \d+\)"


CORRUPTIONS = {"bom": (with_bom, "(encoding)"), "nul": (with_nul, "(encoding)"),
               "latin1": (with_latin1, "(encoding)"), "syntax": (with_bad_syntax, "(syntax)")}


def run(*args):
    return CliRunner().invoke(cli.main, list(args), catch_exceptions=True)


def refusal(result, file: Path, key: str) -> str:
    """The reason of a one-line refusal 'error: <file>: <key>: <reason>', exit 2, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.output and result.stdout == ""
    message = result.stderr.rstrip("\n")
    assert "\n" not in message, message
    prefix = f"error: {file}: {key}: "
    assert message.startswith(prefix), (message, prefix)
    return message[len(prefix):]


@pytest.mark.parametrize("corruption", CORRUPTIONS)
def test_robot_file_that_is_not_text_or_not_toml(corruption, tmp_path):
    corrupt, key = CORRUPTIONS[corruption]
    data, pattern = corrupt(ROBOT.read_bytes())
    path = tmp_path / "robot.toml"
    path.write_bytes(data)
    reason = refusal(run("inspect", str(path)), path, key)
    assert re.fullmatch(pattern, reason), (reason, pattern)
    with pytest.raises(RobotFileError) as info:
        load_description(path)
    assert (info.value.file, info.value.key, info.value.reason) == (str(path), key, reason)


@pytest.mark.parametrize("kind", SCENARIOS)
@pytest.mark.parametrize("corruption", CORRUPTIONS)
def test_scenario_file_that_is_not_text_or_not_toml(corruption, kind, tmp_path):
    corrupt, key = CORRUPTIONS[corruption]
    data, pattern = corrupt(SCENARIOS[kind].read_bytes())
    path = tmp_path / f"{kind}.toml"
    path.write_bytes(data)
    reason = refusal(run("simulate", str(path), "--out", str(tmp_path / "out")), path, key)
    assert re.fullmatch(pattern, reason), (reason, pattern)
    assert not (tmp_path / "out").exists()
    with pytest.raises(ScenarioError) as info:
        read_scenario_file(path)
    assert (info.value.key, info.value.reason) == (key, reason)


@pytest.mark.parametrize("corruption", ["bom", "nul", "latin1"])
def test_robot_and_scenario_files_are_refused_in_the_same_words(corruption, tmp_path):
    """The same bad bytes in front of a robot file and of a scenario file: the same key and reason."""
    corrupt, key = CORRUPTIONS[corruption]
    reasons = []
    for name, source, command in (("r.toml", ROBOT, "inspect"), ("s.toml", SCENARIOS["lti"], "simulate")):
        # the same first line for both, so that the offsets agree
        data = b"# a comment line\n" + source.read_bytes()
        path = tmp_path / name
        path.write_bytes(corrupt(data)[0])
        reasons.append(refusal(run(command, str(path)), path, key))
    assert reasons[0] == reasons[1]


def test_text_given_directly_is_checked_like_a_file():
    """parse_description checks the UTF-8 bytes of its text: a BOM, a NUL and a lone surrogate."""
    text = ROBOT.read_text(encoding="utf-8")
    for bad, pattern in (("\ufeff" + text, r"byte-order mark"), (text.replace("\n", "\n\x00", 1), r"NUL byte"),
                         (text.replace("\n", "\n# \udcfc\n", 1), r"not UTF-8 text")):
        with pytest.raises(RobotFileError) as info:
            parse_description(bad, file="given.toml")
        assert info.value.key == "(encoding)" and re.search(pattern, info.value.reason), info.value


# (kind, replaced text, replacement, key, reason): one unknown key per kind, next to the key it
# was meant to be, and the same key misspelt alone (then the key it should be is missing)
MISSPELT = [
    ("lti", "lambda = 0.01", "lambda = 0.01\nlamda = 0.01", "controller[0].lamda",
     "unknown key (did you mean 'lambda'?); expected one of: "),
    ("robot", "[gpc.global]\nN = 20", "[gpc.global]\nN = 20\nlamda = 0.1", "gpc.global.lamda",
     "unknown key (did you mean 'lambda'?); expected one of: "),
    ("mapc", "samples = 300", "samples = 300\nsampels = 3", "experiment.sampels",
     "unknown key (did you mean 'samples'?); expected one of: "),
    ("lti", "lambda = 0.01", "lamda = 0.01", "controller[0].lambda",
     "required key is missing (is 'lamda' a misspelling of it?)"),
    ("mapc", "samples = 300", "sampels = 300", "experiment.samples",
     "required key is missing (is 'sampels' a misspelling of it?)"),
]


@pytest.mark.parametrize("kind, old, new, key, reason", MISSPELT, ids=[f"{m[0]}-{m[3]}" for m in MISSPELT])
def test_misspelt_scenario_key_gets_a_hint(kind, old, new, key, reason, tmp_path):
    text = SCENARIOS[kind].read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / f"{kind}.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    got = refusal(run("simulate", str(path), "--out", str(tmp_path / "out")), path, key)
    assert got.startswith(reason), (got, reason)
    if "expected one of" in reason:
        # the list names the key it was meant to be among the keys the table takes
        meant = re.search(r"did you mean '(\w+)'", reason).group(1)
        assert meant in got[len(reason):].split(", ")
    assert not (tmp_path / "out").exists()
