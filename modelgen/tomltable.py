"""The one checked TOML reader: files decoded with clear refusals, then typed, checked reads by key.

:func:`read_toml` reads a file's bytes and :func:`decode_toml` turns them into tables, refusing a
file that is not text (a byte-order mark, bytes that are not UTF-8, NUL bytes) with the same kind of
one-line error as a TOML syntax error. Robot files and every scenario kind are read through them.

A :class:`TomlTable` wraps one table of a file decoded by ``tomllib``. Each read names the key,
checks its type and range and records the key as read; :meth:`TomlTable.done` then rejects the
keys nobody read, so a misspelt key is an error and never silently ignored. Every failure is an
exception of the class given to the table (by default :class:`ScenarioError`) naming the file, the
full dotted key (``controller[0].lambda``) and the reason.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from .errors import GpcgenError

__all__ = ["REQUIRED", "ScenarioError", "TomlTable", "typename", "decode_toml", "read_toml"]

#: The ``default`` of a read that makes the key required (the default of every read).
REQUIRED = object()


class ScenarioError(GpcgenError, ValueError):
    """A scenario file that cannot be used: names the file, the key and the reason."""

    def __init__(self, file: str | Path, key: str, reason: str) -> None:
        self.file, self.key, self.reason = str(file), key, reason
        super().__init__(f"{file}: {key}: {reason}")


def typename(value) -> str:
    """Describe a TOML value for an error message.

    Parameters
    ----------
    value
        Any value decoded by ``tomllib``.

    Returns
    -------
    str
        For example ``"boolean true"``, ``"number 3"``, ``"string 'x'"``, ``"an array"``.
    """
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, (int, float)):
        return f"number {value!r}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


class TomlTable:
    """One TOML table: typed reads by key, then :meth:`done` rejects the keys nobody read.

    Parameters
    ----------
    file : str
        The file the table comes from, as it is to appear in messages.
    path : str
        The dotted key of the table in the file (``""`` for the top level).
    data : dict
        The decoded table.
    error : type of ScenarioError, optional
        The exception class raised for every problem; called as ``error(file, key, reason)``.

    Raises
    ------
    ScenarioError
        (Of class ``error``.) ``data`` is not a table.

    Notes
    -----
    Every read method takes ``default``: without it the key is required, with it a missing key
    gives ``default``. Where the method says so, ``default=None`` gives ``None`` for a missing key.
    """

    def __init__(self, file: str, path: str, data, error: type[ScenarioError] = ScenarioError) -> None:
        self.file, self.path, self.data, self.error_class = file, path, data, error
        if not isinstance(data, dict):
            raise error(file, path or "(top level)", f"expected a table, got {typename(data)}")
        self.read: set[str] = set()

    def key(self, name: str) -> str:
        """The full dotted key of ``name`` in this table, as used in messages."""
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, reason: str) -> ScenarioError:
        """The exception (not raised) for key ``name`` of this table failing for ``reason``."""
        return self.error_class(self.file, self.key(name), reason)

    def has(self, name: str) -> bool:
        """Whether the table holds key ``name`` (does not count as a read)."""
        return name in self.data

    def raw(self, name: str, default=REQUIRED):
        """The value of ``name`` as decoded, unchecked.

        Raises
        ------
        ScenarioError
            The key is missing and no ``default`` is given.
        """
        self.read.add(name)
        if name not in self.data:
            if default is REQUIRED:
                raise self.error(name, "required key is missing")
            return default
        return self.data[name]

    def table(self, name: str, default=REQUIRED) -> TomlTable | None:
        """The sub-table ``[name]``; ``default=None`` makes it optional (``None`` when absent)."""
        value = self.raw(name, default)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(name, f"expected a table, got {typename(value)}")
        return TomlTable(self.file, self.key(name), value, self.error_class)

    def tables(self, name: str, required: bool = True) -> list[TomlTable]:
        """The array of tables ``[[name]]``, keyed ``name[0]``, ``name[1]``, ...

        Parameters
        ----------
        name : str
            The key.
        required : bool, optional
            When true (the default) the array must be present and hold at least one table; when
            false a missing key gives ``[]`` and an empty array is accepted.
        """
        value = self.raw(name, REQUIRED if required else [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, f"expected an array of tables ([[{self.key(name)}]]), got {typename(value)}")
        if required and not value:
            raise self.error(name, "expected at least one entry")
        return [TomlTable(self.file, f"{self.key(name)}[{i}]", v, self.error_class) for i, v in enumerate(value)]

    def string(self, name: str, default=REQUIRED, choices: tuple[str, ...] | None = None) -> str:
        """A string, optionally one of ``choices``."""
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {typename(value)}")
        if choices is not None and value not in choices:
            raise self.error(name, f"expected one of {', '.join(repr(c) for c in choices)}, got {value!r}")
        return value

    def strings(self, name: str, default=REQUIRED) -> list[str]:
        """A list of strings (possibly empty)."""
        value = self.raw(name, default)
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            raise self.error(name, f"expected a list of strings, got {value!r}")
        return list(value)

    def boolean(self, name: str, default=REQUIRED) -> bool:
        """``true`` or ``false``."""
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"expected true or false, got {typename(value)}")
        return value

    def integer(self, name: str, default=REQUIRED, minimum: int | None = None) -> int | None:
        """An integer (not a boolean, not a float), at least ``minimum`` when given.

        ``default=None`` gives ``None`` for a missing key.
        """
        value = self.raw(name, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"expected an integer, got {typename(value)}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"expected an integer >= {minimum}, got {value}")
        return value

    def number(self, name: str, default=REQUIRED, positive: bool = False, nonnegative: bool = False,
               minimum: float | None = None) -> float | None:
        """A finite number (integer or float, not a boolean) as a float.

        Parameters
        ----------
        name : str
            The key.
        default : optional
            The value of a missing key; ``None`` gives ``None``. Without it the key is required.
        positive, nonnegative : bool, optional
            Require ``> 0`` or ``>= 0``.
        minimum : float, optional
            Require ``>= minimum``.
        """
        value = self.raw(name, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"expected a number, got {typename(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(name, f"expected a finite number, got {value}")
        if positive and not value > 0:
            raise self.error(name, f"expected a positive number, got {value:g}")
        if nonnegative and value < 0:
            raise self.error(name, f"expected a number >= 0, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"expected a number >= {minimum:g}, got {value:g}")
        return value

    def numbers(self, name: str, default=REQUIRED, length: int | None = None) -> list[float] | None:
        """A non-empty list of finite numbers as floats, of ``length`` entries when given.

        ``default=None`` gives ``None`` for a missing key.
        """
        value = self.raw(name, default)
        if value is None and default is None:
            return None
        if not isinstance(value, list) or not value or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value
        ):
            raise self.error(name, f"expected a non-empty list of finite numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(name, f"expected {length} numbers, got {len(value)}")
        return [float(x) for x in value]

    def matrix(self, name: str, rows: int | None = None, cols: int | None = None, what: str = "") -> np.ndarray:
        """A required matrix given as a list of rows of finite numbers.

        Parameters
        ----------
        name : str
            The key.
        rows, cols : int, optional
            The required shape.
        what : str, optional
            Appended to shape messages, e.g. ``" (as A)"``.
        """
        value = self.raw(name)
        if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
            raise self.error(name, f"expected a matrix as a list of rows (e.g. [[1.0, 0.0]]), got {typename(value)}")
        widths = {len(r) for r in value}
        if len(widths) != 1 or 0 in widths:
            raise self.error(name, f"expected rows of one, non-zero length, got lengths {[len(r) for r in value]}")
        for r in value:
            for x in r:
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    raise self.error(name, f"expected numbers, got {typename(x)} {x!r}")
        arr = np.array(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.error(name, "expected finite numbers")
        if rows is not None and arr.shape[0] != rows:
            raise self.error(name, f"expected {rows} rows{what}, got {arr.shape[0]}")
        if cols is not None and arr.shape[1] != cols:
            raise self.error(name, f"expected {cols} columns{what}, got {arr.shape[1]}")
        return arr

    def vector(self, name: str, size: int, default=REQUIRED, what: str = "", nonnegative: bool = False,
               scalar: bool = True) -> np.ndarray:
        """A vector of ``size`` finite numbers.

        Parameters
        ----------
        name : str
            The key.
        size : int
            The required number of entries.
        default : optional
            The value of a missing key (a list, or a number when ``scalar``).
        what : str, optional
            Appended to size messages, e.g. ``" (one per output)"``.
        nonnegative : bool, optional
            Require every entry ``>= 0``.
        scalar : bool, optional
            Accept a single number for ``size`` equal entries (the default).
        """
        value = self.raw(name, default)
        if scalar and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value] * size
        if not isinstance(value, list):
            hint = "a number or a list" if scalar else "a list"
            raise self.error(name, f"expected {hint} of {size} numbers{what}, got {typename(value)}")
        for x in value:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise self.error(name, f"expected numbers, got {typename(x)} {x!r}")
        if len(value) != size:
            raise self.error(name, f"expected {size} entries{what}, got {len(value)}")
        arr = np.array(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.error(name, "expected finite numbers")
        if nonnegative and np.any(arr < 0):
            raise self.error(name, f"expected numbers >= 0, got {arr.tolist()}")
        return arr

    def done(self) -> None:
        """Reject the keys of the table that no read asked for.

        Raises
        ------
        ScenarioError
            Naming the first unknown key and listing the others.
        """
        unknown = [k for k in self.data if k not in self.read]
        if unknown:
            more = f" (also unknown: {', '.join(unknown[1:])})" if unknown[1:] else ""
            raise self.error(unknown[0], "unknown key" + more)


#: The UTF-8 byte-order mark; TOML files must not start with it.
BOM = b"\xef\xbb\xbf"


def decode_toml(data: bytes, file, error=ScenarioError, syntax_key: str = "(syntax)",
                encoding_key: str = "(encoding)") -> dict:
    """The tables of a TOML file's bytes, or one error naming the file and what is wrong.

    Parameters
    ----------
    data : bytes
        The file's contents.
    file : str or Path
        The file as it is to appear in messages.
    error : callable ``(file, key, reason) -> Exception``
        The error class of the file's kind.
    syntax_key, encoding_key : str
        The key named for a TOML syntax error and for bytes that are not text.

    Raises
    ------
    Exception of class ``error``
        A byte-order mark, bytes that are not UTF-8, a NUL byte (a binary file) or a TOML syntax error.
    """
    if data.startswith(BOM):
        raise error(file, encoding_key, "the file starts with a UTF-8 byte-order mark; save it as UTF-8 without one")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise error(file, encoding_key, f"not a text file: a NUL byte at byte {nul}")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(file, encoding_key, f"not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(file, syntax_key, f"not valid TOML: {exc}") from None


def read_toml(path, error=ScenarioError) -> dict:
    """Read and decode the TOML file ``path`` (:func:`decode_toml`).

    Raises
    ------
    Exception of class ``error``
        The file cannot be read (key ``(file)``), is not text or is not valid TOML.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except IsADirectoryError:
        raise error(path, "(file)", "is a directory, not a file") from None
    except OSError as exc:
        raise error(path, "(file)", f"cannot read: {exc.strerror or exc}") from None
    return decode_toml(data, path, error)
