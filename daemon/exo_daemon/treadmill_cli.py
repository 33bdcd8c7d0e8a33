"""``exo daemon treadmill SPEED``: change the simulated treadmill's speed while ``exo daemon
sim --network`` runs (a clinic or study day on the simulated exo). A real exo has no such
command and does not answer. Exit status: 0 set, 1 refused, 2 a bad speed, 3 no simulated
daemon answered."""

from __future__ import annotations

import argparse
import sys

from exo_daemon.stop_signals import StopSignals
from exo_protocol import wire
from exo_protocol.arguments import device_id, number
from exo_protocol.zenoh_session import NoAnswer, ZenohUnavailable, ask, close_session, is_alive, open_zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``exo daemon treadmill``'s arguments."""
    p = sub.add_parser("treadmill", help="change the simulated treadmill's speed while `exo daemon sim --network` runs")
    p.add_argument("speed", type=number(gt=0, le=3.0), help="m/s (0 < speed <= 3)")
    p.add_argument("--connect", action="append", default=None, help=f"the daemon's or a router's endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--device-id", type=device_id, default="exo1")
    p.add_argument("--zenoh-config", default=None, help="a zenoh JSON5 file (TLS, user/password)")
    p.add_argument("--wait", type=number(gt=0, le=600), default=3.0, help="s to wait for the daemon to be seen")
    p.set_defaults(func=cmd_treadmill)


def cmd_treadmill(args: argparse.Namespace, stop: StopSignals) -> int:
    keys, where = wire.keys(args.device_id), args.connect or [DEFAULT_ENDPOINT]
    session = open_zenoh("client", [], where, False, 3000, args.zenoh_config)
    try:
        if not is_alive(session, keys.alive, args.wait):
            print(f"error: no daemon '{args.device_id}' seen at {', '.join(where)} within {args.wait:g} s: is it running?", file=sys.stderr)
            return 3
        try:
            raw = ask(session, keys.treadmill, wire.encode(wire.TreadmillSet(speed_mps=args.speed)))
        except NoAnswer:
            print(f"error: daemon '{args.device_id}' has no simulated treadmill (a real exo, or `exo daemon sim --route`)", file=sys.stderr)
            return 3
        reply = wire.decode_as(raw, wire.Reply)
    except (wire.ProtocolError, ZenohUnavailable) as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    finally:
        close_session(session, [])
    if not reply.ok:
        print(f"refused: {reply.error}", file=sys.stderr)
        return 1
    was = reply.detail.get("before_mps", float("nan"))
    print(f"treadmill at {args.speed:g} m/s (was {was:g}): the wearer follows within a few strides")
    return 0
