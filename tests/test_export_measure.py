"""The export's size and stack measurement (controllers/export/measure.py) and its cache.

A small folder written here (two sources, a header one of them includes, a pointer call) is
measured with an empty cache and again from the cache: the figures are the same, also for a copy
of the folder at another path; a change to the header misses the cache for the file that
includes it and only for that file; a cache entry that cannot be read is measured again.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from controllers.export import measure
from conftest import require_tool

HEADER = "#ifndef H_H\n#define H_H\n#define WIDTH {width}\nint leaf(int x);\n#endif\n"
LEAF = '#include "h.h"\nint leaf(int x)\n{\n    volatile int a[WIDTH];\n    a[0] = x;\n    return a[0] + 1;\n}\n'
ENTRY = ('#include "h.h"\nint entry(int x);\nint entry(int x)\n{\n    volatile int b[8];\n    b[0] = leaf(x);\n'
         '    return b[0];\n}\n')
ALONE = "int alone(int x);\nint alone(int x)\n{\n    return 2 * x;\n}\n"
SOURCES = {"lib": ["src/leaf.c", "src/entry.c"], "other": ["alone.c"]}


def _folder(root: Path, width: int = 16) -> Path:
    (root / "inc").mkdir(parents=True)
    (root / "src").mkdir()
    (root / "inc" / "h.h").write_text(HEADER.format(width=width))
    (root / "src" / "leaf.c").write_text(LEAF)
    (root / "src" / "entry.c").write_text(ENTRY)
    (root / "alone.c").write_text(ALONE)
    return root


def _measure(folder: Path, cache: Path) -> dict:
    return measure.measure_folder(folder, SOURCES, ["inc"], entries=("entry",), cache=cache)


@pytest.fixture(autouse=True)
def _tools():
    require_tool("size")


def _compiles(monkeypatch) -> list:
    calls: list = []
    real = measure._measure_file

    def counted(folder, rel, *args):
        calls.append(rel)
        return real(folder, rel, *args)

    monkeypatch.setattr(measure, "_measure_file", counted)
    return calls


def test_a_cached_measurement_is_the_measurement(tmp_path, monkeypatch):
    folder, cache = _folder(tmp_path / "a"), tmp_path / "cache"
    calls = _compiles(monkeypatch)
    first = _measure(folder, cache)
    assert sorted(calls) == sorted(f for files in SOURCES.values() for f in files)
    assert first["sizes"]["lib"]["src/leaf.c"]["text"] > 0
    if first["stack"] is not None:          # GCC: the chain entry -> leaf, found across the two files
        assert first["stack"]["entry"] > 8 * 4
    calls.clear()
    again = _measure(folder, cache)
    assert calls == [] and again == first
    moved = shutil.copytree(folder, tmp_path / "elsewhere" / "b")   # the figures do not depend on the path
    assert _measure(moved, cache) == first and calls == []


def test_a_header_change_misses_only_the_files_that_include_it(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    first = _measure(_folder(tmp_path / "a", width=16), cache)
    calls = _compiles(monkeypatch)
    wide = _measure(_folder(tmp_path / "b", width=64), cache)
    assert sorted(calls) == ["src/entry.c", "src/leaf.c"]          # alone.c includes nothing of the folder
    assert wide["sizes"]["other"] == first["sizes"]["other"]


def test_an_unreadable_cache_entry_is_measured_again(tmp_path, monkeypatch):
    folder, cache = _folder(tmp_path / "a"), tmp_path / "cache"
    first = _measure(folder, cache)
    for entry in cache.glob("*.json"):
        entry.write_text("{not json")
    calls = _compiles(monkeypatch)
    assert _measure(folder, cache) == first and len(calls) == 3
    assert all(json.loads(e.read_text())["text"] >= 0 for e in cache.glob("*.json"))  # rewritten
