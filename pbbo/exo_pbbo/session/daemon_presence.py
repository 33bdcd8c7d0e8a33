"""Whether the daemon is there (its Zenoh liveliness token), and waiting for it to be."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

from exo_pbbo.session.daemon_link import DaemonLink, DaemonUnavailable
from exo_pbbo.session.interrupts import SessionStopped
from exo_pbbo.session.service_settings import ServiceSettings

log = logging.getLogger("exo.session")


class DaemonPresence:
    """The daemon's liveliness (:meth:`on_liveliness`, a Zenoh liveliness subscriber), and the
    waits for it: at the start (:meth:`wait_first`) and after it went away (:meth:`wait_back`),
    each ending with binding the link to the one daemon that answers."""

    #: s: the shortest wait for a daemon to come back (a restart takes a few seconds)
    MIN_BACK_S = 10.0

    def __init__(self, settings: ServiceSettings, link: Callable[[], DaemonLink], stop: threading.Event) -> None:
        self.s, self.link, self.stop = settings, link, stop
        self._alive = threading.Event()

    @property
    def alive(self) -> bool:
        return self._alive.is_set()

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive.set()
        else:
            self._alive.clear()
            log.warning("the daemon's liveliness is gone")

    def wait_first(self) -> None:
        """The daemon's token within ``daemon_wait_s``, then bind to the one daemon that answers."""
        if not self._alive.wait(self.s.daemon_wait_s):
            raise DaemonUnavailable(
                f"no daemon '{self.s.device_id}' at {', '.join(self.s.connect)} within {self.s.daemon_wait_s:g} s:"
                " is it running, is the endpoint right?"
            )
        self.link().identify()

    def wait_back(self) -> None:
        """After the daemon dropped a trial: its token again, then bind to the daemon that answers
        (a restarted daemon is another Zenoh session), within ``max(daemon_wait_s, MIN_BACK_S)``."""
        deadline = time.monotonic() + max(self.s.daemon_wait_s, self.MIN_BACK_S)
        while not self._alive.is_set():
            if self.stop.is_set():
                raise SessionStopped()
            if time.monotonic() > deadline:
                raise DaemonUnavailable("the daemon went away during a trial and did not come back")
            self.stop.wait(0.1)
        while True:  # a thawed laptop reconnects first
            try:
                self.link().identify()
                return
            except DaemonUnavailable:
                if time.monotonic() > deadline:
                    raise
                if self.stop.wait(0.5):
                    raise SessionStopped() from None
