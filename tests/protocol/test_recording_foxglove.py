"""Recordings as Foxglove reads them: each sample at its own log time, one clock per file, no
empty channel, Foxglove's own Log / FrameTransform / SceneUpdate types with every required
field, a file cut short said to be cut, and a shipped layout that names only what is recorded.
Read back with the project's reader and with the ``mcap`` package's own reader."""

import json
import math
import subprocess
import time
from pathlib import Path

from mcap.reader import make_reader

from exo_protocol import wire
from exo_protocol.recording import channels as ch
from exo_protocol.recording import foxglove as fg
from exo_protocol.recording.clock import FileClock
from exo_protocol.recording.reader import info, iter_records
from exo_protocol.recording.recorder import Recorder
from tests.helpers import EXO

ROOT = Path(__file__).resolve().parents[2]
TWO_DAYS = 2 * 86400.0


def _walk(rec: Recorder, t_wall0: float, samples: int = 2000, per_batch: int = 7, jitter_s: float = 0.0) -> None:
    """A daemon's telemetry: 200 samples/s in batches of ``per_batch`` (a 33 ms batch), each
    batch received 4 ms after its last sample, its clock pair off by +-``jitter_s`` in turn (a
    simulated clock's pace); a status each second that goes to fault once."""
    cols = wire.TELEMETRY_COLUMNS
    k = 0
    while k < samples:
        n = min(per_batch, samples - k)
        rows = [[0.005 * (k + i), 10.0, 1.1, 1.0] + [0.2 * math.sin(0.005 * (k + i))] * 2 + [0.1] * 12 + [None, 0.3, -0.3]
                for i in range(n)]  # fmt: skip
        t_last = 0.005 * (k + n - 1)
        wall = t_wall0 + t_last + (jitter_s if (k // per_batch) % 2 else -jitter_s)
        rec.record(wire.Telemetry(columns=cols, rows=rows, clock_t=t_last, clock_wall=wall), t_wall0 + t_last + 0.004, t_last)
        k += n
        if k % 200 < per_batch:
            state = "fault" if 4.0 < t_last < 6.0 else "assist"
            rec.record(wire.Status(device_id="exo1", state=state, faults=["motor left silent"] if state == "fault" else [], mode="table",
                                   params=None, label="", strides=int(t_last), speed=1.0, t=t_last, laptop_present=True),
                       t_wall0 + t_last + 0.004, t_last)  # fmt: skip


def _check(value: object, schema: dict, where: str) -> None:
    """``value`` has every field ``schema`` requires, of its type, recursively (no jsonschema package here)."""
    kinds = {"object": dict, "array": list, "string": str, "boolean": bool, "integer": int, "number": (int, float)}
    if "type" in schema:
        assert isinstance(value, kinds[schema["type"]]), f"{where}: {value!r} is not {schema['type']}"
    if "oneOf" in schema:
        assert value in [o["const"] for o in schema["oneOf"]], f"{where}: {value!r} not one of the enum"
    if isinstance(value, dict):
        for key in schema.get("required", []):
            assert key in value, f"{where}: required field {key!r} missing"
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                _check(value[key], sub, f"{where}.{key}")
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            _check(v, schema["items"], f"{where}[{i}]")


def test_each_sample_is_logged_at_its_own_time_and_the_file_spans_only_its_walk(tmp_path):
    p = tmp_path / "walk.mcap"
    t_wall0 = time.time() - TWO_DAYS  # data dated two days ago; the recorder's own clock says today
    with Recorder(p, threaded=False) as rec:
        _walk(rec, t_wall0, jitter_s=0.004)  # the offset moving 8 ms a batch would put batches out of order
        rec.mark_condition("Assist On", "start", wearer="AB01", speed_mps=1.0, t_wall=t_wall0 + 1.0)
        rec.record(wire.HeartRate(bpm=90, t_wall=time.time(), rr_s=[0.66], raw="1600"))  # a strap on today's clock
    # the project's reader: 2000 samples, 2000 distinct log times, strictly increasing, each the sample's own time
    left = [(ns, r) for _, ns, r in iter_records(p, {ch.TELEMETRY_LEFT.topic})]
    assert len(left) == 2000
    times = [ns for ns, _ in left]
    assert all(b > a for a, b in zip(times, times[1:], strict=False)), "log times not strictly increasing per sample"
    assert all(abs(ns - round(r["t_wall"] * 1e9)) <= 1000 for ns, r in left)
    assert all(abs(r["t_wall"] - (t_wall0 + r["t"])) < 0.0045 for _, r in left)  # within the clock pair's jitter
    # 5 ms apart, not the batch's 33 ms (2 us: a wall time near 1.8e9 s is a float with 0.24 us steps, rounded twice)
    assert abs(times[1] - times[0] - 5_000_000) <= 2000
    st = info(p)
    span = (st.last_ns - st.first_ns) / 1e9
    assert span < 11.0, f"the file spans {span:.1f} s for a 10 s walk"
    # the mcap package's own reader: the same log times; the guard counted the strap's stamp
    with p.open("rb") as f:
        reader = make_reader(f)
        mc = [(c.topic, m.log_time) for _, c, m in reader.iter_messages(topics=[ch.TELEMETRY_LEFT.topic])]
        health = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[ch.RECORDER.topic])]
    assert [t for _, t in mc] == times
    assert health[-1]["off_clock"] == 1 and "/hr" in health[-1]["last_error"]
    assert abs(health[-1]["t_wall"] - (t_wall0 + 10.0)) < 60.0  # the health record on the data's clock, not today's


