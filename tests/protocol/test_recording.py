"""Recordings in MCAP: every stream with its schema and both clocks, over Zenoh from a running
daemon, cut off by a killed process and still readable, exported as tables."""

import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest

from exo_protocol import wire
from exo_protocol.recording import channels as ch
from exo_protocol.recording.marks import ConditionMarker
from exo_protocol.recording.reader import RecordingError, info, iter_records, read_topics
from exo_protocol.recording.recorder import Recorder
from exo_protocol.recording.zenoh_recorder import ZenohRecorder
from exo_protocol.zenoh_session import make_config
from tests.helpers import EXO, communicate_or_stacks, wait_for


def _rows(n, t0=0.0):
    return [[t0 + 0.005 * i, 10.0 + i, 1.1, 1.0] + [0.1] * 14 + [None, 0.3, -0.3] for i in range(n)]


def test_every_stream_gets_a_channel_with_a_json_schema_and_both_clocks(tmp_path):
    p = tmp_path / "r.mcap"
    with Recorder(p) as rec:
        rec.record(wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=_rows(10, 5.0), clock_t=5.05, clock_wall=1000.05), 1000.06, 7.0)
        rec.record(wire.GaitEvents(events=[wire.GaitEvent(leg="right", t=5.02, cycle_time=1.1, phase_pct=25.0, n=4)],
                                   clock_t=5.05, clock_wall=1000.05))  # fmt: skip
        rec.record(wire.Status(device_id="exo1", state="fault", faults=["motor left silent"], mode="off", params=None, label="",
                               strides=3, speed=None, t=5.1, laptop_present=False, events=["t=5.10s e-stop"]))  # fmt: skip
        rec.record(wire.SessionEvent(kind="vote", session_id=2, wearer="AB01", speed_mps=1.0, iteration=3, choice="B", t_wall=1001.0))
        rec.mark_condition("Assist On", "start", wearer="AB01", speed_mps=1.0, planned_s=300, t_wall=1002.0)
        rec.record(wire.HeartRate(bpm=91, t_wall=1003.0, contact=True, rr_s=[0.66], raw="1600"))
    st = info(p)
    assert st.complete and not st.truncated
    # a channel for each stream that has messages, none empty (no session state was recorded)
    assert set(st.channels) == {c.topic for c in ch.ALL} - {ch.SESSION_STATE.topic} and all(st.counts[t] for t in st.channels)
    data, _ = read_topics(p, {c.topic for c in ch.ALL})
    left = data[ch.TELEMETRY_LEFT.topic]
    assert len(left) == 10 and left[0]["qd"] == 0.3 and data[ch.TELEMETRY_RIGHT.topic][0]["qd"] == -0.3
    # t_wall from the daemon's own clock pair; recv_* from the recorder's clocks
    assert left[0]["t_wall"] == pytest.approx(1000.0) and left[0]["recv_wall"] == 1000.06 and left[0]["recv_mono"] == 7.0
    assert data[ch.GAIT_EVENTS.topic][0] | {} == data[ch.GAIT_EVENTS.topic][0] and data[ch.GAIT_EVENTS.topic][0]["leg"] == "right"
    assert data[ch.GAIT_EVENTS.topic][0]["t_wall"] == pytest.approx(1000.02)
    kinds = [e["kind"] for e in data[ch.FAULTS.topic]]
    assert kinds == ["state", "fault", "event"]
    # the status took its wall time from the telemetry's clock pair
    assert data[ch.STATUS.topic][0]["t_wall"] == pytest.approx(1000.1)
    assert data[ch.SESSION_EVENTS.topic][0]["choice"] == "B"
    assert data[ch.CONDITIONS.topic][0]["condition"] == "Assist On" and data[ch.CONDITIONS.topic][0]["t_wall"] == 1002.0
    assert data[ch.HEART_RATE.topic][0]["bpm"] == 91
    # schemas are JSON schemas naming a unit for each telemetry field
    from mcap.reader import make_reader

    with p.open("rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
    assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
    assert "rad/s" in schemas["exo.LegTelemetry"]["properties"]["qd"]["description"]
    assert all(c.message_encoding == "json" for c in summary.channels.values())


def test_a_bad_condition_mark_is_refused_with_its_reason(tmp_path):
    with Recorder(tmp_path / "r.mcap") as rec:
        with pytest.raises(wire.ProtocolError, match="edge"):
            rec.mark_condition("No Exo", "begin")
        with pytest.raises(wire.ProtocolError, match="condition"):
            rec.mark_condition("   ", "start")


def test_a_message_after_close_is_counted_dropped_and_one_before_start_is_an_error(tmp_path):
    """A subscriber's last callback can race the close: it is dropped, never a traceback."""
    hr = wire.HeartRate(bpm=91, t_wall=1003.0, contact=True, rr_s=[0.66], raw="1600")
    rec = Recorder(tmp_path / "r.mcap")
    with pytest.raises(RuntimeError, match="not started"):
        rec.record(hr)
    with rec:
        assert rec.record(hr)
    assert rec.record(hr) is False and rec.dropped == 1
    assert info(tmp_path / "r.mcap").complete


def test_the_laptop_side_recorder_records_a_running_daemon_over_zenoh(daemon, endpoint, tmp_path):
    import zenoh

    from exo_pbbo.study.heart_rate import HeartRateBridge, encode_hrm

    p = tmp_path / "laptop.mcap"
    rec = Recorder(p).start()
    with ZenohRecorder(rec, "exo1", connect=[endpoint]) as zr:
        wait_for(lambda: zr.received["telemetry"] > 5 and zr.received["gait"] > 2 and zr.received["status"] > 2, 30, "streams over Zenoh")
        with zenoh.open(make_config("peer", ["tcp/127.0.0.1:0"], [endpoint])) as z:
            # the marks and the strap's reading are sent once: first the recorder must hear this peer
            probe = z.declare_publisher(wire.keys("exo1").condition)
            wait_for(lambda: probe.matching_status.matching, 30, "the recorder to subscribe to this peer's marks")
            probe.undeclare()
            with ConditionMarker(z, "exo1", wearer="AB01") as marks:
                marks.start("Assist Off", speed_mps=1.0, planned_s=300)
                bridge = HeartRateBridge(z, "exo1", sensor="test strap")
                bridge.on_payload(encode_hrm(88, True, None, [0.68]))
                z.put(wire.keys("exo1").telemetry, b"not a message")
                marks.end("Assist Off", speed_mps=1.0)
                wait_for(lambda: zr.received["condition"] == 2 and zr.received["heart_rate"] == 1, 30, "marks and heart rate")
                bridge.close()
        wait_for(lambda: rec.rejected == 1, 5, "the bad payload counted")
    rec.close()
    data, st = read_topics(p, {ch.TELEMETRY_LEFT.topic, ch.GAIT_EVENTS.topic, ch.CONDITIONS.topic, ch.HEART_RATE.topic, ch.RECORDER.topic})
    assert st.complete
    left = data[ch.TELEMETRY_LEFT.topic]
    assert len(left) > 50 and all(r["qd"] is not None for r in left)
    assert {e["leg"] for e in data[ch.GAIT_EVENTS.topic]} == {"left", "right"}
    # gait events sit between the telemetry samples on the same wall clock
    ev = data[ch.GAIT_EVENTS.topic][-1]
    assert left[0]["t_wall"] - 5 < ev["t_wall"] < left[-1]["t_wall"] + 5
    assert [m["edge"] for m in data[ch.CONDITIONS.topic]] == ["start", "end"]
    assert data[ch.HEART_RATE.topic][0]["bpm"] == 88 and data[ch.HEART_RATE.topic][0]["sensor"] == "test strap"
    assert data[ch.RECORDER.topic][-1]["rejected"] == 1 and "not a JSON message" in data[ch.RECORDER.topic][-1]["last_error"]


WRITER = textwrap.dedent(
    """
    import sys, time
    from exo_protocol import wire
    from exo_protocol.recording.recorder import Recorder
    rec = Recorder(sys.argv[1], flush_s=0.2).start()
    k = 0
    print("writing", flush=True)
    while True:
        rows = [[k * 0.005 + 0.005 * i, 1.0, 1.1, 1.0] + [0.1] * 14 + [None, 0.0, 0.0] for i in range(20)]
        rec.record(wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=rows, clock_t=k * 0.005, clock_wall=time.time()))
        k += 20
        time.sleep(0.02)
    """
)


def _so_far(p):
    """What a recording being written holds so far (None before its first chunk is on disk)."""
    try:
        return info(p)
    except (OSError, RecordingError):
        return None


@pytest.mark.slow
def test_a_recording_cut_off_by_kill_9_is_readable_up_to_its_last_chunk(tmp_path):
    p = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(p)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "writing"

        def enough() -> bool:
            st = _so_far(p)
            return st is not None and st.chunks >= 5 and st.counts.get(ch.TELEMETRY_LEFT.topic, 0) > 1000

        wait_for(enough, 60, "five chunks and 1000 samples on disk")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    st = info(p)
    assert not st.complete and st.chunks >= 5, st
    assert st.counts[ch.TELEMETRY_LEFT.topic] > 1000
    ts = [r["t"] for _, _, r in iter_records(p, {ch.TELEMETRY_LEFT.topic})]
    assert ts == sorted(ts) and ts[0] == 0.0
    res = subprocess.run([EXO, "recording", "info", str(p)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and ("TRUNCATED" in res.stdout or "not closed" in res.stdout), res.stdout + res.stderr


def test_a_file_cut_anywhere_reads_to_its_last_whole_chunk(tmp_path):
    p = tmp_path / "whole.mcap"
    with Recorder(p, threaded=False, chunk_bytes=4096) as rec:
        for k in range(60):
            rec.record(wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=_rows(10, k * 0.05), clock_t=k * 0.05, clock_wall=k * 0.05))
    raw = p.read_bytes()
    whole = info(p)
    assert whole.complete
    last = 0
    for cut in range(100, len(raw), 997):
        q = tmp_path / f"cut-{cut}.mcap"
        q.write_bytes(raw[:cut])
        if last == 0:  # before the first whole chunk there is nothing to read: said in one line
            try:
                st = info(q)
            except RecordingError as err:
                assert "no readable data" in str(err)
                continue
        st = info(q)
        assert not st.complete and st.messages <= whole.messages
        assert st.messages >= last  # a longer file never holds less
        last = st.messages
    assert last > 0.8 * whole.messages


def test_what_is_not_a_recording_is_named_in_one_line(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(os.urandom(4000))
    with pytest.raises(RecordingError, match="not an MCAP recording"):
        info(junk)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + os.urandom(3000))
    with pytest.raises(RecordingError, match="no readable data"):
        info(bad)
    with pytest.raises(RecordingError, match="no such file"):
        info(tmp_path / "missing.mcap")
    for f in (junk, bad):
        res = subprocess.run([EXO, "recording", "export", str(f)], capture_output=True, text=True, timeout=60)
        assert res.returncode == 2 and res.stderr.startswith("error: ") and len(res.stderr.strip().splitlines()) == 1, res.stderr


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_writes_a_table_per_stream_as_a_process(tmp_path, fmt):
    p = tmp_path / "r.mcap"
    with Recorder(p) as rec:
        rec.record(wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=_rows(30), clock_t=0.15, clock_wall=100.15))
        rec.mark_condition("No Exo", "start", speed_mps=0.6, t_wall=100.0)
        rec.record(wire.HeartRate(bpm=77, t_wall=100.5, rr_s=[0.7, 0.8]))
    out = tmp_path / "tables"
    res = subprocess.run([EXO, "recording", "export", str(p), "--format", fmt, "--out", str(out)],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert {f.stem for f in out.iterdir()} >= {"telemetry", "conditions", "heart_rate", "recorder_health", "telemetry_batches"}
    assert "exporting [" in res.stderr and " MB read, done" in res.stderr, res.stderr  # progress on the way
    if fmt == "csv":
        import csv

        rows = list(csv.DictReader((out / "telemetry.csv").open()))
        hr = list(csv.DictReader((out / "heart_rate.csv").open()))
    else:
        import pyarrow.parquet as pq

        rows = pq.read_table(out / "telemetry.parquet").to_pylist()
        hr = pq.read_table(out / "heart_rate.parquet").to_pylist()
    assert len(rows) == 30 and float(rows[1]["t"]) == 0.005 and float(rows[0]["qd_l"]) == 0.3 and float(rows[0]["qd_r"]) == -0.3
    assert json.loads(hr[0]["rr_s"]) == [0.7, 0.8]


@pytest.mark.slow
def test_exo_recording_run_records_a_daemon_and_stops_cleanly_on_sigint(daemon, endpoint, tmp_path):
    from exo_pbbo.study.heart_rate import encode_hrm, write_payloads

    p = tmp_path / "run.mcap"
    hr = tmp_path / "hr.txt"
    write_payloads(hr, [(0.1 * i, encode_hrm(80 + i % 5, True, None, [0.75])) for i in range(20)])
    proc = subprocess.Popen([EXO, "recording", "run", "--out", str(p), "--connect", endpoint,
                             "--hr-replay", str(hr)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=os.environ | {"PYTHONUNBUFFERED": "1"})  # fmt: skip
    try:
        assert proc.stdout.readline().startswith("recording device 'exo1'")

        def enough() -> bool:  # all the strap's readings (0.1 s apart), and a stream of the daemon's
            st = _so_far(p)
            n = st.counts if st is not None else {}
            return n.get(ch.HEART_RATE.topic, 0) == 20 and n.get(ch.TELEMETRY_LEFT.topic, 0) > 100 and n.get(ch.STATUS.topic, 0) > 3

        wait_for(enough, 60, "the recording to hold the strap's readings and the daemon's streams")
        proc.send_signal(signal.SIGINT)
        out, err = communicate_or_stacks(proc, 30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "telemetry" in out and "Traceback" not in err
    st = info(p)
    assert st.complete and st.counts[ch.TELEMETRY_LEFT.topic] > 100 and st.counts[ch.STATUS.topic] > 3
    assert st.counts[ch.HEART_RATE.topic] == 20  # the strap's readings, published and recorded by the same process
    again = subprocess.run([EXO, "recording", "run", "--out", str(p), "--connect", endpoint, "--duration", "1"],
                           capture_output=True, text=True, timeout=60)  # fmt: skip
    assert again.returncode == 2 and "exists" in again.stderr


@pytest.mark.slow
def test_the_daemon_records_on_its_own_disk_and_readers_expand_what_it_published(tmp_path, endpoint):
    p = tmp_path / "exo.mcap"
    res = subprocess.run([EXO, "daemon", "sim", "--network", "--listen", endpoint, "--duration", "6",
                          "--record", str(p)], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr
    st = info(p)
    assert st.complete and st.counts["/wire/telemetry"] > 10 and st.counts["/wire/gait_events"] > 2
    data, _ = read_topics(p, {ch.TELEMETRY_RIGHT.topic, ch.GAIT_EVENTS.topic, ch.STATUS.topic})
    right = data[ch.TELEMETRY_RIGHT.topic]
    assert len(right) > 500 and all(r["qd"] is not None for r in right)
    assert {e["leg"] for e in data[ch.GAIT_EVENTS.topic]} == {"left", "right"} and data[ch.STATUS.topic]
    # expanded for Foxglove: a message per sample at the sample's own time, Foxglove's channels, the source untouched
    ex = subprocess.run([EXO, "recording", "expand", str(p)], capture_output=True, text=True, timeout=120)
    out = tmp_path / "exo-expanded.mcap"
    assert ex.returncode == 0 and f"messages to {out}" in ex.stdout, ex.stdout + ex.stderr
    xst = info(out)
    assert xst.complete and not any(t.startswith(ch.WIRE_PREFIX) for t in xst.channels) and all(xst.counts[t] for t in xst.channels)
    assert {"/tf", "/scene", "/log", ch.TELEMETRY_RIGHT.topic} <= set(xst.channels)
    times = [ns for _, ns, _ in iter_records(out, {ch.TELEMETRY_RIGHT.topic})]
    assert len(times) == len(right) and all(b > a for a, b in zip(times, times[1:], strict=False))
    again = subprocess.run([EXO, "recording", "expand", str(p)], capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and again.stderr.startswith(f"error: {out} exists") and len(again.stderr.splitlines()) == 1
    no_net = subprocess.run([EXO, "daemon", "sim", "--duration", "1", "--record", str(tmp_path / "x.mcap")],
                            capture_output=True, text=True, timeout=60)  # fmt: skip
    assert no_net.returncode == 2 and "--network" in no_net.stderr
