"""The session lease is bound to the Zenoh session that took it: a peer that declares a
``cmd/apply`` queryable sees the laptop's token, and that token sent from its own Zenoh
session is refused with the reason, by the real daemon node, over loopback."""

from __future__ import annotations

import threading

import zenoh

from exo_pbbo.session.daemon_link import DaemonLink
from exo_protocol import wire
from exo_protocol.profile import Profile
from exo_protocol.zenoh_session import close_session, open_zenoh

GOOD = Profile(15.0, 5.0, 37.0, 1.0, 65.0, -9.0)


def _ask(z: zenoh.Session, key: str, msg: wire.Message, source: zenoh.SourceInfo | None = None) -> list[wire.Message]:
    return [wire.decode(r.ok.payload.to_bytes()) for r in z.get(key, payload=wire.encode(msg), source_info=source, timeout=5.0) if r.ok]


def test_a_token_seen_by_a_listening_peer_is_refused_from_its_session(daemon, endpoint):
    keys = wire.keys("exo1")
    laptop = open_zenoh("peer", [], [endpoint], False, 3000, None)
    peer = open_zenoh("peer", ["tcp/127.0.0.1:0"], [endpoint], False, 3000, None)  # listening: the laptop finds it by gossip
    seen: list[str] = []
    got = threading.Event()

    def forger(q: zenoh.Query) -> None:  # what a peer that declares cmd/apply receives
        if q.payload is not None:
            msg = wire.decode(q.payload.to_bytes())
            if isinstance(msg, wire.Apply) and msg.lease:
                seen.append(msg.lease)
                got.set()

    decl = [peer.declare_queryable(keys.apply, forger)]
    try:
        link = DaemonLink(laptop, keys, 5.0)
        link.identify()
        link.acquire("laptop-1 (pid 1)", "kim", 1)
        for _ in range(20):  # until the laptop reaches the peer
            link.apply_trial(GOOD, "A")
            if got.wait(0.5):
                break
        assert seen and seen[-1] == link.token  # the token went to the listening peer too
        stolen = seen[-1]
        own = zenoh.SourceInfo(peer.declare_querier(keys.apply).id, 1)
        for source in (own, None):  # its own session named, or none
            bad = _ask(peer, keys.apply, wire.Apply(mode="trial", params=GOOD, label="forged", lease=stolen), source)
            assert len(bad) == 1 and isinstance(bad[0], wire.Reply) and not bad[0].ok, bad
            assert bad[0].code is wire.Code.LEASE_HELD and "bound to the Zenoh session" in bad[0].error, bad[0]
            assert str(laptop.zid()) in bad[0].error
        for op in ("renew", "release"):
            bad = _ask(peer, keys.lease, wire.LeaseRequest(op=op, holder="laptop-1 (pid 1)", token=stolen), own)
            assert not bad[0].ok and bad[0].code is wire.Code.LEASE_HELD and "bound to the Zenoh session" in bad[0].error, bad[0]
        table = _ask(peer, keys.table, wire.TableSet(wearer="kim", speed_mps=1.0, params=GOOD, lease=stolen), own)
        assert not table[0].ok and "bound to the Zenoh session" in table[0].error, table[0]
        assert daemon.node.commands.label == "A"  # the forged trial changed nothing
        link.check_lease()
        link.apply_trial(GOOD, "B")  # the holder's own session still commands
        assert daemon.node.commands.label == "B"
        link.release()
    finally:
        close_session(peer, decl)
        close_session(laptop, [])
