"""The one exception base of gpcgen.

Every error the project raises on purpose derives from :class:`GpcgenError`: a bad robot or
scenario file, an unreachable pose, an argument of the wrong shape, a failed C build, a step of the
compiled loop that returns a status. The command line turns any of them into one line naming the
file, the key or the argument and the reason, and exit status 2; any other exception is a bug and
keeps its traceback.

Each concrete class also derives from the built-in class that describes it best (``ValueError``
for bad input, ``RuntimeError`` for a failed compilation), so code that catches those keeps working.
"""

from __future__ import annotations

__all__ = ["GpcgenError", "one_line"]


class GpcgenError(Exception):
    """Base of every error gpcgen raises for a reason a user can act on."""


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` as one line: its first line, with a note when lines were left out.

    Parameters
    ----------
    exc : BaseException

    Returns
    -------
    str
    """
    text = str(exc).strip() or type(exc).__name__
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if len(lines) <= 1:
        return text
    return f"{lines[0]} (and {len(lines) - 1} more lines of detail)"
