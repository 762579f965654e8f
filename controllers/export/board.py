"""The controller's memory against a board class's RAM (``gpcgen export --target``).

A board class is one of the bare-metal targets of :mod:`controllers.export.embedded` with a stated
RAM (:attr:`~controllers.export.embedded.Target.ram`, read from a typical board of the class). The
check is a warning, not a refusal: the board at hand may have more RAM than the class's typical
one, and the controller's memory is the static buffer alone (the firmware's stack, its own data
and the C library come on top of it).
"""

from __future__ import annotations

from dataclasses import dataclass

from controllers.export.embedded import TARGETS, Target
from modelgen.errors import GpcgenError

__all__ = ["BOARDS", "BoardError", "BoardFit", "board", "board_fit"]


class BoardError(GpcgenError, ValueError):
    """An unknown board class, or a precision the class does not build."""


#: The board classes by name: the targets with a stated RAM.
BOARDS = {name: t for name, t in TARGETS.items() if t.ram > 0}


def board(name: str, precision: str) -> Target:
    """The board class ``name``, checked against the export's ``precision``.

    Raises
    ------
    BoardError
        ``name`` is not a board class, or the class does not build ``precision``.
    """
    if name not in BOARDS:
        raise BoardError(f"--target: unknown board class {name!r}; valid: {', '.join(BOARDS)}")
    t = BOARDS[name]
    if precision not in t.precisions:
        raise BoardError(f"--target {name}: builds {' or '.join(t.precisions)} precision only, "
                         f"not {precision} (use --precision {t.precisions[0]})")
    return t


@dataclass(frozen=True)
class BoardFit:
    """The controller's memory against one board class's RAM.

    Attributes
    ----------
    target : str
        The board class.
    ram : int
        Its RAM, bytes.
    memsize : int
        The controller's memory (``gpcgen_memsize``), bytes.
    """

    target: str
    ram: int
    memsize: int

    @property
    def share(self) -> float:
        """The controller's memory as a fraction of the RAM."""
        return self.memsize / self.ram

    @property
    def fits(self) -> bool:
        """Whether the controller's memory is within the RAM."""
        return self.memsize <= self.ram

    def lines(self) -> list[str]:
        """The summary line and, when the memory exceeds the RAM, the warning line."""
        t = BOARDS[self.target]
        out = [f"  target {self.target}: {self.ram} bytes of RAM ({t.ram_board}); the controller memory is "
               f"{100 * self.share:.0f} % of it"]
        if not self.fits:
            out.append(f"warning: the controller memory ({self.memsize} bytes) exceeds a {self.target}'s RAM "
                       f"({self.ram} bytes) by {self.memsize - self.ram} bytes")
        return out

    def as_json(self) -> dict:
        """The manifest's ``target`` entry."""
        return {"name": self.target, "ram": self.ram, "share": round(self.share, 4), "fits": self.fits}


def board_fit(name: str, precision: str, memsize: int) -> BoardFit:
    """The controller's memory ``memsize`` (bytes) against the board class ``name``'s RAM."""
    return BoardFit(name, board(name, precision).ram, int(memsize))
