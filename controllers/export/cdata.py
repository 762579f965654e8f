"""Numbers and arrays as C source: literals that read back to the exporter's values.

A ``double`` is written as Python's shortest round-trip decimal (``repr``), which a C compiler
reads back to the same double; a ``float`` as numpy's shortest round-trip decimal of the
``float32`` value with the ``f`` suffix. Infinities become ``HUGE_VAL`` / ``HUGE_VALF``
(``<math.h>``); NaN is refused (no setting of the loop may hold one).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.export.case import ExportError

__all__ = ["REALS", "c_literal", "c_array", "c_matrix"]

#: The C types a real array may be written in.
REALS = ("double", "float")
_PER_LINE = 4


def c_literal(value: float, real: str = "double") -> str:
    """One real number as a C literal of type ``real`` (``"double"`` or ``"float"``).

    Raises
    ------
    ExportError
        ``value`` is NaN, or ``real`` is not one of :data:`REALS`.
    """
    if real not in REALS:
        raise ExportError(f"real: expected one of {REALS}, got {real!r}")
    x = float(value)
    if math.isnan(x):
        raise ExportError("a setting holds NaN, which no C setting of the loop takes")
    if math.isinf(x):
        name = "HUGE_VAL" if real == "double" else "HUGE_VALF"
        return name if x > 0 else f"-{name}"
    if real == "double":
        text = repr(x)
    else:
        text = str(np.float32(x))
        if not math.isfinite(float(np.float32(x))):
            raise ExportError(f"{x!r} overflows single precision")
    if "." not in text and "e" not in text and "inf" not in text:
        text += ".0"
    return text if real == "double" else text + "f"


def c_array(name: str, values, real: str = "double", comment: str = "", static: bool = True,
            ctype: str | None = None) -> str:
    """``static const <ctype> name[n] = {...};`` with ``values`` flattened as given (at least one).

    Parameters
    ----------
    name : str
        The C identifier.
    values : array_like
        Flattened in C order: pass column-major matrices as ``M.ravel(order="F")``.
    real : {"double", "float"}
    comment : str
        Written above the array (one line).
    static : bool
        ``static`` (file scope of the configuration) or an external definition (the example's data).
    ctype : str, optional
        The array's C type (``gpcgen_real``); default ``real``. The literals are of ``real``.
    """
    flat = [c_literal(v, real) for v in np.asarray(values, dtype=float).ravel()]
    if not flat:
        raise ExportError(f"{name}: an empty array has no C form")
    lines = [", ".join(flat[i:i + _PER_LINE]) for i in range(0, len(flat), _PER_LINE)]
    head = f"{'static ' if static else ''}const {ctype or real} {name}[{len(flat)}] = {{"
    body = ",\n".join(f"    {ln}" for ln in lines)
    note = f"/* {comment} */\n" if comment else ""
    return f"{note}{head}\n{body}\n}};\n"


def c_matrix(name: str, M, real: str = "double", what: str = "", static: bool = True,
             ctype: str | None = None) -> str:
    """A matrix as a column-major :func:`c_array`, its shape in the comment."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    comment = f"{what + ': ' if what else ''}{M.shape[0]} x {M.shape[1]}, column-major"
    return c_array(name, M.ravel(order="F"), real, comment, static, ctype)
