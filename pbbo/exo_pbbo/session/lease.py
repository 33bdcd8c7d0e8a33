"""The session's hold on the exo: one session per exo, by the daemon's lease.

:class:`exo_pbbo.session.daemon_link.DaemonLink` asks for, renews and releases the lease;
this module says who holds it and when taking another session's over is safe.
"""

from __future__ import annotations

import logging
import os
import re
import socket
from collections.abc import Callable

from exo_pbbo.session.daemon_link import DaemonLink
from exo_pbbo.session.service_settings import ServiceSettings
from exo_protocol import wire

log = logging.getLogger("exo.session")

_HOLDER_HERE = re.compile(r"(?:protocol on )?(?P<host>\S+) \(pid (?P<pid>\d+)\)")


def this_process() -> str:
    """The default holder's name: this computer and process, e.g. ``laptop (pid 4242)``."""
    return f"{socket.gethostname()} (pid {os.getpid()})"


def dead_local_holder(refusal: wire.Refused) -> int | None:
    """The pid of the lease's holder a ``lease_held`` ``refusal`` names (its detail) if it ran on
    this computer and is not running any more (a crashed or killed session here), else None:
    only then is taking over its lease known to be safe without asking the clinician."""
    holder = refusal.detail.get("holder") if refusal.code is wire.Code.LEASE_HELD else None
    m = _HOLDER_HERE.fullmatch(holder) if isinstance(holder, str) else None
    if m is None or m["host"] != socket.gethostname():
        return None
    pid = int(m["pid"])
    if pid == os.getpid():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return pid
    except PermissionError:  # running, as another user
        return None
    return None


class ExoLease:
    """Takes the exo's lease for a session and selects its wearer on the daemon.

    The holder is ``settings.holder`` (default :func:`this_process`); ``settings.take_over``
    takes the lease from whoever holds it, as does a holder that :func:`dead_local_holder` finds gone.
    """

    def __init__(self, settings: ServiceSettings, link: Callable[[], DaemonLink]) -> None:
        self.s, self.link = settings, link

    def hold(self, wearer: str, session_id: int) -> None:
        """Hold the exo for ``wearer``'s session ``session_id`` (0: not made yet); ``ValueError``
        naming the holder if another session has it."""
        holder = self.s.holder or this_process()
        link = self.link()
        try:
            link.acquire(holder, wearer, session_id, self.s.take_over)
        except wire.Refused as refused:
            gone = dead_local_holder(refused)
            if gone is None:
                raise
            log.warning("the lease's holder, pid %d on this computer, is gone: taking its lease over", gone)
            link.acquire(holder, wearer, session_id, take_over=True)
        link.command("wearer", wire.WearerSelect(wearer=wearer))

    def name(self, session_id: int) -> None:
        """The session the lease is for, once it is made (if the lease is held)."""
        link = self.link()
        if link.token:
            link.name_session(session_id)
