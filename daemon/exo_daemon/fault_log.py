"""The supervisor's faults, resets and state changes in the daemon's log (stderr; the journal
under systemd), written by a thread of their own, never by the control thread.

Each note is logged once, and each kind at most once per ``every_s``: what comes in between
is counted and said with the kind's next line ("3 more like it since"), so a fault that
flaps a thousand times a second is a few lines, not megabytes.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

log = logging.getLogger("exo.safety")


class RateLimitedLog:
    """Lines by key: each key at most once per ``every_s`` (s); the skipped ones counted."""

    def __init__(self, logger: logging.Logger, every_s: float = 5.0) -> None:
        self.logger, self.every_s = logger, every_s
        self._last: dict[str, float] = {}
        self._skipped: dict[str, int] = {}

    def line(self, key: str, text: str, now: float | None = None) -> bool:
        """Log ``text`` unless ``key`` was logged less than ``every_s`` ago; True if logged."""
        now = time.monotonic() if now is None else now
        if now - self._last.get(key, -float("inf")) < self.every_s:
            self._skipped[key] = self._skipped.get(key, 0) + 1
            return False
        self._last[key] = now
        skipped = self._skipped.pop(key, 0)
        more = f" ({skipped} more like it in the last {self.every_s:g} s)" if skipped else ""
        self.logger.warning("%s%s", text, more)
        return True

    def flush(self) -> None:
        """Say what was skipped and not said yet."""
        for key, n in sorted(self._skipped.items()):
            self.logger.warning("%s: %d more not logged in the last %g s", key, n, self.every_s)
        self._skipped.clear()


class FaultLog:
    """Drains ``notes`` (``(key, line)`` pairs a :class:`~exo_daemon.control.safety.Supervisor`
    appends) into the log every ``period_s`` on a daemon thread."""

    def __init__(self, notes: deque[tuple[str, str]], every_s: float = 5.0, period_s: float = 0.1) -> None:
        self.notes, self.period_s = notes, period_s
        self.out = RateLimitedLog(log, every_s)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> FaultLog:
        self._thread = threading.Thread(target=self._run, name="exo-fault-log", daemon=True)
        self._thread.start()
        return self

    def drain(self) -> None:
        while self.notes:
            try:
                key, text = self.notes.popleft()
            except IndexError:
                return
            self.out.line(key, text)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.drain()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.drain()
        self.out.flush()
