"""A grid of snapshots that crosses every input :func:`exo_panel.situation.judge` reads, and the
digest of its verdict on each, pinned in ``judge_pinned.txt`` beside this file.

The grid is the product of how the exo is heard (presence and the status's age), what its
status says, where a session is and whether its service is there; the inputs no rule combines
with those (the table, a study protocol, the heart rate, telemetry's age, the device id) are
drawn for each case from a seeded generator. A change to any banner, reason, age or countdown
changes some digest: ``test_panel_judge.py`` names the cases and shows what they now say.

After an intended change, write the digests again: ``python -m tests.panel.judge_grid``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import random
from collections.abc import Iterator
from pathlib import Path

from exo_panel.data import Presence, Snapshot
from exo_panel.situation import Situation, judge
from exo_protocol import wire
from tests.panel.scripted import base_session, base_status

PINNED = Path(__file__).with_name("judge_pinned.txt")
NOW = 1000.0

# How the exo is heard: its liveliness token, and the status's age (None: a status with no arrival time).
LINKS: dict[str, tuple[Presence, float | None]] = {
    "present, fresh": (Presence(True, NOW - 30), 0.1),
    "present, stale": (Presence(True, NOW - 30), 2.5),
    "present, untimed": (Presence(True, NOW - 30), None),
    "gone 30 s ago": (Presence(False, NOW - 30), 12.0),
    "never seen": (Presence(False, None), 12.0),
}

LOST = "t=95.00s laptop lost during a trial: fell back to table"
STATUSES: dict[str, dict[str, object] | None] = {
    "none": None,
    "assist table": {},
    "assist table, no speed": {"speed": None},
    "assist trial": {"mode": "trial", "label": "pbbo 7: A"},
    "assist trial, no label": {"mode": "trial"},
    "assist transparent": {"mode": "transparent"},
    "assist, profile off": {"mode": "off"},
    "off table": {"state": "off"},
    "off, profile off": {"state": "off", "mode": "off"},
    "fault, no reason": {"state": "fault"},
    "fault, reasons": {"state": "fault", "faults": ["motor left silent for 12 ms", "joint right beyond 1.6 rad"]},
    "fault, e-stop": {"state": "fault", "faults": ["motor left silent", "E-stop: panel e-stop button (from panel)"]},
    "warnings": {"warnings": ["exo.yaml did not load: defaults in use", "profiles.yaml: row 1.4 m/s skipped"]},
    "laptop gone": {"laptop_present": False},
    "laptop gone, recent event": {"laptop_present": False, "events": ["t=90.00s started", LOST]},
    "laptop gone, old event": {"laptop_present": False, "t": 1000.0, "events": [LOST]},
    "laptop gone, untimed event": {"laptop_present": False, "t": 1000.0, "events": ["laptop lost: fell back to off"]},
    "laptop gone, earlier event": {"laptop_present": False, "events": [LOST, "t=97.00s wearer selected"]},
    "laptop back, event": {"events": [LOST]},
    "lease of session 12": {"lease_holder": "laptop-3 (pid 41)", "lease_session": 12, "lease_wearer": "Ana"},
    "lease of session 7": {"lease_holder": "laptop-1 (pid 9)", "lease_session": 7, "lease_wearer": "山田 花子"},
    "lease of a protocol": {"lease_holder": "protocol on lab-2 (pid 77)", "lease_wearer": ""},
    "fault, lease, laptop gone": {
        "state": "fault",
        "faults": ["over-temperature 81 degC"],
        "lease_holder": "laptop-3 (pid 41)",
        "lease_session": 12,
        "laptop_present": False,
        "warnings": ["clock jumped"],
    },
}

# A session's state and its age (None: a state with no arrival time).
SESSIONS: dict[str, tuple[dict[str, object] | None, float | None]] = {
    "none": (None, None),
    "starting": ({"phase": "starting", "walked": []}, 0.5),
    "trial_A, none walked": ({"phase": "trial_A", "walked": []}, 0.5),
    "trial_B, A walked": ({}, 0.5),
    "trial_A, B walked": ({"phase": "trial_A", "walked": ["B"]}, 0.5),
    "vote, both walked": ({"phase": "vote", "walked": ["A", "B"]}, 0.5),
    "vote, A walked": ({"phase": "vote", "walked": ["A"]}, 0.5),
    "paused, message": ({"phase": "paused", "message": "speed 0.62 m/s, not 1.00: paused"}, 3.0),
    "paused": ({"phase": "paused"}, 3.0),
    "break": ({"phase": "break", "break_remaining_s": 300.0}, 4.6),
    "break, no countdown": ({"phase": "break"}, 4.6),
    "break, over": ({"phase": "break", "break_remaining_s": 2.0}, 9.0),
    "break, untimed": ({"phase": "break", "break_remaining_s": 120.0}, None),
    "done": ({"phase": "done", "va": 0.8}, 20.0),
    "stopped": ({"phase": "stopped", "message": "stopped: 3 votes stored"}, 4.0),
    "unknown phase": ({"phase": "validating"}, 0.5),
    "session 12, trial_B": ({"session_id": 12}, 0.5),
}

SERVICES: dict[str, Presence] = {
    "service there": Presence(True, NOW - 8),
    "service gone 8 s": Presence(False, NOW - 8),
    "service never seen": Presence(False, None),
}

TABLE = wire.Table(rows=[wire.TableRow(1.0, [15.0, 6.0, 35.0, 1.0, 65.0, -9.0])], wearer="")


def _protocol(phase: str) -> wire.ProtocolState:
    return wire.ProtocolState(
        wearer="x", index=1, total=3, condition="Assist Off", mode="transparent", duration_s=300, remaining_s=200, phase=phase
    )


# The inputs no rule combines with the others: (name, Snapshot fields).
SIDES: dict[str, list[tuple[str, dict[str, object]]]] = {
    "table": [("table", {"table": TABLE, "table_at": NOW - 1}), ("no table", {})],
    "protocol": [
        ("no protocol", {}),
        ("protocol running", {"protocol": _protocol("running"), "protocol_at": NOW - 2.0}),
        ("protocol running, stale", {"protocol": _protocol("running"), "protocol_at": NOW - 7.0}),
        ("protocol waiting, old", {"protocol": _protocol("waiting"), "protocol_at": NOW - 40.0}),
        ("protocol done", {"protocol": _protocol("done"), "protocol_at": NOW - 1.0}),
        ("protocol done, old", {"protocol": _protocol("done"), "protocol_at": NOW - 40.0}),
    ],
    "restart": [("no restart", {}), ("daemon restarted 1 s ago", {"restarted_at": NOW - 1.0})],
    "heart": [
        ("no heart rate", {}),
        ("heart rate", {"heart": wire.HeartRate(bpm=112, t_wall=0.0), "heart_at": NOW - 1.0}),
        ("heart rate, stale", {"heart": wire.HeartRate(bpm=98, t_wall=0.0), "heart_at": NOW - 6.0}),
    ],
    "telemetry": [("telemetry", {"telemetry_at": NOW - 0.05}), ("telemetry stale", {"telemetry_at": NOW - 1.5}), ("no telemetry", {})],
}
DEVICES = ("exo1", "exo-7")


@dataclasses.dataclass(frozen=True)
class Case:
    label: str
    snap: Snapshot
    device_id: str


def cases() -> Iterator[Case]:
    """Every case of the grid, always in the same order with the same side inputs."""
    rng = random.Random(27)
    for (link, (exo, st_age)), (st_name, st_kw), (ss_name, (ss_kw, ss_age)), (svc_name, service) in itertools.product(
        LINKS.items(), STATUSES.items(), SESSIONS.items(), SERVICES.items()
    ):
        st = None if st_kw is None else base_status(**st_kw)
        ss = None if ss_kw is None else base_session(**ss_kw)
        kw: dict[str, object] = {}
        names = []
        for options in SIDES.values():
            name, fields = rng.choice(options)
            names.append(name)
            kw.update(fields)
        device_id = rng.choice(DEVICES)
        kw.setdefault("telemetry_at", None)
        snap = Snapshot(
            now=NOW,
            batches=(),
            telemetry_version=1,
            status=st,
            status_at=None if st is None or st_age is None else NOW - st_age,
            session=ss,
            session_at=None if ss is None or ss_age is None else NOW - ss_age,
            exo=exo,
            service=service,
            **kw,  # type: ignore[arg-type]
        )
        label = " | ".join([link, f"status {st_name}", f"session {ss_name}", svc_name, *names, device_id])
        yield Case(label, snap, device_id)


def verdict(sit: Situation) -> str:
    """Every field of ``sit`` as canonical JSON."""
    return json.dumps(dataclasses.asdict(sit), sort_keys=True, ensure_ascii=False)


def digest(sit: Situation) -> str:
    return hashlib.sha256(verdict(sit).encode()).hexdigest()[:10]


def digests() -> list[str]:
    return [digest(judge(c.snap, c.device_id)) for c in cases()]


def read_pinned() -> list[str]:
    return [line for line in PINNED.read_text().splitlines() if line and not line.startswith("#")]


def write_pinned() -> None:
    head = "# judge's verdict on each case of tests/panel/judge_grid.py, in order (sha256, first 10 hex digits)\n"
    PINNED.write_text(head + "\n".join(digests()) + "\n")


if __name__ == "__main__":
    write_pinned()
    print(f"{len(read_pinned())} digests written to {PINNED}")
