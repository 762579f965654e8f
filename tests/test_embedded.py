"""The embedded targets (:mod:`controllers.export.embedded`) on an exported controller: strict cross builds that
link, fit and use no heap, and the exported example under qemu-arm logging what the host build logs.

The folder is ``gpcgen export`` of robot-s-curve's global GPC at N = 10 / Nu = 5, shortened to
0.8 s (:func:`controllers.bench.export_folder.export_folder`). The checks that need a cross toolchain
are marked ``embedded`` (``make test-embedded``, not in ``make test``); each skips with a one-line
reason when its toolchain is missing and fails under ``GPCGEN_REQUIRE_TOOLS=1``. The figures they
measure (sizes per target, static RAM, the qemu runs' deviation from the host's) are written to
``build/embedded/figures.json``; ``gpcgen bench export`` measures and prints them with its targets.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers.export import embedded as em
from controllers.loop.build import C_DIR
from modelgen.cbuild import CompileError, build_root
from conftest import require_tool

#: Double: the qemu log against the host's, per sample and column relative to the column's largest value.
DOUBLE_RTOL = 1e-9
#: Single: the qemu single build against the host single build (the same float operations; only
#: the C libraries' exp, sin, cos may round differently).
SINGLE_RTOL = 1e-4

SINGLE = em.single_supported(C_DIR / "gpcgen.h")
needs_single = pytest.mark.skipif(not SINGLE, reason="the loop has no single-precision build yet "
                                                     "(no gpcgen_real in controllers/clib/gpcgen.h)")


def _tools(target: str) -> None:
    for tool in em.get_target(target).tools():
        require_tool(tool)


# ---------------------------------------------------------------------------------------------
# without a toolchain: the targets' descriptions and the refusals
# ---------------------------------------------------------------------------------------------


def test_every_target_is_strict_and_rounds_like_the_host():
    for target in em.TARGETS.values():
        for precision in target.precisions:
            flags = em.target_flags(target, precision)
            for flag in ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-ffp-contract=off"):
                assert flag in flags, f"{target.name} {precision}: {flag} missing"
            assert ("-Wdouble-promotion" in flags) == (precision == "single")
    assert "-mfpu=fpv5-d16" in em.TARGETS["cortex-m7"].cpu_flags
    assert "-mfpu=fpv4-sp-d16" in em.TARGETS["cortex-m4f"].cpu_flags
    assert em.TARGETS["arm-linux"].runner[0] == "qemu-arm"


@pytest.mark.parametrize("call, words", [
    (lambda: em.get_target("cortex-m3"), ("target", "cortex-m3", "cortex-m7")),
    (lambda: em.target_flags(em.TARGETS["cortex-m4f"], "double"), ("precision", "cortex-m4f", "'double'")),
    (lambda: em.target_flags(em.TARGETS["cortex-m7"], "half"), ("precision", "'half'")),
    (lambda: em.log_deviation(np.zeros((3, 2)), np.zeros((4, 2))), ("log", "(4, 2)", "(3, 2)")),
    (lambda: em.exported_sources(C_DIR), ("folder", "gpcgen export", str(C_DIR))),
    (lambda: em.read_log("t,y0\n0,1\n1\n"), ("log", "line 3", "2 values")),
    (lambda: em.read_log(""), ("log", "header")),
])
def test_bad_input_is_refused_by_name(call, words):
    with pytest.raises(em.EmbeddedError) as info:
        call()
    for word in words:
        assert word in str(info.value)


def test_log_deviation_is_relative_to_each_column():
    ref = np.array([[0.0, 100.0], [0.0, -200.0]])
    assert em.log_deviation(ref, ref) == 0.0
    assert em.log_deviation(ref + [[0.0, 2e-6]], ref) == pytest.approx(1e-8)
    assert em.log_deviation(ref + [[3e-7, 0.0]], ref) == pytest.approx(3e-7)  # a zero column: absolute


# ---------------------------------------------------------------------------------------------
# cross builds
# ---------------------------------------------------------------------------------------------


_FOLDERS: dict = {}


def exported(precision: str):
    """The exported folder in ``precision``, made once per test run."""
    from controllers.bench.export_folder import export_folder

    from controllers.export.case import ExportError

    if precision not in _FOLDERS:
        try:
            _FOLDERS[precision] = export_folder(precision, quick=True)
        except ExportError as exc:
            if precision == "single" and "--precision single" in str(exc):  # the export's own refusal
                _FOLDERS[precision] = f"gpcgen export refuses single precision: {exc}"
            else:
                raise
    if isinstance(_FOLDERS[precision], str):
        pytest.skip(_FOLDERS[precision])
    return _FOLDERS[precision]


def test_read_log_reads_the_header_and_the_rows():
    columns, table = em.read_log("t,y0,u0\n0,1.5,-2\n0.001,1e-3,3\n")
    assert columns == ["t", "y0", "u0"]
    assert table.tolist() == [[0.0, 1.5, -2.0], [0.001, 1e-3, 3.0]]


@pytest.fixture(scope="module")
def figures():
    """Collects the measured figures; written to build/embedded/figures.json after the module."""
    found: dict = {}
    yield found
    if found:
        path = build_root() / "embedded" / "figures.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        old = json.loads(path.read_text()) if path.is_file() else {}
        old.update(found)
        path.write_text(json.dumps(old, indent=2, sort_keys=True) + "\n")


@pytest.mark.embedded
def test_heap_check_finds_a_malloc(tmp_path):
    """Negative control of the heap check: an object that calls malloc is reported."""
    _tools("cortex-m7")
    src = tmp_path / "uses_heap.c"
    src.write_text("#include <stdlib.h>\nvoid *grab(size_t n) { return malloc(n); }\n")
    source_set = em.SourceSet(library=[src], example=[], include=[tmp_path])
    target = em.TARGETS["cortex-m7"]
    flags = em.target_flags(target, "double")
    from modelgen.cbuild import run_compiler

    obj = run_compiler([*flags, "-c", str(source_set.library[0])], tmp_path / "uses_heap.o", cc=[target.tool("gcc")])
    assert em.heap_references(target, [obj]) == {"uses_heap.o": ["malloc"]}


@pytest.mark.embedded
def test_strict_flags_fail_on_a_warning(tmp_path):
    """A warning of the cross compiler is an error (an unused variable under -Wall -Werror)."""
    _tools("cortex-m7")
    main = tmp_path / "warns.c"
    main.write_text("int main(void) { int unused; return 0; }\n")
    with pytest.raises(CompileError, match="unused"):
        em.cross_build("cortex-m7", em.SourceSet(library=[], example=[main]), "double", tmp_path)


@pytest.mark.embedded
@pytest.mark.parametrize("target, precision", [
    ("cortex-m7", "double"),
    pytest.param("cortex-m7", "single", marks=needs_single),
    pytest.param("cortex-m4f", "single", marks=needs_single),
])
def test_bare_metal_firmware_links_fits_and_uses_no_heap(target, precision, figures):
    """Strict flags under -fshort-enums, linked with newlib; sizes read; the config's buffer is the static RAM."""
    _tools(target)
    folder = exported(precision)
    memsize = json.loads((folder / "manifest.json").read_text())["memsize"]
    build = em.cross_build(target, em.exported_sources(folder, firmware=True), precision)
    fig = em.build_figures(build)
    assert fig["heap_references"] == {}, f"the library references the heap: {fig['heap_references']}"
    assert fig["static_ram"] == memsize and fig["memory_symbol"] == em.MEMORY_SYMBOL
    assert fig["program"]["text"] > 0 and fig["program"]["bss"] >= memsize
    figures[f"{target}-{precision}"] = fig


