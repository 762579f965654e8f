"""``gpcgen export``: one GPC of a scenario as a folder that builds with nothing but a C99 compiler.

The folder (``docs/export.md``)::

    README.md  manifest.json  CMakeLists.txt  Makefile
    controller_config.h  controller_config.c     the settings as static const data, the memory
    gpcgen/      the loop's header and sources (copied from controllers/clib)
    model/       the generated model functions the loop calls, one file each
    example/     main.c, example_data.h/.c, the generated plant step function

:func:`export` takes the :class:`~controllers.export.case.ExportCase` of one controller (the
caller builds it from a scenario through its kind,
:func:`controllers.experiments.registry.export_case`: export knows no scenario kind), creates the
controller once with the project's compiled loop (:class:`controllers.loop.binding.CLoop`) for its
memory size and its initial covariance factor (made at create, at the initial estimate; written as
the setting ``S0``, so that no exported step iterates from ``S = 0``), renders the files, compiles each of them to measure its code size and stack
(:mod:`controllers.export.measure`), and moves the folder into place whole. Nothing in it depends
on time, host paths or the order of a directory listing, so a second export of the same scenario
is byte-identical (the measured sizes depend on the compiler, which the manifest names).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.loop.build import C_DIR, LIBRARY_SOURCES
from controllers.engine.output import usable_folder

from controllers.export.case import ExportCase, ExportError
from controllers.export.config_writer import controller_config, example_data, fill, template
from modelgen.permissions import publish

__all__ = ["PRECISIONS", "ExportResult", "check_out", "export", "render_function"]

#: The precisions ``--precision`` takes.
PRECISIONS = ("double", "single")
LIBRARY = "gpcgen_controller"
#: The harness entries the example reproduces; any other would be silently dropped, so refused.
_ENTRIES = {"samples", "Ts", "N", "Nu", "N0", "incremental", "observer", "kalman_sweeps", "kalman_max_iter",
            "kalman_tol", "rank_rtol", "preview", "C", "Qy", "Qu", "Sq", "Sr", "G", "x0", "u0", "w", "plant_x0",
            "plant_C", "noise", "dist_input", "dist_output", "u_min", "u_max", "du_min", "du_max", "u_out_min",
            "u_out_max", "qp_max_iter", "z_min", "z_max", "soft_weight", "Cz", "Dz", "z_applied",
            "z_output_offset"}


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export` wrote: the folder, the case, and the manifest's figures."""

    folder: Path
    case: ExportCase
    manifest: dict


#: The project's own folders, beside the packages: an export never writes over them or into them.
PROJECT_ROOT = Path(__file__).resolve().parents[2]
PROJECT_FOLDERS = ("controllers", "modelgen", "generated", "scenarios", "docs", "tests", ".git", ".ci")


def check_out(out, force: bool) -> Path:
    """``--out`` if the export may write there, checked before any work.

    Refused: an empty path; a symbolic link (dangling or not: the folder is replaced by renames,
    which would replace the link, not its target); the current folder or one of its parents; the
    project's own folders (:data:`PROJECT_FOLDERS`, the project root and its parents); a non-empty
    folder without ``force``; and with ``force``, a folder holding anything a previous export did
    not write (its ``manifest.json`` lists every file it wrote), named in the message.

    Raises
    ------
    OutputError
        A file, or a folder that cannot be written (:func:`controllers.engine.output.usable_folder`).
    ExportError
        The refusals above.
    """
    if str(out) == "":
        raise ExportError("--out: an empty path; name the folder to write")
    raw = Path(out)
    if raw.is_symlink():
        what = "a symbolic link to nothing" if not raw.exists() else "a symbolic link"
        raise ExportError(f"--out: {out} is {what}; name the folder itself")
    target = raw.resolve()
    here = Path.cwd().resolve()
    if target == here or target in here.parents:
        raise ExportError(f"--out: {out} is the current folder or one of its parents; name a folder of its own")
    if target == PROJECT_ROOT or target in PROJECT_ROOT.parents or any(
            target == PROJECT_ROOT / f or PROJECT_ROOT / f in target.parents for f in PROJECT_FOLDERS):
        raise ExportError(f"--out: {out} is a folder of the project itself; name a folder outside it, "
                          "or one under out/ or build/")
    out = usable_folder(out, "--out")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise ExportError(f"--out: {out} is not empty; give --force to replace it")
        stray = _not_exported(out)
        if stray is not None:
            raise ExportError(f"--out: {out} holds {stray}, which no export wrote; --force replaces only "
                              "an empty folder or a previous export")
    return out


