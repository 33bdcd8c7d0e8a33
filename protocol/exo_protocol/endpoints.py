"""Zenoh endpoints (``tcp/127.0.0.1:7447``): checked where they are typed, before any session opens."""

from __future__ import annotations

import re
from collections.abc import Sequence

#: Link protocols zenoh speaks; ``host:port`` ones are checked further.
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial", "vsock")
_HOST_PORT = ("tcp", "udp", "tls", "quic", "ws")


def endpoint_problem(endpoint: object) -> str | None:
    """Why ``endpoint`` (e.g. ``tcp/127.0.0.1:7447``) is not one zenoh can use, or None."""
    if not isinstance(endpoint, str) or not endpoint:
        return f"expected an endpoint such as 'tcp/127.0.0.1:7447', got {endpoint!r}"
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto not in PROTOCOLS or not rest:
        return f"{endpoint!r} is not an endpoint: expected PROTOCOL/ADDRESS with PROTOCOL one of {', '.join(PROTOCOLS)}"
    if proto in _HOST_PORT:
        address = rest.split("#", 1)[0].split("?", 1)[0]
        m = re.fullmatch(r"(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9._-]+):(\d{1,5})", address)
        if not m or int(m.group(2)) > 65535:
            return f"{endpoint!r} is not an endpoint: expected {proto}/HOST:PORT with a port from 0 to 65535"
    return None


def check_endpoints(what: str, endpoints: Sequence[object]) -> None:
    """``ValueError`` naming ``what`` (e.g. ``--connect``) and the first endpoint that is wrong."""
    for e in endpoints:
        why = endpoint_problem(e)
        if why:
            raise ValueError(f"{what}: {why}")
