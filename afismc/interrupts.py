"""Ctrl-C and SIGTERM handled one way at any moment: a flag the runs look at between blocks.

The command line installs :func:`handling` around its work.  A signal only sets a flag; every loop
that runs for long (the tick's blocks of a single run, each block of a batch's runs, a study's
chunks, a tuning's trials, an experiment's cases) calls :func:`check`, which raises
:class:`Interrupted` once the flag is set.  So an interrupt lands at a known point even while
numba compiles or a worker thread is inside MuJoCo (an exception raised from the handler itself
could be swallowed by a library or arrive in the middle of a C call), and the run in progress then
closes its logs marked ``failed`` with the reason, finished work stays valid, and the command
exits with 128 + the signal's number (130 for SIGINT, 143 for SIGTERM).  A second signal while
the first is being handled raises at once.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Any


class Interrupted(BaseException):
    """A run stopped by a signal (a BaseException: no ``except Exception`` swallows it)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        self.signal_name = signal.Signals(self.signum).name
        #: the result of the run cut off, as far as it got (set by afismc.sim.simulate.run_case)
        self.partial: Any = None
        #: what the command keeps of the interrupted work (set by the command line), for its message
        self.what: str | None = None
        super().__init__(f"interrupted by {self.signal_name}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


_received: list[int] = []
_lock = threading.Lock()


def _handler(signum, frame) -> None:
    with _lock:
        first = not _received
        _received.append(signum)
    if not first:
        raise Interrupted(signum)


def check() -> None:
    """Raise :class:`Interrupted` if a signal has arrived (call between blocks of work)."""
    if _received:
        raise Interrupted(_received[0])


def received() -> int | None:
    """The first signal received, or None."""
    return _received[0] if _received else None


@contextlib.contextmanager
def handling():
    """SIGINT and SIGTERM set the flag while inside (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    _received.clear()
    for s in old:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _received.clear()
