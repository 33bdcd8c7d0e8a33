"""Opening Zenoh sessions the same way everywhere (daemon, PbBO service, panel, router).

Traps handled here (docs/decisions/core.md, "Zenoh"): multicast scouting is off unless asked
for; the lease is set explicitly (a dead Wi-Fi link is otherwise noticed after 10 s);
callers close sessions in ``with``/``finally`` (callback threads are not daemon threads,
so an unclosed session hangs the process at exit).

Every way a session can fail to open (a malformed endpoint, a zenoh config file that does
not parse, nothing listening where a client connects, a port already taken) is a
:class:`ZenohUnavailable` saying what and where, never zenoh's own exception: the commands
print it as one line.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, TypedDict, TypeVar, Unpack

import zenoh

from exo_protocol.endpoints import endpoint_problem

log = logging.getLogger("exo.zenoh")


class ZenohUnavailable(RuntimeError):
    """A Zenoh session could not be opened; ``str()`` says what and where."""


def make_config(
    mode: str = "peer",
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    multicast_scouting: bool = False,
    lease_ms: int = 3000,
    config_file: str | None = None,
) -> zenoh.Config:
    """A zenoh config: ``config_file`` (TLS, auth) first, then these settings over it.
    :class:`ZenohUnavailable` for a bad endpoint or a file zenoh cannot read."""
    for what, endpoints in (("listen", listen or []), ("connect", connect or [])):
        why = next((w for w in map(endpoint_problem, endpoints) if w), None)
        if why:
            raise ZenohUnavailable(f"{what} endpoint {why}")
    try:
        conf = zenoh.Config.from_file(str(Path(config_file))) if config_file else zenoh.Config()
    except (zenoh.ZError, OSError, ValueError) as err:
        raise ZenohUnavailable(f"zenoh config {config_file}: {_first_line(err)}") from None
    try:
        conf.insert_json5("mode", json.dumps(mode))
        if listen is not None:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect is not None:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
            # a link dropped by the other side's lease (a laptop frozen or asleep) is tried again
            # within 1 s, not zenoh's default back-off of up to 4 s
            conf.insert_json5("connect/retry", "{period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2}")
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    except (zenoh.ZError, ValueError) as err:
        raise ZenohUnavailable(f"zenoh config: {_first_line(err)}") from None
    return conf


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return re.sub(r"\s+at /\S+$", "", text)[:300]  # zenoh appends the Rust source location


def open_zenoh(
    mode: str = "peer",
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    multicast_scouting: bool = False,
    lease_ms: int = 3000,
    config_file: str | None = None,
) -> zenoh.Session:
    """Open a session; :class:`ZenohUnavailable` saying what and where if it cannot be."""
    conf = make_config(mode, listen, connect, multicast_scouting, lease_ms, config_file)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as err:
        text = _first_line(err)
        if "connect" in text.lower() and connect:
            raise ZenohUnavailable(
                f"nothing answers at {', '.join(connect)}: is the daemon (or the router) running there? ({text})"
            ) from None
        if ("bind" in text.lower() or "in use" in text.lower()) and listen:
            raise ZenohUnavailable(f"cannot listen on {', '.join(listen)}: is the port taken (another daemon)? ({text})") from None
        raise ZenohUnavailable(f"cannot open a Zenoh session: {text}") from None


class NetworkLike(Protocol):
    """What :func:`open_session` reads: the fields of :class:`exo_daemon.settings.NetworkSettings`."""

    @property
    def mode(self) -> str: ...
    @property
    def listen(self) -> list[str]: ...
    @property
    def connect(self) -> list[str]: ...
    @property
    def multicast_scouting(self) -> bool: ...
    @property
    def lease_ms(self) -> int: ...
    @property
    def zenoh_config(self) -> str | None: ...


class SessionOptions(TypedDict, total=False):
    """The keyword arguments of :func:`open_zenoh`, any of which may override a ``NetworkLike``."""

    mode: str
    listen: list[str] | None
    connect: list[str] | None
    multicast_scouting: bool
    lease_ms: int
    config_file: str | None


def open_session(net: NetworkLike, **overrides: Unpack[SessionOptions]) -> zenoh.Session:
    """Open a session from a :class:`exo_daemon.settings.NetworkSettings`-like object."""
    args = SessionOptions(
        mode=net.mode,
        listen=net.listen,
        connect=net.connect,
        multicast_scouting=net.multicast_scouting,
        lease_ms=net.lease_ms,
        config_file=net.zenoh_config,
    )
    args.update(overrides)
    return open_zenoh(**args)


def set_up_or_close(set_up: Callable[[], None], close: Callable[[], None]) -> None:
    """Run ``set_up`` (declarations, servers) right after a session is opened; if it raises,
    ``close`` everything first (an open Zenoh session would hang the process at exit), then
    re-raise."""
    try:
        set_up()
    except BaseException:
        close()
        raise


class Declaration(Protocol):
    """A zenoh declaration that :func:`close_session` undeclares: subscriber, queryable, token, publisher."""

    def undeclare(self) -> object: ...


_D = TypeVar("_D", bound=Declaration)


def close_session(session: zenoh.Session | None, declarations: list[_D]) -> None:
    """Undeclare ``declarations`` (subscribers, queryables, tokens), then close ``session``.

    Closing matters: callback threads are not daemon threads, so a session left open hangs
    the process at exit. A close that times out (the link is cut, so the goodbye cannot be
    sent) is logged, not raised: the session is closed on this side all the same.
    """
    if session is None:
        return
    for d in declarations:
        try:
            d.undeclare()
        except Exception:  # already gone with its session
            pass
    declarations.clear()
    try:
        session.close()
    except zenoh.ZError as err:  # e.g. "close operation timed out": the link is down, the peer never hears it
        log.warning("zenoh session closed without telling its peers: %s", _first_line(err))


class NoAnswer(RuntimeError):
    """A query got no reply: nobody serves the key, or the reply did not come in time."""


def ask(session: zenoh.Session, key: str, payload: bytes, timeout_s: float = 5.0, urgent: bool = True) -> bytes:
    """One query's first reply payload; :class:`NoAnswer` saying why when there is none.

    ``urgent`` (commands, e-stops): the query and its reply go ahead of telemetry on a link
    it fills; a bulk transfer (a recording's chunks) asks with ``urgent=False``, behind status."""
    priority = zenoh.Priority.INTERACTIVE_HIGH if urgent else zenoh.Priority.DATA_LOW
    for r in session.get(key, payload=payload, timeout=timeout_s, priority=priority, express=urgent):
        if r.ok is None:
            why = r.err.payload.to_bytes().decode(errors="replace") if r.err is not None else "an error without a reason"
            raise NoAnswer(f"{key}: {why}")
        return r.ok.payload.to_bytes()
    raise NoAnswer(f"no answer on {key} within {timeout_s:g} s")


def is_alive(session: zenoh.Session, key: str, timeout_s: float) -> bool:
    """Whether a liveliness token is declared on ``key`` (waits up to ``timeout_s``)."""
    return any(r.ok is not None for r in session.liveliness().get(key, timeout=timeout_s))
