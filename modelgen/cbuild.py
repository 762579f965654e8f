"""The project's one C compiler driver: strict flags, shared libraries, objects, programs, caches.

The flags are the project's strict set (docs/embedding.md section 2): C99, pedantic, all warnings
as errors. The compiler is ``$CC`` when set, else ``cc``. Every compilation goes through :func:`run_compiler`, so a failure
raises :class:`CompileError` with the command line and the compiler's output and a warning in
generated code fails loudly. Outputs are written under a temporary name and renamed into place,
so that a run interrupted half-way, or two runs building the same file at once, never leave a
truncated object or program behind.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shlex
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

from modelgen.errors import GpcgenError

__all__ = ["STRICT_FLAGS", "BUILD_DIR_VARIABLE", "CompileError", "compiler", "build_root", "run_compiler", "compile_shared",
           "compile_objects", "compile_cached_object", "compile_program", "building"]

STRICT_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror")


class CompileError(GpcgenError, RuntimeError):
    """The C compiler failed; the message carries its command line and output."""


def compiler() -> list[str]:
    """The C compiler command as a list (``$CC`` may carry flags)."""
    return shlex.split(os.environ.get("CC", "cc"))


#: The environment variable that moves the build folder (for example to a fresh one per CI job).
BUILD_DIR_VARIABLE = "GPCGEN_BUILD_DIR"


def build_root() -> Path:
    """Where compiled libraries, programs and caches go: ``$GPCGEN_BUILD_DIR`` when set, else
    ``build/`` at the project's top (ignored by git).

    Everything in it is named by content and written by rename, so runs started together may
    share it.
    """
    override = os.environ.get(BUILD_DIR_VARIABLE)
    return Path(override) if override else Path(__file__).resolve().parent.parent / "build"


def run_compiler(args: Sequence[str], output: Path, cc: Sequence[str] | None = None,
                 cwd: Path | None = None) -> Path:
    """Run the compiler with ``args`` (everything after the compiler command) writing ``output``.

    The compiler writes to a temporary file next to ``output``, which is then renamed over it.
    ``cc`` is the compiler command (default :func:`compiler`), for example a cross compiler
    (:mod:`controllers.export.embedded`). ``cwd`` is the folder the compiler runs in (relative
    paths in ``args`` are relative to it; ``output`` is taken as given, relative to the caller's).

    Raises
    ------
    CompileError
        With the command line and the compiler's output.
    """
    output = Path(output).absolute()
    output.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".tmp", dir=output.parent)
    os.close(fd)
    cmd = [*(compiler() if cc is None else cc), *[str(a) for a in args], "-o", tmp]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
        if proc.returncode != 0:
            raise CompileError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
        os.replace(tmp, output)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return output


def compile_shared(sources, output: Path, opt: str = "-O2", extra=()) -> Path:
    """Compile C sources into a shared library ``output`` with the strict flags."""
    return run_compiler([*STRICT_FLAGS, opt, "-fPIC", "-shared", *map(str, sources), *extra, "-lm"], output)


def compile_objects(sources, workdir: Path, opt: str = "-O2", extra=()) -> list[Path]:
    """Compile each source to an object file in ``workdir`` (strict flags, ``-c``)."""
    workdir = Path(workdir)
    return [run_compiler([*STRICT_FLAGS, opt, "-fPIC", "-c", str(src), *extra], workdir / (Path(src).stem + ".o"))
            for src in sources]


@contextlib.contextmanager
def building(output: Path):
    """Hold an exclusive lock on ``output``'s build while the block runs (POSIX ``flock``).

    Runs started together that need the same cached file then compile it once: the second waits
    for the first and finds the file built. Where ``fcntl`` is missing the block runs unlocked
    (outputs are renamed into place, so that is only slower).
    """
    try:
        import fcntl
    except ImportError:                    # not POSIX
        yield
        return
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    with open(output.parent / f".{output.name}.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def compile_cached_object(source: Path, cache: Path, opt: str = "-O2") -> Path:
    """A position-independent object of ``source`` in ``cache``, compiled once per content.

    The object is named by the sha256 of the source, the flags and the compiler, so every build
    that links the same generated code shares one object, and a rebuild happens only when the code
    changes.
    """
    source = Path(source)
    flags = (*STRICT_FLAGS, opt, "-fPIC")
    h = hashlib.sha256(source.read_bytes())
    h.update(repr((flags, compiler())).encode())
    obj = Path(cache) / f"{source.stem}-{h.hexdigest()[:16]}.o"
    if not obj.is_file():
        with building(obj):
            if not obj.is_file():          # another run may have built it while this one waited
                run_compiler([*flags, "-c", str(source)], obj)
    return obj


def compile_program(sources: Sequence[Path], output: Path, opt: str = "-O2", extra: Sequence[str] = (),
                    defines: Sequence[str] = (), include: Sequence[Path] = ()) -> Path:
    """Compile and link a C program with the strict flags.

    Raises
    ------
    CompileError
        With the compiler's command line and output.
    """
    return run_compiler([*STRICT_FLAGS, opt, *[f"-I{d}" for d in include], *[f"-D{d}" for d in defines],
                         *map(str, sources), *extra, "-lm"], output)
