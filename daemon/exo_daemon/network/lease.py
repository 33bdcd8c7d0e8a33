"""One session per exo: the lease a session service holds while it runs.

A session acquires the lease (holder, wearer, session id) and gets a token; it renews the
lease within ``lease_s`` or loses it (a dead laptop's lease expires by itself). While a
lease is held, every command that could change what the wearer feels (a trial, the table,
the wearer selected) must carry the token; anyone else is refused, code ``lease_held`` (no
token) or ``lease_lost`` (a token that is not the lease's: it expired, was released or taken
over), with a message and a detail naming the holder. Turning assistance off, the e-stop and
a fault reset are never refused: safety first. ``take_over`` replaces a lease whose holder
is known to be gone (the clinician says so).

A lease is bound to the Zenoh session that acquired it (its id, from the query's source
info): a command, renewal or release carrying the right token from another session is
refused (``lease_held``, saying so), so a peer that only listens to the holder's queries
gains nothing from the token it saw. A lease acquired by a query that names no session is
bound to none (tools and older laptops). The source info is the querier's claim: a peer that
copies the holder's as well is not stopped here; the router's TLS and ACL are what stop it.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from exo_protocol import wire


def _session(session_id: int) -> str:
    """A lease's session in words: its number, or "a new session" (0: taken before the session is made)."""
    return f"session {session_id}" if session_id else "a new session"


@dataclass
class Lease:
    holder: str
    wearer: str
    session_id: int
    token: str
    since: float  # time.time()
    expires: float  # time.monotonic()
    zid: str = ""  # the Zenoh session that acquired it ('' bound to none)


class LeaseManager:
    """The exo's one lease; ``event(text)`` records changes (status events and the log)."""

    def __init__(self, lease_s: float, event: Callable[[str], None], clock: Callable[[], float] = time.monotonic) -> None:
        self.lease_s, self.event, self.clock = lease_s, event, clock
        self._lock = threading.Lock()
        self._lease: Lease | None = None

    def current(self) -> Lease | None:
        """The lease in force now (an expired one is dropped, with an event)."""
        with self._lock:
            lease = self._lease
            if lease is not None and self.clock() > lease.expires:
                self._lease = None
                self.event(f"session lease of {lease.holder} ({_session(lease.session_id)}) expired: not renewed in {self.lease_s:g} s")
                return None
            return lease

    def describe(self, lease: Lease) -> str:
        left = max(0.0, lease.expires - self.clock())
        return (
            f"{_session(lease.session_id)} of {lease.wearer or 'no wearer'}, held by {lease.holder}"
            f" since {time.strftime('%H:%M:%S', time.localtime(lease.since))} (the lease ends unless renewed within {left:.0f} s;"
            " `--take-over` if that laptop is gone)"
        )

    def refused(self, code: wire.Code, what: str, lease: Lease) -> wire.Refused:
        """The refusal of ``what`` while ``lease`` is held, naming its holder (in words and in its detail)."""
        detail = {"holder": lease.holder, "session_id": lease.session_id, "wearer": lease.wearer}
        return wire.Refused(code, f"{what} refused: the exo is in {self.describe(lease)}", **detail)

    def check(self, token: str, what: str, source: str = "") -> None:
        """``wire.Refused`` naming the holder if a lease is held and ``token`` is not its token:
        ``lease_lost`` for a token (it was this caller's lease), ``lease_held`` for none; and
        ``lease_held`` for its token sent from another Zenoh session than the holder's (``source``)."""
        lease = self.current()
        if lease is not None and token != lease.token:
            raise self.refused(wire.Code.LEASE_LOST if token else wire.Code.LEASE_HELD, what, lease)
        if lease is not None:
            self._check_source(lease, what, source)

    def _check_source(self, lease: Lease, what: str, source: str) -> None:
        if lease.zid and source != lease.zid:
            detail = {"holder": lease.holder, "session_id": lease.session_id, "wearer": lease.wearer}
            raise wire.Refused(
                wire.Code.LEASE_HELD,
                f"{what} refused: the lease's token is bound to the Zenoh session that took it ({lease.zid}),"
                f" and this query comes from {source or 'a session that does not say which'}",
                **detail,
            )

    def request(self, msg: wire.LeaseRequest, source: str = "") -> dict[str, object]:
        """Acquire (bound to ``source``, the querier's Zenoh id), renew or release; the reply's
        detail, or ``wire.Refused`` saying why not."""
        lease = self.current()
        now = self.clock()
        with self._lock:
            if msg.op == "acquire":
                if lease is not None and not msg.take_over:
                    raise self.refused(wire.Code.LEASE_HELD, "lease", lease)
                new = Lease(msg.holder, msg.wearer, msg.session_id, secrets.token_hex(8), time.time(), now + self.lease_s, source)
                self._lease = new
                taken = f", taken over from {lease.holder}" if lease is not None else ""
                self.event(f"session lease to {msg.holder} ({_session(msg.session_id)} of {msg.wearer or 'no wearer'}){taken}")
                return {"token": new.token, "lease_s": self.lease_s}
            if lease is None or msg.token != lease.token:
                raise wire.Refused(wire.Code.LEASE_LOST, f"{msg.op} refused: this lease is not held (expired, released or taken over)")
            self._check_source(lease, msg.op, source)
            if msg.op == "renew":  # the holder may name its session now (it is made once the lease is held)
                lease.expires = now + self.lease_s
                lease.session_id = msg.session_id or lease.session_id
                return {"token": lease.token, "lease_s": self.lease_s}
            self._lease = None
            self.event(f"session lease of {lease.holder} ({_session(lease.session_id)}) released")
            return {}