def test_foxglove_channels_carry_the_foxglove_schemas_and_every_required_field(tmp_path):
    p = tmp_path / "fg.mcap"
    t_wall0 = 1_700_000_000.0
    with Recorder(p, threaded=False) as rec:
        _walk(rec, t_wall0, samples=1400)
        rec.mark_condition("No Exo", "start", wearer="AB01", speed_mps=1.25, label="1 of 3", t_wall=t_wall0 + 2.0)
    with p.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        counts = summary.statistics.channel_message_counts
        by_topic = {c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()}
        # no empty channel: every channel registered has messages
        assert all(counts[cid] > 0 for cid in summary.channels), {c.topic: counts[cid] for cid, c in summary.channels.items()}
        assert not any(t.startswith(ch.WIRE_PREFIX) for t in by_topic)
        for topic, name in (("/log", "foxglove.Log"), ("/tf", "foxglove.FrameTransform"), ("/scene", "foxglove.SceneUpdate")):
            c, schema = by_topic[topic]
            assert schema.name == name and schema.encoding == "jsonschema" and c.message_encoding == "json"
            assert json.loads(schema.data)["title"] == name
            for _, _, m in reader.iter_messages(topics=[topic]):
                rec = json.loads(m.data)
                _check(rec, json.loads(schema.data), topic)
                ts = rec["timestamp"] if "timestamp" in rec else rec["entities"][0]["timestamp"]
                assert m.log_time == ts["sec"] * 1_000_000_000 + ts["nsec"]
    logs = [r for _, _, r in iter_records(p, {"/log"})]
    assert [(r["message"].split(":")[0], r["level"]) for r in logs if "motor left silent" in r["message"]] == [
        ("fault", fg.ERROR),
        ("cleared", fg.WARNING),
    ]
    assert any(r["message"].startswith("state: ") and r["level"] == fg.ERROR for r in logs)  # assist -> fault
    assert any("condition No Exo at 1.25 m/s start (1 of 3) [AB01]" == r["message"] for r in logs)
    tf = [r for _, _, r in iter_records(p, {"/tf"})]
    assert {r["child_frame_id"] for r in tf} == {"thigh_left", "thigh_right"}
    assert abs(len(tf) - 2 * 7.0 * fg.TF_HZ) <= 2  # 1400 samples are 7 s: TF_HZ transforms a second per leg
    left_tf = [fg.stamp_s(r["timestamp"]) for r in tf if r["child_frame_id"] == "thigh_left"]
    assert all(0.9 / fg.TF_HZ < b - a < 1.1 / fg.TF_HZ for a, b in zip(left_tf, left_tf[1:], strict=False))
    scenes = [r for _, _, r in iter_records(p, {"/scene"})]
    assert len(scenes) == 1 and {e["frame_id"] for e in scenes[0]["entities"]} == {"pelvis", "thigh_left", "thigh_right"}


