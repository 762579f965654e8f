"""The one checked TOML reader: files decoded with clear refusals, then typed, checked reads by key.

:func:`read_toml` reads a file's bytes and :func:`decode_toml` turns them into tables, refusing a
file that is not text (a byte-order mark, bytes that are not UTF-8, NUL bytes) with the same kind of
one-line error as a TOML syntax error. Robot files and every scenario kind are read through them.

A :class:`TomlTable` wraps one table of a file decoded by ``tomllib``. Each read names the key,
checks its type and range and records the key as read; :meth:`TomlTable.done` then rejects the
keys nobody read, so a misspelt key is an error and never silently ignored. A reader may also
declare a table's keys up front (:meth:`TomlTable.expect`): unknown keys are then refused before
missing ones, since a misspelt key is the usual cause of a missing one. Every failure is an
exception of the class given to the table (by default :class:`ScenarioError`) naming the file, the
full dotted key (``controller[0].lambda``, ``arm[2].proximal.length``) and the reason.

The wording is the same for every kind of file:

* a missing key: ``required key is missing``;
* an unknown key: ``unknown key (did you mean 'length'?); expected one of: length, mass`` (the
  hint when a known key is close, compared without regard to case; the keys the table takes when
  the reader declared or asked for any; ``; also unknown: ...`` naming the others);
* a wrong type: ``expected a number, got a string ('0.2')``, with the value for a scalar;
* a range: ``expected a number > 0, got 0``, ``expected a number >= 0, got -1``;
* an entry of an array: its own key, ``base[1]: expected a finite number, got inf``;
* a file that is not text or not TOML: the keys ``(encoding)`` and ``(syntax)`` (also arrays and
  inline tables nested deeper than :data:`MAX_NESTING`); a file that cannot be read or is not a
  regular file: ``(file)``.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import stat
import tomllib
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from modelgen.errors import GpcgenError

__all__ = ["REQUIRED", "ScenarioError", "TomlTable", "typename", "close_match", "decode_toml", "read_bytes",
           "read_toml", "file_problem", "MAX_FILE_BYTES", "MAX_NESTING"]

#: The ``default`` of a read that makes the key required (the default of every read).
REQUIRED = object()

#: A key written bare in TOML; any other key is shown quoted in messages (``drives."re 25"``).
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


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
        The TOML type with the value of a scalar: ``"a boolean (true)"``, ``"an integer (3)"``,
        ``"a float (0.25)"``, ``"a string ('x')"``; ``"an array"``, ``"a table"``; ``"a datetime"``,
        ``"a date"``, ``"a time"`` for TOML's dates and times.
    """
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, int):
        return f"an integer ({value})"
    if isinstance(value, float):
        return f"a float ({value!r})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


def close_match(name: str, candidates: Iterable[str], cutoff: float = 0.6) -> str | None:
    """The candidate closest to ``name`` (``difflib``, ignoring case), or None when none is close.

    Parameters
    ----------
    name : str
        A key as written in a file.
    candidates : iterable of str
        The keys it may have been meant to be.
    cutoff : float, optional
        The least similarity ratio in ``[0, 1]`` that counts as close (``difflib``'s default 0.6).

    Returns
    -------
    str or None
        One of ``candidates``, as spelt there.
    """
    by_lower: dict[str, str] = {}
    for c in candidates:
        by_lower.setdefault(c.lower(), c)
    found = difflib.get_close_matches(name.lower(), list(by_lower), n=1, cutoff=cutoff)
    return by_lower[found[0]] if found else None


