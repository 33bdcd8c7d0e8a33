"""The laptop tells a lost lease by the daemon's code, never by its words; a refused lease is taken
over without asking only when its holder was a session on this computer that is no longer running."""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys

import pytest
import zenoh

from exo_daemon.network.lease import LeaseManager
from exo_pbbo.session.daemon_link import DaemonLink, LeaseLost
from exo_pbbo.session.lease import dead_local_holder
from exo_protocol import wire
from exo_protocol.profile import Profile
from exo_protocol.zenoh_guard import queryable
from exo_protocol.zenoh_session import close_session, open_zenoh
from tests.helpers import free_port

GOOD = Profile(15.0, 5.0, 37.0, 1.0, 65.0, -9.0)
log = logging.getLogger("tests.lease")


def refusal(holder: str) -> wire.Refused:
    leases = LeaseManager(9.0, event=lambda _: None)
    leases.request(wire.LeaseRequest(op="acquire", holder=holder, wearer="kim", session_id=1))
    with pytest.raises(wire.Refused) as refused:
        leases.request(wire.LeaseRequest(op="acquire", holder="another", wearer="kim", session_id=1))
    assert refused.value.code is wire.Code.LEASE_HELD and refused.value.detail["holder"] == holder
    return refused.value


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
    # Only a lease_held refusal names a holder to take over from, whatever its words say.
    words = refusal(f"{here} (pid {gone.pid})")
    assert dead_local_holder(wire.Refused(wire.Code.BAD_REQUEST, str(words), **words.detail)) is None


def test_the_daemons_lease_codes_tell_no_token_from_a_token_that_lost_its_lease() -> None:
    leases = LeaseManager(9.0, event=lambda _: None)
    token = str(leases.request(wire.LeaseRequest(op="acquire", holder="laptop-1 (pid 1)", wearer="kim", session_id=1))["token"])
    leases.check(token, "apply trial")  # the holder's own command
    with pytest.raises(wire.Refused) as held:
        leases.check("", "apply trial")
    assert held.value.code is wire.Code.LEASE_HELD and held.value.detail == {"holder": "laptop-1 (pid 1)", "session_id": 1, "wearer": "kim"}
    leases.request(wire.LeaseRequest(op="acquire", holder="laptop-2 (pid 2)", wearer="kim", session_id=2, take_over=True))
    with pytest.raises(wire.Refused) as lost:
        leases.check(token, "apply trial")
    assert lost.value.code is wire.Code.LEASE_LOST and lost.value.detail["holder"] == "laptop-2 (pid 2)"
    with pytest.raises(wire.Refused) as renew:
        leases.request(wire.LeaseRequest(op="renew", holder="laptop-1 (pid 1)", token=token))
    assert renew.value.code is wire.Code.LEASE_LOST


class StandInDaemon:
    """A daemon's cmd/table, cmd/lease and cmd/apply on a real Zenoh session, refusing ``apply`` as told."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.keys = wire.keys("exo1")
        self.apply_refusal: wire.Refused | None = None

    def _table(self, payload: bytes | None) -> bytes:
        wire.decode(payload, (wire.TableGet, wire.TableSet))
        return wire.encode(wire.Table(rows=[]))

    def _lease(self, payload: bytes | None) -> bytes:
        msg = wire.decode_as(payload, wire.LeaseRequest)
        return wire.ok_reply(token="t-1", lease_s=600.0) if msg.op != "release" else wire.ok_reply()

    def _apply(self, payload: bytes | None) -> bytes:
        wire.decode_as(payload, wire.Apply)
        if self.apply_refusal is not None:
            raise self.apply_refusal
        return wire.ok_reply(mode="trial", trial_id="trial-1")

    def __enter__(self) -> StandInDaemon:
        self.z = open_zenoh("peer", [self.endpoint], [], False, 3000)
        k = self.keys
        self.decl = [
            self.z.declare_queryable(k.table, queryable(self._table, log, "cmd/table")),
            self.z.declare_queryable(k.lease, queryable(self._lease, log, "cmd/lease")),
            self.z.declare_queryable(k.apply, queryable(self._apply, log, "cmd/apply")),
        ]
        return self

    def __exit__(self, *exc: object) -> None:
        close_session(self.z, self.decl)


def _held_link(endpoint: str) -> tuple[zenoh.Session, DaemonLink]:
    z = open_zenoh("peer", [], [endpoint], False, 3000)
    link = DaemonLink(z, wire.keys("exo1"), timeout_s=5.0)
    link.identify()
    link.acquire("laptop-1 (pid 1)", "kim", 1)
    return z, link


@pytest.mark.slow
def test_a_lease_taken_over_is_told_by_its_code_not_by_its_words() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with StandInDaemon(endpoint) as daemon:
        z, link = _held_link(endpoint)
        try:
            assert link.apply_trial(GOOD, "A") == "trial-1"
            # Words that say nothing of a session, in another language: the code says the lease is gone.
            daemon.apply_refusal = wire.Refused(wire.Code.LEASE_LOST, "la sesión 4 de Ana tiene el exo")
            with pytest.raises(LeaseLost, match="la sesión 4 de Ana tiene el exo"):
                link.apply_trial(GOOD, "A")
            with pytest.raises(LeaseLost):
                link.check_lease()
        finally:
            link.release()
            z.close()
        z, link = _held_link(endpoint)
        try:
            # The words of a lease refusal with another code: not a lost lease, the daemon's code kept.
            daemon.apply_refusal = wire.Refused(wire.Code.OUT_OF_BOUNDS, "apply trial refused: the exo is in session 3 of kim")
            with pytest.raises(wire.Refused) as refused:
                link.apply_trial(GOOD, "A")
            assert refused.value.code is wire.Code.OUT_OF_BOUNDS and not isinstance(refused.value, LeaseLost)
            link.check_lease()  # still held
            assert link.lease_lost == ""
        finally:
            link.release()
            z.close()


def test_a_session_whose_lease_another_takes_over_learns_it_from_the_daemon(daemon, endpoint) -> None:
    first, link = _held_link(endpoint)
    second = open_zenoh("peer", [], [endpoint], False, 3000)
    try:
        assert link.apply_trial(GOOD, "A")
        other = DaemonLink(second, wire.keys(daemon.cfg.device_id), timeout_s=5.0)
        with pytest.raises(wire.Refused) as held:
            other.acquire("laptop-2 (pid 2)", "kim", 2)
        assert held.value.code is wire.Code.LEASE_HELD and held.value.detail["holder"] == "laptop-1 (pid 1)"
        other.acquire("laptop-2 (pid 2)", "kim", 2, take_over=True)
        with pytest.raises(LeaseLost, match="held by laptop-2"):
            link.apply_trial(GOOD, "B")
        assert daemon.dm.profile.trial == GOOD  # the refused trial changed nothing
        other.release()
    finally:
        link.release()
        first.close()
        second.close()
