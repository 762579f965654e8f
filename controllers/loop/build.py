"""Build the compiled loop: its C sources, the generated model code, one shared library or program.

Everything is compiled by :mod:`modelgen.cbuild` (the project's one compiler driver, strict flags)
and cached by content in the build folder (``build/cloop``): a library or program is named by the
hash of its sources, headers and flags and rebuilt only when one of them changes; outputs are
renamed into place, so concurrent builds never see a half-written file.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Sequence

from modelgen.cbuild import (STRICT_FLAGS, build_root, building, compile_cached_object, compile_program,
                             compile_shared, compiler, run_compiler)

__all__ = ["C_DIR", "LIBRARY_SOURCES", "library_sources", "default_build_dir", "object_cache_dir", "digest",
           "compile_model_objects", "compile_loop_objects", "model_sources", "build_library", "compile_executable"]

#: The hand-written C of the loop (this package's folder).
C_DIR = Path(__file__).resolve().parents[1] / "clib"
#: Library sources, in link order (the harness and benchmark mains are separate).
LIBRARY_SOURCES = ("linalg.c", "zoh.c", "kalman.c", "gpc.c", "riccati.c", "qp.c", "ipm.c", "ipm_rows.c", "ipm_soft.c",
                   "bounds.c", "bounds_rows.c",
                   "loop_layout.c", "loop_model.c", "loop_kalman.c", "loop.c")


def library_sources() -> list[Path]:
    """Paths of the library's C sources."""
    return [C_DIR / name for name in LIBRARY_SOURCES]


def default_build_dir() -> Path:
    """``build/cloop`` at the project's top (ignored by git)."""
    return build_root() / "cloop"


def digest(paths, flags) -> str:
    """Content hash of ``paths``, the loop's headers, ``flags`` and the compiler (16 hex digits)."""
    h = hashlib.sha256()
    for p in sorted(str(p) for p in paths):
        h.update(p.encode())
        h.update(Path(p).read_bytes())
    for path in sorted(C_DIR.glob("*.h")):
        h.update(path.read_bytes())
    h.update(repr(tuple(flags)).encode())
    h.update(repr(compiler()).encode())
    return h.hexdigest()[:16]


def object_cache_dir() -> Path:
    """Where compiled model objects are kept between runs (``build/cloop/obj``, content-addressed)."""
    return default_build_dir() / "obj"


def compile_model_objects(sources: Sequence[Path], cache_dir: Path | None = None, opt: str = "-O2") -> list[Path]:
    """Compile generated model sources to position-independent objects, once per content.

    Generated robot code is large (a second to tens of seconds per file); its objects are named by
    the sha256 of the source, the flags and the compiler (:func:`modelgen.cbuild.compile_cached_object`),
    so every build variant of the loop (the ctypes library, the harness, the sanitizer builds) links
    the same object.
    """
    cache = Path(cache_dir) if cache_dir is not None else object_cache_dir()
    return [compile_cached_object(src, cache, opt) for src in sources]


def compile_loop_objects(opt: str = "-O2", extra: Sequence[str] = (), cache_dir: Path | None = None) -> list[Path]:
    """The loop's sources as position-independent objects, compiled once per content and flags.

    One folder of objects per digest of the sources, the loop's headers, ``opt``, ``extra`` and the
    compiler (:func:`digest`), so every library and program built with the same flags (the ctypes
    libraries of every model, the harnesses, the benchmarks) links the same objects and only the
    link is redone for another model.
    """
    folder = (Path(cache_dir) if cache_dir is not None else object_cache_dir()) / \
        f"loop-{digest(library_sources(), (opt, *extra))}"
    objects = [folder / (src.stem + ".o") for src in library_sources()]
    if not all(obj.is_file() for obj in objects):
        with building(folder):             # runs started together compile the set once
            for src, obj in zip(library_sources(), objects):
                if not obj.is_file():
                    run_compiler([*STRICT_FLAGS, opt, "-fPIC", f"-I{C_DIR}", *extra, "-c", str(src)], obj)
    return objects


def model_sources(models) -> list[Path]:
    """The generated sources of the models (:class:`controllers.loop.model.ModelSpec`), each once, in order."""
    out: list[Path] = []
    for m in models:
        for src in m.sources:
            if Path(src) not in out:
                out.append(Path(src))
    return out


def build_library(models: Sequence = (), out_dir: Path | None = None, opt: str = "-O2",
                  extra: Sequence[str] = (), object_dir: Path | None = None,
                  extra_sources: Sequence[Path] = ()) -> Path:
    """Compile the loop and link it with the models' generated code into one shared library.

    Parameters
    ----------
    models : sequence of ModelSpec
        Their ``sources`` are compiled (once per content, :func:`compile_model_objects`) and linked in.
    out_dir : Path, optional
        Default :func:`default_build_dir`.
    opt, extra :
        Optimisation flag and extra compiler arguments of the loop's sources, after the strict flags
        of :mod:`modelgen.cbuild`.
    object_dir : Path, optional
        Cache of the model objects and the loop's (default :func:`object_cache_dir`).
    extra_sources : sequence of Path
        More generated sources to link in (a plant's step function, for a harness linked with the
        shared library).

    Returns
    -------
    Path
        ``out_dir/libgpcgen-<hash>.so``; rebuilt only when a source, a header or a flag changed.
    """
    generated = model_sources(models)
    for src in extra_sources:
        if Path(src) not in generated:
            generated.append(Path(src))
    objs = compile_model_objects(generated, object_dir)
    sources = library_sources()
    out_dir = Path(out_dir) if out_dir is not None else default_build_dir()
    out = out_dir / f"libgpcgen-{digest([*sources, *objs], (opt, *extra))}.so"
    if not out.is_file():   # the loop's objects, compiled once for these flags, and a link
        loop = compile_loop_objects(opt, extra, object_dir)
        compile_shared([*loop, *objs], out, opt=opt, extra=[f"-I{C_DIR}", *extra])
    return out


def compile_executable(sources: Sequence[Path], output: Path, opt: str = "-O2", extra: Sequence[str] = (),
                       defines: Sequence[str] = ()) -> Path:
    """Compile and link a C program with the loop's headers and the strict flags.

    Raises
    ------
    modelgen.cbuild.CompileError
        With the compiler's command line and output.
    """
    return compile_program(sources, output, opt=opt, extra=extra, defines=defines, include=(C_DIR,))
