"""Embedded targets: cross-compile an exported controller for ARM, read its sizes, check it for heap use, run it under qemu.

Three targets (:data:`TARGETS`, docs/embedded.md section 1):

* ``cortex-m7``: a Cortex-M7 with the double-precision FPU (``arm-none-eabi-gcc``, newlib);
* ``cortex-m4f``: a Cortex-M4F, whose FPU has single precision only (the single build);
* ``arm-linux``: 32-bit ARM Linux (``arm-linux-gnueabihf-gcc``, linked statically), run on the
  host under ``qemu-arm``, so that its log can be compared with the host build's.

Every source is compiled with the project's strict flags (:data:`modelgen.cbuild.STRICT_FLAGS`),
``-O2`` and ``-ffp-contract=off`` (:data:`COMMON_FLAGS`), plus ``-Wdouble-promotion`` in single
precision. The bare-metal builds are linked (newlib, ``--specs=nosys.specs``, the toolchain's
default startup code and linker script) to read their sizes, not to run: the point is that the
controller links without an operating system, without a heap, and fits.

A build is described by a :class:`SourceSet`: the library (the loop's C, the generated model
functions and the controller's configuration, the code that goes into firmware), the example (a
``main`` and, for a closed loop, the plant) and the name of the static memory buffer.
:func:`exported_sources` makes one from a folder written by ``gpcgen export``: with its example
(the closed loop, CSV log on stdout) for ARM Linux and the host, with :data:`FIRMWARE_MAIN` (set
up and step, nothing else) for bare metal, so that the sizes are the controller's.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from modelgen.cbuild import STRICT_FLAGS, build_root, compiler, run_compiler
from modelgen.errors import GpcgenError

__all__ = ["EmbeddedError", "Target", "TARGETS", "HOST", "PRECISIONS", "COMMON_FLAGS", "HEAP_SYMBOLS", "MEMORY_SYMBOL",
           "FIRMWARE_MAIN", "STEP_TIMER", "SourceSet", "CrossBuild", "get_target", "target_flags", "single_supported",
           "exported_sources", "compile_library", "cross_build", "cmake_library", "section_sizes", "symbol_size", "heap_references", "run_program",
           "read_log", "log_deviation", "build_figures"]


class EmbeddedError(GpcgenError, ValueError):
    """A bad target, precision or source set, a missing tool or symbol, a failed run under qemu."""


PRECISIONS = ("double", "single")

#: Flags of every target after the strict ones. ``-ffp-contract=off``: the compiler must not fuse
#: ``a * b + c`` into one fused multiply-add (the Cortex-M7's and M4F's FPUs have one, the host's
#: x86-64 build without ``-mfma`` has none), so that host and target round every operation alike
#: and their logs can be compared sample by sample. ``-ffunction-sections -fdata-sections`` with
#: ``--gc-sections`` at the link drop the generated functions the controller does not call.
COMMON_FLAGS = ("-O2", "-ffp-contract=off", "-ffunction-sections", "-fdata-sections")

#: The C library's heap functions; the library objects must not reference any of them.
HEAP_SYMBOLS = ("malloc", "calloc", "realloc", "free")

#: The static memory buffer of an exported controller as ``gpcgen export`` names it; the name
#: :func:`exported_sources` uses is read from the folder's ``controller_config.c``.
MEMORY_SYMBOL = "gpcgen_config_memory"
#: The firmware's main for an exported folder: set up, a few steps, no heap, no I/O.
FIRMWARE_MAIN = Path(__file__).resolve().parent / "firmware_main.c"
#: Times every ``gpcgen_step`` of an example compiled with ``-Dgpcgen_step=gpcgen_timed_step``; writes
#: the times (s), one a line, to the file ``$GPCGEN_STEP_TIMES`` at exit.
STEP_TIMER = Path(__file__).resolve().parent / "step_timer.c"


@dataclass(frozen=True)
class Target:
    """One cross target.

    Attributes
    ----------
    name : str
        Its key in :data:`TARGETS`.
    title : str
        A one-line description.
    prefix : str
        The toolchain's prefix: ``<prefix>gcc``, ``<prefix>size``, ``<prefix>nm``.
    cpu_flags : tuple of str
        Architecture, FPU and float ABI.
    link_flags : tuple of str
        Added at the link.
    precisions : tuple of str
        The precisions the target builds (the M4F's FPU has no double).
    runner : tuple of str
        The command that runs its programs on the host (empty: run directly, or not at all).
    bare_metal : bool
        Linked only, never run here.
    ram : int
        The RAM (bytes) of a typical board of the class, which ``gpcgen export --target`` holds the
        controller's memory against (0: not a board class, no check).
    ram_board : str
        The board that ``ram`` is read from.
    """

    name: str
    title: str
    prefix: str
    cpu_flags: tuple
    link_flags: tuple
    precisions: tuple
    runner: tuple = ()
    bare_metal: bool = False
    ram: int = 0
    ram_board: str = ""

    def tool(self, name: str) -> str:
        """The toolchain's ``name`` (``gcc``, ``size``, ``nm``) as a command."""
        return f"{self.prefix}{name}"

    def compiler(self) -> list[str]:
        """The compiler command: ``<prefix>gcc``; the host's is :func:`modelgen.cbuild.compiler` (``$CC`` or cc)."""
        return compiler() if self.name == "host" else [self.tool("gcc")]

    def tools(self) -> tuple:
        """Every executable the target needs: compiler, size, nm, and the runner."""
        return (self.compiler()[0], self.tool("size"), self.tool("nm"), *self.runner[:1])


_BARE_METAL_LINK = ("--specs=nosys.specs", "-Wl,--gc-sections")

#: The targets by name (docs/embedded.md section 1).
TARGETS = {
    t.name: t for t in (
        Target("cortex-m7", "Cortex-M7, double-precision FPU (fpv5-d16), bare metal, newlib",
               "arm-none-eabi-", ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb"),
               _BARE_METAL_LINK, ("double", "single"), bare_metal=True,
               ram=320 * 1024, ram_board="the STM32F746's 320 KiB of SRAM"),
        Target("cortex-m4f", "Cortex-M4F, single-precision FPU (fpv4-sp-d16), bare metal, newlib",
               "arm-none-eabi-", ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb"),
               _BARE_METAL_LINK, ("single",), bare_metal=True,
               ram=128 * 1024, ram_board="the STM32F405's 128 KiB of main SRAM (its 64 KiB CCM aside)"),
        Target("arm-linux", "32-bit ARM Linux (armhf, glibc), linked statically, run under qemu-arm",
               "arm-linux-gnueabihf-", (), ("-static", "-Wl,--gc-sections"), ("double", "single"),
               ("qemu-arm", "-L", "/usr/arm-linux-gnueabihf")),
    )
}


#: This machine, built with the same flags as the targets: the reference of the qemu runs and the timing.
HOST = Target("host", "this machine's C compiler ($CC or cc)", "", (), ("-Wl,--gc-sections",), ("double", "single"))


def get_target(name: str) -> Target:
    """The target called ``name``.

    Raises
    ------
    EmbeddedError
        ``name`` is not one of :data:`TARGETS`.
    """
    if name == HOST.name:
        return HOST
    if name not in TARGETS:
        raise EmbeddedError(f"target: expected one of {', '.join(TARGETS)} or host, got {name!r}")
    return TARGETS[name]


def _check_precision(target: Target, precision: str) -> None:
    if precision not in PRECISIONS:
        raise EmbeddedError(f"precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision not in target.precisions:
        raise EmbeddedError(f"precision: target {target.name} builds {', '.join(target.precisions)}, "
                            f"got {precision!r}")


def target_flags(target: Target, precision: str = "double") -> list[str]:
    """Compiler flags of ``target`` in ``precision``: strict, common, CPU, and the single build's.

    Single precision adds ``-DGPCGEN_SINGLE`` (the loop's ``gpcgen_real`` is then ``float``) and
    ``-Wdouble-promotion``, so that a ``double`` computation left in the single build (a constant
    without ``f``, a call of ``exp`` for ``expf``) is an error, not a silent software double on an FPU
    that has none.
    """
    _check_precision(target, precision)
    single = ("-DGPCGEN_SINGLE", "-Wdouble-promotion") if precision == "single" else ()
    return [*STRICT_FLAGS, *COMMON_FLAGS, *target.cpu_flags, *single]


def single_supported(header: Path) -> bool:
    """Whether the loop's header ``header`` (``gpcgen.h``) has the single-precision build (``gpcgen_real``)."""
    return "gpcgen_real" in Path(header).read_text(encoding="utf-8")


@dataclass
class SourceSet:
    """What to cross-compile.

    Attributes
    ----------
    library : list of Path
        The controller: the loop's C and the generated model functions (checked for heap use,
        measured as the firmware's code).
    example : list of Path
        The ``main`` and anything else only the example needs (a plant, a CSV writer).
    include : list of Path
        Header folders.
    defines : list of str
        ``NAME=value`` macros of every source.
    memory_symbol : str
        The static memory buffer whose size is the controller's static RAM.
    example_defines : list of str
        Macros of the example's sources only (``gpcgen_step=gpcgen_timed_step``, :data:`STEP_TIMER`).
    """

    library: list
    example: list
    include: list = field(default_factory=list)
    defines: list = field(default_factory=list)
    memory_symbol: str = MEMORY_SYMBOL
    example_defines: list = field(default_factory=list)


def exported_sources(folder: Path, firmware: bool = False, timing: bool = False) -> SourceSet:
    """The sources of a folder written by ``gpcgen export``.

    Parameters
    ----------
    folder : Path
        The exported folder: ``controller_config.c``, ``gpcgen/``, ``model/``, ``example/`` and
        the ``Makefile`` whose ``DEFINES`` every source is compiled with.
    firmware : bool
        The example is :data:`FIRMWARE_MAIN` (set up, a few steps, no I/O: the firmware's own code
        and nothing else) instead of the folder's ``example/`` (the closed loop against the
        generated plant, its CSV log on stdout).
    timing : bool
        Add :data:`STEP_TIMER` to the example, which then times its every ``gpcgen_step``.

    Raises
    ------
    EmbeddedError
        ``folder`` is not an exported folder.
    """
    folder = Path(folder)
    config = folder / "controller_config.c"
    if not config.is_file() or not (folder / "gpcgen" / "gpcgen.h").is_file():
        raise EmbeddedError(f"folder: expected a folder written by gpcgen export (controller_config.c, "
                            f"gpcgen/gpcgen.h), got {folder}")
    defines = []
    makefile = folder / "Makefile"
    for line in (makefile.read_text(encoding="utf-8").splitlines() if makefile.is_file() else ()):
        if re.match(r"DEFINES\s*=", line):
            defines = [d[2:] for d in line.split("=", 1)[1].split() if d.startswith("-D")]
    buffer = re.search(r"\b(\w+)\s*\[\s*GPCGEN_CONFIG_MEMSIZE\s*\]", config.read_text(encoding="utf-8"))
    if buffer is None:
        raise EmbeddedError(f"folder: expected the memory buffer '<name>[GPCGEN_CONFIG_MEMSIZE]' in {config}, "
                            "found none")
    library = [config, *sorted((folder / "gpcgen").glob("*.c")), *sorted((folder / "model").glob("*.c"))]
    example = [FIRMWARE_MAIN] if firmware else sorted((folder / "example").glob("*.c"))
    if timing:
        example.append(STEP_TIMER)
    return SourceSet(library=library, example=example,
                     include=[folder, folder / "gpcgen", folder / "model", folder / "example"],
                     defines=defines, memory_symbol=buffer.group(1),
                     example_defines=["gpcgen_step=gpcgen_timed_step"] if timing else [])


@dataclass
class CrossBuild:
    """A linked cross build: the target, the precision, the program and the objects it was linked from."""

    target: Target
    precision: str
    program: Path
    library_objects: list
    example_objects: list
    memory_symbol: str


def _require(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        raise EmbeddedError(f"{tool}: not installed (docs/embedded.md section 3 says how to install it)")
    return path


def _digest(*parts) -> str:
    h = hashlib.sha256()
    for part in parts:
        h.update(part if isinstance(part, bytes) else repr(part).encode())
    return h.hexdigest()[:16]


def _compile_object(target: Target, flags: Sequence[str], source: Path, headers: Sequence[Path], cache: Path) -> Path:
    """``source`` compiled to an object in ``cache``, named by its content, the headers' and the flags."""
    key = _digest(source.read_bytes(), *[h.read_bytes() for h in headers], tuple(flags), target.compiler())
    obj = cache / f"{source.stem}-{key}.o"
    if not obj.is_file():
        run_compiler([*flags, "-c", str(source)], obj, cc=target.compiler())
    return obj


def compile_library(target: Target | str, sources: SourceSet, precision: str = "double",
                    out_dir: Path | None = None) -> list[Path]:
    """Compile the library of ``sources`` for ``target`` in ``precision``, without linking.

    Objects are cached by content in ``out_dir`` (default ``build/embedded``).

    Raises
    ------
    EmbeddedError, modelgen.cbuild.CompileError
        As :func:`cross_build`.
    """
    target, flags, headers, cache = _prepare(target, sources, precision, out_dir)
    return [_compile_object(target, flags, Path(s), headers, cache) for s in sources.library]


def _prepare(target, sources: SourceSet, precision: str, out_dir):
    target = get_target(target) if isinstance(target, str) else target
    flags = target_flags(target, precision)
    for tool in target.tools():
        _require(tool)
    headers = sorted({h for d in sources.include for h in Path(d).glob("*.h")})
    if precision == "single" and not any(h.name == "gpcgen.h" and single_supported(h) for h in headers):
        raise EmbeddedError("precision: 'single' needs a gpcgen.h with gpcgen_real (the single-precision "
                            "build of the loop); these sources have none")
    flags += [f"-I{d}" for d in sources.include] + [f"-D{d}" for d in sources.defines]
    out = Path(out_dir) if out_dir is not None else build_root() / "embedded"
    return target, flags, headers, out / "obj" / f"{target.name}-{precision}"


def cross_build(target: Target | str, sources: SourceSet, precision: str = "double",
                out_dir: Path | None = None) -> CrossBuild:
    """Compile ``sources`` for ``target`` in ``precision`` and link the example.

    Objects are cached by content in ``out_dir`` (default ``build/embedded``), so a second build of
    the same sources recompiles nothing.

    Raises
    ------
    EmbeddedError
        An unknown target or precision, a missing tool, single precision asked of sources without it.
    modelgen.cbuild.CompileError
        A warning or an error of the cross compiler (the strict flags make every warning one).
    """
    target, flags, headers, cache = _prepare(target, sources, precision, out_dir)
    lib = [_compile_object(target, flags, Path(s), headers, cache) for s in sources.library]
    ex_flags = [*flags, *[f"-D{d}" for d in sources.example_defines]]
    ex = [_compile_object(target, ex_flags, Path(s), headers, cache) for s in sources.example]
    link = [*target_flags(target, precision), *target.link_flags]
    name = Path(sources.example[0]).stem if sources.example else "program"
    out = cache.parent.parent
    program = out / f"{name}-{target.name}-{precision}-{_digest(*[o.name for o in (*lib, *ex)], tuple(link))}.elf"
    if not program.is_file():
        run_compiler([*link, *map(str, ex), *map(str, lib), "-lm"], program, cc=target.compiler())
    return CrossBuild(target, precision, program, lib, ex, sources.memory_symbol)


def cmake_library(target: Target | str, folder: Path, out_dir: Path | None = None) -> Path:
    """Build an exported folder's library with the folder's own ``CMakeLists.txt``, cross-compiled.

    CMake is pointed at the target's compiler and CPU flags (``CMAKE_SYSTEM_NAME`` Generic for bare
    metal, so that it tries no program link without start-up code); the folder's strict flags and
    precision define come from its ``CMakeLists.txt``. Returns the static library.

    Raises
    ------
    EmbeddedError
        A missing tool, a folder without an ``add_library``, a failed configure or build (with
        CMake's output).
    """
    target = get_target(target) if isinstance(target, str) else target
    folder = Path(folder)
    lists = folder / "CMakeLists.txt"
    name = re.search(r"add_library\(\s*(\w+)", lists.read_text(encoding="utf-8")) if lists.is_file() else None
    if name is None:
        raise EmbeddedError(f"folder: expected a CMakeLists.txt with an add_library in {folder}, found none")
    for tool in (*target.tools(), "cmake"):
        _require(tool)
    out = (Path(out_dir) if out_dir is not None else build_root() / "embedded") / "cmake" / f"{folder.name}-{target.name}"
    configure = ["cmake", "-S", str(folder), "-B", str(out), f"-DCMAKE_C_COMPILER={target.compiler()[0]}",
                 f"-DCMAKE_C_FLAGS={' '.join([*target.cpu_flags, *COMMON_FLAGS[1:]])}"]
    if target is not HOST:
        configure += [f"-DCMAKE_SYSTEM_NAME={'Generic' if target.bare_metal else 'Linux'}", "-DCMAKE_SYSTEM_PROCESSOR=arm",
                      "-DCMAKE_TRY_COMPILE_TARGET_TYPE=STATIC_LIBRARY"]
    for cmd in (configure, ["cmake", "--build", str(out), "--target", name.group(1)]):
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise EmbeddedError(f"{' '.join(cmd)}: exit status {proc.returncode}\n{proc.stdout}{proc.stderr}")
    libraries = sorted(out.glob(f"lib{name.group(1)}.a"))
    if not libraries:
        raise EmbeddedError(f"{folder.name}: cmake built no lib{name.group(1)}.a in {out}")
    return libraries[0]


def _tool_output(cmd: Sequence[str]) -> str:
    proc = subprocess.run(list(cmd), capture_output=True, text=True)
    if proc.returncode != 0:
        raise EmbeddedError(f"{' '.join(map(str, cmd))}: exit status {proc.returncode}: {proc.stderr.strip()}")
    return proc.stdout


def section_sizes(target: Target, files: Sequence[Path]) -> dict:
    """``text``, ``data`` and ``bss`` bytes of ``files`` (objects or a program), summed.

    ``<prefix>size -B`` (Berkeley format): ``text`` counts code and read-only data (what goes into
    flash), ``data`` the initialised variables (copied from flash to RAM at start-up), ``bss`` the
    zeroed ones (RAM only).
    """
    out = _tool_output([target.tool("size"), "-B", *map(str, files)])
    totals = {"text": 0, "data": 0, "bss": 0}
    for line in out.splitlines()[1:]:
        parts = line.split()
        if len(parts) >= 3 and parts[0].isdigit():
            for key, value in zip(("text", "data", "bss"), parts[:3]):
                totals[key] += int(value)
    return totals


def symbol_size(target: Target, program: Path, symbol: str) -> int:
    """Bytes of ``symbol`` in ``program`` (``<prefix>nm -S --size-sort``).

    Raises
    ------
    EmbeddedError
        ``symbol`` is not in ``program`` with a size.
    """
    for line in _tool_output([target.tool("nm"), "-S", "--size-sort", str(program)]).splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] == symbol:
            return int(parts[1], 16)
    raise EmbeddedError(f"symbol: expected the static memory buffer {symbol!r} in {Path(program).name}, "
                        "found no such symbol with a size")


def heap_references(target: Target, objects: Sequence[Path]) -> dict:
    """Object name -> the heap functions (:data:`HEAP_SYMBOLS`) it references (``nm -u``); empty: none."""
    found = {}
    for obj in objects:
        undefined = {line.split()[-1] for line in _tool_output([target.tool("nm"), "-u", str(obj)]).splitlines()
                     if line.strip()}
        hits = sorted(undefined.intersection(HEAP_SYMBOLS))
        if hits:
            found[Path(obj).name] = hits
    return found


def run_program(build: CrossBuild, args: Sequence[str] = (), cwd: Path | None = None, env: dict | None = None,
                prefix: Sequence[str] = (), timeout: float = 600.0) -> subprocess.CompletedProcess:
    """Run the build's program: on the host directly, for ARM Linux under qemu-arm.

    ``prefix`` goes before the command (``taskset -c 0``).

    Raises
    ------
    EmbeddedError
        The target is bare metal (nothing runs it here), or its runner is not installed.
    """
    if build.target.bare_metal:
        runs = ", ".join(t.name for t in (*TARGETS.values(), HOST) if not t.bare_metal)
        raise EmbeddedError(f"target: {build.target.name} is bare metal, its programs are linked, not run; "
                            f"expected one of {runs}")
    if build.target.runner:
        _require(build.target.runner[0])
    return subprocess.run([*prefix, *build.target.runner, str(build.program), *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def read_log(text: str):
    """A CSV log (a header line, then numbers) as ``(columns, (samples, columns) array)``.

    Raises
    ------
    EmbeddedError
        No header, or a row of another length.
    """
    import numpy as np

    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise EmbeddedError("log: expected a CSV header line, got no output")
    columns = lines[0].split(",")
    rows = [ln.split(",") for ln in lines[1:]]
    bad = [i + 2 for i, r in enumerate(rows) if len(r) != len(columns)]
    if bad:
        raise EmbeddedError(f"log: line {bad[0]}: expected {len(columns)} values, got {len(rows[bad[0] - 2])}")
    return columns, np.array(rows, dtype=float).reshape(len(rows), len(columns))


def log_deviation(log, reference) -> float:
    """Largest ``|log - reference|`` over the samples, each column relative to its largest ``|reference|``.

    A column that is zero throughout is taken absolutely. Both are (samples, columns) arrays of the
    same shape (two CSV logs of one run).

    Raises
    ------
    EmbeddedError
        The shapes differ (the runs stopped at different samples).
    """
    import numpy as np

    a, b = np.asarray(log, dtype=float), np.asarray(reference, dtype=float)
    if a.shape != b.shape:
        raise EmbeddedError(f"log: expected the reference's shape {b.shape}, got {a.shape}")
    if a.size == 0:
        return 0.0
    scale = np.max(np.abs(b), axis=0)
    scale[scale == 0] = 1.0
    return float(np.max(np.abs(a - b) / scale))


def build_figures(build: CrossBuild) -> dict:
    """The figures of a build: the linked program's sizes, the static RAM, the library's heap references.

    The sizes are those of the linked program (unused generated functions dropped by
    ``--gc-sections``): for the bare-metal targets the firmware's, C library start-up included; for
    ARM Linux a static glibc program, far larger than the controller.
    """
    t = build.target
    return {
        "target": t.name, "precision": build.precision, "compiler": t.compiler()[0],
        "flags": [*target_flags(t, build.precision)],
        "program": section_sizes(t, [build.program]),
        "static_ram": symbol_size(t, build.program, build.memory_symbol),
        "memory_symbol": build.memory_symbol,
        "heap_references": heap_references(t, build.library_objects),
    }