@pytest.mark.embedded
@pytest.mark.parametrize("target, precision", [("cortex-m7", "double"), ("cortex-m7", "single"),
                                               ("cortex-m4f", "single")])
def test_the_loop_compiles_strictly_for_bare_metal_and_uses_no_heap(target, precision, figures):
    """The loop's own sources (controllers/clib), -Wdouble-promotion in single: no double left in the float build."""
    from controllers.loop.build import library_sources

    _tools(target)
    if precision == "single" and not SINGLE:
        pytest.skip("the loop has no single-precision build (no gpcgen_real in controllers/clib/gpcgen.h)")
    t = em.get_target(target)
    objects = em.compile_library(t, em.SourceSet(library=library_sources(), example=[], include=[C_DIR]), precision)
    assert em.heap_references(t, objects) == {}
    figures[f"loop-{target}-{precision}"] = {"objects": em.section_sizes(t, objects)}


@pytest.mark.embedded
@pytest.mark.parametrize("target, precision", [("cortex-m7", "double"), ("cortex-m4f", "single")])
def test_the_exported_cmake_project_cross_builds_its_library(target, precision):
    """The folder's own CMakeLists.txt with the target's compiler: its strict flags hold, no heap."""
    _tools(target)
    require_tool("cmake")
    folder = exported(precision)
    library = em.cmake_library(target, folder)
    t = em.get_target(target)
    assert em.heap_references(t, [library]) == {}
    assert em.section_sizes(t, [library])["text"] > 0


