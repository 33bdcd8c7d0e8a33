"""``exo router``: a Zenoh router (a Python session in router mode is a real router).

``--config`` takes a zenoh JSON5 file such as ``config/zenoh-router.json5`` (TLS,
user/password, ACL); ``--listen`` overrides its endpoints; ``--connect`` joins another router
(a clinic's router to a server's: two routers in a mesh). Runs until SIGTERM/SIGINT and
closes its session on the way out. ``exo router acl`` writes a config whose ACL gives every
exo and viewer its own identity (:mod:`exo_protocol.router_acl`).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

import zenoh

from exo_protocol.endpoints import endpoint_problem
from exo_protocol.zenoh_session import close_session


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["acl"]:  # exo router acl: write a config with an identity per exo and viewer
        from exo_protocol.router_acl import main as acl_main

        return acl_main(argv[1:])
    ap = argparse.ArgumentParser(prog="exo router", description=__doc__, epilog="exo router acl --help: a config with an identity per exo")
    ap.add_argument("--config", default=None, help="zenoh JSON5 config (default: plain router on tcp/127.0.0.1:7447)")
    ap.add_argument("--listen", action="append", default=None)
    ap.add_argument("--connect", action="append", default=None, help="another router to join (a clinic's router to the server's)")
    args = ap.parse_args(argv)
    for what, endpoints in (("--listen", args.listen or []), ("--connect", args.connect or [])):
        why = next((w for w in map(endpoint_problem, endpoints) if w), None)
        if why:
            ap.error(f"{what}: {why}")
    try:
        conf = zenoh.Config.from_file(args.config) if args.config else zenoh.Config()
        conf.insert_json5("mode", '"router"')
        if args.listen or not args.config:
            conf.insert_json5("listen/endpoints", json.dumps(args.listen or ["tcp/127.0.0.1:7447"]))
        if args.connect:
            conf.insert_json5("connect/endpoints", json.dumps(args.connect))
        if not args.config:
            conf.insert_json5("scouting/multicast/enabled", "false")
        session = zenoh.open(conf)
    except Exception as err:  # zenoh reports bad configs as ZError
        print(f"router: cannot start: {err}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        print(f"zenoh router {session.zid()} running", flush=True)
        # Wake now and then: a SIGTERM the kernel hands to one of zenoh's threads runs its
        # Python handler only once the main thread executes bytecode again (seen as a hang in CI).
        while not stop.wait(0.2):
            pass
    finally:
        close_session(session, [])
    print("router stopped", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
