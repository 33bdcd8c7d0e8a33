"""Opening Zenoh sessions the same way everywhere (daemon, PbBO service, panel, router).

Traps handled here (docs/decisions.md, "Zenoh"): multicast scouting is off unless asked
for; the lease is set explicitly (a dead Wi-Fi link is otherwise noticed after 10 s);
callers close sessions in ``with``/``finally`` (callback threads are not daemon threads,
so an unclosed session hangs the process at exit).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import zenoh


def make_config(
    mode: str = "peer",
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    multicast_scouting: bool = False,
    lease_ms: int = 3000,
    config_file: str | None = None,
) -> zenoh.Config:
    conf = zenoh.Config.from_file(str(Path(config_file))) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    conf.insert_json5("transport/link/tx/keep_alive", "4")
    return conf


def open_session(net, **overrides) -> zenoh.Session:
    """Open a session from a :class:`daemon.settings.NetworkSettings`-like object."""
    args = dict(
        mode=net.mode,
        listen=net.listen,
        connect=net.connect,
        multicast_scouting=net.multicast_scouting,
        lease_ms=net.lease_ms,
        config_file=net.zenoh_config,
    )
    args.update(overrides)
    return zenoh.open(make_config(**args))


def set_up_or_close(set_up: Callable[[], None], close: Callable[[], None]) -> None:
    """Run ``set_up`` (declarations, servers) right after a session is opened; if it raises,
    ``close`` everything first (an open Zenoh session would hang the process at exit), then
    re-raise."""
    try:
        set_up()
    except BaseException:
        close()
        raise


def close_session(session: zenoh.Session | None, declarations: list) -> None:
    """Undeclare ``declarations`` (subscribers, queryables, tokens), then close ``session``.

    Closing matters: callback threads are not daemon threads, so a session left open hangs
    the process at exit.
    """
    if session is None:
        return
    for d in declarations:
        try:
            d.undeclare()
        except Exception:  # already gone with its session
            pass
    declarations.clear()
    session.close()
