"""``exo status [--watch] [--json] [--all]``: what the daemon says of itself, from a shell.

Reads the daemon's status over Zenoh (the ``status`` key it publishes a few times a second)
and its table (asked on ``cmd/table``), and prints the state, each fault with its count, the
profile mode, the wearer and the table that assists, who holds the exo for a session, whether
the laptop is there, the walking speed and cadence. ``--json``: one JSON object per status, one
per line. ``--watch``: go on printing, at most one status per ``--interval`` s, until Ctrl-C.
``--all``: every exo the daemon's router knows, one line each (state, faults, speed, cadence,
wearer, link age), heard for ``--listen`` s (:mod:`exo_protocol.fleet`).

Exit status: 0 a status was printed; 3 no daemon answered within ``--timeout`` s (or Zenoh
could not be opened).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from typing import Any

import zenoh

from exo_protocol import wire
from exo_protocol.arguments import device_id
from exo_protocol.fleet import Fleet, fleet_table
from exo_protocol.zenoh_session import NoAnswer, ZenohUnavailable, ask, close_session, is_alive, open_zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def cadence(cycle_time: float | None) -> float | None:
    """Steps per minute from a gait cycle of ``cycle_time`` s (two steps per cycle)."""
    return None if not cycle_time or cycle_time <= 0 else 120.0 / cycle_time


def table_summary(session: zenoh.Session, keys: wire.KeyExprs, wearer: str) -> dict[str, Any]:
    """Which table assists for ``wearer``: ``{"whose", "speeds"}`` (``whose`` '' for the default
    table); ``{}`` if the daemon did not answer."""
    try:
        own = wire.decode_as(ask(session, keys.table, wire.encode(wire.TableGet(wearer=wearer)), 2.0), wire.Table)
        if wearer and not own.rows:
            default = wire.decode_as(ask(session, keys.table, wire.encode(wire.TableGet(wearer="")), 2.0), wire.Table)
            return {"whose": "", "speeds": [r.speed_mps for r in default.rows], "note": f"{wearer} has no table of their own"}
    except (NoAnswer, wire.ProtocolError):
        return {}
    return {"whose": wearer, "speeds": [r.speed_mps for r in own.rows]}


def as_json(st: wire.Status, table: dict[str, Any]) -> dict[str, Any]:
    counts = st.fault_counts or [1] * len(st.faults)
    return {
        "device_id": st.device_id,
        "t": st.t,
        "state": st.state,
        "faults": [{"fault": f, "count": n} for f, n in zip(st.faults, counts)],
        "mode": st.mode,
        "label": st.label,
        "wearer": st.wearer,
        "table": table,
        "lease_holder": st.lease_holder,
        "lease_session": st.lease_session,
        "lease_wearer": st.lease_wearer,
        "laptop_present": st.laptop_present,
        "speed_mps": st.speed,
        "cadence_steps_min": cadence(st.cycle_time),
        "strides": st.strides,
        "warnings": list(st.warnings),
    }


def as_text(st: wire.Status, table: dict[str, Any]) -> str:
    counts = st.fault_counts or [1] * len(st.faults)
    lines = [f"{st.device_id}: {st.state.upper()}, mode {st.mode}" + (f" ({st.label})" if st.label else "") + f", daemon t={st.t:.1f} s"]
    if st.faults:
        lines.append(f"faults ({len(st.faults)}):")
        lines += [f"  {f}" + ("" if n == 1 or f.endswith("times)") else f" ({n} times)") for f, n in zip(st.faults, counts)]
    else:
        lines.append("faults: none")
    if table:
        speeds = ", ".join(f"{v:g}" for v in table["speeds"]) or "no rows"
        whose = f"{table['whose']}'s table" if table["whose"] else "the default table"
        note = f"; {table['note']}" if table.get("note") else ""
        lines.append(f"wearer: {st.wearer or '(none)'}, assisting with {whose} ({speeds} m/s){note}")
    else:
        lines.append(f"wearer: {st.wearer or '(none)'} (the table was not told)")
    if st.lease_holder:
        who = f" for {st.lease_wearer}" if st.lease_wearer else ""
        lines.append(f"session lease: {st.lease_holder}, session {st.lease_session}{who}")
    else:
        lines.append("session lease: nobody")
    lines.append(f"laptop: {'present' if st.laptop_present else 'not connected'}")
    steps = cadence(st.cycle_time)
    speed = "unknown" if st.speed is None else f"{st.speed:.2f} m/s"
    lines.append(f"speed {speed}, cadence {'unknown' if steps is None else f'{steps:.0f} steps/min'}, {st.strides} strides")
    lines += [f"warning: {w}" for w in st.warnings]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo status", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--watch", action="store_true", help="go on printing until Ctrl-C")
    ap.add_argument("--json", action="store_true", help="one JSON object per status, one per line")
    ap.add_argument("--device-id", type=device_id, default="exo1")
    ap.add_argument("--connect", action="append", default=None, help=f"the daemon's or a router's endpoint (default {DEFAULT_ENDPOINT})")
    ap.add_argument("--zenoh-config", default=None, help="a zenoh JSON5 file (TLS, user/password)")
    ap.add_argument("--timeout", type=float, default=5.0, help="s to wait for the daemon's status")
    ap.add_argument("--interval", type=float, default=1.0, help="with --watch: s between two statuses printed, at least")
    ap.add_argument("--all", action="store_true", help="every exo the router knows, one line each")
    ap.add_argument("--listen", type=float, default=1.5, help="with --all: s to listen before printing")
    args = ap.parse_args(argv)
    for name in ("timeout", "interval", "listen"):
        value = getattr(args, name)
        if not (0 < value < 3600):
            ap.error(f"--{name} must be a number of seconds in (0, 3600), got {value}")
    where = ", ".join(args.connect or [DEFAULT_ENDPOINT])
    keys = wire.keys(args.device_id)
    latest: list[wire.Status] = []
    arrived = threading.Event()
    stop = threading.Event()

    def on_status(sample: zenoh.Sample) -> None:
        try:
            msg = wire.decode_as(sample.payload.to_bytes(), wire.Status)
        except wire.ProtocolError:
            return
        latest[:] = [msg]
        arrived.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = open_zenoh("client", [], args.connect or [DEFAULT_ENDPOINT], False, 3000, args.zenoh_config)
    except ZenohUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    if args.all:
        return _all(session, args, where, stop)
    try:
        sub = session.declare_subscriber(keys.status, on_status)
        if not arrived.wait(args.timeout):
            seen = is_alive(session, keys.alive, 0.5)
            why = "it is seen but sent no status" if seen else "is it running, and is --connect right?"
            print(f"error: no status from daemon '{args.device_id}' at {where} within {args.timeout:g} s: {why}", file=sys.stderr)
            return 3
        wearer, table = None, {}
        last_seen = time.monotonic()
        while True:
            st = latest[0]
            if st.wearer != wearer:  # the table is asked again when the wearer changes
                wearer, table = st.wearer, table_summary(session, keys, st.wearer)
            print(json.dumps(as_json(st, table)) if args.json else as_text(st, table), flush=True)
            if not args.watch or stop.is_set():
                break
            arrived.clear()
            if stop.wait(args.interval):
                break
            while not arrived.wait(0.2):
                if stop.is_set():
                    return 0
                if time.monotonic() - last_seen > args.timeout:
                    print(f"no status from daemon '{args.device_id}' for {args.timeout:g} s: still waiting", file=sys.stderr, flush=True)
                    last_seen = time.monotonic()
            last_seen = time.monotonic()
            if not args.json:
                print(flush=True)
        sub.undeclare()
    finally:
        close_session(session, [])
    return 0


def _all(session: zenoh.Session, args: argparse.Namespace, where: str, stop: threading.Event) -> int:
    """``--all``: listen ``--listen`` s, print every exo (again each ``--interval`` s with ``--watch``)."""
    fleet = Fleet()
    decl = fleet.listen(session)
    try:
        if stop.wait(args.listen):
            return 0
        while True:
            rows = fleet.rows()
            if not rows and not args.watch:
                print(f"error: no exo heard at {where} within {args.listen:g} s: is --connect the router's endpoint?", file=sys.stderr)
                return 3
            if args.json:
                print(json.dumps([r.as_json() for r in rows]), flush=True)
            else:
                print(fleet_table(rows) if rows else "no exo heard yet", flush=True)
            if not args.watch or stop.wait(args.interval):
                return 0
            if not args.json:
                print(flush=True)
    finally:
        close_session(session, decl)


if __name__ == "__main__":
    raise SystemExit(main())
