"""A status anyone can publish: its texts reach no reader's terminal, page or log as control
characters, escape sequences or bidi overrides. Taken as shown text at the wire type
(:func:`exo_protocol.schema.shown_text`), so the panel, ``exo status`` (plain, ``--json``,
``--all``) and every other decoder read the same clean text; published on real Zenoh loopback."""

from __future__ import annotations

import json
import subprocess
import threading

import pytest

from exo_panel.panel import Panel, PanelSettings
from exo_protocol import wire
from exo_protocol.schema import UNSHOWN, shown_text
from exo_protocol.zenoh_session import close_session, open_zenoh
from tests.helpers import EXO, free_port, wait_for

HOSTILE = [
    "\x1b[2J\x1b[31mclear and red",  # ANSI escapes: clear the screen, colour
    "\x1b]0;owned\x07",  # a terminal title (OSC ... BEL)
    "\x9b31m C1 CSI",  # the one-character CSI
    "line\roverwritten",  # a carriage return overwrites what was printed
    "admin\u202etxt.exe",  # right-to-left override: reads as "adminexe.txt"
    "\u2066isolate\u2069 and zero\u200bwidth",
    "nul\x00 del\x7f sep\u2028 private\ue000",
]
TEXTS = {"label": HOSTILE[0], "faults": HOSTILE[1:4], "events": HOSTILE[4:], "warnings": ["two\nlines\tand a tab"],
         "wearer": "Eve\u202e", "lease_holder": "laptop\x1b[8m", "lease_wearer": "w\x07", "trial_id": "t\x1b"}  # fmt: skip


def hostile_status(device_id: str = "exo1") -> bytes:
    """A status as a forger would send it: JSON with every text field hostile."""
    body = {"v": wire.PROTOCOL_VERSION, "type": "status", "device_id": device_id, "state": "fault", "mode": "off", "params": None,
            "strides": 3, "speed": 1.0, "t": 5.0, "laptop_present": True} | TEXTS  # fmt: skip
    body["faults"] = list(body["faults"])
    return json.dumps(body).encode()


def texts(st: wire.Status) -> list[str]:
    return [st.label, *st.faults, *st.events, *st.warnings, st.wearer, st.lease_holder, st.lease_wearer, st.trial_id]


def test_shown_text_keeps_what_people_read_and_marks_the_rest():
    for ok in ("motor left silent for 12 ms", "김민준", "Ana Müller", "Ольга", "山田 花子", "🙂 ok", ""):
        assert shown_text(ok) == ok
    for bad in HOSTILE:
        out = shown_text(bad)
        assert out.isprintable() and len(out) == len(bad) and UNSHOWN in out
    assert shown_text("a\tb\nc") == "a b c"
    assert shown_text("admin\u202etxt.exe") == "admin?txt.exe"


def test_a_decoded_status_is_clean_and_a_bad_device_id_is_refused():
    st = wire.decode_as(hostile_status(), wire.Status)
    assert all(t.isprintable() for t in texts(st)), texts(st)
    assert st.label == "?[2J?[31mclear and red" and st.wearer == "Eve?"
    for dev in ("exo1\x1b[31m", "*", "a/b", "", "é x"):
        with pytest.raises(wire.ProtocolError, match="device_id: a device id is"):
            wire.decode(hostile_status(dev), wire.Status)
    # what a reader encodes again is what it decoded: clean
    again = wire.decode_as(wire.encode(st), wire.Status)
    assert texts(again) == texts(st)


class Forger:
    """A peer on loopback publishing ``payload`` on exo1's status key five times a second."""

    def __init__(self, endpoint: str, payload: bytes) -> None:
        self.z = open_zenoh("peer", [endpoint], [], False)
        self.pub = self.z.declare_publisher(wire.keys("exo1").status)
        self.token = self.z.liveliness().declare_token(wire.keys("exo1").alive)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(payload,), daemon=True)
        self.thread.start()

    def _run(self, payload: bytes) -> None:
        while not self.stop.wait(0.2):
            self.pub.put(payload)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        close_session(self.z, [self.token, self.pub])


@pytest.mark.slow
def test_every_reader_of_a_hostile_status_on_zenoh_reads_clean_text(endpoint):
    forger = Forger(endpoint, hostile_status())
    try:
        s = PanelSettings(connect=(endpoint,), port=free_port(), observer_port=None, update_hz=5)
        with Panel(s) as panel:
            wait_for(lambda: panel.data.status is not None, what="the forged status in the panel")
            with panel.data.lock:
                st = panel.data.status
            assert st is not None and st.label.startswith("?[2J") and all(t.isprintable() for t in texts(st)), texts(st)
        for extra in ([], ["--json"], ["--all", "--listen", "1.5"]):
            res = subprocess.run([EXO, "status", "--connect", endpoint, "--timeout", "20", *extra], capture_output=True, text=True,
                                 timeout=90)  # fmt: skip
            assert res.returncode == 0, res.stdout + res.stderr
            assert res.stdout.strip() and all(line.isprintable() for line in res.stdout.splitlines()), res.stdout
            assert "\x1b" not in res.stderr and "\u202e" not in res.stderr and "Traceback" not in res.stderr
            if extra == ["--json"]:
                d = json.loads(res.stdout.splitlines()[0])
                assert d["label"] == "?[2J?[31mclear and red" and d["faults"][0]["fault"] == "?]0;owned?"
            elif not extra:
                assert "?[2J?[31mclear and red" in res.stdout and "line?overwritten" in res.stdout
    finally:
        forger.close()


def _hostile_answer(endpoint: str, keys: list[str], body: dict) -> tuple:
    """A peer answering ``keys`` with ``body`` (JSON) and present as exo1, as a forger in peer mode can."""
    z = open_zenoh("peer", [endpoint], [], False, 3000)
    raw = json.dumps({"v": wire.PROTOCOL_VERSION} | body).encode()
    qs = [z.declare_queryable(k, lambda q, raw=raw: q.reply(q.key_expr, raw)) for k in keys]
    return z, [*qs, z.liveliness().declare_token(wire.keys("exo1").alive)]  # as if the exo were there


@pytest.mark.parametrize(
    ("argv", "keys"),
    [
        (["assist", "on"], ["exo/exo1/cmd/**"]),
        (["session", "resume"], ["exo/exo1/session/control"]),
    ],
)
def test_a_hostile_answer_to_a_command_reaches_the_terminal_as_clean_text(endpoint, argv, keys):
    """Any peer may answer a query in peer mode: its refusal's text is shown text at the wire
    type, so the clinician's terminal gets no escape sequence from it."""
    z, qs = _hostile_answer(endpoint, keys, {"type": "reply", "ok": False, "code": "in_fault", "error": HOSTILE[0] + " " + HOSTILE[4]})
    try:
        res = subprocess.run([EXO, *argv, "--connect", endpoint], capture_output=True, text=True, timeout=90)
    finally:
        close_session(z, qs)
    out = res.stdout + res.stderr
    assert res.returncode != 0 and "?[2J?[31mclear and red" in out, out
    assert "\x1b" not in out and "\u202e" not in out and "Traceback" not in out, out