def _not_exported(folder: Path) -> str | None:
    """The first path in ``folder`` that its ``manifest.json`` does not list (None: every one is listed)."""
    listed: set[str] = set()
    try:
        manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
        files = manifest["files"] if isinstance(manifest, dict) else None
        if isinstance(files, dict) and "controller_config.c" in files:
            listed = {str(k) for k in files} | {"manifest.json"}
    except (OSError, ValueError, KeyError):
        pass
    parents = {str(Path(f).parent.as_posix()) for f in listed}
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if path.is_dir() and not path.is_symlink():
            if rel in parents or any(p.startswith(rel + "/") for p in parents):
                continue
            return rel + "/"
        if rel not in listed:
            return rel
    return None


def render_function(f, real: str = "double") -> dict[str, bytes]:
    """One generated CasADi Function on its own: ``<name>.c`` and ``<name>.h`` (strict-clean, no
    timestamps), its ``casadi_real`` ``real`` (:func:`modelgen.codegen.render_functions`)."""
    from modelgen.codegen import render_functions

    return render_functions([f], f.name(), real)


def _plant_functions(case: ExportCase) -> list:
    """The plant's generated functions of the example: its step, and for a robot scenario's log
    the input map (and the null space the mechanical plant's voltage needs)."""
    r = case.robot
    return [case.plant] + ([] if r is None else [r.input_map] + ([] if r.null_space is None else [r.null_space]))


def _status_rows() -> str:
    """The ``gpcgen_status`` table of the loop: names (``gpcgen.h``) and messages (``loop.c``)."""
    from controllers.loop.binding import STATUS_NAMES

    body = re.search(r"STATUS_MESSAGES\[GPCGEN_STATUS_COUNT\]\s*=\s*\{(.*?)\};", (C_DIR / "loop.c").read_text(), re.S)
    messages, current = [], []
    for m in re.finditer(r'"((?:[^"\\]|\\.)*)"|,', body.group(1)):
        if m.group(0) == ",":                       # adjacent literals join; a comma ends an entry
            messages.append("".join(current))
            current = []
        else:
            current.append(m.group(1))
    if current:
        messages.append("".join(current))
    if len(messages) != len(STATUS_NAMES):
        raise ExportError(f"loop.c: expected {len(STATUS_NAMES)} status messages, found {len(messages)}")
    return "".join(f"| `{n}` | {m} |\n" for n, m in zip(STATUS_NAMES, messages))


def _loop_memory(case: ExportCase, single: bool) -> tuple[int, object]:
    """``gpcgen_memsize`` of the case's controller on this host, and the (double) compiled controller.

    The controller is created by the project's loop in double (:class:`controllers.loop.binding.CLoop`);
    for a single-precision export the size is that of the loop compiled with ``-DGPCGEN_SINGLE``,
    asked with the same dimensions (the work sizes of CasADi's functions do not depend on the real
    type).
    """
    import ctypes

    from controllers.loop.binding import CLibrary, CLoop
    from controllers.loop.build import build_library

    loop = CLoop(CLibrary(build_library([case.model])), case.model, case.settings)
    if not single:
        return loop.memsize, loop
    lib = ctypes.CDLL(str(build_library((), extra=("-DGPCGEN_SINGLE",))))
    lib.gpcgen_memsize.restype = ctypes.c_size_t
    lib.gpcgen_memsize.argtypes = [ctypes.c_void_p]
    size = int(lib.gpcgen_memsize(ctypes.byref(loop._cdims)))
    if size == 0:
        raise ExportError(f"{case.name}: the single-precision loop refuses the dimensions (gpcgen_memsize = 0)")
    return size, loop


def _initial_factor(loop):
    """``S_init`` (nxp, nxp), lower: the initial covariance factor the project's loop computed at create
    (at the initial estimate ``x0``), read through ``gpcgen_initial_factor``; written as the setting
    ``S0``, it makes the exported controller start exactly as the project's does."""
    return np.array(loop.initial_factor, dtype=float)


def _tables(files: dict, measured: dict) -> tuple[str, str]:
    rows = []
    for group, sizes in measured["sizes"].items():
        for rel, s in sizes.items():
            rows.append(f"| `{rel}` | {s['text']} | {s['data']} | {s['bss']} | {s['total']} |\n")
    about = {"README.md": "this file", "manifest.json": "versions, sha256 of every file, the figures below",
             "CMakeLists.txt": "CMake: the library target and the example", "Makefile": "the same with plain make",
             "controller_config.h": "dimensions, memory size, setup API", "controller_config.c":
             "settings as static const data, the static memory, gpcgen_config_setup()",
             "example/main.c": "the closed loop as a timer interrupt runs it; the CSV log on stdout",
             "example/example_data.h": "the run's data: sizes and declarations",
             "example/example_data.c": "setpoints, noise, disturbances, plant x0 and C (a robot's drive "
                                       "constants), the calls of the plant's functions",
             "example/robot_log.c": "simulate's robot log: torques, currents, voltages, antagonistic torque, error",
             "example/robot_log.h": "the robot log's functions"}
    listed = []
    for rel in sorted(files):
        what = about.get(rel)
        if what is None:
            folder = rel.split("/")[0]
            what = {"gpcgen": "the loop (copied from the project)", "model": "generated model function (loop)",
                    "example": "generated plant function (example only)"}.get(folder, "")
        listed.append(f"| `{rel}` | {what} |\n")
    return "".join(listed), "".join(rows)


