"""The daemon's Zenoh side and the PbBO session service, over real Zenoh sessions on loopback."""

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exo_pbbo.session.runner import SessionRunner
from exo_pbbo.session.service import ServiceSettings, SessionService
from exo_pbbo.session.store import SessionStore
from exo_protocol import wire
from exo_protocol.profile import Profile
from exo_protocol.zenoh_session import make_config
from tests.helpers import EXO, small_config, wait_for


def client(endpoint):
    return zenoh.open(make_config(listen=[], connect=[endpoint]))


def ask(session, key, payload, timeout=5.0):
    for r in session.get(key, payload=payload, timeout=timeout):
        return wire.decode(r.ok.payload.to_bytes())
    raise AssertionError(f"no reply on {key}")


def test_apply_trial_refusals_and_table(daemon, endpoint):
    k = wire.keys(daemon.cfg.device_id)
    with client(endpoint) as z:
        r = ask(z, k.apply, wire.encode(wire.Apply(mode="trial", params=Profile(15, 5, 37, 1, 90, -9))))
        assert not r.ok and r.code is wire.Code.OUT_OF_BOUNDS and "a3=90 % outside [50, 85]" in r.error
        crossing = b'{"v": 2, "type": "apply", "mode": "trial", "params": [30, 5, 20, 1, 65, -9]}'  # no Profile can be made of it
        r = ask(z, k.apply, crossing)
        assert not r.ok and r.code is wire.Code.BAD_REQUEST and r.error.startswith("apply.params.a2: knot times must be strictly")
        assert daemon.dm.profile.mode == "table"  # refused requests changed nothing
        r = ask(z, k.apply, wire.encode(wire.Apply(mode="trial", params=Profile(15, 5, 37, 1, 65, -9), label="A")))
        assert r.ok and daemon.dm.profile.mode == "trial"
        t = ask(z, k.table, wire.encode(wire.TableGet()))
        assert [row.speed_mps for row in t.rows] == [0.6, 1.0, 1.4]
        t = ask(z, k.table, wire.encode(wire.TableSet(speed_mps=1.2, params=Profile(12, 4, 35, 1, 60, -8))))
        assert [row.speed_mps for row in t.rows] == [0.6, 1.0, 1.2, 1.4]
        assert daemon.dm.profile.mode == "trial"  # setting the table does not change the mode
        assert "speed_mps: 1.2" in daemon.node.table_path.read_text()
        r = ask(z, k.table, wire.encode(wire.TableSet(speed_mps=1.2, params=Profile(12, 40, 35, 1, 60, -8))))
        assert isinstance(r, wire.Reply) and not r.ok and r.code is wire.Code.OUT_OF_BOUNDS and "b1=40" in r.error
        r = ask(z, k.table, wire.encode(wire.TableSet(speed_mps=3.0, params=Profile(12, 4, 35, 1, 60, -8))))
        assert not r.ok and r.code is wire.Code.BAD_REQUEST and r.error.startswith("speed_mps: expected a value <= 2.5")
        r = ask(z, k.table, wire.encode(wire.TableSet(delete_speed_mps=0.9)))
        assert not r.ok and r.code is wire.Code.NOT_FOUND


def test_status_and_telemetry_flow(daemon, endpoint):
    k = wire.keys(daemon.cfg.device_id)
    tel, st = [], []
    with client(endpoint) as z:
        subs = [
            z.declare_subscriber(k.telemetry, lambda s: tel.append(wire.decode(s.payload.to_bytes()))),
            z.declare_subscriber(k.status, lambda s: st.append(wire.decode(s.payload.to_bytes()))),
        ]
        wait_for(lambda: len(tel) > 5 and len(st) > 2, what="telemetry and status")
        for s in subs:
            s.undeclare()
    assert tel[-1].columns == wire.TELEMETRY_COLUMNS and tel[-1].rows
    assert st[-1].device_id == daemon.cfg.device_id and st[-1].state in ("assist", "off")


