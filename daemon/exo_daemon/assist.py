"""``exo assist on|off|reset``: ask the daemon for assistance, for none, or to leave a fault.

``on`` assists with the speed-adaptive profile table (``apply`` mode ``table``), refused while
the daemon is in fault (the reply says which); ``off`` commands no torque (mode ``off`` and
state ``off``); ``reset`` clears each fault whose condition no longer holds and waits for the
daemon's answer: it prints what was cleared and, if a fault stays (its condition still holds,
or implausible motor replies have not been plausible for ``safety.fault_reset_plausible_s``),
which one and why, and exits 1 (the exo stays in fault). Once no fault stays the exo is off,
and ``on`` assists again. Talks to the daemon over Zenoh like the panel's buttons. Exit
status: 0 done, 1 refused or a fault stays (the reason is printed), 3 no daemon answered.
"""

from __future__ import annotations

import argparse
import sys

from exo_protocol import wire
from exo_protocol.arguments import device_id, number
from exo_protocol.zenoh_session import NoAnswer, ZenohUnavailable, ask, close_session, is_alive, open_zenoh

#: what each op asks, in order: (key, message)
OPS: dict[str, list[tuple[str, wire.Message]]] = {
    "on": [("apply", wire.Apply(mode="table", label="assistance on"))],
    "off": [("apply", wire.Apply(mode="off", label="assistance off")), ("state", wire.StateRequest(op="off"))],
    "reset": [("state", wire.StateRequest(op="reset"))],
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo assist", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("op", choices=list(OPS))
    ap.add_argument("--device-id", type=device_id, default="exo1")
    ap.add_argument("--connect", action="append", default=None, help="the daemon's or a router's endpoint (default tcp/127.0.0.1:7447)")
    ap.add_argument("--zenoh-config", default=None, help="a zenoh JSON5 file (TLS, user/password)")
    ap.add_argument("--wait", type=number(gt=0, le=600), default=3.0, help="s to wait for the daemon to be seen")
    args = ap.parse_args(argv)
    keys = wire.keys(args.device_id)
    try:
        session = open_zenoh("client", [], args.connect or ["tcp/127.0.0.1:7447"], False, 3000, args.zenoh_config)
    except ZenohUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    try:
        if not is_alive(session, keys.alive, args.wait):
            where = ", ".join(args.connect or ["tcp/127.0.0.1:7447"])
            print(f"error: no daemon '{args.device_id}' seen at {where} within {args.wait:g} s: is it running?", file=sys.stderr)
            return 3
        for key, msg in OPS[args.op]:
            reply = wire.decode_as(ask(session, getattr(keys, key), wire.encode(msg)), wire.Reply)
            if not reply.ok:
                break
    except NoAnswer as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    except wire.ProtocolError as err:
        print(f"error: the daemon answered something this side cannot read: {err}", file=sys.stderr)
        return 3
    finally:
        close_session(session, [])
    if args.op == "reset":
        return _reset_outcome(reply)
    if not reply.ok:
        print(f"refused: {reply.error}", file=sys.stderr)
        return 1
    done = {
        "on": "assistance requested",
        "off": "assistance off",
    }
    print(done[args.op])
    return 0


def _reset_outcome(reply: wire.Reply) -> int:
    """Print what a reset did from the daemon's reply (``state``, ``cleared``, ``stays``); 0 if
    no fault stays, 1 if one does or the reset was refused."""
    d = reply.detail
    cleared, stays = d.get("cleared"), d.get("stays")
    if not isinstance(cleared, list) or not isinstance(stays, list):  # no reset outcome: a plain refusal
        print(f"refused: {reply.error or 'the daemon did not say what the reset did'}", file=sys.stderr)
        return 1
    for text in cleared:
        print(f"cleared: {text}")
    for item in stays:
        fault, why = (item.get("fault"), item.get("why")) if isinstance(item, dict) else (item, "")
        print(f"stays: {fault}: {why}", file=sys.stderr)
    state = d.get("state", "?")
    if stays:
        print(f"reset incomplete: the exo stays in fault ({len(stays)} fault(s) stay)", file=sys.stderr)
        return 1
    if not cleared:
        print(f"no fault to reset: the exo is {state}")
        return 0
    print(f"fault reset: the exo is {state} until assistance is asked for")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
