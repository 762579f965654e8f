"""File modes of what gpcgen writes: the user's umask, as a plain ``open`` or ``mkdir`` would give.

Every output is written under a temporary name and renamed into place (atomic writes), and the
temporary files and folders of :mod:`tempfile` are private (0600 and 0700) whatever the umask.
:func:`publish` gives such a file or folder the mode a plain ``open`` (0666) or ``mkdir`` (0777)
would have given it under the process's umask, before it is renamed into place.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["umask", "publish"]


def umask() -> int:
    """The process's umask (reading it means setting it: it is set back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def publish(path: str | Path, folder: bool) -> Path:
    """Give ``path`` the mode the umask gives a new file (0666) or folder (0777); returns ``path``.

    Parameters
    ----------
    path : str or Path
        A file or folder this process created.
    folder : bool
        Whether ``path`` is a folder. Only ``path`` itself is changed, not what it holds.
    """
    path = Path(path)
    os.chmod(path, (0o777 if folder else 0o666) & ~umask())
    return path
