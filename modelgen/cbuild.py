"""Compile generated and hand-written C with the system compiler.

The flags are the project's strict set (docs/embedding.md section 2): C99, pedantic, all warnings as errors. The
compiler is ``$CC`` when set, else ``cc``. Errors raise :class:`CompileError` with the compiler's
output, so a warning in generated code fails loudly.
"""

from __future__ import annotations

import os
import shlex
import subprocess
from pathlib import Path

STRICT_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror")


class CompileError(RuntimeError):
    """The C compiler failed; the message carries its command line and output."""


def compiler() -> list[str]:
    """The C compiler command as a list (``$CC`` may carry flags)."""
    return shlex.split(os.environ.get("CC", "cc"))


def compile_shared(sources, output: Path, opt: str = "-O2", extra=()) -> Path:
    """Compile C sources into a shared library ``output`` with the strict flags."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    cmd = [*compiler(), *STRICT_FLAGS, opt, "-fPIC", "-shared", *map(str, sources), "-o", str(output),
           *extra, "-lm"]
    return _run(cmd, output)


def compile_objects(sources, workdir: Path, opt: str = "-O2", extra=()) -> list[Path]:
    """Compile each source to an object file in ``workdir`` (strict flags, ``-c``)."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    objs = []
    for src in sources:
        obj = workdir / (Path(src).stem + ".o")
        _run([*compiler(), *STRICT_FLAGS, opt, "-fPIC", "-c", str(src), "-o", str(obj), *extra], obj)
        objs.append(obj)
    return objs


def _run(cmd, output: Path) -> Path:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    return output
