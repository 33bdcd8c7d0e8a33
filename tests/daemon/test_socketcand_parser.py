"""What a socketcand server sends, into the exo's parser (:mod:`exo_daemon.motors.socketcand`):
any bytes give frames, counted malformed messages and a bounded rest, never an exception;
well-formed frames come out exactly, however the stream is cut into reads."""

from __future__ import annotations

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from exo_daemon.motors.socketcand import MAX_MESSAGE, parse, parse_frame, send_text


@st.composite
def frame_text(draw: st.DrawFn) -> tuple[bytes, tuple[int, bool, bytes]]:
    extended = draw(st.booleans())
    ident = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    data = draw(st.binary(max_size=8))
    secs, micros = draw(st.integers(0, 10**10)), draw(st.integers(0, 999_999))
    text = f"< frame {ident:0{8 if extended else 3}X} {secs}.{micros:06d} {data.hex().upper()} >"
    return text.encode(), (ident, extended, data)


ATOMS = st.sampled_from(
    [b"<", b">", b" ", b"frame", b"< frame ", b" >", b"\xff", b"\xe9", b"\x00", b"zz", b"1.0", b"< ok >", b"< hi >", b"nan"]
)
NOISE = st.lists(st.one_of(ATOMS, st.binary(max_size=12)), max_size=30).map(b"".join)


@settings(max_examples=200, deadline=None)
@given(NOISE)
def test_any_bytes_parse_without_an_exception_and_leave_a_bounded_rest(data):
    p = parse(data)
    assert len(p.rest) <= MAX_MESSAGE
    for m in p.frames:
        assert 0 <= len(m.data) <= 8 and m.dlc == len(m.data)
        assert m.arbitration_id <= (0x1FFFFFFF if m.is_extended_id else 0x7FF)
    assert all(len(t) <= 80 for t in p.malformed)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.one_of(frame_text(), NOISE.map(lambda b: (b, None))), min_size=1, max_size=12), st.lists(st.integers(1, 60), max_size=8))
def test_frames_between_garbage_come_out_whole_however_the_stream_is_cut(items, cuts):
    stream = b"".join(raw for raw, _ in items)
    whole = parse(stream)
    got, buf, i = [], b"", 0
    for step in [*cuts, len(stream)]:  # the same bytes read in pieces, as TCP delivers them
        buf += stream[i : i + step]
        i += step
        p = parse(buf)
        got += p.frames
        buf = p.rest
    got += parse(buf + b" ").frames
    key = [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got]
    assert key == [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in whole.frames]
    clean = [want for raw, want in items if want is not None]
    if all(want is not None for _, want in items):  # nothing but frames: each one, in order
        assert key == clean


def test_malformed_frames_are_named_and_others_kept_apart():
    p = parse(b"< frame zz 1.0 00 >\xff\xfe< frame 000 1.0 \xc3\xa9 >< frame 000 nan 0102 >< ok >< frame 001 2.5 0A0B >< fra")
    assert [bytes(m.data) for m in p.frames] == [b"\x0a\x0b"] and p.frames[0].timestamp == 2.5
    assert len(p.malformed) == 4 and p.malformed[0] == "< frame zz 1.0 00 >"
    assert p.others == ["< ok >"] and p.rest == b"< fra"
    assert parse(b"<" + b"x" * 300).malformed  # a message that never ends is dropped, not kept growing
    assert parse_frame("< frame 800 1.0 00 >") is None  # beyond an 11-bit id


def test_what_the_bus_sends_is_what_a_server_reads():
    assert send_text(can.Message(arbitration_id=1, data=bytes([0xFF] * 7 + [0xFC]), is_extended_id=False)) == (
        "< send 001 8 FF FF FF FF FF FF FF FC >"
    )
    assert send_text(can.Message(arbitration_id=0x123, data=b"", is_extended_id=False)) == "< send 123 0 >"
