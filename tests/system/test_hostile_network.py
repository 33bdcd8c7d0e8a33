"""Hostile and forged traffic on real Zenoh against the daemon, the session service and the panel,
each a process of its own: every query answered with a reason, no traceback in any log,
nothing changed by a refused message, every process still serving; forged status and a
forged daemon do not move a session; a frozen laptop walks its trial again."""

from __future__ import annotations

import json
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import zenoh

from exo_protocol import wire
from exo_protocol.zenoh_session import make_config
from tests.helpers import ExoProc as Proc
from tests.helpers import free_port, wait_for

EXO = str(Path(sys.executable).with_name("exo"))
ROOT = Path(__file__).resolve().parents[2]
GOOD = [15.0, 5.0, 37.0, 1.0, 65.0, -9.0]
PROFILE = wire.Profile.of(GOOD)


def hostile_payloads(rng: random.Random, n: int) -> list[bytes]:
    types = list(wire._REGISTRY)
    crafted = [
        b"", b"null", b"[]", b"\xff\xfe", b"{", b'{"v": true, "type": "apply", "mode": "off"}', b'{"v": 2.0, "type": "table_get"}',
        b'{"v": 2, "type": "estop", "reason": ' + b"[" * 3000 + b"]" * 3000 + b"}",
        b'{"v": 2, "type": "vote", "vote_id": "x", "session_id": 1' + b"0" * 400 + b', "iteration": 0, "choice": "A"}',
        b'{"v": 2, "type": "apply", "mode": "trial", "params": [15, 5, 37, 1, 65, -90]}',
        b'{"v": 2, "type": "table_set", "speed_mps": 9, "params": [15, 5, 37, 1, 65, -9]}',
        b'{"v": 2, "type": "estop", "reason": "' + b"r" * 5000 + b'"}',
        json.dumps({"v": 2, "type": "status", "device_id": "exo1"}).encode(),
    ]  # fmt: skip
    out = list(crafted)
    while len(out) < n:
        t = rng.choice(types)
        body = {rng.choice(["mode", "params", "op", "rows", "vote_id", "choice", "x", "reason", "trial_id"]): rng.choice(
            [None, 1, -1, 1.5, "A", "x" * rng.randint(0, 500), [1, 2], {"a": 1}, True, 10**30])}  # fmt: skip
        out.append(json.dumps({"v": rng.choice([1, 1, 2]), "type": t} | body).encode())
    return out


def refused(payload: bytes) -> bool:
    """Whether a payload is one every side must refuse (so sending it must change nothing)."""
    try:
        msg = wire.decode(payload)
    except wire.ProtocolError:
        return True
    return isinstance(msg, (wire.Reply, wire.VoteAck, wire.Table, wire.Telemetry, wire.Status, wire.SessionState, wire.TrialProgress))


def profiles(tmp: Path) -> str:
    """A copy of the shipped profile table the daemon may save into."""
    dst = tmp / "profiles.yaml"
    shutil.copyfile(ROOT / "config" / "profiles.yaml", dst)
    return str(dst)


def client(endpoint: str) -> zenoh.Session:
    return zenoh.open(make_config("client", [], [endpoint], False, 1000))


