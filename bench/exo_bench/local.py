"""What the benchmarks start on this machine: a free TCP port, the ``exo`` command, a router."""

from __future__ import annotations

import socket
import subprocess
import sys

#: The ``exo`` command of the interpreter running the benchmark (the same install).
EXO = [sys.executable, "-m", "exo_protocol.cli"]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def start_router(listen: str, connect: str | None = None) -> subprocess.Popen:
    """``exo router`` listening on ``listen`` (joined to ``connect``), once it says it runs."""
    cmd = [*EXO, "router", "--listen", listen, *(["--connect", connect] if connect else [])]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    said = p.stdout.readline() if p.stdout else ""  # "zenoh router <id> running", once it listens
    if "running" not in said:
        p.kill()
        raise RuntimeError(f"exo router did not start: {said.strip()}")
    return p
