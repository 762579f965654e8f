"""A stop asked for by a signal, held until the running loop's next sample sees it.

The command line stops a run on Ctrl-C or SIGTERM by raising ``KeyboardInterrupt`` from its
signal handler (:func:`on_signal`), so that every cleanup runs. Raised while the numpy backend
is inside a CasADi evaluation (most of a sample's time), the exception can be lost: CasADi's
Python layer drops it, and the run goes on to its end. The handler therefore also records the request, and every
closed loop calls :func:`check` once a sample (:class:`controllers.engine.simulate.Progress`),
which raises the interrupt again where nothing can drop it.
"""

from __future__ import annotations

__all__ = ["on_signal", "request", "check", "reset"]

_requested = False


def request() -> None:
    """Record that the run is to stop (called from a signal handler: sets a flag only)."""
    global _requested
    _requested = True


def on_signal(signum, frame) -> None:
    """The command line's SIGTERM and SIGINT handler: record the stop and raise ``KeyboardInterrupt``
    (temporary folders and partial outputs are removed as the run unwinds)."""
    request()
    raise KeyboardInterrupt


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a stop was requested and not yet reset."""
    if _requested:
        raise KeyboardInterrupt


def reset() -> None:
    """Forget a requested stop (for a process that goes on after handling it)."""
    global _requested
    _requested = False
