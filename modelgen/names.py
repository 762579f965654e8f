"""The names a user gives in a file: one rule, checked when the file is read.

A robot's name becomes the prefix of every C symbol of its generated code and the name of its
folder in ``generated/``; a scenario's, controller's or case's name becomes a folder or a file name
of the outputs, and for the compiled harness part of a C symbol. So a name must be usable as all
of these, on every file system, and decide no path outside the folder it is written to.

The rule: letters and digits in groups joined by single ``-`` (a robot: lower-case letters only;
other names may also use upper-case letters and ``_``), starting with a letter, at most
:data:`NAME_MAX` characters, not starting with ``casadi`` or ``gpcgen`` (the prefixes of
CasADi's and the loop's own C symbols), and not one of the words CasADi reserves for its own
Functions, :data:`RESERVED_WORDS` (``null``, ``jac``, ``hess``: its code generator aborts on a
file of that name), compared without regard to case. Its C form replaces every ``-`` by ``_``
(:func:`c_identifier`): ``fivebar-redundant`` -> ``fivebar_redundant``. Such a name has no path
separator, no ``..``, no space and no character a file system or a C compiler could object to.
"""

from __future__ import annotations

import re

__all__ = ["NAME_MAX", "RESERVED_PREFIXES", "RESERVED_WORDS", "name_problem", "c_identifier"]

#: The longest name (characters): generated file names and C symbols stay far below every limit.
NAME_MAX = 48
#: Prefixes of C symbols that are not the user's.
RESERVED_PREFIXES = ("casadi", "gpcgen")
#: Names CasADi refuses as a Function's or a generated file's name (``casadi::Function::check_name``).
RESERVED_WORDS = ("null", "jac", "hess")
_ROBOT = re.compile(r"[a-z][a-z0-9]*(?:-[a-z0-9]+)*")
_OTHER = re.compile(r"[A-Za-z][A-Za-z0-9]*(?:[-_][A-Za-z0-9]+)*")


def name_problem(value, robot: bool = False) -> str | None:
    """Why ``value`` cannot be a name (a sentence to follow "expected a name ..."), or None when it can.

    Parameters
    ----------
    value : object
        What the file holds.
    robot : bool
        Apply the robot rule (lower case only).
    """
    if not isinstance(value, str):
        return f"a string, got {type(value).__name__}"
    pattern = _ROBOT if robot else _OTHER
    letters = "lower-case letters" if robot else "letters"
    joins = "'-'" if robot else "'-' or '_'"
    if not value:
        return "a non-empty name"
    if len(value) > NAME_MAX:
        return f"at most {NAME_MAX} characters, got {len(value)}"
    if not pattern.fullmatch(value):
        return (f"{letters} and digits in groups joined by single {joins}, starting with a letter "
                f"(usable as a file name and, with '-' as '_', a C identifier), got {value!r}")
    lowered = value.lower()
    for prefix in RESERVED_PREFIXES:
        if lowered.startswith(prefix):
            return f"a name not starting with {prefix!r} (the prefix of other C symbols), got {value!r}"
    if lowered in RESERVED_WORDS:
        words = ", ".join(repr(w) for w in RESERVED_WORDS)
        return f"a name that is not a word CasADi reserves ({words}), got {value!r}"
    return None


def c_identifier(name: str) -> str:
    """The C form of a checked name: ``-`` replaced by ``_``."""
    return name.replace("-", "_")
