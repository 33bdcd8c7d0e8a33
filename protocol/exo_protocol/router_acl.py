"""``exo router acl``: a router config whose ACL gives every exo and every viewer its own identity.

The shipped sample (``zenoh-router.json5``) knows one exo. A group walk has many, and an
ACL rule names its keys literally (Zenoh has no "the subject's own id" in a key): a rule
``exo/*/status`` for every exo's identity would let one exo publish as another. This command
writes, for each exo, rules on ``exo/<its id>/...`` only, so exo2's certificate and password
can publish, serve and be commanded as exo2 and nothing else; for the laptops the sample's
rules (they command every exo); for observers (see everything) and far observers (the remote
stream and the small messages, never the full-rate telemetry) the rules of the sample.

An identity is a certificate's common name and a username together, both the identity's name
(as in the sample). The output is JSON, which is JSON5: ``exo router --config FILE``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

from exo_protocol import wire
from exo_protocol.endpoints import endpoint_problem

#: An identity is a certificate's common name and a username: plain ASCII, so that no name can
#: look like another (a Cyrillic "е" in "ехо1" beside "exo1").
IDENTITY = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")

#: What every identity that watches may declare, and what may flow out to it.
_WATCH = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_RECEIVE = ["put", "delete", "reply", "liveliness_token", "declare_subscriber", "declare_queryable", "declare_liveliness_subscriber"]
#: What an exo publishes, under its own id.
EXO_PUBLISHES = ("telemetry", "remote/**", "status", "table", "gait", "alive")
#: What a far observer may receive: the remote stream and the small messages.
FAR_KEYS = ("remote/**", "status", "alive", "table", "gait", "session/state", "study/protocol", "hr", "laptop/alive")


def _rule(rid: str, flow: str, keys: list[str], messages: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "flows": [flow], "key_exprs": keys, "messages": messages}


def access_control(exos: list[str], laptops: list[str], observers: list[str], far_observers: list[str]) -> dict[str, Any]:
    """The ``access_control`` section: deny by default, one subject per identity, each exo's
    rules on its own keys only. ValueError naming the identity when one is not a device id
    (letters, digits, ``-``, ``_``) or is given twice."""
    seen: set[str] = set()
    for kind, names in (("exo", exos), ("laptop", laptops), ("observer", observers), ("far observer", far_observers)):
        for n in names:
            if why := wire.device_id_problem(n):
                raise ValueError(f"{kind} identity {n!r}: {why}")
            if not IDENTITY.fullmatch(n):
                raise ValueError(f"{kind} identity {n!r}: ASCII letters, digits, '-' and '_', from a letter or digit, at most 64")
            if n in seen:
                raise ValueError(f"identity {n!r} is given twice: one identity, one role")
            seen.add(n)
    if not exos:
        raise ValueError("no exo: give at least one --exo")
    rules = [
        _rule("observe", "ingress", ["exo/**"], _WATCH),
        _rule("receive", "egress", ["exo/**"], _RECEIVE),
        _rule("laptop-command", "ingress", ["exo/*/cmd/**", "exo/*/session/**"], ["query"]),
        _rule(
            "laptop-session",
            "ingress",
            ["exo/*/session/**", "exo/*/laptop/**", "exo/*/study/**", "exo/*/hr"],
            ["put", "liveliness_token", "declare_queryable", "reply"],
        ),
        _rule("laptop-queried", "egress", ["exo/*/session/**"], ["query"]),
        _rule("observe-remote", "ingress", [f"exo/*/{k}" for k in FAR_KEYS], _WATCH),
        _rule(
            "receive-remote",
            "egress",
            [f"exo/*/{k}" for k in FAR_KEYS],
            ["put", "delete", "liveliness_token", "declare_subscriber", "declare_liveliness_subscriber"],
        ),
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for dev in exos:
        own = f"exo/{dev}"
        rules += [
            _rule(f"{dev}-publish", "ingress", [f"{own}/{k}" for k in EXO_PUBLISHES], ["put", "liveliness_token"]),
            _rule(f"{dev}-serve", "ingress", [f"{own}/cmd/**"], ["declare_queryable", "reply"]),
            _rule(f"{dev}-commanded", "egress", [f"{own}/cmd/**"], ["query"]),
        ]
        subjects.append({"id": f"exo:{dev}", "cert_common_names": [dev], "usernames": [dev]})
        policies.append({"subjects": [f"exo:{dev}"], "rules": ["observe", "receive", f"{dev}-publish", f"{dev}-serve", f"{dev}-commanded"]})
    for kind, names, granted in (
        ("laptop", laptops, ["observe", "receive", "laptop-command", "laptop-session", "laptop-queried"]),
        ("observer", observers, ["observe", "receive"]),
        ("far-observer", far_observers, ["observe-remote", "receive-remote"]),
    ):
        for n in names:
            subjects.append({"id": f"{kind}:{n}", "cert_common_names": [n], "usernames": [n]})
            policies.append({"subjects": [f"{kind}:{n}"], "rules": granted})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config(acl: dict[str, Any], listen: str, tls_dir: str, credentials: str) -> dict[str, Any]:
    """A whole router config around ``acl``: mutual TLS with ``tls_dir``'s ``ca.pem``,
    ``router.pem`` and ``router-key.pem``, user/password from ``credentials`` (lines
    ``user:password``), the sample's 3 s lease."""
    tls = Path(tls_dir)
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {
                "tx": {"lease": 3000, "keep_alive": 4},
                "tls": {
                    "root_ca_certificate": str(tls / "ca.pem"),
                    "listen_certificate": str(tls / "router.pem"),
                    "listen_private_key": str(tls / "router-key.pem"),
                    "enable_mtls": True,
                },
            },
            "auth": {"usrpwd": {"user": "router", "password": "change-me", "dictionary_file": credentials}},
        },
        "access_control": acl,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo router acl", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--exo", action="append", default=[], help="an exo's identity (its device id); once per exo")
    ap.add_argument("--laptop", action="append", default=None, help="a laptop's identity (default: laptop)")
    ap.add_argument("--observer", action="append", default=[], help="an identity that sees everything and commands nothing")
    ap.add_argument("--far-observer", action="append", default=[], help="an identity across the internet: remote stream and status only")
    ap.add_argument("--listen", default="tls/0.0.0.0:7447")
    ap.add_argument("--tls-dir", default="/etc/exo-pbbo/tls", help="folder of ca.pem, router.pem, router-key.pem")
    ap.add_argument("--credentials", default="/etc/exo-pbbo/zenoh-credentials.txt", help="the user:password file")
    ap.add_argument("--out", required=True, help="the config to write (refused if it exists)")
    args = ap.parse_args(argv)
    try:
        acl = access_control(args.exo, args.laptop or ["laptop"], args.observer, args.far_observer)
    except ValueError as err:
        ap.error(str(err))
    if why := endpoint_problem(args.listen):
        ap.error(f"--listen: {why}")
    if not args.listen.startswith("tls/"):
        ap.error(f"--listen {args.listen}: a tls/ endpoint (identities are certificates' common names: without TLS none would match)")
    for flag, value in (("--tls-dir", args.tls_dir), ("--credentials", args.credentials)):
        if not value.strip() or any(not c.isprintable() for c in value):
            ap.error(f"{flag}: a path, got {value!r}")
    if args.out.endswith(("/", os.sep)) or Path(args.out).is_dir():
        ap.error(f"--out {args.out}: a file to write, not a folder")
    text = "// written by exo router acl: run it again to change it\n" + json.dumps(
        router_config(acl, args.listen, args.tls_dir, args.credentials), indent=2
    )
    try:
        fd = os.open(args.out, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o640)
    except FileExistsError:
        print(f"error: {args.out} exists: not overwritten (move it away, or give another --out)", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"error: {args.out}: {err.strerror}", file=sys.stderr)
        return 2
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text + "\n")
    except OSError as err:  # a full disk, a file size limit: no half-written config is left
        os.unlink(args.out)
        print(f"error: {args.out} could not be written: {err.strerror}; nothing left there", file=sys.stderr)
        return 2
    n = len(args.exo)
    print(f"{args.out}: {n} exo{'s' if n != 1 else ''}, each publishing and served only under its own id")
    return 0
