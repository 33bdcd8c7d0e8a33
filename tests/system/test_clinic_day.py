"""A clinic's day on the simulated exo, every part a process of its own over real Zenoh: two
wearers, their own tables, one session per exo, checked speeds, pauses and breaks, two trials
at one speed, a protocol of conditions; and each ordinary slip refused or handled."""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
import zenoh

from exo_protocol import wire
from exo_protocol.zenoh_session import make_config
from tests.helpers import ExoProc as Proc
from tests.helpers import free_port, wait_for

EXO = str(Path(sys.executable).with_name("exo"))
ROOT = Path(__file__).resolve().parents[2]
QUICK = ["--votes", "2", "--validation", "1", "--strides", "1"]


def exo(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def clinic(tmp_path):
    """A daemon on the simulated treadmill at 1.0 m/s (4x real time), a store, a config folder."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cfg = tmp_path / "config"
    shutil.copytree(ROOT / "config", cfg)
    pbbo = yaml.safe_load((cfg / "pbbo.yaml").read_text())
    pbbo["optimizer"]["n_candidates"] = 300
    pbbo["protocol"] |= {"walking_budget_s": 0}  # no breaks unless a test asks for one
    (cfg / "pbbo.yaml").write_text(yaml.safe_dump(pbbo))
    daemon = Proc(
        "daemon", "sim", "--network", "--listen", endpoint, "--profiles", str(cfg / "profiles.yaml"), "--duration", "0", "--pace", "4"
    )
    wait_for(lambda: any("simulated exo" in ln for ln in daemon.lines), 30, "the daemon")
    store = tmp_path / "sessions.db"
    for name, mass in (("kim", "62"), ("ana", "80")):
        assert exo("wearer", "--store", str(store), "add", name, "--mass", mass).returncode == 0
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
        on = exo("assist", "on", "--connect", endpoint)
        assert on.returncode == 1 and "session 1 of kim" in on.stderr
        assert exo("assist", "off", "--connect", endpoint).returncode == 0  # turning off is never refused
        taker = exo(*session(store, cfg, endpoint, "ana", 1.0, "--simulated-wearer", "1", "--take-over", *QUICK))
        assert taker.returncode == 0, taker.stderr
        assert first.wait(60) == 4 and "no longer holds the exo" in first.text()
    finally:
        first.stop()


@pytest.mark.slow
@pytest.mark.parametrize("speed", ["5.0", "-1", "nan", "0.1"])
def test_a_speed_outside_the_protocol_range_is_refused(clinic, speed):
    endpoint, store, cfg, _ = clinic
    res = exo(*session(store, cfg, endpoint, "kim", 1.0)[:-2], "--connect", endpoint, "--speed", speed)
    assert res.returncode == 2 and "outside the protocol's range" in res.stderr, res.stderr
    assert sessions_of(store, "kim") == []


@pytest.mark.slow
def test_an_unknown_wearer_is_refused_with_the_closest_name(clinic):
    endpoint, store, cfg, _ = clinic
    res = exo(*session(store, cfg, endpoint, "kimm", 1.0))
    assert res.returncode == 2 and "no wearer 'kimm' (did you mean 'kim'?)" in res.stderr


def watch_session(endpoint: str, into: list[wire.SessionState]) -> tuple[zenoh.Session, object]:
    z = zenoh.open(make_config("client", [], [endpoint], False, 1000))
    sub = z.declare_subscriber(
        wire.keys("exo1").session_state, lambda s: into.append(wire.decode_as(s.payload.to_bytes(), wire.SessionState))
    )
    return z, sub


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
def test_pause_and_resume_walk_the_option_again(clinic):
    endpoint, store, cfg, _ = clinic
    states: list[wire.SessionState] = []
    z, sub = watch_session(endpoint, states)
    run = Proc(*session(store, cfg, endpoint, "kim", 1.0))
    try:
        wait_for(lambda: any(s.phase == "trial_A" for s in states), 60, "the first trial")
        control = wire.keys("exo1").session_control
        for r in z.get(control, payload=wire.encode(wire.SessionControl(op="pause", option="off")), timeout=5):
            assert wire.decode_as(r.ok.payload.to_bytes(), wire.Reply).ok
        wait_for(lambda: states[-1].phase == "paused", 20, "paused")
        n = len(states)
        for r in z.get(control, payload=wire.encode(wire.SessionControl(op="resume")), timeout=5):
            assert wire.decode_as(r.ok.payload.to_bytes(), wire.Reply).ok
        wait_for(
            lambda: any(s.phase == "trial_A" and s.strides_walked == 0 for s in states[n:]), 20, "option A walked again from its start"
        )
        # SIGTERM: the session says on the wire that it ended, so a panel lets go of its banners.
        assert run.stop() == 143
        wait_for(lambda: states[-1].phase == "stopped", 10, "the session's end on the wire")
        assert states[-1].message.startswith("stopped: 0 votes stored"), states[-1].message
    finally:
        run.stop()
        sub.undeclare()
        z.close()


def start_daemon(cfg: Path, endpoint: str, speed: float) -> Proc:
    d = Proc("daemon", "sim", "--network", "--listen", endpoint, "--profiles", str(cfg / "profiles.yaml"), "--speed", str(speed),
             "--duration", "0", "--pace", "4")  # fmt: skip
    wait_for(lambda: any("simulated exo" in ln for ln in d.lines), 30, "the daemon")
    return d


@pytest.mark.slow
def test_a_clinic_morning(clinic, tmp_path):
    """Two wearers, three speeds each (the treadmill set for each speed: a daemon per speed, the
    tables kept in its profiles.yaml across restarts), kim twice at 1.0 m/s with a break on
    the way, then a protocol of conditions for ana."""
    endpoint, store, cfg, daemon = clinic
    daemon.stop()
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
        daemon = start_daemon(cfg, endpoint, speed)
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
    daemon = start_daemon(cfg, endpoint, 1.0)
    clinic_daemon = daemon
    kim, ana = sessions_of(store, "kim"), sessions_of(store, "ana")
    assert [round(s[1], 1) for s in kim] == [0.6, 1.0, 1.0, 1.4] and all(s[2] == "done" for s in kim + ana)
    assert [s[3] for s in kim] == [1, 0, 1, 1]  # the second trial at 1.0 m/s is the accepted one, the first kept beside it
    import json

    kim_table, ana_table = daemon_table(endpoint, "kim"), daemon_table(endpoint, "ana")
    assert set(kim_table) == {0.6, 1.0, 1.4} and set(ana_table) == {0.6, 1.0, 1.4}
    assert kim_table[1.0] == pytest.approx(json.loads(kim[2][4])) and kim_table[0.6] == pytest.approx(json.loads(kim[0][4]))
    assert ana_table[1.0] == pytest.approx(json.loads(ana[1][4]))
    default = yaml.safe_load((ROOT / "config" / "profiles.yaml").read_text())["profiles"]
    assert daemon_table(endpoint, "") == {r["speed_mps"]: r["params"] for r in default}  # the default table untouched
    # the clinician prefers kim's first trial at 1.0 m/s after all
    back = exo("wearer", "--store", str(store), "accept", str(kim[1][0]), "--connect", endpoint)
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
