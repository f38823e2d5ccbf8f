"""How a run ends on SIGINT (Ctrl-C) or SIGTERM: one exception, raised where it is safe.

:class:`RunInterrupted` is a ``KeyboardInterrupt`` that knows its signal (exit status 130 for
SIGINT, 143 for SIGTERM) and may carry the rows recorded before it (``partial_results``).

:func:`interruptible` installs handlers for both signals for the duration of a run:

* immediate (the default): the handler raises at once. For a process that runs no FMU code
  itself (the parent of isolated variant processes): its blocking waits are interrupted.
* deferred: the handler only notes the signal, and :func:`check` raises it. For a process in
  which FMUs run (an in-process run, an SSP run, a variant process): an exception raised inside
  an FMU's Python code would come back as ``fmi2Fatal`` and be recorded as an FMU failure, so the
  master calls :func:`check` between steps instead (robopid.cosim.master).
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["RunInterrupted", "interruptible", "check", "clear", "pending", "EXIT_STATUS"]

#: Exit status of a run ended by a signal (128 + the signal number, as shells report it).
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}
_NAMES = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}

_state = {"pending": None, "deferred": False}


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by SIGINT or SIGTERM (``signal_number``); ``partial_results``: rows so far."""

    def __init__(self, signal_number: int = signal.SIGINT, partial_results=None):
        self.signal_number = int(signal_number)
        self.partial_results = partial_results
        super().__init__(f"interrupted ({self.signal_name})")

    @property
    def signal_name(self) -> str:
        return _NAMES.get(self.signal_number, f"signal {self.signal_number}")

    @property
    def exit_code(self) -> int:
        return EXIT_STATUS.get(self.signal_number, 128 + self.signal_number)


def as_run_interrupted(exc: BaseException) -> RunInterrupted:
    """``exc`` (a KeyboardInterrupt) as a RunInterrupted (a plain one is a SIGINT)."""
    return exc if isinstance(exc, RunInterrupted) else RunInterrupted(signal.SIGINT)


def pending() -> int | None:
    """The signal noted by a deferred handler and not yet raised, or None."""
    return _state["pending"]


def deferred_active() -> bool:
    """True while a deferred :func:`interruptible` is installed (the master then calls check)."""
    return _state["deferred"]


def clear() -> None:
    """Forget a noted signal (after the caller has acted on it, e.g. stopped its children)."""
    _state["pending"] = None


def check() -> None:
    """Raise the noted signal as RunInterrupted (a no-op without one)."""
    number = _state["pending"]
    if number is not None:
        _state["pending"] = None
        raise RunInterrupted(number)


@contextmanager
def interruptible(deferred: bool = False):
    """SIGINT and SIGTERM end the enclosed code with RunInterrupted (see the module docstring).

    Outside the main thread (signals cannot be handled there) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(number, _frame):
        if deferred:
            if _state["pending"] is None:
                _state["pending"] = number
        else:
            raise RunInterrupted(number)

    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    saved = dict(_state)
    _state.update(pending=None, deferred=deferred)
    for number in previous:
        signal.signal(number, handler)
    try:
        yield
        if deferred:
            check()  # a signal that came after the last step: still an interruption
    finally:
        for number, old in previous.items():
            signal.signal(number, old if old is not None else signal.SIG_DFL)
        _state.update(saved)
