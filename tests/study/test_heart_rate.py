"""Heart rate: Heart Rate Measurement payloads as straps send them, a fake BLE client, the
bridge to Zenoh, and the commands as processes."""

import asyncio
import os
import signal
import subprocess

import pytest
from hypothesis import given
from hypothesis import strategies as st

from exo_pbbo.study.heart_rate import FakeStrapClient, HeartRateBridge, encode_hrm, parse_hrm, read_payloads, stream_strap, write_payloads
from exo_protocol import wire
from tests.helpers import EXO

# Payloads as straps send them (hex): flags, rate, [energy], [RR in 1/1024 s].
RECORDED = [
    ("0048", 72, None, None, []),  # 8-bit rate, no contact status
    ("0648", 72, True, None, []),  # contact supported and detected
    ("0448", 72, False, None, []),  # contact supported, not detected (strap off the skin)
    ("164b3a03", 75, True, None, [826 / 1024]),  # a chest strap's usual: contact + one RR interval
    ("1052a0029e02", 82, None, None, [672 / 1024, 670 / 1024]),  # two RR intervals in one notification
    ("012c01", 300, None, None, []),  # 16-bit rate
    ("19500023010003", 80, None, 0x0123, [0x0300 / 1024]),  # 16-bit rate, energy expended, RR
    ("0e5a1400", 90, True, 20, []),  # energy expended with 8-bit rate
]


@pytest.mark.parametrize("hexed,bpm,contact,energy,rr", RECORDED)
def test_recorded_payloads_decode(hexed, bpm, contact, energy, rr):
    m = parse_hrm(bytes.fromhex(hexed))
    assert (m.bpm, m.contact, m.energy_kj) == (bpm, contact, energy)
    assert m.rr_s == pytest.approx(rr)


@pytest.mark.parametrize(
    "hexed,why",
    [("", "empty"), ("01", "16-bit"), ("0150", "16-bit"), ("08", "no rate"), ("0850", "energy"), ("105001", "2 bytes each"),
     ("005001", "after the last field"), ("8050", "reserved")],
)  # fmt: skip
def test_broken_payloads_are_refused_saying_why(hexed, why):
    with pytest.raises(ValueError, match=why):
        parse_hrm(bytes.fromhex(hexed))


@given(
    bpm=st.integers(0, 65535),
    contact=st.sampled_from([None, True, False]),
    energy=st.one_of(st.none(), st.integers(0, 65535)),
    rr=st.lists(st.integers(1, 65535), max_size=8),
)
def test_encode_and_parse_agree(bpm, contact, energy, rr):
    m = parse_hrm(encode_hrm(bpm, contact, energy, [r / 1024 for r in rr]))
    assert (m.bpm, m.contact, m.energy_kj) == (bpm, contact, energy)
    assert m.rr_s == pytest.approx([r / 1024 for r in rr])


def test_the_strap_is_read_through_reconnects_with_a_fake_client():
    payloads = [encode_hrm(60 + i, True, None, [1.0]) for i in range(8)]
    factory = FakeStrapClient.factory(payloads, interval_s=0.005, drop_after=3, fail_first=1)
    got: list[int] = []

    async def main():
        stop = asyncio.Event()

        def on(p: bytes) -> None:
            got.append(parse_hrm(p).bpm)
            if len(got) == len(payloads):
                stop.set()

        await asyncio.wait_for(stream_strap("AA:BB:CC:DD:EE:FF", on, stop, client_factory=factory, retry_s=0.01), timeout=10)

    asyncio.run(main())
    assert got == [60 + i for i in range(8)]
    assert factory.state["connects"] == 2  # one failed attempt, a drop after 3 notifications, a reconnect


def test_a_strap_that_cannot_be_reached_raises_after_the_retries_allowed():
    factory = FakeStrapClient.factory([], fail_first=10)

    async def main():
        await stream_strap("AA:BB", lambda p: None, asyncio.Event(), client_factory=factory, retry_s=0.0, max_failures=3)

    with pytest.raises(OSError, match="not found"):
        asyncio.run(main())


def test_the_bridge_publishes_decoded_readings_and_keeps_the_raw_bytes(endpoint):
    import zenoh

    from exo_protocol.zenoh_session import make_config
    from tests.helpers import wait_for

    got = []
    with zenoh.open(make_config("peer", [endpoint], [])) as a, zenoh.open(make_config("peer", [], [endpoint])) as b:
        sub = b.declare_subscriber(wire.keys("exo1").heart_rate, lambda s: got.append(wire.decode(s.payload.to_bytes(), wire.HeartRate)))
        import time

        time.sleep(0.5)
        bridge = HeartRateBridge(a, "exo1", sensor="C4:00:11")
        assert bridge.on_payload(bytes.fromhex("164b3a03")) is not None
        assert bridge.on_payload(b"") is None and bridge.rejected == 1
        wait_for(lambda: got, 5, "the reading over Zenoh")
        bridge.close()
        sub.undeclare()
    m = got[0]
    assert m.bpm == 75 and m.contact is True and m.rr_s == pytest.approx([826 / 1024], abs=1e-6) and m.raw == "164b3a03"
    assert m.sensor == "C4:00:11"


def test_exo_recording_hr_replays_recorded_payloads_as_a_process(endpoint, tmp_path):
    import zenoh

    from exo_protocol.zenoh_session import make_config

    f = tmp_path / "payloads.txt"
    write_payloads(f, [(0.05 * i, encode_hrm(70 + i, True, None, [0.8])) for i in range(20)])
    assert len(read_payloads(f)) == 20
    got = []
    with zenoh.open(make_config("peer", [endpoint], [])) as z:
        sub = z.declare_subscriber(wire.keys("exo1").heart_rate, lambda s: got.append(wire.decode(s.payload.to_bytes()).bpm))
        res = subprocess.run([EXO, "recording", "hr", "--replay", str(f), "--connect", endpoint],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
        sub.undeclare()
    assert res.returncode == 0, res.stderr
    assert "published 20" in res.stdout
    assert got and got == sorted(got) and got[-1] == 89


def test_exo_recording_hr_without_a_reachable_strap_fails_in_one_line(tmp_path):
    """The real client (bleak) runs in the command: with no Bluetooth here it must give up with one line."""
    env = os.environ | {"PYTHONUNBUFFERED": "1"}
    res = subprocess.run([EXO, "recording", "hr", "AA:BB:CC:DD:EE:FF", "--retries", "1", "--connect",
                          "tcp/127.0.0.1:9"], capture_output=True, text=True, timeout=120, env=env)  # fmt: skip
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.startswith("error: heart rate strap AA:BB:CC:DD:EE:FF") and len(res.stderr.strip().splitlines()) == 1, res.stderr
    bad = tmp_path / "bad.txt"
    bad.write_text("0.0 zz\n")
    res = subprocess.run(
        [EXO, "recording", "hr", "--replay", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2 and "bad.txt:1" in res.stderr


def test_sigint_stops_a_replay_cleanly(tmp_path):
    f = tmp_path / "long.txt"
    write_payloads(f, [(1.0 * i, encode_hrm(70, True)) for i in range(100)])
    proc = subprocess.Popen([EXO, "recording", "hr", "--replay", str(f), "--connect", "tcp/127.0.0.1:9"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=os.environ | {"PYTHONUNBUFFERED": "1"})  # fmt: skip
    try:
        assert proc.stdout.readline().startswith("heart rate from")
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "Traceback" not in err, err
