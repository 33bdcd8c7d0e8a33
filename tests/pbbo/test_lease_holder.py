"""A refused lease is taken over without asking only when its holder was a session on this
computer that is no longer running."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from exo_daemon.network.lease import LeaseManager
from exo_pbbo.session.lease import dead_local_holder
from exo_protocol import wire


def refusal(holder: str) -> str:
    leases = LeaseManager(9.0, event=lambda _: None)
    leases.request(wire.LeaseRequest(op="acquire", holder=holder, wearer="kim", session_id=1))
    with pytest.raises(ValueError) as refused:
        leases.request(wire.LeaseRequest(op="acquire", holder="another", wearer="kim", session_id=1))
    return str(refused.value)


def test_a_killed_session_here_is_taken_over_but_a_running_one_or_another_computers_is_not() -> None:
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    here = socket.gethostname()
    assert dead_local_holder(refusal(f"{here} (pid {gone.pid})")) == gone.pid
    assert dead_local_holder(refusal(f"protocol on {here} (pid {gone.pid})")) == gone.pid
    assert dead_local_holder(refusal(f"{here} (pid {os.getppid()})")) is None  # still running
    assert dead_local_holder(refusal(f"{here} (pid {os.getpid()})")) is None  # this very process
    assert dead_local_holder(refusal(f"{here}-other (pid {gone.pid})")) is None  # another computer
    assert dead_local_holder(refusal("panel")) is None