def _memory_text(memsize: int, measured: dict) -> str:
    lines = [f"- Controller memory: `GPCGEN_CONFIG_MEMSIZE` = {memsize} bytes (`gpcgen_memsize` on the exporting "
             "host), one static buffer in `controller_config.c`, checked against `gpcgen_memsize` at setup. Nothing "
             "is allocated after it.\n"]
    stack = measured["stack"]
    if stack is None:
        lines.append("- Stack: not measured (the compiler has no `-fstack-usage -fcallgraph-info=su`).\n")
    else:
        for entry, n in stack.items():
            lines.append(f"- Stack of `{entry}`: at most {n} bytes on the exporting host (its worst call chain, model "
                         "functions included; GCC `-fstack-usage -fcallgraph-info=su`, the flags of the code size "
                         "below).\n")
    return "".join(lines)


def _build_files(case: ExportCase, lib_sources, example_sources, headers, defines) -> dict[str, bytes]:
    """``CMakeLists.txt`` and ``Makefile``: the library of the loop, the model and the configuration,
    and the example, every file with the project's strict flags and ``defines``
    (``GPCGEN_EXPORTED=1`` marks the exported build when there is no other)."""
    from modelgen.cbuild import STRICT_FLAGS

    defines = list(defines) or ["GPCGEN_EXPORTED=1"]
    project = f"{case.scenario}_{case.name}".replace("-", "_")
    cmake = fill(template("CMakeLists.txt"), {
        "PROJECT": project, "LIBRARY": LIBRARY, "STRICT_FLAGS": " ".join(STRICT_FLAGS),
        "LIBRARY_SOURCES": "".join(f"  {s}\n" for s in lib_sources).rstrip("\n"),
        "EXAMPLE_SOURCES": "".join(f"  {s}\n" for s in example_sources).rstrip("\n"),
        "DEFINES": " ".join(defines)}, "CMakeLists.txt")
    cont = " \\\n\t"
    make = fill(template("Makefile"), {
        "LIBRARY": LIBRARY, "STRICT_FLAGS": " ".join(STRICT_FLAGS), "MAKE_DEFINES": " ".join(f"-D{d}" for d in defines),
        "LIBRARY_SOURCES": cont.join(lib_sources), "EXAMPLE_SOURCES": cont.join(example_sources),
        "HEADERS": cont.join(headers)}, "Makefile")
    return {"CMakeLists.txt": cmake.encode(), "Makefile": make.encode()}


