"""SIGTERM and SIGINT during the daemon's start-up and run: a clean stop at any moment.

This module imports nothing heavy, so the ``exo`` command installs the handlers before it
imports the daemon (numpy, zenoh, python-can take a second or more to load); a
signal in that time is remembered and ends the start-up cleanly instead of killing the
process.
"""

from __future__ import annotations

import logging
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Protocol

log = logging.getLogger("exo")


class Stoppable(Protocol):
    def request_stop(self) -> None: ...


class StopRequested(BaseException):
    """A stop signal arrived during a wait that :meth:`StopSignals.interruptible` guards."""


class StopSignals:
    """SIGTERM and SIGINT handlers, installed before anything else starts.

    A signal before the loop exists is remembered and stops the loop as soon as it is
    attached (so start-up ends cleanly instead of being killed); once attached, a signal
    begins the loop's shutdown sequence.
    """

    def __init__(self) -> None:
        self.requested: str | None = None
        self._loop: Stoppable | None = None
        self._interrupt = False

    def install(self) -> StopSignals:
        signal.signal(signal.SIGTERM, self._handle)
        signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        self.requested = signal.Signals(signum).name
        log.info("%s: stopping", self.requested)
        if self._loop is not None:
            self._loop.request_stop()
        elif self._interrupt:
            raise StopRequested(self.requested)

    @contextmanager
    def interruptible(self) -> Iterator[None]:
        """Within this block a stop signal raises :class:`StopRequested` at once (a wait for a
        server that does not answer ends); outside it, a signal is remembered."""
        if self.requested:
            raise StopRequested(self.requested)
        self._interrupt = True
        try:
            yield
        finally:
            self._interrupt = False

    def attach(self, loop: Stoppable) -> None:
        self._loop = loop
        if self.requested:
            loop.request_stop()