def _quoted(name: str) -> str:
    return name if _BARE_KEY.fullmatch(name) else '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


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
    error : callable ``(file, key, reason) -> Exception``, optional
        The exception class raised for every problem (by default :class:`ScenarioError`; robot
        files use ``RobotFileError``).

    Raises
    ------
    ScenarioError
        (Of class ``error``.) ``data`` is not a table.

    Notes
    -----
    Every read method takes ``default``: without it the key is required, with it a missing key
    gives ``default``. Where the method says so, ``default=None`` gives ``None`` for a missing key.
    """

    def __init__(self, file: str, path: str, data,
                 error: Callable[[str, str, str], Exception] = ScenarioError) -> None:
        self.file, self.path, self.data, self.error_class = file, path, data, error
        if not isinstance(data, dict):
            raise error(file, path or "(top level)", f"expected a table, got {typename(data)}")
        # Ordered sets (dicts of None): the keys asked for, and the keys declared by expect().
        self.read: dict[str, None] = {}
        self.declared: dict[str, None] = {}

    def key(self, name: str) -> str:
        """The full dotted key of ``name`` in this table, as used in messages (quoted unless bare)."""
        return f"{self.path}.{_quoted(name)}" if self.path else _quoted(name)

    def error(self, name: str, reason: str) -> Exception:
        """The exception (not raised) for key ``name`` of this table failing for ``reason``."""
        return self.error_class(self.file, self.key(name), reason)

    def has(self, name: str) -> bool:
        """Whether the table holds key ``name`` (does not count as a read)."""
        return name in self.data

    def names(self) -> list[str]:
        """The keys of the table in file order (does not count as a read)."""
        return list(self.data)

    def known(self) -> list[str]:
        """The keys this table takes, as far as the reader said: declared first, then asked for."""
        return list({**self.declared, **self.read})

    def expect(self, required: Iterable[str] = (), optional: Iterable[str] = (),
               refused: dict[str, str] | None = None) -> None:
        """Declare the table's keys and check them now: unknown keys first, then missing ones.

        A misspelt key is the usual cause of a missing one, so it is the one reported. The keys
        still have to be read; :meth:`done` then also rejects a declared key nobody read.

        Parameters
        ----------
        required, optional : iterable of str
            The keys the table must and may hold, in the order the message lists them.
        refused : dict of str to str, optional
            Keys that have a meaning elsewhere but not here, each with the reason it is refused.

        Raises
        ------
        ScenarioError
            (Of class ``error``.) The first key of the table that is refused or unknown, else the
            first required key that is missing.
        """
        required, optional = tuple(required), tuple(optional)
        for name in required + optional:
            self.declared[name] = None
        for name in self.data:
            if name in self.declared:
                continue
            if refused and name in refused:
                raise self.error(name, refused[name])
            raise self.error(name, self._unknown_reason(name, []))
        for name in required:
            if name not in self.data:
                raise self.error(name, "required key is missing")

    def _unknown_reason(self, name: str, others: list[str]) -> str:
        known = self.known()
        hint = close_match(name, known)
        reason = "unknown key" + (f" (did you mean {hint!r}?)" if hint else "")
        if known:
            reason += f"; expected one of: {', '.join(_quoted(k) for k in known)}"
        if others:
            reason += f"; also unknown: {', '.join(_quoted(k) for k in others)}"
        return reason

    def raw(self, name: str, default=REQUIRED):
        """The value of ``name`` as decoded, unchecked.

        Raises
        ------
        ScenarioError
            The key is missing and no ``default`` is given. When a key of the table that nobody
            read or declared is close to ``name``, the message asks whether it is a misspelling
            (only a question: the reader may not have asked for that key yet).
        """
        self.read[name] = None
        if name not in self.data:
            if default is REQUIRED:
                unread = [k for k in self.data if k not in self.read and k not in self.declared]
                # stricter than the unknown-key hint: an unread key may yet be a valid one
                near = close_match(name, unread, cutoff=0.8)
                hint = f" (is {_quoted(near)!r} a misspelling of it?)" if near else ""
                raise self.error(name, "required key is missing" + hint)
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

    def tables(self, name: str, required: bool = True, start: int = 0) -> list[TomlTable]:
        """The array of tables ``[[name]]``, keyed ``name[0]``, ``name[1]``, ...

        Parameters
        ----------
        name : str
            The key.
        required : bool, optional
            When true (the default) the array must be present and hold at least one table; when
            false a missing key gives ``[]`` and an empty array is accepted.
        start : int, optional
            The number of the first table in messages (robot files count ``arm[1]`` from 1).
        """
        value = self.raw(name, REQUIRED if required else [])
        section = f"[[{self.key(name)}]]"
        if not isinstance(value, list):
            raise self.error(name, f"expected an array of tables ({section} sections), got {typename(value)}")
        if required and not value:
            raise self.error(name, "expected at least one entry")
        keys = [f"{self.key(name)}[{i + start}]" for i in range(len(value))]
        for key, v in zip(keys, value):
            if not isinstance(v, dict):
                raise self.error_class(self.file, key, f"expected a table (one {section} section), got {typename(v)}")
        return [TomlTable(self.file, key, v, self.error_class) for key, v in zip(keys, value)]

    def string(self, name: str, default=REQUIRED, choices: tuple[str, ...] | None = None) -> str:
        """A string, optionally one of ``choices``."""
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {typename(value)}")
        if choices is not None and value not in choices:
            raise self.error(name, f"expected one of {', '.join(repr(c) for c in choices)}, got {value!r}")
        return value

    def strings(self, name: str, default=REQUIRED) -> list[str]:
        """An array of strings (possibly empty)."""
        value = self.raw(name, default)
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            raise self.error(name, f"expected an array of strings, got {value!r}")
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

    def _float(self, key: str, value) -> float:
        """``value`` as a finite float; errors name ``key`` (a full key, e.g. ``base[1]``)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error_class(self.file, key, f"expected a number, got {typename(value)}")
        try:
            x = float(value)
        except OverflowError:
            raise self.error_class(self.file, key, f"number too large for a float: {value}") from None
        if not math.isfinite(x):
            raise self.error_class(self.file, key, f"expected a finite number, got {x}")
        return x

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
        value = self._float(self.key(name), value)
        if positive and not value > 0:
            raise self.error(name, f"expected a number > 0, got {value:g}")
        if nonnegative and value < 0:
            raise self.error(name, f"expected a number >= 0, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"expected a number >= {minimum:g}, got {value:g}")
        return value

    def numbers(self, name: str, default=REQUIRED, length: int | None = None) -> list[float] | None:
        """A non-empty array of finite numbers as floats, of ``length`` entries when given.

        ``default=None`` gives ``None`` for a missing key.
        """
        value = self.raw(name, default)
        if value is None and default is None:
            return None
        if not isinstance(value, list) or not value or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value
        ):
            raise self.error(name, f"expected a non-empty array of finite numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(name, f"expected {length} numbers, got {len(value)}")
        return [self._float(f"{self.key(name)}[{j}]", x) for j, x in enumerate(value)]

    def matrix(self, name: str, rows: int | None = None, cols: int | None = None, what: str = "") -> np.ndarray:
        """A required matrix given as an array of rows of finite numbers.

        Parameters
        ----------
        name : str
            The key.
        rows, cols : int, optional
            The required shape.
        what : str, optional
            Appended to shape messages, e.g. ``" (as A)"``.

        Raises
        ------
        ScenarioError
            (Of class ``error``.) Not an array of rows of one length, a wrong shape, or an entry
            that is not a finite number (keyed ``name[i][j]``).
        """
        value = self.raw(name)
        if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
            raise self.error(name, f"expected a matrix as an array of rows (e.g. [[1.0, 0.0]]), got {typename(value)}")
        widths = {len(r) for r in value}
        if len(widths) != 1 or 0 in widths:
            raise self.error(name, f"expected rows of one, non-zero length, got lengths {[len(r) for r in value]}")
        arr = np.array([[self._float(f"{self.key(name)}[{i}][{j}]", x) for j, x in enumerate(r)]
                        for i, r in enumerate(value)], dtype=float)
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
            The value of a missing key (an array, or a number when ``scalar``).
        what : str, optional
            Appended to size messages, e.g. ``" (one per output)"``.
        nonnegative : bool, optional
            Require every entry ``>= 0``.
        scalar : bool, optional
            Accept a single number for ``size`` equal entries (the default).

        Raises
        ------
        ScenarioError
            (Of class ``error``.) Not an array (or number), a wrong length, or an entry that is not
            a finite number (keyed ``name[j]``, from 0) or is negative under ``nonnegative``.
        """
        value = self.raw(name, default)
        if scalar and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value] * size
        if not isinstance(value, list):
            hint = "a number or an array" if scalar else "an array"
            raise self.error(name, f"expected {hint} of {size} numbers{what}, got {typename(value)}")
        if len(value) != size:
            raise self.error(name, f"expected {size} entries{what}, got {len(value)}")
        arr = np.array([self._float(f"{self.key(name)}[{j}]", x) for j, x in enumerate(value)], dtype=float)
        if nonnegative:
            for j, x in enumerate(arr):
                if x < 0:
                    raise self.error_class(self.file, f"{self.key(name)}[{j}]", f"expected a number >= 0, got {x:g}")
        return arr

    def done(self) -> None:
        """Reject the keys of the table that no read asked for.

        Raises
        ------
        ScenarioError
            (Of class ``error``.) Naming the first unknown key, with a "did you mean" hint when a
            known key is close, the keys the table takes, and the other unknown keys.
        """
        unknown = [k for k in self.data if k not in self.read]
        if unknown and unknown[0] in self.declared:
            # expect() accepted it, so the file is fine and the reader forgot to read it
            raise self.error(unknown[0], "accepted by expect() but never read: a bug of the reader")
        if unknown:
            raise self.error(unknown[0], self._unknown_reason(unknown[0], unknown[1:]))


#: The UTF-8 byte-order mark; TOML files must not start with it.
BOM = b"\xef\xbb\xbf"

#: The deepest arrays and inline tables may nest (the shipped files: 3); ``tomllib`` recurses.
MAX_NESTING = 64

# What can hold a bracket that is not one: strings (multi-line first) and comments; then brackets.
_NESTING_TOKEN = re.compile(r'"""(?:[^\\]|\\[\s\S])*?"""(?!")|\'\'\'[\s\S]*?\'\'\'(?!\')'
                            r'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'|#[^\n]*|[\[{]|[\]}]')


def _too_deep(text: str) -> tuple[int, int] | None:
    """``(line, depth)`` where arrays and inline tables first nest deeper than :data:`MAX_NESTING`, or None.

    A lexical scan, without recursion: brackets in strings and comments do not count; a table
    header (``[[arm]]``) counts as two levels.
    """
    if text.count("[") + text.count("{") <= MAX_NESTING:
        return None
    depth = 0
    for m in _NESTING_TOKEN.finditer(text):
        ch = m.group()
        if ch in "[{":
            depth += 1
            if depth > MAX_NESTING:
                return text.count("\n", 0, m.start()) + 1, depth
        elif ch in "]}":
            depth = max(depth - 1, 0)
    return None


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
    deep = _too_deep(text)
    if deep is not None:
        raise error(file, syntax_key, f"expected arrays and inline tables nested at most {MAX_NESTING} levels "
                                      f"deep, got more at line {deep[0]}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(file, syntax_key, f"not valid TOML: {exc}") from None
    except RecursionError:  # pragma: no cover - _too_deep refuses such a file first
        raise error(file, syntax_key, f"expected nesting at most {MAX_NESTING} levels deep, got more") from None

#: The largest robot or scenario file read (bytes); the shipped ones are below 10 kB.
MAX_FILE_BYTES = 16 * 1024 * 1024

_FILE_TYPES = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
               (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


def file_problem(path) -> str | None:
    """Why ``path`` cannot be read as a robot or scenario file, or None when it is a regular file.

    Decided on ``os.stat`` before anything opens it: ``/dev/zero`` would be read forever and a FIFO
    would block the open. The reason is ``not a regular file (a FIFO)`` (a directory, a character
    or block device, a socket) or ``cannot read: ...`` (``No such file or directory``, a permission).
    """
    try:
        st = os.stat(path)
    except OSError as exc:
        return f"cannot read: {exc.strerror or exc}"
    if stat.S_ISREG(st.st_mode):
        return None
    what = next((name for test, name in _FILE_TYPES if test(st.st_mode)), "a special file")
    return f"not a regular file ({what})"


def read_bytes(path, error=ScenarioError, file=None) -> bytes:
    """The bytes of the file ``path``, or one error naming the file.

    Parameters
    ----------
    path : str or Path
    error : callable ``(file, key, reason) -> Exception``
        The error class of the file's kind.
    file : str, optional
        The file as it is to appear in messages (default ``path``).

    Raises
    ------
    Exception of class ``error``
        The file is missing, not a regular file (a directory, a device such as ``/dev/zero``, a
        FIFO), larger than :data:`MAX_FILE_BYTES` or cannot be read (key ``(file)``).
    """
    path = Path(path)
    shown = path if file is None else file
    problem = file_problem(path)
    if problem is not None:
        raise error(shown, "(file)", problem)
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise error(shown, "(file)", f"cannot read: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise error(shown, "(file)", f"expected a file of at most {MAX_FILE_BYTES:,} bytes, got a larger one")
    return data


# read_toml's parameters are read_bytes', documented again on purpose: each is a public entry point
def read_toml(path, error=ScenarioError, file=None) -> dict:
    """Read and decode the TOML file ``path`` (:func:`read_bytes`, :func:`decode_toml`).

    Parameters
    ----------
    path : str or Path
    error : callable ``(file, key, reason) -> Exception``
        The error class of the file's kind.
    file : str, optional
        The file as it is to appear in messages (default ``path``).

    Raises
    ------
    Exception of class ``error``
        The file cannot be read (key ``(file)``), is not text (``(encoding)``) or is not valid TOML
        (``(syntax)``).
    """
    return decode_toml(read_bytes(path, error, file), Path(path) if file is None else file, error)
