"""Checked conversion of array arguments, shared by the reference controllers.

Each function converts ``value`` to a float array, checks its shape and that every entry is finite,
and otherwise raises ``error`` (a ``ValueError`` subclass of the calling module) with a message
that starts with the argument's name, then says what was expected and what was given.
"""

from __future__ import annotations

import numpy as np


def real_array(name: str, value, error: type[ValueError] = ValueError, kind: str = "an array of real numbers"):
    """``value`` as a new float array; a complex one is refused, never cut to its real part.

    Every argument check of the package converts through here, so no module silently drops an
    imaginary part (numpy would, with only a warning).
    """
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
