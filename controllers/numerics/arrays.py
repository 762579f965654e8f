"""Checked conversion of array arguments, shared by the reference controllers.

Each function converts ``value`` to a float array, checks its shape and that every entry is finite,
and otherwise raises ``error`` (a ``ValueError`` subclass of the calling module) with a message
that starts with the argument's name, then says what was expected and what was given.
"""

from __future__ import annotations

import numbers

import numpy as np


def _where(index: tuple) -> str:
    return "" if not index else " at " + "".join(f"[{i}]" for i in index)


_PLAIN = frozenset((float, int, np.float64))   # the common numbers, passed without further look


def _not_a_number(value, index: tuple = ()) -> str | None:
    """What in ``value`` is not a number, as the rest of a message (``"a str ('1') at [0]"``); None if all are.

    A bool is an ``int`` to Python and ``np.asarray(x, dtype=float)`` reads ``"1.5"`` as 1.5 and
    ``None`` as NaN, so each is looked for here: in scalars, in nested lists and tuples (where
    numpy would turn ``[True, 1.0]`` into floats), in numpy arrays by their dtype (object arrays
    entry by entry). Anything else (an array-like object) is judged by the array numpy makes of it.
    """
    if type(value) in _PLAIN:
        return None
    if isinstance(value, (np.ndarray, np.generic)):
        kind = value.dtype.kind
        if kind in "iufc":
            return None
        if value.ndim == 0 and kind in "bUSO":
            return _not_a_number(value.item(), index)
        if kind == "b":
            return f"a numpy array of booleans (shape {value.shape}){_where(index)}"
        if kind in "US":
            return f"a numpy array of strings (dtype {value.dtype}, shape {value.shape}){_where(index)}"
        if kind == "O":
            for at in np.ndindex(value.shape):
                found = _not_a_number(value[at], index + at)
                if found is not None:
                    return found
            return None
        return f"a numpy array of dtype {value.dtype}{_where(index)}"
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            if type(item) in _PLAIN:
                continue
            found = _not_a_number(item, index + (i,))
            if found is not None:
                return found
        return None
    if isinstance(value, bool):
        return f"a bool ({value!r}){_where(index)}"
    if value is None:
        return f"None{_where(index)}"
    if isinstance(value, (str, bytes)):
        return f"a {type(value).__name__} ({value!r}){_where(index)}"
    if isinstance(value, numbers.Number):
        return None
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return None               # the conversion names what is wrong
    if arr.dtype.kind == "O" and arr.ndim == 0:
        return None               # an object numpy does not see into: the conversion judges it
    return _not_a_number(arr, index)


def real_array(name: str, value, error: type[ValueError] = ValueError, kind: str = "an array of real numbers"):
    """``value`` as a new float array; a complex one is refused, never cut to its real part.

    Every argument check of the package converts through here, so no module silently drops an
    imaginary part (numpy would, with only a warning), and none takes a string, a bool or None
    for a number (numpy would read ``"1.5"`` as 1.5, ``True`` as 1 and ``None`` as NaN): those
    are refused with ``error``, alone or anywhere inside the array (``kind`` says what was
    expected), e.g. ``u_max: expected numbers, got a str ('1')``.
    """
    bad = _not_a_number(value)
    if bad is not None:
        raise error(f"{name}: expected {kind}, got {bad}")
    try:
        complex_ = np.iscomplexobj(np.asarray(value))
    except (TypeError, ValueError):
        complex_ = False          # a ragged or odd value: the conversion below names what is wrong
    if complex_:
        raise error(f"{name}: expected real numbers, got complex ones (the imaginary part would be dropped)")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: expected {kind}, got {type(value).__name__} ({exc})") from None


def _real(name: str, value, kind: str, error) -> np.ndarray:
    return real_array(name, value, error, f"a {kind}")


def finite_matrix(name: str, value, rows: int | None = None, cols: int | None = None, *,
                  error: type[ValueError] = ValueError) -> np.ndarray:
    """A finite 2-D float array (a scalar is read as 1 x 1) with the expected rows and columns."""
    arr = _real(name, value, "2-D array of numbers", error)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise error(f"{name}: expected a 2-D array, got an array of shape {arr.shape}")
    if rows is not None and arr.shape[0] != rows:
        raise error(f"{name}: expected {rows} rows, got shape {arr.shape}")
    if cols is not None and arr.shape[1] != cols:
        raise error(f"{name}: expected {cols} columns, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name}: expected finite entries, got {np.count_nonzero(~np.isfinite(arr))} non-finite")
    return arr


def finite_vector(name: str, value, size: int, *, error: type[ValueError] = ValueError) -> np.ndarray:
    """A finite 1-D float array of ``size`` entries (a scalar when ``size == 1``, a row or column too)."""
    arr = _real(name, value, "vector of numbers", error)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.shape != (size,):
        raise error(f"{name}: expected a vector of {size} entries, got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name}: expected finite entries, got {np.count_nonzero(~np.isfinite(arr))} non-finite")
    return arr