def test_a_thigh_swings_forward_for_a_positive_hip_angle():
    q = fg.thigh_rotation(0.5)
    # rotate the thigh's knee end (0, 0, -L) by the quaternion: x forward must come out positive
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    knee_x = -2 * (x * z + w * y)  # row x of the rotation matrix times (0, 0, -1)
    knee_z = -(1 - 2 * (x * x + y * y))
    assert knee_x > 0 and math.isclose(math.atan2(knee_x, -knee_z), 0.5, abs_tol=1e-5)
    assert fg.thigh_rotation(0.0) == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def test_the_clock_guard_keeps_out_of_order_records_and_moves_only_another_clocks():
    c = FileClock(guard_s=600.0)
    assert c.place("/a", 1_000 * 10**9, 0.0, 5) == 1_000 * 10**9
    assert c.place("/a", 1_300 * 10**9, 0.1, 5) == 1_300 * 10**9  # within the guard of the expected time: kept
    assert c.place("/hr", 900 * 10**9, 0.2, 5) == 900 * 10**9  # before the newest, within the span: kept (out of order)
    moved = c.place("/status", 200_000 * 10**9, 0.3, 5)  # days ahead: another clock
    assert abs(moved - 1_300_200_000_000) < 10**6 and c.off_clock == 1 and c.last.startswith("/status: +")
    assert c.place("/health", None, 10.3, 5) == 1_310_200_000_000  # no time of its own: the recording's time now
    assert FileClock().place("/health", None, 3.0, 5) == 5  # nothing written yet: the recorder's wall clock


def test_exo_recording_info_says_a_file_cut_short_is_cut(tmp_path):
    p = tmp_path / "whole.mcap"
    with Recorder(p, threaded=False, chunk_bytes=4096) as rec:
        _walk(rec, 1_700_000_000.0, samples=600)
    whole = subprocess.run([EXO, "recording", "info", str(p)], capture_output=True, text=True, timeout=60)
    assert whole.returncode == 0 and "complete (closed cleanly)" in whole.stdout and "CUT" not in whole.stdout, whole.stdout
    assert "no messages on" not in whole.stdout
    raw = p.read_bytes()
    for name, size in (("tail", len(raw) - 1), ("half", len(raw) // 2)):
        cut = tmp_path / f"{name}.mcap"
        cut.write_bytes(raw[:size])
        res = subprocess.run([EXO, "recording", "info", str(cut)], capture_output=True, text=True, timeout=60)
        assert res.returncode == 0 and "CUT SHORT" in res.stdout.splitlines()[0], res.stdout + res.stderr


def test_the_shipped_layout_plots_only_channels_and_fields_the_recording_has():
    doc = json.loads((ROOT / "docs" / "foxglove" / "exo-study-layout.json").read_text())
    panels = doc["configById"]

    def leaves(node: object) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])  # type: ignore[index]

    assert sorted(leaves(doc["layout"])) == sorted(panels)
    kinds = {k.split("!")[0] for k in panels}
    assert {"Plot", "StateTransitions", "RosOut", "3D"} <= kinds
    paths = [p["value"] for cfg in panels.values() for p in cfg.get("paths", [])]
    assert len(paths) >= 10
    for path in paths:
        topic, field = path.rsplit(".", 1)
        assert topic in ch.BY_TOPIC and field in ch.BY_TOPIC[topic].fields, path
    assert panels["RosOut!log"]["topicToRender"] == ch.LOG.topic
    assert panels["3D!exo"]["followTf"] == "pelvis"


def test_a_daemon_clock_pair_that_runs_back_keeps_the_samples_in_order_and_a_clock_set_back_is_taken():
    conv = ch.Converter()
    cols = wire.TELEMETRY_COLUMNS
    walls: list[float] = []
    # offsets (wall - daemon clock, s) per batch: jitter, a 2 s catch-up burst of a stalled simulation, then a clock set back 2 min
    offsets = [1000.0, 999.996, 1000.003, 998.0, 998.0, 998.0, 878.0]
    for k, off in enumerate(offsets):
        rows = [[0.035 * k + 0.005 * i, 10.0, 1.1, 1.0] + [0.1] * 14 + [None, 0.3, -0.3] for i in range(7)]
        t_last = rows[-1][0]
        msg = wire.Telemetry(columns=cols, rows=rows, clock_t=t_last, clock_wall=t_last + off)
        walls += [r["t_wall"] for topic, r in conv.convert(msg, 0.0, 0.0) if topic == ch.TELEMETRY_LEFT.topic]
    before_step = walls[: 6 * 7]
    assert all(b > a for a, b in zip(before_step, before_step[1:], strict=False))
    assert walls[0] == 1000.0 and all(abs((b - a) - 0.005) < 1e-6 for a, b in zip(walls[:7], walls[1:7], strict=False))
    assert walls[6 * 7] < walls[6 * 7 - 1] - 100  # the 2 min step back is the wall clock set: taken as it is