@pytest.mark.embedded
def test_the_exported_example_links_for_bare_metal_too():
    """The folder's own example (plant, data, printf) links with newlib's stub system calls."""
    _tools("cortex-m7")
    build = em.cross_build("cortex-m7", em.exported_sources(exported("double")), "double")
    assert em.section_sizes(build.target, [build.program])["text"] > 0


@pytest.mark.embedded
@pytest.mark.parametrize("precision, rtol", [
    ("double", DOUBLE_RTOL),
    pytest.param("single", SINGLE_RTOL, marks=needs_single),
])
def test_exported_example_under_qemu_logs_what_the_host_build_logs(precision, rtol, figures, tmp_path):
    from controllers.bench.export_folder import host_run, qemu_run

    _tools("arm-linux")
    folder = exported(precision)
    host, _ = host_run(folder, precision, tmp_path)
    build, qemu = qemu_run(folder, precision, build_root() / "embedded")
    assert em.heap_references(build.target, build.library_objects) == {}
    deviation = em.log_deviation(qemu, host)
    assert deviation <= rtol, f"qemu log {precision}: {deviation:.3g} from the host's (at most {rtol:g})"
    figures[f"arm-linux-{precision}"] = {"samples": int(host.shape[0]), "deviation": deviation, "rtol": rtol,
                                         "program": em.section_sizes(build.target, [build.program])}


def _documented_recipe() -> str:
    """The ``sh`` block of ``docs/embedded.md`` section 2 that builds an exported folder ``fw`` by hand."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs/embedded.md").read_text(encoding="utf-8")
    by_hand = text[text.index("By hand, an exported folder cross-builds"):]
    return re.search(r"```sh\n(.*?)```", by_hand, flags=re.S).group(1)


@pytest.mark.embedded
@needs_single
def test_the_documented_by_hand_builds_work(tmp_path):
    """The make and CMake commands of ``docs/embedded.md`` section 2, run as written on a Cortex-M4F
    single export."""
    import shutil
    import subprocess

    _tools("cortex-m4f")
    require_tool("cmake")
    shutil.copytree(exported("single"), tmp_path / "fw")
    proc = subprocess.run(["bash", "-euo", "pipefail", "-c", _documented_recipe()], cwd=tmp_path,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for program in (tmp_path / "fw" / "closed_loop", tmp_path / "fw" / "build-m4f" / "closed_loop"):
        assert program.is_file(), program
        header = program.read_bytes()[:20]
        assert header[:4] == b"\x7fELF" and header[18] == 40, program   # e_machine 40: ARM
