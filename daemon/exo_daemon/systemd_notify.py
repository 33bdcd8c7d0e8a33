"""systemd integration without a dependency: ``sd_notify`` and a health-gated watchdog.

``READY=1`` once the loop runs; ``WATCHDOG=1`` every half watchdog interval *only if the
control loop's tick counter advanced* since the last ping, so a stuck loop stops the
pings and systemd restarts the daemon, however healthy the other threads are.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from collections.abc import Callable

log = logging.getLogger("exo.systemd")
_FAILED: set[str] = set()  # notifications already said to have failed


def sd_notify(message: str) -> bool:
    """Send one notification to ``$NOTIFY_SOCKET``; False when not run by systemd or when it
    cannot be sent (logged once per message: a notification is never worth stopping the
    daemon, whose shutdown must still close everything it opened)."""
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr:
        return False
    if addr.startswith("@"):  # abstract namespace
        addr = "\0" + addr[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.connect(addr)
            sock.sendall(message.encode())
    except OSError as err:
        kind = message.split("=", 1)[0]
        if kind not in _FAILED:
            _FAILED.add(kind)
            log.warning("systemd notification %s not sent to NOTIFY_SOCKET=%s: %s", kind, os.environ.get("NOTIFY_SOCKET"), err)
        return False
    return True


def watchdog_interval_s() -> float | None:
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and int(pid) != os.getpid()):
        return None
    return int(usec) / 1e6


class HealthWatchdog:
    """Pings systemd while ``health()`` (a counter, e.g. the loop's tick count) keeps changing;
    silent as soon as it stops."""

    def __init__(self, health: Callable[[], int], interval_s: float | None = None, notify: Callable[[str], object] = sd_notify) -> None:
        self.health = health
        self.interval = interval_s if interval_s is not None else watchdog_interval_s()
        self.notify = notify
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.pings = 0

    def start(self) -> HealthWatchdog:
        if self.interval:
            self._thread = threading.Thread(target=self._run, name="exo-watchdog", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        assert self.interval is not None  # started only with an interval
        last = self.health()
        while not self._stop.wait(self.interval / 2):
            now = self.health()
            if now != last:
                self.notify("WATCHDOG=1")
                self.pings += 1
            last = now

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