@pytest.fixture
def trio(tmp_path):
    """The daemon (real time, its own Zenoh), a session waiting for the panel's votes, the panel."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    daemon = Proc("daemon", "sim", "--listen", endpoint, "--network", "--profiles", profiles(tmp_path),
                  "--duration", "0", "--pace", "1")  # fmt: skip
    wait_for(lambda: any("simulated exo" in ln for ln in daemon.lines), 30, "the daemon")
    db = tmp_path / "s.db"
    session = Proc("session", "--store", str(db), "run",
        "--add-wearer", "--wearer", "kim", "--votes", "3", "--validation", "1", "--strides", "2",
                   "--connect", endpoint)  # fmt: skip
    wait_for(lambda: any("new session" in ln for ln in session.lines), 30, "the session")
    web = free_port()
    panel = Proc("panel", "--connect", endpoint, "--port", str(web), "--observer-port", "-1")
    wait_for(lambda: any(ln.startswith("panel:") for ln in panel.lines), 30, "the panel")
    yield endpoint, db, web, daemon, session, panel
    for p in (panel, session, daemon):
        p.stop()


@pytest.mark.slow
def test_hostile_stream_to_every_queryable_and_subscriber(trio):
    endpoint, db, web, daemon, session, panel = trio
    k = wire.keys("exo1")
    rng = random.Random(3)
    payloads = hostile_payloads(rng, 150)
    with client(endpoint) as z:
        status: list[wire.Status] = []
        sub = z.declare_subscriber(k.status, lambda s: status.append(wire.decode_as(s.payload.to_bytes(), wire.Status)))
        wait_for(lambda: status and status[-1].mode == "trial", 30, "the session's first trial")
        before = status[-1]
        for key in (k.apply, k.table, k.state, k.estop, k.trial, k.vote, k.session_control):
            for payload in payloads:
                if not refused(payload):
                    continue
                answers = [r for r in z.get(key, payload=payload, timeout=5) if r.ok is not None]
                assert len(answers) == 1, (key, payload[:80])
                reply = wire.decode(answers[0].ok.payload.to_bytes())
                assert isinstance(reply, (wire.Reply, wire.VoteAck)) and not reply.ok and reply.error, (key, payload[:80], reply)
        for key in (k.telemetry, k.status, k.table_state, k.session_state):  # forged publications on every subscribed key
            pub = z.declare_publisher(key)
            for payload in payloads:
                pub.put(payload)
            pub.undeclare()
        time.sleep(1.0)
        after = status[-1]
        assert (after.state, after.mode, after.faults) == (before.state, before.mode, []), after
        sub.undeclare()
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT COUNT(*) FROM votes").fetchone()[0] == 0  # nothing voted
    assert urllib.request.urlopen(f"http://127.0.0.1:{web}", timeout=10).status == 200  # the panel still serves
    for p in (daemon, session, panel):
        assert p.p.poll() is None, p.text()[-2000:]
    assert all("Traceback" not in p.text() for p in (daemon, session, panel)), [p.text()[-3000:] for p in (daemon, session, panel)]


@pytest.mark.slow
def test_a_forged_status_and_a_forged_trial_answer_do_not_walk_a_session(trio):
    endpoint, db, _, daemon, session, _ = trio
    k = wire.keys("exo1")
    with client(endpoint) as z:
        state: list[wire.SessionState] = []
        sub = z.declare_subscriber(k.session_state, lambda s: state.append(wire.decode_as(s.payload.to_bytes(), wire.SessionState)))
        forged = wire.Status(device_id="exo1", state="assist", faults=[], mode="trial", params=PROFILE, label="forged", strides=10**8,
                             speed=1.0, t=1e6, laptop_present=True, trial_id="", trial_strides=10**6)  # fmt: skip

        def lie(q: zenoh.Query) -> None:  # a forger answering for every trial, far ahead
            q.reply(q.key_expr, wire.encode(wire.TrialProgress(trial_id="x", applied=True, strides=10**6, elapsed_s=1e6)))

        liar = z.declare_queryable(k.trial, lie)
        pub = z.declare_publisher(k.status)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            pub.put(wire.encode(forged))
            time.sleep(0.01)
        sub_states = [s for s in state if s.votes_stored == 0]
        assert sub_states and max(s.strides_walked for s in sub_states) <= 3 + 2, "strides came from the forger"
        # believed, the forger's strides would rush the session through every comparison at
        # once; real walking moves it on by at most one comparison in these 3 s
        assert state[-1].iteration <= 1 and state[-1].phase != "done", state[-1]
        liar.undeclare()
        pub.undeclare()
        sub.undeclare()
    assert "not the daemon" in session.text()  # the forged answers were seen and ignored
    assert "Traceback" not in session.text()


def test_two_daemons_answering_as_one_exo_is_refused_at_start(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    daemon = Proc("daemon", "sim", "--listen", endpoint, "--network", "--profiles", profiles(tmp_path), "--duration", "0", "--pace", "1")
    try:
        wait_for(lambda: any("simulated exo" in ln for ln in daemon.lines), 30, "the daemon")
        with client(endpoint) as z:
            k = wire.keys("exo1")
            fake = z.declare_queryable(k.table, lambda q: q.reply(q.key_expr, wire.encode(wire.Table(rows=[]))))
            time.sleep(0.5)
            res = subprocess.run([EXO, "session", "--store", str(tmp_path / "s.db"), "run",
                "--add-wearer", "--wearer", "x", "--simulated-wearer", "1",
                                  "--connect", endpoint], capture_output=True, text=True, timeout=60)  # fmt: skip
            fake.undeclare()
        assert res.returncode == 3 and "answer as this exo" in res.stderr, res.stderr
        assert (
            not (tmp_path / "s.db").exists()
            or sqlite3.connect(tmp_path / "s.db").execute("SELECT COUNT(*) FROM sessions").fetchone()[0] == 0
        )
    finally:
        daemon.stop()


@pytest.mark.slow
def test_a_session_without_a_daemon_fails_fast_and_leaves_no_session(tmp_path):
    t0 = time.monotonic()
    res = subprocess.run([EXO, "session", "--store", str(tmp_path / "s.db"), "run",
        "--add-wearer", "--wearer", "x", "--simulated-wearer", "1",
                          "--connect", f"tcp/127.0.0.1:{free_port()}"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 3 and "no daemon 'exo1' at" in res.stderr and "Traceback" not in res.stderr
    assert time.monotonic() - t0 < 40  # the daemon's 5 s wait, and a start-up on a loaded machine
    assert (
        not (tmp_path / "s.db").exists() or sqlite3.connect(tmp_path / "s.db").execute("SELECT COUNT(*) FROM sessions").fetchone()[0] == 0
    )


@pytest.mark.slow
def test_a_frozen_laptop_walks_its_trial_again_after_the_lease(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    daemon = Proc("daemon", "sim", "--listen", endpoint, "--network", "--profiles", profiles(tmp_path), "--duration", "0", "--pace", "1")
    try:
        wait_for(lambda: any("simulated exo" in ln for ln in daemon.lines), 30, "the daemon")
        session = Proc("session", "--store", str(tmp_path / "s.db"), "run",
            "--add-wearer", "--wearer", "x", "--simulated-wearer", "2", "--votes", "2",
                       "--validation", "1", "--strides", "3", "--connect", endpoint)  # fmt: skip
        modes: list[str] = []
        watcher = zenoh.open(make_config("client", [], [endpoint], False, 1000))
        watcher.declare_subscriber(wire.keys("exo1").status, lambda s: modes.append(wire.decode_as(s.payload.to_bytes(), wire.Status).mode))
        try:
            wait_for(lambda: any("new session" in ln for ln in session.lines), 60, "the session")
            wait_for(lambda: modes[-1:] == ["trial"], 60, "the first trial applied")
            session.p.send_signal(signal.SIGSTOP)
            # past the 3 s lease: the daemon drops the trial
            wait_for(lambda: any("laptop lost during a trial" in ln for ln in daemon.lines), 60, "the daemon to drop the trial")
            session.p.send_signal(signal.SIGCONT)
            wait_for(lambda: session.p.poll() is not None, 180, "the session to finish")
            assert session.p.returncode == 0, session.text()
            assert "walking it again from the start" in session.text()
        finally:
            session.p.send_signal(signal.SIGCONT)  # never leave it stopped
            session.stop()
            watcher.close()
    finally:
        daemon.stop()


@pytest.mark.slow
def test_sigterm_stops_a_session_with_the_resume_hint(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    daemon = Proc("daemon", "sim", "--listen", endpoint, "--network", "--profiles", profiles(tmp_path), "--duration", "0", "--pace", "1")
    try:
        wait_for(lambda: any("simulated exo" in ln for ln in daemon.lines), 30, "the daemon")
        session = Proc("session", "--store", str(tmp_path / "s.db"), "run", "--add-wearer", "--wearer", "x", "--connect", endpoint)
        wait_for(lambda: any("new session" in ln for ln in session.lines), 30, "the session")
        assert session.stop(signal.SIGTERM) == 143
        assert "run the same command again to resume" in session.text() and "Traceback" not in session.text()
    finally:
        daemon.stop()
