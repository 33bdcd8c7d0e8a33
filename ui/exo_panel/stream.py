"""Which telemetry stream a panel subscribes to: the full one near the exo, the remote one far from it.

The full stream (``exo/<id>/telemetry``, about 35 KiB/s) is for the exo's own network: the
laptop beside the treadmill, a clinic's LAN. Across the internet a panel subscribes to the
remote stream (``exo/<id>/remote/telemetry``, about 2 KiB/s, 25 samples/s: see
``exo_daemon.network.remote_stream``). ``auto`` decides by where the panel connects: every
endpoint on this machine or on a private network (loopback, RFC 1918, link-local, IPv6 ULA,
``localhost``, ``*.local``) is near; any other address or host name is far.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Sequence

STREAMS = ("auto", "full", "remote")

#: The networks taken as near: loopback, RFC 1918, link-local, IPv6 ULA. Not ``is_private``,
#: which also holds documentation and benchmarking ranges (203.0.113.0/24, 198.18.0.0/15,
#: 2001:db8::/32) that stand for the internet in examples and lab set-ups.
NEAR_NETWORKS = tuple(
    ipaddress.ip_network(n)
    for n in ("127.0.0.0/8", "10.0.0.0/8", "172.16.0.0/12", "192.168.0.0/16", "169.254.0.0/16", "::1/128", "fe80::/10", "fc00::/7")
)


def endpoint_host(endpoint: str) -> str | None:
    """The host of ``PROTO/HOST:PORT[?...]`` (brackets of an IPv6 address removed), or None
    for an endpoint without one (``unixsock-stream/...``)."""
    _, _, rest = endpoint.partition("/")
    address = rest.split("#", 1)[0].split("?", 1)[0]
    host, sep, _port = address.rpartition(":")
    if not sep or not host:
        return None
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def is_near(host: str | None) -> bool:
    """Whether ``host`` is on this machine or a private network (None: a local socket)."""
    if host is None:
        return True
    name = host.lower().rstrip(".")
    if name == "localhost" or name.endswith(".local") or name.endswith(".localhost"):
        return True
    try:
        ip = ipaddress.ip_address(name)
    except ValueError:
        return False  # a host name on the internet
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_unspecified or any(ip in net for net in NEAR_NETWORKS)


def choose_stream(stream: str, connect: Sequence[str]) -> str:
    """``full`` or ``remote`` for a panel asked for ``stream`` (one of :data:`STREAMS`) that
    connects to ``connect``: ``auto`` is ``remote`` if any endpoint is far."""
    if stream not in STREAMS:
        raise ValueError(f"stream must be one of {', '.join(STREAMS)}, got {stream!r}")
    if stream != "auto":
        return stream
    return "full" if all(is_near(endpoint_host(e)) for e in connect) else "remote"