def test_estop_and_reset_over_the_wire(daemon, endpoint):
    k = wire.keys(daemon.cfg.device_id)
    with client(endpoint) as z:
        assert ask(z, k.estop, wire.encode(wire.EStop(reason="test", source="panel"))).ok
        wait_for(lambda: daemon.dm.loop.supervisor.state.value == "fault", what="fault")
        r = ask(z, k.apply, wire.encode(wire.Apply(mode="table")))
        assert not r.ok and r.code is wire.Code.IN_FAULT and "reset first" in r.error
        assert ask(z, k.state, wire.encode(wire.StateRequest(op="reset"))).ok
        wait_for(lambda: daemon.dm.loop.supervisor.state.value == "off", what="off after reset")
        assert ask(z, k.state, wire.encode(wire.StateRequest(op="assist"))).ok


HOSTILE = [
    b"",
    b"\xff\xfe",
    b"[]",
    b'{"v": 3, "type": "apply", "mode": "off"}',  # another protocol version
    b'{"v": 2, "type": "nope"}',
    b'{"v": 2, "type": "apply", "mode": "trial", "params": [1, 2, 3]}',
    b'{"v": 2, "type": "apply", "mode": "trial", "params": [15, NaN, 37, 1, 65, -9]}',
    b'{"v": 2, "type": "apply", "mode": "off", "extra": 1}',
    b'{"v": 2, "type": "estop", "reason": 5}',
    b'{"v": 2, "type": "table_set", "rows": [{"speed_mps": 1.0}]}',
    b'{"v": 2, "type": "vote", "vote_id": "x", "session_id": 1, "iteration": 0, "choice": "A"}',
    b"{" * 100_000,
    b'{"v": 2, "type": "apply", "mode": "off", "label": "' + b"x" * 300_000 + b'"}',
]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.one_of(st.sampled_from(HOSTILE), st.binary(max_size=300)))
def test_hostile_payloads_get_an_error_and_change_nothing(daemon, endpoint, payload):
    k = wire.keys(daemon.cfg.device_id)
    prof = daemon.dm.profile
    before = (prof.mode, prof.trial, prof.table.rows, daemon.dm.loop.supervisor.state)
    with client(endpoint) as z:
        for key in ("apply", "table", "state"):
            r = ask(z, getattr(k, key), payload)
            assert isinstance(r, wire.Reply) and not r.ok and r.error
    assert (prof.mode, prof.trial, prof.table.rows, daemon.dm.loop.supervisor.state) == before


LAPTOP = textwrap.dedent(
    """
    import sys, time, zenoh
    from exo_protocol import wire
    from exo_protocol.zenoh_session import make_config
    z = zenoh.open(make_config(listen=[], connect=[sys.argv[1]], lease_ms=1000))
    k = wire.keys("exo1")
    token = z.liveliness().declare_token(k.laptop_alive)
    time.sleep(0.5)
    for r in z.get(k.apply, payload=wire.encode(wire.Apply(mode="trial", params=[15, 5, 37, 1, 65, -9])), timeout=5):
        print(wire.decode(r.ok.payload.to_bytes()).ok, flush=True)
    time.sleep(60)
    """
)


