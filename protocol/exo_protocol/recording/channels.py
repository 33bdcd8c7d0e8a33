"""The recording's channels: one MCAP channel per stream, each with a JSON schema.

Messages are JSON (``message_encoding: json``, ``schema encoding: jsonschema``), the form
Foxglove and the ``mcap`` tools read without plugins. Every record carries

* ``t_wall``: s since the Unix epoch, when the thing happened by the sender's wall clock
  (a telemetry sample: the daemon's wall clock read beside its loop clock, so
  ``t_wall = clock_wall - (clock_t - t)``), and
* ``recv_wall`` / ``recv_mono``: the recorder's wall clock and ``CLOCK_MONOTONIC`` (s) when
  the message reached it,

and the daemon's records also ``t``, the daemon's loop clock (s). An MCAP message's
``log_time`` is ``t_wall`` (ns), the sample's own time, so each of a batch's samples is plotted at its
time; the recorder keeps every log time on the file's one clock
(:mod:`~exo_protocol.recording.clock`). External devices (metabolic cart, EMG, heart-rate
strap) are aligned on ``t_wall``.

Besides the exo's own channels, Foxglove's message types (:mod:`~exo_protocol.recording.foxglove`):
``/log`` (``foxglove.Log``: state changes, faults, condition marks, session events),
``/tf`` (``foxglove.FrameTransform``: pelvis -> each thigh at a sample's hip angle, ``TF_HZ``
times a second) and
``/scene`` (``foxglove.SceneUpdate``: the exo drawn on those frames, once per recording).

:class:`Converter` turns wire messages into ``(topic, record)`` pairs; it keeps the little
state it needs to write status changes and fault events as events of their own.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from exo_protocol import wire
from exo_protocol.recording import foxglove as fg
from exo_protocol.schema import to_dict

PROFILE = "exo-pbbo"  # the MCAP header's profile


@dataclass(frozen=True)
class Channel:
    """One MCAP channel: its topic, schema name and JSON schema properties (name -> (type, description))."""

    topic: str
    schema: str
    title: str
    fields: dict[str, tuple[str, str]]
    foxglove: bool = False  # one of Foxglove's own types: its schema is :data:`foxglove.SCHEMAS`'s

    def json_schema(self) -> bytes:
        """The channel's JSON schema (draft 2020-12), units in each property's description."""
        if self.foxglove:
            return json.dumps(fg.SCHEMAS[self.schema], sort_keys=True).encode()
        props: dict[str, Any] = {}
        for name, (kind, doc) in self.fields.items():
            props[name] = {"type": _TYPES[kind], "description": doc}
            if kind == "numbers":
                props[name]["items"] = {"type": "number"}
        return json.dumps(
            {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": self.title, "type": "object", "properties": props},
            sort_keys=True,
        ).encode()


_TYPES: dict[str, Any] = {
    "number": "number",
    "number?": ["number", "null"],
    "integer": "integer",
    "string": "string",
    "boolean": "boolean",
    "boolean?": ["boolean", "null"],
    "numbers": "array",
    "numbers?": ["array", "null"],
    "strings": "array",
    "object": "object",
}

_STAMPS = {
    "t_wall": ("number", "s since the Unix epoch, by the sender's wall clock"),
    "recv_wall": ("number", "s since the Unix epoch, when the recorder received it"),
    "recv_mono": ("number", "s, the recorder's CLOCK_MONOTONIC when it received it"),
}
_DAEMON_T = {"t": ("number", "s, the daemon's loop clock")}

_LEG = {
    "q": ("number", "rad, hip angle (flexion +)"),
    "qd": ("number?", "rad/s, hip velocity (flexion +)"),
    "tau_d": ("number", "Nm, desired interaction torque (flexion +: the profile through control.profile_positive)"),
    "tau_hat": ("number", "Nm, interaction torque estimated by the NDOB (flexion +)"),
    "u": ("number", "Nm, motor torque command (flexion +)"),
    "current": ("number", "A, motor current"),
    "temperature": ("number?", "degC, motor temperature"),
    "tau_true": ("number?", "Nm, true interaction torque (flexion +, simulation only)"),
}

TELEMETRY_LEFT = Channel("/exo/telemetry/left", "exo.LegTelemetry", "One leg's sample", _DAEMON_T | _LEG | _STAMPS)
TELEMETRY_RIGHT = Channel("/exo/telemetry/right", "exo.LegTelemetry", "One leg's sample", _DAEMON_T | _LEG | _STAMPS)
GAIT_STATE = Channel(
    "/exo/telemetry/gait",
    "exo.GaitState",
    "Gait phase, cycle time and speed of one sample",
    _DAEMON_T
    | {
        "phase": ("number?", "%, gait phase of the left leg (0 = heel strike)"),
        "cycle_time": ("number?", "s, cycle time"),
        "speed": ("number?", "m/s, estimated walking speed"),
        "speed_true": ("number?", "m/s, true speed (simulation only)"),
    }
    | _STAMPS,
)
TELEMETRY_BATCH = Channel(
    "/exo/telemetry/batch",
    "exo.TelemetryBatch",
    "One telemetry batch as received: size and the daemon's drops",
    {
        "rows": ("integer", "samples in the batch"),
        "dropped": ("integer", "samples the daemon dropped before this batch (slow network)"),
        "clock_t": ("number?", "s, the daemon clock when sent"),
        "clock_wall": ("number?", "s since the Unix epoch, the daemon's wall clock beside clock_t"),
    }
    | _STAMPS,
)
GAIT_EVENTS = Channel(
    "/exo/gait_events",
    "exo.GaitEvent",
    "A leg's gait event (hip angle crossing its reference downwards)",
    _DAEMON_T
    | {
        "leg": ("string", "left or right"),
        "cycle_time": ("number?", "s, the cycle the event completed"),
        "phase_pct": ("number", "%, gait phase the event marks (0 = heel strike)"),
        "n": ("integer", "cycles the leg has completed"),
    }
    | _STAMPS,
)
STATUS = Channel(
    "/exo/status",
    "exo.Status",
    "The daemon's status",
    _DAEMON_T
    | {
        "state": ("string", "off / assist / fault"),
        "faults": ("strings", "active faults"),
        "mode": ("string", "off / table / trial"),
        "params": ("numbers?", "[a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm], the active profile"),
        "label": ("string", "what the applied profile is"),
        "strides": ("integer", "gait cycles completed (left leg)"),
        "speed": ("number?", "m/s, estimate"),
        "laptop_present": ("boolean", "the laptop's liveliness token is seen"),
    }
    | _STAMPS,
)
FAULTS = Channel(
    "/exo/events",
    "exo.Event",
    "A state change, fault or notable event of the daemon",
    _DAEMON_T
    | {
        "kind": ("string", "state (a change of state), fault (a new fault), cleared (faults gone), event (the daemon's event text)"),
        "state": ("string", "off / assist / fault after it"),
        "text": ("string", "what happened"),
    }
    | _STAMPS,
)
SESSION_STATE = Channel(
    "/session/state",
    "exo.SessionState",
    "The preference session's state",
    {
        "session_id": ("integer", ""),
        "wearer": ("string", ""),
        "speed_mps": ("number", "m/s"),
        "phase": ("string", "starting / trial_A / trial_B / vote / done"),
        "iteration": ("integer", "0-based comparison index"),
        "total": ("integer", "comparisons in the session"),
        "votes_stored": ("integer", ""),
        "option_a": ("numbers?", "params of option A"),
        "option_b": ("numbers?", "params of option B"),
        "validation": ("boolean", "a blind validation pair"),
        "va": ("number?", "validation accuracy, when done"),
        "best": ("numbers?", "the recommendation so far"),
        "message": ("string", ""),
    }
    | _STAMPS,
)
SESSION_EVENTS = Channel(
    "/session/events",
    "exo.SessionEvent",
    "A trial applied, a vote stored, a session done",
    {
        "kind": ("string", "applied / vote / done"),
        "session_id": ("integer", ""),
        "wearer": ("string", ""),
        "speed_mps": ("number", "m/s"),
        "iteration": ("integer", "0-based comparison index"),
        "validation": ("boolean", "a blind validation pair"),
        "option": ("string", "applied: A or B"),
        "params": ("numbers?", "applied: the option's params; done: the recommendation"),
        "choice": ("string", "vote: A, B or none"),
        "va": ("number?", "done: validation accuracy"),
    }
    | _STAMPS,
)
CONDITIONS = Channel(
    "/study/conditions",
    "exo.ConditionMark",
    "Start or end of a study condition (No Exo, Assist Off, Assist On, ...)",
    {
        "condition": ("string", "the condition's name"),
        "edge": ("string", "start or end"),
        "wearer": ("string", ""),
        "speed_mps": ("number?", "m/s, treadmill speed (null: overground)"),
        "label": ("string", ""),
        "planned_s": ("number?", "s, planned duration"),
    }
    | _STAMPS,
)
HEART_RATE = Channel(
    "/hr",
    "exo.HeartRate",
    "One heart-rate strap notification (Heart Rate Measurement 0x2A37)",
    {
        "bpm": ("integer", "beats per minute"),
        "contact": ("boolean?", "skin contact (null: not reported)"),
        "energy_kj": ("number?", "kJ expended since the strap's reset"),
        "rr_s": ("numbers", "s, RR intervals"),
        "sensor": ("string", "the strap's address or name"),
        "raw": ("string", "the characteristic's bytes, hex"),
    }
    | _STAMPS,
)
RECORDER = Channel(
    "/recording/health",
    "exo.RecorderHealth",
    "The recorder's own counts, written every few seconds",
    {
        "messages": ("integer", "messages written so far"),
        "dropped": ("integer", "messages the recorder dropped (its queue was full)"),
        "rejected": ("integer", "messages refused by the wire decoder"),
        "off_clock": ("integer", "records on another clock, written at the recording's time instead of their own"),
        "last_error": ("string", "the last refusal's reason"),
    }
    | _STAMPS,
)

LOG = Channel("/log", fg.LOG, "Faults, state changes, condition marks and session events, for Foxglove's Log panel",
              {"timestamp": ("object", "s since the Unix epoch, as sec + nsec"), "level": ("integer", "2 info, 3 warning, 4 error"),
               "message": ("string", ""), "name": ("string", "who: daemon, study, session"), "file": ("string", ""),
               "line": ("integer", "")}, foxglove=True)  # fmt: skip
TF = Channel("/tf", fg.FRAME_TRANSFORM, "pelvis -> thigh_left / thigh_right at a sample's hip angle, TF_HZ a second",
             {"timestamp": ("object", "s since the Unix epoch, as sec + nsec"), "parent_frame_id": ("string", ""),
              "child_frame_id": ("string", ""), "translation": ("object", "m"), "rotation": ("object", "quaternion")},
             foxglove=True)  # fmt: skip
SCENE = Channel("/scene", fg.SCENE_UPDATE, "The exo drawn on its frames for Foxglove's 3D panel",
                {"deletions": ("object", ""), "entities": ("object", "")}, foxglove=True)  # fmt: skip

#: The on-exo recorder writes each wire message as published, on ``/wire/<type>``; readers
#: expand those into the channels above (:class:`Converter`), with the MCAP log time as
#: ``recv_wall`` and the publish time as ``recv_mono``.
WIRE_PREFIX = "/wire/"
WIRE_TYPES = ("telemetry", "gait_events", "status", "session_state", "session_event", "condition_mark", "heart_rate")

ALL: tuple[Channel, ...] = (
    TELEMETRY_LEFT, TELEMETRY_RIGHT, GAIT_STATE, TELEMETRY_BATCH, GAIT_EVENTS, STATUS, FAULTS,
    SESSION_STATE, SESSION_EVENTS, CONDITIONS, HEART_RATE, RECORDER, LOG, TF, SCENE,
)  # fmt: skip
BY_TOPIC = {c.topic: c for c in ALL}


ORDER_GAP = 0.1  # of the daemon-clock gap: a batch's first sample goes this far after the stream's last, not before it
OFFSET_STEP_S = 60.0  # s: a larger step back of the daemon-to-wall offset is a wall clock set, taken as it is


def log_time_s(rec: dict[str, Any]) -> float | None:
    """s since the Unix epoch a record is logged at: its ``t_wall`` (the exo's channels) or its
    ``timestamp`` (Foxglove's; a scene update: its first entity's); None for a record with
    neither (it is logged at the recording's time now)."""
    t = rec.get("t_wall")
    if isinstance(t, (int, float)):
        return float(t)
    ts = rec.get("timestamp")
    if ts is None and rec.get("entities"):  # a SceneUpdate: its first entity's time
        ts = rec["entities"][0].get("timestamp")
    if isinstance(ts, dict) and "sec" in ts:
        return fg.stamp_s(ts)
    return None


_LOG_LEVEL = {"fault": fg.ERROR, "cleared": fg.WARNING, "state": fg.INFO, "event": fg.INFO}


def log_of(topic: str, rec: dict[str, Any]) -> dict[str, Any] | None:
    """The ``foxglove.Log`` line of an event, condition mark or session event record; None for other records."""
    t = rec.get("t_wall", 0.0)
    if topic == FAULTS.topic:
        level = fg.ERROR if rec["kind"] == "state" and rec.get("state") == "fault" else _LOG_LEVEL.get(rec["kind"], fg.INFO)
        return fg.log(t, level, f"{rec['kind']}: {rec['text']} (state {rec['state']})", "daemon")
    if topic == CONDITIONS.topic:
        speed = f" at {rec['speed_mps']:g} m/s" if rec.get("speed_mps") else ""
        label = f" ({rec['label']})" if rec.get("label") else ""
        who = f" [{rec['wearer']}]" if rec.get("wearer") else ""
        return fg.log(t, fg.INFO, f"condition {rec['condition']}{speed} {rec['edge']}{label}{who}", "study")
    if topic == SESSION_EVENTS.topic:
        what = {"applied": f"option {rec.get('option', '')} applied", "vote": f"vote {rec.get('choice', '')}", "done": "session done"}
        text = what.get(str(rec.get("kind")), str(rec.get("kind")))
        return fg.log(t, fg.INFO, f"session {rec.get('session_id')} comparison {rec.get('iteration', 0) + 1}: {text}", "session")
    return None


def _stamps(t_wall: float, recv_wall: float, recv_mono: float) -> dict[str, float]:
    return {"t_wall": round(t_wall, 6), "recv_wall": round(recv_wall, 6), "recv_mono": round(recv_mono, 6)}


class Converter:
    """Wire messages -> ``(topic, record)``; remembers the last status to write changes as events."""

    def __init__(self) -> None:
        self._state: str | None = None
        self._faults: set[str] = set()
        self._events: set[str] = set()
        self._offset: float | None = None  # s, wall - daemon clock, from the newest telemetry or gait message
        self._scene = False  # the exo's scene written
        self._tf_slot: dict[str, int] = {}  # leg topic -> the 1/TF_HZ slot of its newest transform
        self._last: dict[str, tuple[float, float]] = {}  # stream -> (daemon clock, wall time) of its newest sample, s

    def convert(self, msg: wire.Message, recv_wall: float, recv_mono: float) -> Iterator[tuple[str, dict[str, Any]]]:
        """The records of one message, with their Foxglove companions (a log line for an event, the
        thigh transforms ``TF_HZ`` times a second, the scene once); a message type the recording does not know gives none."""
        for topic, rec in self._convert(msg, recv_wall, recv_mono):
            if topic == TELEMETRY_LEFT.topic or topic == TELEMETRY_RIGHT.topic:
                if not self._scene:
                    self._scene = True
                    yield SCENE.topic, fg.exo_scene(rec["t_wall"])
                yield topic, rec
                slot = math.floor(rec["t_wall"] * fg.TF_HZ)
                if rec["q"] is not None and self._tf_slot.get(topic) != slot:
                    self._tf_slot[topic] = slot
                    yield TF.topic, fg.thigh_transform(rec["t_wall"], "left" if topic == TELEMETRY_LEFT.topic else "right", rec["q"])
                continue
            yield topic, rec
            line = log_of(topic, rec)
            if line is not None:
                yield LOG.topic, line

    def _convert(self, msg: wire.Message, recv_wall: float, recv_mono: float) -> Iterator[tuple[str, dict[str, Any]]]:
        if isinstance(msg, wire.Telemetry):
            yield from self._telemetry(msg, recv_wall, recv_mono)
        elif isinstance(msg, wire.GaitEvents):
            yield from self._gait(msg, recv_wall, recv_mono)
        elif isinstance(msg, wire.Status):
            yield from self._status(msg, recv_wall, recv_mono)
        elif isinstance(msg, wire.SessionState):
            d = {k: to_dict(getattr(msg, k)) for k in SESSION_STATE.fields if hasattr(msg, k)}
            yield SESSION_STATE.topic, d | _stamps(recv_wall, recv_wall, recv_mono)
        elif isinstance(msg, wire.SessionEvent):
            d = {k: to_dict(getattr(msg, k)) for k in SESSION_EVENTS.fields if hasattr(msg, k) and k != "t_wall"}
            yield SESSION_EVENTS.topic, d | _stamps(msg.t_wall or recv_wall, recv_wall, recv_mono)
        elif isinstance(msg, wire.ConditionMark):
            d = {k: to_dict(getattr(msg, k)) for k in CONDITIONS.fields if hasattr(msg, k) and k != "t_wall"}
            yield CONDITIONS.topic, d | _stamps(msg.t_wall, recv_wall, recv_mono)
        elif isinstance(msg, wire.HeartRate):
            d = {k: to_dict(getattr(msg, k)) for k in HEART_RATE.fields if hasattr(msg, k) and k != "t_wall"}
            yield HEART_RATE.topic, d | _stamps(msg.t_wall, recv_wall, recv_mono)

    def _wall_of(self, stream: str, clock_t: float | None, clock_wall: float | None, t_first: float, t_last: float,
                 recv_wall: float) -> float:  # fmt: skip
        """Offset (s) from the daemon's clock to wall time for one message of ``stream``: measured by
        the daemon's own clock pair if sent, else by the receipt of the newest sample.

        Each message's pair is read anew, so consecutive messages' offsets jitter (a simulated
        daemon's clock keeps its pace only roughly; receipt times carry the network's delay).
        Where the new offset would put the message's first sample at or before the stream's
        last one, the sample is put ``ORDER_GAP`` of their daemon-clock gap after it instead, so
        each stream's samples keep their order and the offset catches up within a few messages;
        a step back over ``OFFSET_STEP_S`` (the wall clock set back) is taken as it is."""
        off = clock_wall - clock_t if clock_t is not None and clock_wall is not None else recv_wall - t_last
        last = self._last.get(stream)
        if last is not None:
            last_t, last_wall = last
            behind = last_wall - (t_first + off)
            if t_first > last_t and 0 <= behind < OFFSET_STEP_S:
                off = last_wall + ORDER_GAP * (t_first - last_t) - t_first
        self._last[stream] = (t_last, t_last + off)
        self._offset = off
        return off

    def _telemetry(self, msg: wire.Telemetry, recv_wall: float, recv_mono: float) -> Iterator[tuple[str, dict[str, Any]]]:
        col = {c: i for i, c in enumerate(msg.columns)}
        if "t" not in col or not msg.rows:
            return
        it = col["t"]
        times = [t for r in msg.rows if (t := r[it]) is not None]
        if not times:
            return
        offset = self._wall_of("telemetry", msg.clock_t, msg.clock_wall, float(times[0]), float(times[-1]), recv_wall)
        yield TELEMETRY_BATCH.topic, {"rows": len(msg.rows), "dropped": msg.dropped, "clock_t": msg.clock_t,
                                      "clock_wall": msg.clock_wall} | _stamps(recv_wall, recv_wall, recv_mono)  # fmt: skip

        def get(r: list[float | None], name: str) -> float | None:
            i = col.get(name)
            return None if i is None else r[i]

        for r in msg.rows:
            t = r[it]
            if t is None:
                continue
            st = _stamps(t + offset, recv_wall, recv_mono)
            for side, ch in (("l", TELEMETRY_LEFT), ("r", TELEMETRY_RIGHT)):
                yield (
                    ch.topic,
                    {
                        "t": t,
                        "q": get(r, f"q_{side}"),
                        "qd": get(r, f"qd_{side}"),
                        "tau_d": get(r, f"tau_d_{side}"),
                        "tau_hat": get(r, f"tau_hat_{side}"),
                        "u": get(r, f"u_{side}"),
                        "current": get(r, f"i_{side}"),
                        "temperature": get(r, f"temp_{side}"),
                        "tau_true": get(r, f"tau_true_{side}"),
                    }
                    | st,
                )
            yield GAIT_STATE.topic, {"t": t, "phase": get(r, "phase"), "cycle_time": get(r, "cycle_time"),
                                     "speed": get(r, "speed"), "speed_true": get(r, "speed_true")} | st  # fmt: skip

    def _gait(self, msg: wire.GaitEvents, recv_wall: float, recv_mono: float) -> Iterator[tuple[str, dict[str, Any]]]:
        if not msg.events:
            return
        offset = self._wall_of("gait", msg.clock_t, msg.clock_wall, msg.events[0].t, msg.events[-1].t, recv_wall)
        for e in msg.events:
            yield GAIT_EVENTS.topic, {"t": e.t, "leg": e.leg, "cycle_time": e.cycle_time, "phase_pct": e.phase_pct,
                                      "n": e.n} | _stamps(e.t + offset, recv_wall, recv_mono)  # fmt: skip

    def _status(self, msg: wire.Status, recv_wall: float, recv_mono: float) -> Iterator[tuple[str, dict[str, Any]]]:
        st = _stamps(recv_wall if self._offset is None else msg.t + self._offset, recv_wall, recv_mono)
        d = {k: to_dict(getattr(msg, k)) for k in STATUS.fields if hasattr(msg, k)}
        yield STATUS.topic, d | st
        if msg.state != self._state:
            yield FAULTS.topic, {"t": msg.t, "kind": "state", "state": msg.state, "text": f"{self._state or 'start'} -> {msg.state}"} | st
            self._state = msg.state
        faults = set(msg.faults)
        for f in sorted(faults - self._faults):
            yield FAULTS.topic, {"t": msg.t, "kind": "fault", "state": msg.state, "text": f} | st
        if self._faults and not faults:
            yield FAULTS.topic, {"t": msg.t, "kind": "cleared", "state": msg.state, "text": "; ".join(sorted(self._faults))} | st
        self._faults = faults
        for e in msg.events:
            if e not in self._events:
                yield FAULTS.topic, {"t": msg.t, "kind": "event", "state": msg.state, "text": e} | st
        self._events = set(msg.events)
