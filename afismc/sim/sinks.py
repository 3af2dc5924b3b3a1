"""Where a run goes while it runs: the :class:`Sink` protocol and the thread that feeds sinks."""

from __future__ import annotations

import queue
import threading
from typing import Protocol

import numpy as np


class Sink(Protocol):
    """Something that receives a run as it happens (a log writer; :mod:`afismc.logs`).

    ``open`` before the first tick: the case, the plant (names, timing, model), the names of the
    recorded signals and a context dict (``plant``: the plant's description, ``n_steps``,
    ``units``: the unit of every recorded and derived signal);
    ``write`` once per block: ticks k0..k1 are final in the run's arrays ``signals`` (name ->
    (N, ...), see :mod:`afismc.signals`) with times ``t_s``; ``close`` with the finished
    :class:`afismc.sim.results.RunResult` (also after a failure: ``result.error`` says why).
    """

    def open(self, case, plant, signal_names: list[str], context: dict) -> None: ...
    def write(self, k0: int, k1: int, t_s: np.ndarray, signals: dict[str, np.ndarray]) -> None: ...
    def close(self, result) -> None: ...


class SinkWriter:
    """Hands the sinks their blocks on one background thread, at most one block behind the loop.

    The compiled tick releases the GIL, so the sinks' Python work (MCAP encoding) runs on the
    other core meanwhile.  The recorded arrays are preallocated and a block's rows are final when
    it is handed over, so the thread reads them while the loop fills later rows.  Handing over a
    block first waits until the previous one is written (a handshake, :meth:`write`), so at any
    moment at most one handed-over block is not yet on disk: a kill loses at most that one (a
    queue of one plus the block being written lost two: 12 of 16 kills measured).  A sink's
    exception is raised in the caller's thread at the next block or at :meth:`finish`.  Without
    sinks it does nothing.
    """

    def __init__(self, sinks):
        self.sinks = tuple(sinks)
        self.error: BaseException | None = None
        if not self.sinks:
            self.thread = None
            return
        self.queue: queue.Queue = queue.Queue(maxsize=1)
        self.thread = threading.Thread(target=self._work, name="afismc-sinks", daemon=True)
        self.thread.start()

    def _work(self):
        while True:
            item = self.queue.get()
            if item is None:
                return
            if self.error is None:
                try:
                    for s in self.sinks:
                        s.write(*item)
                except BaseException as exc:      # re-raised in the caller's thread
                    self.error = exc
            self.queue.task_done()

    def _raise(self):
        if self.error is not None:
            exc, self.error = self.error, None
            raise exc

    def write(self, k0: int, k1: int, t_s, signals) -> None:
        if self.thread is None:
            return
        self.queue.join()                         # the previous block is written (the handshake)
        self._raise()
        self.queue.put((k0, k1, t_s, signals))

    def finish(self) -> None:
        """Wait until every block is written (then the sinks may be closed)."""
        if self.thread is None:
            return
        self.queue.put(None)
        self.thread.join()
        self.thread = None
        self._raise()