def test_laptop_vanishing_mid_trial_makes_the_daemon_fall_back(endpoint, tmp_path):
    from tests.helpers import RunningDaemon

    with RunningDaemon(endpoint, tmp_path / "p.yaml", lease_ms=1000) as d:
        proc = subprocess.Popen([sys.executable, "-c", LAPTOP, endpoint], stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline().strip() == "True"
            wait_for(lambda: d.dm.profile.mode == "trial" and d.node.laptop_present, what="trial applied")
            t0 = time.monotonic()
            proc.kill()  # the laptop vanishes without a goodbye: only the lease notices
            wait_for(lambda: d.dm.profile.mode == "table", timeout=30, what="fallback to the table")
            elapsed = time.monotonic() - t0
        finally:
            proc.kill()
            proc.wait()
        assert elapsed < 8.0  # the 1 s lease plus detection, on a loaded machine; zenoh's own lease would be 10 s
        assert any("laptop lost during a trial: fell back to table" in e for e in d.node.events)


def run_session_in_process(endpoint, db, votes=3, val=1, strides=2, wearer_seed=5):
    from exo_pbbo.wearers import SimulatedWearer

    # Every validated profile is written, whatever its VA: this is about the path from the
    # votes to the exo's table, not about how good 3 votes can make a profile.
    with SessionStore(db) as store:
        runner = SessionRunner.create(store, "sim", 1.0, small_config(votes, val), seed=1)
        st = ServiceSettings(connect=[endpoint], strides_per_trial=strides, accept_min_va=0.0)
        with SessionService(runner, st, wearer=SimulatedWearer.random(wearer_seed)) as svc:
            return svc.run(), svc


@pytest.mark.slow
def test_whole_simulated_session_end_to_end(daemon, endpoint, tmp_path):
    result, svc = run_session_in_process(endpoint, tmp_path / "s.db")
    assert result["va"] is not None and len(result["best"]) == 6
    with SessionStore(tmp_path / "s.db") as store:
        assert store.count_votes(result["session_id"]) == 4
        assert store.session(result["session_id"])["status"] == "done"
    assert daemon.dm.profile.mode == "table"
    row = next(r for r in daemon.dm.profile.table.rows if r.speed_mps == 1.0)
    assert list(row.params) == pytest.approx(result["best"])
    assert "speed_mps: 1.0" in daemon.node.table_path.read_text()
    assert svc.timings  # vote -> next trial applied was measured


@pytest.mark.slow
def test_panel_style_votes_with_ids_and_duplicates(daemon, endpoint, tmp_path):
    """Votes arrive over Zenoh (as from the panel); a repeated vote id is acknowledged, not stored twice."""
    import threading

    db = tmp_path / "s.db"
    with SessionStore(db) as store:
        runner = SessionRunner.create(store, "web", 1.0, small_config(2, 1), seed=2)
        st = ServiceSettings(connect=[endpoint], strides_per_trial=1)
        with SessionService(runner, st) as svc:
            th = threading.Thread(target=svc.run, daemon=True)  # completes: all 3 votes arrive
            th.start()
            k = wire.keys("exo1")
            with client(endpoint) as z:
                for idx in range(3):
                    wait_for(lambda i=idx: svc.phase == "vote" and svc.walked(i) == {"A", "B"}, timeout=30, what=f"vote phase {idx}")
                    vote = wire.Vote(vote_id=f"web-{idx}", session_id=runner.session_id, iteration=idx, choice="A")
                    ack = ask(z, k.vote, wire.encode(vote))
                    assert ack.ok and ack.stored and not ack.duplicate
                    again = ask(z, k.vote, wire.encode(vote))
                    assert again.ok and again.duplicate and not again.stored
                    bad = ask(z, k.vote, wire.encode(wire.Vote(vote_id="x", session_id=999, iteration=idx, choice="A")))
                    assert not bad.ok and bad.code is wire.Code.STALE and "session" in bad.error
            th.join(timeout=30)
        assert store.count_votes(runner.session_id) == 3


@pytest.mark.slow
def test_kill_and_resume_loses_and_doubles_nothing(daemon, endpoint, tmp_path):
    db = tmp_path / "s.db"
    cmd = [EXO, "session", "--store", str(db), "run", "--add-wearer", "--wearer", "kim", "--speed", "1.0",
           "--simulated-wearer", "7", "--votes", "5", "--validation", "2", "--strides", "1", "--connect", endpoint, "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def stored():
        if not db.exists():
            return 0
        with sqlite3.connect(db) as c:
            try:
                return c.execute("SELECT COUNT(*) FROM votes").fetchone()[0]
            except sqlite3.OperationalError:
                return 0

    try:
        wait_for(lambda: stored() >= 3, timeout=60, what="3 votes")
        proc.send_signal(signal.SIGKILL)  # no goodbye
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    n = stored()
    with SessionStore(db) as store:
        expected = SessionRunner(store, 1).current()  # what must come next, from the store alone
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "resuming session 1" in res.stdout and f"{n} votes stored" in res.stdout
    with SessionStore(db) as store:
        votes = store.votes(1)
        assert [v.idx for v in votes] == list(range(7))  # none lost, none doubled
        assert votes[n].x_a == expected.a and votes[n].x_b == expected.b  # the same next pair
        assert store.session(1)["status"] == "done"


def test_daemon_process_exits_cleanly_on_sigterm(endpoint):
    proc = subprocess.Popen(
        [EXO, "daemon", "sim", "--listen", endpoint, "--network", "--duration", "0", "--pace", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    try:
        assert "Zenoh device" in proc.stdout.readline()
        with client(endpoint) as z:  # a peer is connected when the signal arrives
            wait_for(lambda: any(True for _ in z.liveliness().get(wire.keys("exo1").alive, timeout=1)), what="daemon alive")
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "shutdown complete" in out
