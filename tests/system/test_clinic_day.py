"""A clinic's day on the simulated exo, every part a process of its own over real Zenoh: two
wearers, their own tables, one session per exo, checked speeds, pauses and breaks, two trials
at one speed, a protocol of conditions; and each ordinary slip refused or handled."""

from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
import zenoh

from exo_protocol import wire
from exo_protocol.units import duration_words
from exo_protocol.zenoh_session import make_config
from tests.helpers import ExoProc as Proc
from tests.helpers import free_port, wait_for

EXO = str(Path(sys.executable).with_name("exo"))
ROOT = Path(__file__).resolve().parents[2]
QUICK = ["--votes", "2", "--validation", "1", "--strides", "1"]


def exo(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def clinic_files(tmp_path):
    """A config folder (fewer candidates, no breaks unless a test asks) and a store with two wearers."""
    cfg = tmp_path / "config"
    shutil.copytree(ROOT / "config", cfg)
    pbbo = yaml.safe_load((cfg / "pbbo.yaml").read_text())
    pbbo["optimizer"]["n_candidates"] = 300
    pbbo["protocol"] |= {"walking_budget_s": 0}  # no breaks unless a test asks for one
    (cfg / "pbbo.yaml").write_text(yaml.safe_dump(pbbo))
    store = tmp_path / "sessions.db"
    for name, mass in (("kim", "62"), ("ana", "80")):
        assert exo("wearer", "--store", str(store), "add", name, "--mass", mass).returncode == 0
    return store, cfg


@pytest.fixture
def clinic(clinic_files):
    """A daemon on the simulated treadmill at 1.0 m/s (4x real time), a store, a config folder."""
    store, cfg = clinic_files
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    daemon = Proc(
        "daemon", "sim", "--network", "--listen", endpoint, "--profiles", str(cfg / "profiles.yaml"), "--duration", "0", "--pace", "4"
    )
    wait_for(lambda: any("simulated exo" in ln for ln in daemon.lines), 30, "the daemon")
    yield endpoint, store, cfg, daemon
    daemon.stop()


def session(store: Path, cfg: Path, endpoint: str, wearer: str, speed: float, *extra: str) -> list[str]:
    return ["session", "--store", str(store), "run", "--wearer", wearer, "--speed", str(speed), "--pbbo-config", str(cfg / "pbbo.yaml"),
            "--connect", endpoint, *extra]  # fmt: skip


def daemon_table(endpoint: str, wearer: str) -> dict[float, list[float]]:
    with zenoh.open(make_config("client", [], [endpoint], False, 1000)) as z:
        for r in z.get(wire.keys("exo1").table, payload=wire.encode(wire.TableGet(wearer=wearer)), timeout=5):
            t = wire.decode_as(r.ok.payload.to_bytes(), wire.Table)
            return {row.speed_mps: list(row.params) for row in t.rows}
    raise AssertionError("no table")


def sessions_of(store: Path, wearer: str) -> list[tuple]:
    with sqlite3.connect(store) as con:
        return con.execute(
            "SELECT s.id, s.speed_mps, s.status, s.accepted, s.best FROM sessions s JOIN wearers w ON w.id = s.wearer_id"
            " WHERE w.name = ? ORDER BY s.id",
            (wearer,),
        ).fetchall()


@pytest.mark.slow
def test_a_second_session_on_one_exo_is_refused_and_take_over_is_explicit(clinic):
    endpoint, store, cfg, _ = clinic
    first = Proc(*session(store, cfg, endpoint, "kim", 1.0))  # waits for the panel's votes: it keeps the exo
    try:
        wait_for(lambda: any("new session" in ln for ln in first.lines), 30, "the first session")
        second = exo(*session(store, cfg, endpoint, "ana", 1.0, "--simulated-wearer", "1", *QUICK))
        assert second.returncode == 4, second.stderr
        assert "the exo is in session 1 of kim, held by" in second.stderr
        assert sessions_of(store, "ana") == []  # a refused session leaves no row
        sel = exo("wearer", "--store", str(store), "select", "ana", "--connect", endpoint)
        assert sel.returncode == 1 and "session 1 of kim" in sel.stderr
        on = exo("assist", "on", "--connect", endpoint, "--wait", "30")
        assert on.returncode == 1 and "session 1 of kim" in on.stderr
        assert exo("assist", "off", "--connect", endpoint, "--wait", "30").returncode == 0  # turning off is never refused
        taker = exo(*session(store, cfg, endpoint, "ana", 1.0, "--simulated-wearer", "1", "--take-over", *QUICK))
        assert taker.returncode == 0, taker.stderr
        assert first.wait(60) == 4 and "no longer holds the exo" in first.text()
    finally:
        first.stop()


@pytest.mark.slow
def test_a_speed_outside_the_protocol_range_or_an_unknown_wearer_is_refused_before_the_exo_is_asked(clinic_files):
    store, cfg = clinic_files
    nobody = f"tcp/127.0.0.1:{free_port()}"  # refused before any connection: no daemon needed
    for speed in ("5.0", "-1", "nan", "0.1"):
        res = exo(*session(store, cfg, nobody, "kim", 1.0)[:-2], "--connect", nobody, "--speed", speed)
        assert res.returncode == 2 and "outside the protocol's range" in res.stderr, (speed, res.stderr)
    assert sessions_of(store, "kim") == []
    res = exo(*session(store, cfg, nobody, "kimm", 1.0))
    assert res.returncode == 2 and "no wearer 'kimm' (did you mean 'kim'?)" in res.stderr


def watch_session(endpoint: str, into: list[wire.SessionState]) -> tuple[zenoh.Session, object]:
    z = zenoh.open(make_config("client", [], [endpoint], False, 1000))
    sub = z.declare_subscriber(
        wire.keys("exo1").session_state, lambda s: into.append(wire.decode_as(s.payload.to_bytes(), wire.SessionState))
    )
    return z, sub


def watch_status(z: zenoh.Session, into: list[wire.Status]) -> object:
    """A subscriber appending every status of exo1 to ``into`` (undeclare it when done)."""
    return z.declare_subscriber(wire.keys("exo1").status, lambda x: into.append(wire.decode_as(x.payload.to_bytes(), wire.Status)))


def ask_ok(z: zenoh.Session, key: str, msg: wire.Message, kind: type[wire.Message] = wire.Reply, timeout: float = 5) -> None:
    """Send ``msg`` on ``key``: at least one answer must come, and every answer must be ok."""
    replies = z.get(key, payload=wire.encode(msg), timeout=timeout)
    answers = [wire.decode_as(r.ok.payload.to_bytes(), kind) for r in replies if r.ok is not None]
    assert answers and all(a.ok for a in answers), (key, answers)


ESTOP = wire.EStop(reason="strap slipped", source="test")


@pytest.mark.slow
def test_a_session_at_another_speed_than_the_treadmill_pauses_and_says_why(clinic):
    endpoint, store, cfg, _ = clinic
    states: list[wire.SessionState] = []
    z, sub = watch_session(endpoint, states)
    run = Proc(*session(store, cfg, endpoint, "kim", 1.4, "--simulated-wearer", "1", *QUICK))
    try:
        wait_for(lambda: any(s.phase == "paused" for s in states), 60, "the pause")
        paused = next(s for s in states if s.phase == "paused")
        assert "the daemon measures " in paused.message and "at 1.40 m/s" in paused.message, paused.message
    finally:
        run.stop()
        sub.undeclare()
        z.close()


@pytest.mark.slow
def test_pause_and_resume_walk_the_option_again_and_a_rest_before_b_walks_the_comparison_again(clinic):
    endpoint, store, cfg, _ = clinic
    states: list[wire.SessionState] = []
    z, sub = watch_session(endpoint, states)
    run = Proc(*session(store, cfg, endpoint, "kim", 1.0))
    control = wire.keys("exo1").session_control

    def pause_and_resume() -> int:
        for op in ("pause", "resume"):
            ask_ok(z, control, wire.SessionControl(op=op, option="off" if op == "pause" else ""))
            if op == "pause":
                wait_for(lambda: states[-1].phase == "paused", 20, "paused")
                n = len(states)
        return n

    try:
        wait_for(lambda: any(s.phase == "trial_A" for s in states), 60, "the first trial")
        n = pause_and_resume()
        wait_for(
            lambda: any(s.phase == "trial_A" and s.strides_walked == 0 for s in states[n:]), 20, "option A walked again from its start"
        )
        wait_for(lambda: states[-1].phase == "trial_B" and states[-1].walked == ["A"], 60, "option B, A confirmed walked")
        n = pause_and_resume()  # a rest between A and B would split the comparison
        wait_for(lambda: any(s.phase == "trial_A" for s in states[n:]), 20, "the comparison walked again from option A")
        again = next(s for s in states[n:] if s.phase == "trial_A")
        assert again.iteration == 0 and again.walked == [] and "walked again from option A" in again.message, again
        # the clinician turns assistance off from a shell: the session pauses and leaves it off until resumed
        statuses: list[wire.Status] = []
        st = watch_status(z, statuses)
        n = len(states)
        off = exo("assist", "off", "--connect", endpoint, "--wait", "30")
        assert off.returncode == 0, off.stderr
        wait_for(lambda: any(s.phase == "paused" for s in states[n:]), 20, "the session paused by assistance off")
        paused = next(s for s in states[n:] if s.phase == "paused")
        assert "assistance was turned off" in paused.message, paused.message
        m = len(statuses)
        wait_for(lambda: len(statuses) >= m + 5, 20, "five more statuses")  # about a second of them
        assert all(x.state == "off" for x in statuses[m:]), [(x.state, x.mode) for x in statuses[m:]]
        st.undeclare()
        n = len(states)
        ask_ok(z, control, wire.SessionControl(op="resume"))
        wait_for(lambda: any(s.phase == "trial_A" and s.strides_walked == 0 for s in states[n:]), 20, "walked again once resumed")
        # SIGTERM: the session says on the wire that it ended, so a panel lets go of its banners.
        assert run.stop() == 143
        wait_for(lambda: states[-1].phase == "stopped", 10, "the session's end on the wire")
        assert states[-1].message.startswith("stopped: 0 votes stored"), states[-1].message
    finally:
        run.stop()
        sub.undeclare()
        z.close()


@pytest.mark.slow
def test_a_fault_mid_trial_pauses_the_session_a_reset_keeps_it_off_and_a_resume_walks_the_option_again(clinic):
    endpoint, store, cfg, _ = clinic
    states: list[wire.SessionState] = []
    statuses: list[wire.Status] = []
    z, sub = watch_session(endpoint, states)
    keys = wire.keys("exo1")
    st = watch_status(z, statuses)
    run = Proc(*session(store, cfg, endpoint, "kim", 1.0))
    try:
        wait_for(lambda: any(s.phase == "trial_A" for s in states), 60, "the first trial")
        res = exo("session", "resume", "--connect", endpoint)  # nothing to resume: refused, not queued for later
        assert res.returncode == 1 and "nothing is paused: the session is walking option A" in res.stderr, (res.stdout, res.stderr)
        n = len(states)
        ask_ok(z, keys.estop, ESTOP)
        wait_for(lambda: any(s.phase == "paused" for s in states[n:]), 20, "the session paused by the fault")
        paused = next(s for s in states[n:] if s.phase == "paused")
        assert "went into fault" in paused.message and "strap slipped" in paused.message, paused.message
        assert "exo assist reset" in paused.message and "exo session resume" in paused.message, paused.message
        # a resume while in fault is refused, from a shell as from the panel
        res = exo("session", "resume", "--connect", endpoint, "--wait", "30")
        assert res.returncode == 1 and "not resumed" in res.stderr and "strap slipped" in res.stderr, (res.stdout, res.stderr)
        # the reset clears the fault and nothing more: no torque until the session is resumed
        res = exo("assist", "reset", "--connect", endpoint, "--wait", "30")
        assert res.returncode == 0 and "until assistance is asked for" in res.stdout, (res.stdout, res.stderr)
        n, m = len(states), len(statuses)
        wait_for(lambda: len(statuses) >= m + 15, 30, "fifteen more statuses")  # about 3 s of them
        assert all(x.state == "off" for x in statuses[m + 1 :]), [(x.state, x.mode) for x in statuses[m:]]
        assert all(s.phase == "paused" for s in states[n:]), [s.phase for s in states[n:]]
        res = exo("session", "resume", "--connect", endpoint, "--wait", "30")
        assert res.returncode == 0 and "resumed: walking option A" in res.stdout, (res.stdout, res.stderr)
        wait_for(lambda: any(s.phase == "trial_A" and s.strides_walked == 0 for s in states[n:]), 20, "option A walked again")
        m = len(states)
        wait_for(lambda: any(s.strides_walked > 0 for s in states[m:]), 60, "strides counted on it")
        res = exo("session", "pause", "--connect", endpoint, "--wait", "30")
        assert res.returncode == 0 and res.stdout.startswith("paused"), (res.stdout, res.stderr)
    finally:
        run.stop()
        st.undeclare()
        sub.undeclare()
        z.close()


def test_session_resume_and_pause_with_no_session_say_so():
    nobody = f"tcp/127.0.0.1:{free_port()}"
    res = exo("session", "resume", "--connect", nobody)
    assert res.returncode == 3 and "nothing answers" in res.stderr and "Traceback" not in res.stderr, res.stderr
    res = exo("session", "pause", "--assist", "full", "--connect", nobody)
    assert res.returncode == 2 and "argument --assist: invalid choice" in res.stderr, res.stderr


@pytest.mark.slow
def test_a_fault_while_the_session_is_paused_holds_it_paused_until_reset_and_resume(clinic):
    endpoint, store, cfg, _ = clinic
    states: list[wire.SessionState] = []
    z, sub = watch_session(endpoint, states)
    run = Proc(*session(store, cfg, endpoint, "kim", 1.0))
    keys = wire.keys("exo1")

    try:
        wait_for(lambda: any(s.phase == "trial_A" for s in states), 60, "the first trial")
        ask_ok(z, keys.session_control, wire.SessionControl(op="pause", option="table"))
        wait_for(lambda: states[-1].phase == "paused", 20, "paused by the clinician")
        statuses: list[wire.Status] = []
        st = watch_status(z, statuses)
        ask_ok(z, keys.estop, ESTOP)  # while paused: no trial to end
        wait_for(lambda: any(x.state == "fault" for x in statuses), 20, "the exo in fault")
        st.undeclare()
        n = len(states)
        ask_ok(z, keys.session_control, wire.SessionControl(op="resume"))
        wait_for(lambda: any("still in fault, so not resumed" in s.message for s in states[n:]), 20, "the session paused by the fault")
        assert run.p.poll() is None, run.text()[-2000:]
        paused = next(s for s in states[n:] if "in fault" in s.message)
        assert paused.phase == "paused" and "strap slipped" in paused.message and "exo assist reset" in paused.message, paused
        n = len(states)
        res = exo("assist", "reset", "--connect", endpoint, "--wait", "30")
        assert res.returncode == 0, res.stderr
        ask_ok(z, keys.session_control, wire.SessionControl(op="resume"))
        wait_for(lambda: any(s.phase == "trial_A" and s.strides_walked == 0 for s in states[n:]), 20, "option A walked again")
        assert run.p.poll() is None, run.text()[-2000:]
    finally:
        run.stop()
        sub.undeclare()
        z.close()


@pytest.mark.slow
def test_a_daemon_restarted_while_the_session_is_paused_for_a_fault_is_walked_on_once_resumed(clinic):
    endpoint, store, cfg, daemon = clinic
    states: list[wire.SessionState] = []
    z, sub = watch_session(endpoint, states)
    run = Proc(*session(store, cfg, endpoint, "kim", 1.0))
    keys, again = wire.keys("exo1"), None
    try:
        wait_for(lambda: any(s.phase == "trial_A" for s in states), 60, "the first trial")
        ask_ok(z, keys.estop, ESTOP)
        wait_for(lambda: states[-1].phase == "paused" and "went into fault" in states[-1].message, 20, "the session paused by the fault")
        assert daemon.stop() == 0
        n = len(states)
        again = Proc("daemon", "sim", "--network", "--listen", endpoint, "--profiles", str(cfg / "profiles.yaml"), "--duration", "0",
                     "--pace", "4")  # fmt: skip
        wait_for(lambda: any("simulated exo" in ln for ln in again.lines), 30, "the daemon again")
        assert all(s.phase == "paused" for s in states[n:]), [s.phase for s in states[n:]]  # no word to go on yet
        n = len(states)

        def resumed() -> bool:  # the laptop's Zenoh client reconnects to the new daemon on its own time: ask until it answers
            replies = [wire.decode_as(r.ok.payload.to_bytes(), wire.Reply) for r in z.get(keys.session_control,
                       payload=wire.encode(wire.SessionControl(op="resume")), timeout=5) if r.ok is not None]  # fmt: skip
            assert all(r.ok for r in replies), replies
            return bool(replies)

        wait_for(resumed, 30, "the session's answer to the resume")
        wait_for(lambda: any(s.phase == "trial_A" and s.strides_walked == 0 for s in states[n:]), 30, "option A walked again once resumed")
        m = len(states)
        wait_for(lambda: any(s.strides_walked > 0 for s in states[m:]), 60, "strides counted on the restarted daemon")
    finally:
        run.stop()
        if again is not None:
            again.stop()
        sub.undeclare()
        z.close()


@pytest.mark.slow
def test_a_fault_during_the_last_vote_still_ends_the_session_done_with_its_votes_and_profile_stored(clinic):
    endpoint, store, cfg, _ = clinic
    states: list[wire.SessionState] = []
    statuses: list[wire.Status] = []
    z, sub = watch_session(endpoint, states)
    keys = wire.keys("exo1")
    st = watch_status(z, statuses)
    run = Proc(*session(store, cfg, endpoint, "kim", 1.0, "--votes", "1", "--validation", "1", "--strides", "1"))
    try:
        for i in range(2):
            wait_for(lambda i=i: any(s.phase == "vote" and s.iteration == i for s in states), 120, f"comparison {i + 1}'s vote")
            if i == 1:  # the last one: a fault before the wearer answers
                ask_ok(z, keys.estop, ESTOP)
                wait_for(lambda: any(x.state == "fault" for x in statuses), 20, "the exo in fault")
            vote = wire.Vote(vote_id=f"v{i}", session_id=1, iteration=i, choice="A")
            ask_ok(z, keys.vote, vote, wire.VoteAck, timeout=10)
        assert run.wait(60) == 0, run.text()[-2000:]
        assert "session 1 done" in run.text() and "`exo assist reset`, then `exo assist on`" in run.text(), run.text()[-2000:]
        ((sid, _, status, _, best),) = sessions_of(store, "kim")
        assert status == "done" and len(json.loads(best)) == 6, sessions_of(store, "kim")
        with sqlite3.connect(store) as con:
            assert con.execute("SELECT COUNT(*) FROM votes WHERE session_id = ?", (sid,)).fetchone()[0] == 2  # both votes kept
    finally:
        run.stop()
        st.undeclare()
        sub.undeclare()
        z.close()


@pytest.mark.slow
def test_a_fault_during_a_break_holds_the_session_until_reset_and_resume(clinic, tmp_path):
    endpoint, store, cfg, _ = clinic
    with_break = tmp_path / "pbbo-break.yaml"
    d = yaml.safe_load((cfg / "pbbo.yaml").read_text())
    d["protocol"] |= {"walking_budget_s": 1.0, "break_s": 60, "break_resume": "manual"}
    with_break.write_text(yaml.safe_dump(d))
    states: list[wire.SessionState] = []
    statuses: list[wire.Status] = []
    z, sub = watch_session(endpoint, states)
    keys = wire.keys("exo1")
    st = watch_status(z, statuses)
    args = [str(with_break) if a == str(cfg / "pbbo.yaml") else a for a in session(store, cfg, endpoint, "kim", 1.0)]
    run = Proc(*args)

    try:
        wait_for(lambda: any(s.phase == "break" for s in states), 90, "a break")
        ask_ok(z, keys.estop, ESTOP)
        wait_for(lambda: any(x.state == "fault" for x in statuses), 20, "the exo in fault")
        n = len(states)
        ask_ok(z, keys.session_control, wire.SessionControl(op="resume"))  # the break cut short: then a pause for the resume
        wait_for(lambda: any(s.phase == "paused" and "break over" in s.message for s in states[n:]), 20, "the pause after the break")
        assert run.p.poll() is None, run.text()[-2000:]
        n = len(states)
        ask_ok(z, keys.session_control, wire.SessionControl(op="resume"))
        wait_for(lambda: any("still in fault, so not resumed" in s.message for s in states[n:]), 20, "the session paused by the fault")
        n = len(states)
        res = exo("assist", "reset", "--connect", endpoint, "--wait", "30")
        assert res.returncode == 0, res.stderr
        ask_ok(z, keys.session_control, wire.SessionControl(op="resume"))
        wait_for(lambda: any(s.phase.startswith("trial_") for s in states[n:]), 20, "the session going on")
        assert run.p.poll() is None, run.text()[-2000:]
    finally:
        run.stop()
        st.undeclare()
        sub.undeclare()
        z.close()


@pytest.fixture
def started():
    """The daemons a test starts, each stopped when it ends, whatever happened (a failed
    assertion must not leave a simulated exo running for the rest of the suite)."""
    procs: list[Proc] = []
    yield procs
    for p in procs:
        p.stop()


def start_daemon(cfg: Path, endpoint: str, speed: float, started: list[Proc] | None = None) -> Proc:
    d = Proc("daemon", "sim", "--network", "--listen", endpoint, "--profiles", str(cfg / "profiles.yaml"), "--speed", str(speed),
             "--duration", "0", "--pace", "4")  # fmt: skip
    if started is not None:
        started.append(d)
    wait_for(lambda: any("simulated exo" in ln for ln in d.lines), 30, "the daemon")
    return d


@pytest.mark.slow
def test_a_clinic_morning(clinic_files, tmp_path, started):
    """Two wearers, three speeds each (the treadmill set for each speed: a daemon per speed, the
    tables kept in its profiles.yaml across restarts), kim twice at 1.0 m/s with a break on
    the way, then a protocol of conditions for ana."""
    store, cfg = clinic_files
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # Each speed from scratch. Every session is written into the table whatever it validates at
    # (accept_min_va 0: a one-pair validation's vote depends on the torque the wearer felt, which a
    # loaded machine changes), so kim's second at 1.0 m/s replaces the first.
    base = yaml.safe_load((cfg / "pbbo.yaml").read_text())
    base["protocol"] |= {"speed_aware": False, "accept_min_va": 0.0}
    (cfg / "pbbo.yaml").write_text(yaml.safe_dump(base))
    with_break = tmp_path / "pbbo-break.yaml"
    d = yaml.safe_load((cfg / "pbbo.yaml").read_text())
    d["protocol"] |= {"walking_budget_s": 1.0, "break_s": 2, "break_resume": "auto"}
    with_break.write_text(yaml.safe_dump(d))
    states: list[wire.SessionState] = []
    plan = {
        0.6: [("kim", []), ("ana", [])],
        1.0: [("kim", ["--pbbo-config", str(with_break)]), ("ana", []), ("kim", ["--new"])],
        1.4: [("kim", []), ("ana", [])],
    }
    seed = 0
    for speed, runs in plan.items():
        daemon = start_daemon(cfg, endpoint, speed, started)
        z, sub = watch_session(endpoint, states)
        try:
            for wearer, extra in runs:
                seed += 1
                args = session(store, cfg, endpoint, wearer, speed, "--simulated-wearer", str(seed), *QUICK)
                if extra[:1] == ["--pbbo-config"]:
                    args = [str(with_break) if a == str(cfg / "pbbo.yaml") else a for a in args]
                else:
                    args += extra
                res = exo(*args, timeout=300)
                assert res.returncode == 0, (wearer, speed, res.stdout[-1000:], res.stderr[-2000:])
                if extra == ["--new"]:
                    assert "(replacing session 3's, still stored: `exo wearer accept 3` puts it back)" in res.stdout
        finally:
            sub.undeclare()
            z.close()
            if speed != 1.0:
                daemon.stop()
            else:
                keep = daemon
        if speed == 1.0:
            keep.stop()
    assert any(s.phase == "break" and s.break_remaining_s is not None for s in states), "a break was taken"
    daemon = start_daemon(cfg, endpoint, 1.0, started)
    clinic_daemon = daemon
    kim, ana = sessions_of(store, "kim"), sessions_of(store, "ana")
    assert [round(s[1], 1) for s in kim] == [0.6, 1.0, 1.0, 1.4] and all(s[2] == "done" for s in kim + ana)
    assert [s[3] for s in kim] == [1, 0, 1, 1]  # the second trial at 1.0 m/s is the accepted one, the first kept beside it
    kim_table, ana_table = daemon_table(endpoint, "kim"), daemon_table(endpoint, "ana")
    assert set(kim_table) == {0.6, 1.0, 1.4} and set(ana_table) == {0.6, 1.0, 1.4}
    assert kim_table[1.0] == pytest.approx(json.loads(kim[2][4])) and kim_table[0.6] == pytest.approx(json.loads(kim[0][4]))
    assert ana_table[1.0] == pytest.approx(json.loads(ana[1][4]))
    default = yaml.safe_load((ROOT / "config" / "profiles.yaml").read_text())["profiles"]
    assert daemon_table(endpoint, "") == {r["speed_mps"]: r["params"] for r in default}  # the default table untouched
    # the clinician prefers kim's first trial at 1.0 m/s after all
    # (with the clinic's pbbo.yaml, whose accept_min_va 0 is the one its sessions were written under)
    back = exo("wearer", "--store", str(store), "accept", str(kim[1][0]), "--pbbo-config", str(cfg / "pbbo.yaml"),
               "--connect", endpoint)  # fmt: skip
    assert back.returncode == 0, back.stderr
    assert daemon_table(endpoint, "kim")[1.0] == pytest.approx(json.loads(kim[1][4]))
    assert [s[3] for s in sessions_of(store, "kim")] == [1, 1, 0, 1]
    # the conditions for ana, scripted
    protocol = tmp_path / "protocol.yaml"
    protocol.write_text(yaml.safe_dump({"speed_mps": 1.0, "conditions": [
        {"name": "No Exo", "mode": "none", "duration_s": 1.5}, {"name": "Assist Off", "mode": "transparent", "duration_s": 1.5},
        {"name": "Assist On", "mode": "table", "duration_s": 1.5}]}))  # fmt: skip
    marks: list[wire.ConditionMark] = []
    modes: list[str] = []
    with zenoh.open(make_config("client", [], [endpoint], False, 1000)) as z2:
        k = wire.keys("exo1")
        s1 = z2.declare_subscriber(k.condition, lambda s: marks.append(wire.decode_as(s.payload.to_bytes(), wire.ConditionMark)))
        s2 = z2.declare_subscriber(k.status, lambda s: modes.append(wire.decode_as(s.payload.to_bytes(), wire.Status).mode))
        res = exo("protocol", "run", "--wearer", "ana", "--protocol", str(protocol), "--store", str(store), "--connect", endpoint,
                  "--no-prompt", "--every", "1")  # fmt: skip
        s1.undeclare()
        s2.undeclare()
    assert res.returncode == 0, res.stderr
    assert [(m.condition, m.edge) for m in marks] == [(c, e) for c in ("No Exo", "Assist Off", "Assist On") for e in ("start", "end")]
    assert "transparent" in modes and "table" in modes
    with sqlite3.connect(store) as con:
        rows = con.execute("SELECT name, outcome FROM conditions ORDER BY id").fetchall()
    assert rows == [("No Exo", "done"), ("Assist Off", "done"), ("Assist On", "done")]
    assert clinic_daemon.p.poll() is None and "Traceback" not in clinic_daemon.text()
    clinic_daemon.stop()


class Typed:
    """An ``exo`` command on a pseudo-terminal, as a clinician runs it: what it prints is kept,
    what the test types goes to its terminal."""

    def __init__(self, *args: str) -> None:
        import os
        import pty
        import threading

        self.master, slave = pty.openpty()
        self.p = subprocess.Popen([EXO, *args], stdin=slave, stdout=slave, stderr=slave, env=os.environ | {"PYTHONUNBUFFERED": "1"})
        os.close(slave)
        self.out = ""
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        import os

        while True:
            try:
                chunk = os.read(self.master, 4096)
            except OSError:
                return
            if not chunk:
                return
            self.out += chunk.decode(errors="replace")

    def type(self, text: str) -> None:
        import os

        os.write(self.master, text.encode())


@pytest.mark.slow
def test_a_session_validated_below_chance_is_stored_not_written_and_accepting_it_needs_a_confirmation(clinic):
    """At the prompt: keys typed while walking are not the vote; the one validation pair
    answered "no preference" gives VA 0 (said to be 0 or 1), and the profile does not become
    kim's row until `exo wearer accept ID --confirm`, which says what it replaces."""
    endpoint, store, cfg, _ = clinic
    args = session(store, cfg, endpoint, "kim", 1.0, "--prompt", *QUICK)
    args = args[: args.index("--speed")] + args[args.index("--speed") + 2 :]  # no --speed: the default is said
    states: list[wire.SessionState] = []
    z, sub = watch_session(endpoint, states)
    run = Typed(*args)
    try:
        wait_for(lambda: "new session" in run.out, 30, "the session")
        assert "--speed not given: the session is at 1.0 m/s" in run.out
        wait_for(lambda: any(st.phase == "trial_A" for st in states), 60, "option A walked")
        run.type("b\n")  # typed while option A is walked: not a vote
        for n, answer in enumerate(("a", "a", "n"), start=1):
            wait_for(lambda n=n: run.out.count("which felt better?") >= n, 60, f"question {n}")
            run.type(answer + "\n")
        assert run.p.wait(60) == 0, run.out[-2000:]
    finally:
        if run.p.poll() is None:
            run.p.kill()
        sub.undeclare()
        z.close()
    assert "ignored" in run.out, run.out[-2000:]
    assert "1/3 votes, " in run.out and "left" in run.out  # progress with the time left
    assert "VA 0.00 (one validation pair: VA can only be 0 or 1)" in run.out, run.out[-2000:]
    assert "validation accuracy 0.00 is below 0.5 (protocol.accept_min_va): the profile is stored, not written" in run.out
    ((sid, _, status, accepted, best),) = sessions_of(store, "kim")
    assert status == "done" and not accepted
    with sqlite3.connect(store) as con:
        prefs = [r[0] for r in con.execute("SELECT pref FROM votes WHERE session_id = ? ORDER BY idx", (sid,))]
    assert prefs[0] == prefs[1] != prefs[2], prefs  # a, a (not the b typed early), then no preference
    default_row = daemon_table(endpoint, "")[1.0]
    assert daemon_table(endpoint, "kim").get(1.0, default_row) != json.loads(best)
    refused = exo("wearer", "--store", str(store), "accept", str(sid), "--connect", endpoint)
    assert refused.returncode == 1, refused.stderr
    assert f"session {sid} was validated at VA 0.00, below 0.5" in refused.stderr and "it would replace no session's row" in refused.stderr
    ok = exo("wearer", "--store", str(store), "accept", str(sid), "--confirm", "--connect", endpoint)
    assert ok.returncode == 0 and "VA 0.00" in ok.stdout and "it replaces no session's row at 1 m/s" in ok.stdout, ok.stdout + ok.stderr
    assert daemon_table(endpoint, "kim")[1.0] == pytest.approx(json.loads(best))
    again = exo("wearer", "--store", str(store), "accept", str(sid), "--connect", endpoint)
    assert again.returncode == 0 and "already: nothing changed" in again.stdout
    report = exo("session", "--store", str(store), "report", "--out", str(store.parent / "report"))
    assert report.returncode == 0 and "1/1 sessions, done" in report.stderr, report.stderr  # its progress on the way
    assert (store.parent / "report" / "per-speed.png").exists()


@pytest.mark.slow
def test_the_walking_budget_goes_on_from_the_wearers_earlier_session_that_day(clinic, tmp_path):
    endpoint, store, cfg, _ = clinic
    first = exo(*session(store, cfg, endpoint, "kim", 1.0, "--simulated-wearer", "1", *QUICK))
    assert first.returncode == 0, first.stderr
    with sqlite3.connect(store) as con:
        (walked,) = con.execute("SELECT walked_s FROM wearers WHERE name = 'kim'").fetchone()
    assert walked > 0
    # a second session whose budget the first already used up: its break comes before any trial
    tight = tmp_path / "pbbo-tight.yaml"
    d = yaml.safe_load((cfg / "pbbo.yaml").read_text())
    d["protocol"] |= {"walking_budget_s": walked / 2, "break_s": 60, "break_resume": "auto"}
    tight.write_text(yaml.safe_dump(d))
    states: list[wire.SessionState] = []
    z, sub = watch_session(endpoint, states)
    args = [str(tight) if a == str(cfg / "pbbo.yaml") else a for a in session(store, cfg, endpoint, "kim", 1.0, "--new", *QUICK)]
    second = Proc(*args)
    try:
        wait_for(lambda: any(s.phase in ("break", "trial_A") for s in states), 60, "the second session's first step")
        first_step = next(s for s in states if s.phase in ("break", "trial_A"))
        assert first_step.phase == "break" and first_step.walking_s == pytest.approx(walked, abs=0.01), first_step
        assert f"break: {duration_words(walked)} walked; rest 1 min" in first_step.message, first_step.message
    finally:
        second.stop()
        sub.undeclare()
        z.close()


@pytest.mark.slow
def test_the_simulated_days_treadmill_changes_speed_while_the_daemon_runs(clinic):
    """The README's simulated day: `exo daemon sim --network --duration 0` and `exo daemon
    treadmill V` from another shell; the daemon's speed estimate follows."""
    endpoint, _, _, daemon = clinic
    statuses: list[wire.Status] = []
    with zenoh.open(make_config("client", [], [endpoint], False, 1000)) as z:
        sub = z.declare_subscriber(wire.keys("exo1").status, lambda s: statuses.append(wire.decode_as(s.payload.to_bytes(), wire.Status)))
        wait_for(lambda: any(s.speed is not None and abs(s.speed - 1.0) < 0.1 for s in statuses), 60, "walking at 1.0 m/s")
        res = exo("daemon", "treadmill", "1.4", "--connect", endpoint)
        assert res.returncode == 0 and "treadmill at 1.4 m/s (was 1)" in res.stdout, res.stdout + res.stderr
        n = len(statuses)
        wait_for(lambda: any(s.speed is not None and abs(s.speed - 1.4) < 0.1 for s in statuses[n:]), 60, "walking at 1.4 m/s")
        for bad in ("5", "0", "nan"):
            r = exo("daemon", "treadmill", bad, "--connect", endpoint)
            assert r.returncode == 2 and "argument speed: expected a finite number" in r.stderr and "Traceback" not in r.stderr, r.stderr
        raw = {"v": wire.PROTOCOL_VERSION, "type": "treadmill_set", "speed_mps": 99}  # past the command line: the daemon refuses it too
        replies = [
            wire.decode_as(r.ok.payload.to_bytes(), wire.Reply)
            for r in z.get(wire.keys("exo1").treadmill, payload=json.dumps(raw).encode(), timeout=5)
            if r.ok is not None
        ]
        assert replies and all(not r.ok and "speed_mps" in r.error for r in replies), replies
        sub.undeclare()
    assert any("treadmill: 1 -> 1.4 m/s" in ln for ln in daemon.lines)
