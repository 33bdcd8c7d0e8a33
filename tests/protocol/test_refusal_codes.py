"""A refusal on the wire carries one of a small set of codes beside its sentence."""

from __future__ import annotations

import json

import pytest

from exo_protocol import schema, wire


def test_a_refusal_carries_one_of_the_codes_and_an_answer_without_one_is_not_a_refusal():
    r = wire.decode_as(wire.error_reply(wire.Refused(wire.Code.LEASE_HELD, "held by kim", holder="kim (pid 3)")), wire.Reply)
    assert (r.ok, r.code, r.error, r.detail) == (False, wire.Code.LEASE_HELD, "held by kim", {"holder": "kim (pid 3)"})
    assert wire.decode_as(wire.error_reply(ValueError("nope")), wire.Reply).code is wire.Code.BAD_REQUEST
    assert wire.decode_as(wire.error_reply(KeyError("x")), wire.Reply).code is wire.Code.INTERNAL
    ack = wire.decode_as(wire.error_reply(wire.Refused(wire.Code.STALE, "old"), wire.VoteAck), wire.VoteAck)
    assert (ack.ok, ack.code) == (False, wire.Code.STALE)
    for body, why in (
        ({"ok": False, "error": "no"}, "code: a refusal needs a code"),
        ({"ok": True, "code": "internal"}, "code: only a refusal carries a code"),
        ({"ok": False, "code": "refused"}, "code: expected one of 'bad_request', "),
    ):
        with pytest.raises(wire.ProtocolError, match=why):
            wire.decode(json.dumps({"v": 2, "type": "reply"} | body).encode())
    assert schema.to_dict(wire.Reply(ok=False, code=wire.Code.IN_FAULT))["code"] == "in_fault"


def test_a_peer_of_the_first_protocol_version_is_told_the_versions_apart():
    old = json.dumps({"v": 1, "type": "reply", "ok": False, "error": "in fault"}).encode()
    with pytest.raises(wire.ProtocolError, match=r"^v: protocol version 1 not supported \(this side speaks 2\)"):
        wire.decode(old)


def test_a_recording_of_the_first_version_still_reads():
    recorded = json.dumps({"v": 1, "type": "estop", "reason": "test", "source": "panel"}).encode()
    assert isinstance(wire.decode(recorded, versions=wire.RECORDED_VERSIONS), wire.EStop)
