"""A C test harness built with some of the library's sources into a shared library, named by content."""

from __future__ import annotations

import ctypes
import os
import tempfile
from pathlib import Path

from controllers.loop.build import C_DIR, digest
from modelgen import cbuild


def build_c_harness(build: Path, name: str, harness: str, sources: list[str], single: bool) -> ctypes.CDLL:
    """Compile ``harness`` (C text) with ``sources`` (file names in controllers/clib) into ``build``.

    The library is named ``{name}-{digest}.so`` by the sources' and the harness's content and the
    precision (``GPCGEN_SINGLE`` when ``single``), so a run reuses what an earlier one built.
    """
    paths = [C_DIR / s for s in sources]
    defines = ["-DGPCGEN_SINGLE"] if single else []
    key = digest(paths, (harness, *defines))
    lib = build / f"{name}-{key}.so"
    if not lib.is_file():
        build.mkdir(parents=True, exist_ok=True)
        src = build / f"{name}-{key}.c"
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".c", dir=build)
        with os.fdopen(fd, "w") as f:
            f.write(harness)
        os.replace(tmp, src)  # written by rename: another worker may build the same file
        cbuild.compile_shared([src, *paths], lib, extra=[f"-I{C_DIR}", *defines])
    return ctypes.CDLL(str(lib))
