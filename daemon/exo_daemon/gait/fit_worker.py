"""A helper thread for the control loop's stride fits: their numpy part, off the control tick.

A stride fit (:class:`exo_daemon.gait.stride_series.DeferredFit`) is a few numpy calls: cheap on a
warm core, several times dearer inside a real-time tick, where a core that slept most of
the last millisecond comes back to cold caches. The loop hands the spectrum to
this thread right after a tick's commands are sent; it runs while the control thread
sleeps, and a later tick applies the result in a few microseconds of plain Python. If no
result comes within ``FitWorker.patience_ticks``, the loop fits in its own tick as without
the worker, so a stuck or dead helper costs latency, never a fit.

The thread is made before the control thread takes its real-time settings, so it runs at
normal priority on any of the process's CPUs: on the control thread's core it only gets
the CPU while the control thread sleeps. It shares the GIL: a control thread that wakes
while this one runs Python waits at most the switch interval the loop sets (a fifth of the
period) — the tick starts late, it is not cut short; the benchmark counts it.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable

log = logging.getLogger("exo.fits")


class FitWorker:
    """One daemon thread running submitted zero-argument jobs in order; a context manager."""

    patience_ticks = 50  # ticks the loop waits for a result before fitting in its own tick

    def __init__(self, name: str = "exo-stride-fits") -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self.done = 0  # jobs run
        self.failed = 0  # jobs that raised (logged; the loop then fits in its own tick)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        """Queue ``job``; never blocks."""
        self._jobs.put(job)

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            try:
                job()
                self.done += 1
            except Exception:  # a failed precompute only means the loop fits it itself
                self.failed += 1
                log.exception("stride fit job failed")

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def close(self, timeout_s: float = 1.0) -> None:
        """Let the queued jobs finish, then end the thread (waits up to ``timeout_s``)."""
        self._jobs.put(None)
        self._thread.join(timeout_s)

    def __enter__(self) -> FitWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