def export(case: ExportCase, out, precision: str = "double", force: bool = False,
           target: str | None = None) -> ExportResult:
    """Write the firmware folder of the controller ``case`` into ``out``.

    Parameters
    ----------
    case : ExportCase
        One GPC of a scenario of a kind with a GPC (LTI, robot), as
        :func:`controllers.experiments.registry.export_case` builds it.
    out : path
        The folder; created, or replaced whole with ``force``.
    precision : {"double", "single"}
        The C type of the controller's data and model code.
    force : bool
        Replace a non-empty ``out``.
    target : str, optional
        A board class (:data:`controllers.export.board.BOARDS`): the manifest's ``target`` entry
        holds the controller's memory against the class's RAM.

    Raises
    ------
    ExportError, OutputError
        One line naming the bad input.
    """
    if precision not in PRECISIONS:
        raise ExportError(f"--precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    if target is not None:              # before any work
        from controllers.export.board import board

        board(target, precision)
    out = check_out(out, force)
    extra = sorted(set(case.entries) - _ENTRIES)
    if extra:
        raise ExportError(f"{case.file}: {case.name}: the example cannot reproduce the harness entries {extra}")
    single = precision == "single"
    real = "float" if single else "double"
    if single:                      # the settings of the project's single-precision loop
        from controllers.loop.precision import single_settings

        case = dataclasses.replace(case, settings=single_settings(case.settings))
    memsize, loop = _loop_memory(case, single)
    S0 = _initial_factor(loop)

    files: dict[str, bytes] = {}
    for name in ("gpcgen.h", "gpcgen_internal.h", *LIBRARY_SOURCES):
        files[f"gpcgen/{name}"] = (C_DIR / name).read_bytes()
    for f in case.model.functions().values():
        for name, data in render_function(f, real).items():
            files[f"model/{name}"] = data
    plant_functions = _plant_functions(case)
    for f in plant_functions:                                   # the plant is the truth: double
        for name, data in render_function(f).items():
            files[f"example/{name}"] = data
    for name, text in {**controller_config(case, memsize, S0, real), **example_data(case)}.items():
        files[name] = text.encode()
    files["example/main.c"] = template("example_main.c").encode()
    robot_log = [] if case.robot is None else ["example/robot_log.c"]
    if case.robot is not None:    # the robot scenario's simulate log (example_main.c)
        files["example/robot_log.c"] = template("example_robot_log.c").encode()
        files["example/robot_log.h"] = template("example_robot_log.h").encode()

    loop_sources = [f"gpcgen/{n}" for n in LIBRARY_SOURCES]
    model_sources = sorted(n for n in files if n.startswith("model/") and n.endswith(".c"))
    example_sources = ["example/main.c", "example/example_data.c", *robot_log,
                       *(f"example/{f.name()}.c" for f in plant_functions)]
    lib_sources = [*loop_sources, *model_sources, "controller_config.c"]
    headers = sorted(n for n in files if n.endswith(".h"))
    defines: list[str] = ["GPCGEN_SINGLE"] if single else []
    files.update(_build_files(case, lib_sources, example_sources, headers, defines))

    out.parent.mkdir(parents=True, exist_ok=True)
    stage = publish(Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.absolute().parent)), folder=True)
    try:
        for rel, data in files.items():
            (stage / rel).parent.mkdir(parents=True, exist_ok=True)
            (stage / rel).write_bytes(data)
        from controllers.export.measure import measure_folder

        indirect = [f.name() for f in case.model.functions().values()]
        measured = measure_folder(stage, {"loop": loop_sources, "model": model_sources,
                                          "config": ["controller_config.c"], "example": example_sources},
                                  [".", "gpcgen", "model", "example"], defines, indirect=indirect)
        listed, sizes = _tables({**files, "README.md": b"", "manifest.json": b""}, measured)
        s0_note = ("The initial covariance factor `S0` was computed at export by the project's own loop, at "
                   "the initial estimate" + (" (in double, rounded to float here)" if single else "") +
                   ", and is compiled in: setup does no iteration from `S = 0`, and every step, the first "
                   f"included, makes the same bounded work ({case.settings.kalman_sweeps} Kalman update(s) per "
                   "step)." + (" Compile everything with `-DGPCGEN_SINGLE` (both build files do); `kalman_tol` is "
                               "at least the single-precision floor of the project's loop." if single else ""))
        import casadi as ca

        from modelgen.codegen import tool_version

        readme = fill(template("README.md"), {
            "SCENARIO": case.scenario, "CONTROLLER": case.name, "ABOUT": case.about[:1].upper() + case.about[1:],
            "GPCGEN_VERSION": tool_version(), "CASADI_VERSION": ca.__version__,
            "SCENARIO_FILE": Path(case.file).name, "PRECISION": precision, "FILES": listed, "LIBRARY": LIBRARY,
            "S0_NOTE": s0_note, "STATUSES": _status_rows(), "MEMORY": _memory_text(memsize, measured),
            "SIZE_FLAGS": " ".join(f"`{x}`" for x in measured["flags"]), "SIZES": sizes}, "README.md")
        (stage / "README.md").write_text(readme, encoding="utf-8")
        files["README.md"] = readme.encode()
        manifest = {
            "scenario": case.scenario, "scenario_file": Path(case.file).name, "kind": case.kind,
            "controller": case.name, "precision": precision, "gpcgen_version": tool_version(),
            "casadi_version": ca.__version__, "memsize": memsize, "initial_factor": S0 is not None,
            "samples": case.samples,
            "model_functions": indirect, "plant_function": case.plant.name(),
            "sizes": measured["sizes"], "stack": measured["stack"], "size_flags": measured["flags"],
            "compiler": measured["compiler"],
            "files": {rel: hashlib.sha256(files[rel]).hexdigest() for rel in sorted(files)},
        }
        if target is not None:
            from controllers.export.board import board_fit

            manifest["target"] = board_fit(target, precision, memsize).as_json()
        (stage / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        _replace(stage, out)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    return ExportResult(folder=out, case=case, manifest=manifest)


def _replace(stage: Path, out: Path) -> None:
    """Move ``stage`` to ``out``, replacing an old folder whole (renames only)."""
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.absolute().parent))
        os.replace(out, old / "folder")
    os.replace(stage, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
