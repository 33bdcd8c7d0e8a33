"""What the panel says at a glance, judged without a browser: banners, staleness, why a button is off."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from exo_panel import render
from exo_panel.data import COL, PanelData, Presence, Snapshot
from exo_panel.scene import arrow_points, hip_wxyz
from exo_panel.situation import STATUS_STALE_S, fmt_age, fmt_clock, judge
from exo_panel.view import View
from exo_protocol import wire
from tests.panel.scripted import base_session, base_status

NOW = 1000.0


def snap(status=None, session=None, exo=True, service=True, status_age=0.1, session_age=0.5, **kw) -> Snapshot:
    st = base_status() if status is None else status
    return Snapshot(
        now=NOW,
        batches=(),
        telemetry_at=NOW - 0.05,
        telemetry_version=1,
        status=st or None,
        status_at=NOW - status_age if st else None,
        table=wire.Table(rows=[], wearer=""),
        table_at=NOW - 1,
        session=session,
        session_at=NOW - session_age if session is not None else None,
        exo=Presence(exo, NOW - 30),
        service=Presence(service, NOW - 8),
        **kw,
    )


def test_a_healthy_exo_assisting_is_one_green_banner_and_every_exo_action_is_judged():
    sit = judge(snap())
    assert sit.kinds == ("assist",) and sit.online and not sit.telemetry_stale
    assert sit.title == "exo1 · ASSISTING"
    assert sit.why_not["assist"] == "already assisting" and sit.why_not["off"] is None
    assert sit.why_not["reset"] == "no fault to reset"
    assert sit.why_not["vote"] == "no session running"
    off = judge(snap(base_status(state="off")))
    assert off.kinds == ("off",) and off.why_not["assist"] is None and off.why_not["off"] == "no torque already"


def test_offline_never_heard_presence_gone_or_status_stale():
    never = judge(snap(status=False, exo=False))
    assert never.kinds == ("offline",) and "No word yet" in never.banners[0].lines[0]
    gone = judge(snap(exo=False, status_age=12.0))
    assert gone.kinds == ("offline",) and "went away 30 s ago" in gone.banners[0].lines[0]
    assert "12 s old" in gone.banners[0].lines[1]
    hung = judge(snap(status_age=STATUS_STALE_S + 0.5))
    assert hung.kinds == ("offline",) and "No status for 2.5 s" in hung.banners[0].lines[0]
    for sit in (never, gone, hung):
        assert sit.telemetry_stale
        for a in ("assist", "off", "reset", "profile", "wearer", "table"):
            assert sit.why_not[a] and sit.why_not[a].startswith("the exo is offline"), (a, sit.why_not[a])


def test_a_fault_lists_every_reason_and_an_estop_has_its_own_banner():
    faults = ["motor left silent for 12 ms", "joint right beyond 1.6 rad", "over-temperature 81 degC"]
    sit = judge(snap(base_status(state="fault", faults=faults)))
    assert sit.kinds == ("fault",)
    assert list(sit.banners[0].lines[:3]) == faults
    assert sit.why_not["reset"] is None and sit.why_not["assist"] == "in fault: reset it first"
    assert sit.why_not["profile"] == "in fault: reset it first" and sit.why_not["profile_off"] is None  # no torque: always
    es = judge(snap(base_status(state="fault", faults=["motor left silent", "e-stop: panel e-stop button (from panel)"])))
    assert es.kinds == ("estop",)
    assert es.banners[0].lines[:2] == ("e-stop: panel e-stop button (from panel)", "motor left silent")


def test_session_service_gone_and_laptop_lost():
    s = base_session()
    gone = judge(snap(session=s, service=False, session_age=9.0))
    assert "service_gone" in gone.kinds and gone.session_stale
    assert "No session service for 8.0 s" in gone.banners[gone.kinds.index("service_gone")].lines[0]
    assert all(gone.why_not[a] == "the session service is gone" for a in ("try", "vote", "pause", "resume"))
    lost = judge(snap(base_status(laptop_present=False, events=["t=95.00s laptop lost during a trial: fell back to table"]), session=s))
    assert lost.kinds[0] == "laptop_lost" and "fell back to table" in lost.banners[0].lines[1]
    # After the session, a lost laptop is only news while the daemon's last word says so (recently).
    old = base_status(laptop_present=False, t=1000.0, events=["t=95.00s laptop lost during a trial: fell back to table"])
    assert "laptop_lost" not in judge(snap(old)).kinds
    assert "laptop_lost" not in judge(snap(base_status(laptop_present=False))).kinds


def test_votes_need_both_options_walked_and_the_phase_decides_the_rest():
    walk_b = judge(snap(session=base_session(phase="trial_B", walked=["A"])))
    assert walk_b.why_not["vote"] == "walk option B first (the daemon has confirmed A)"
    assert walk_b.why_not["try"] is None and walk_b.why_not["pause"] is None
    assert walk_b.why_not["resume"] == "the session is not paused"
    none = judge(snap(session=base_session(phase="trial_A", walked=[])))
    assert none.why_not["vote"] == "walk option A and B first (the daemon has confirmed neither)"
    at_vote = judge(snap(session=base_session(phase="vote", walked=["A", "B"])))
    assert at_vote.why_not["vote"] is None and at_vote.why_not["pause"] == "at the vote: vote or try an option again"
    paused = judge(snap(session=base_session(phase="paused", message="speed 0.62 m/s, not 1.00: paused")))
    assert "paused" in paused.kinds and paused.banners[paused.kinds.index("paused")].lines == ("speed 0.62 m/s, not 1.00: paused",)
    assert paused.why_not["resume"] is None and paused.why_not["pause"] == "already paused"
    assert paused.why_not["vote"] == "the session is paused: resume first"
    brk = judge(snap(session=base_session(phase="break", break_remaining_s=300.0), session_age=4.6))
    assert brk.break_left_s == 295.4 and brk.banners[brk.kinds.index("break")].title == "BREAK: 4:55 left"
    done = judge(snap(session=base_session(phase="done")))
    assert done.why_not["vote"] == "session 7 is done" and not done.session_active


def test_another_holders_lease_disables_exo_changes_with_its_name():
    st = base_status(lease_holder="laptop-3 (pid 41)", lease_session=12, lease_wearer="Ana")
    sit = judge(snap(st))
    assert "lease" in sit.kinds
    why = "session 12 (laptop-3 (pid 41)) holds the exo: the daemon takes changes only from it"
    assert sit.why_not["profile"] == sit.why_not["wearer"] == sit.why_not["table"] == why
    assert sit.why_not["profile_off"] is None and sit.why_not["off"] is None  # torque off is never refused
    protocol = judge(snap(base_status(lease_holder="protocol on lab-2 (pid 77)", lease_wearer="Ana")))
    assert protocol.banners[protocol.kinds.index("lease")].title == "protocol on lab-2 (pid 77) holds the exo"
    assert protocol.why_not["table"] == "protocol on lab-2 (pid 77) holds the exo: the daemon takes changes only from it"
    own = judge(snap(st, session=base_session(session_id=12)))
    assert "lease" not in own.kinds  # the session this panel shows: no banner, still no changes from here
    assert own.why_not["table"] == why


def test_ages_and_countdowns_read_as_people_read_them():
    assert [fmt_age(x) for x in (None, 0.42, 12.2, 185, 7500)] == ["never", "0.4 s", "12 s", "3 min 05 s", "2 h 05 min"]
    assert [fmt_clock(x) for x in (0, 65.4, 3723, -3)] == ["0:00", "1:05", "1:02:03", "0:00"]


def test_heart_rate_and_protocol_countdown_tiles_appear_when_published_and_grey_with_age():
    s = snap(
        heart=wire.HeartRate(bpm=112, t_wall=0.0),
        heart_at=NOW - 1.0,
        protocol=wire.ProtocolState(
            wearer="x", index=1, total=3, condition="Assist Off", mode="transparent", duration_s=300, remaining_s=200, phase="running"
        ),
        protocol_at=NOW - 2.0,
    )
    sit = judge(s)
    assert sit.protocol_left_s == 198.0 and not sit.heart_stale
    html = render.tiles(s, sit, np.zeros((0, len(COL))))
    assert 'data-tile="heart"' in html and ">112<" in html and "Assist Off · 2 of 3" in html and ">3:18<" in html
    later = replace(s, now=NOW + 10)
    sit2 = judge(later)
    html2 = render.tiles(later, sit2, np.zeros((0, len(COL))))
    assert sit2.heart_stale and "11 s old" in html2
    assert 'data-tile="heart"' not in render.tiles(snap(), judge(snap()), np.zeros((0, len(COL))))


def test_text_from_the_network_is_never_markup():
    evil = '<img src=x onerror="alert(1)">'
    st = base_status(state="fault", faults=[evil], wearer=evil)
    sit = judge(snap(st, session=base_session(wearer=evil, message=evil)))
    out = (
        render.banners(sit)
        + render.session(snap(st, session=base_session(wearer=evil)), sit)
        + render.exo_details(snap(st), sit, np.zeros((0, len(COL))))
    )
    out += render.table(wire.Table(rows=[], wearer=evil), None)
    assert "<img" not in out and "&lt;img src=x onerror=&quot;alert(1)&quot;&gt;" in out


def test_the_scene_turns_each_thigh_by_its_hip_angle_and_sizes_the_arrow_by_torque():
    w, x, y, z = hip_wxyz(0.4)
    # Rotating the thigh (local -z) by a flexion angle moves the knee forward (+x) and up.
    rot_x = 2 * (x * z + w * y) * -1.0  # x of R @ (0, 0, -1)
    rot_z = (1 - 2 * (x * x + y * y)) * -1.0
    assert np.isclose(rot_x, np.sin(0.4)) and np.isclose(rot_z, -np.cos(0.4))
    a = arrow_points(10.0)
    assert a.shape == (1, 2, 3) and np.isclose(a[0, 1, 0] - a[0, 0, 0], 0.2)  # 2 cm per Nm, forward
    b = arrow_points(-5.0)
    assert np.isclose(b[0, 1, 0] - b[0, 0, 0], -0.1) and b[0, 0, 0] < 0  # from the back of the cuff


def test_the_3d_pose_is_sent_at_most_scene_hz_times_a_second_or_at_every_push():
    def due(scene_hz, times):
        view = SimpleNamespace(s=SimpleNamespace(scene_hz=scene_hz), _pose_at=-np.inf)
        return [View._pose_due(view, t) for t in times]  # type: ignore[arg-type]

    times = [0.0, 0.1, 0.5, 0.99, 1.0, 1.05, 2.2]
    assert due(1.0, times) == [True, False, False, False, True, False, True]
    assert due(None, times) == [True] * len(times)


def test_panel_data_keeps_arrival_times_and_presence():
    d = PanelData(10)
    with d.lock:
        d.keep("status", base_status(), 5.0)
        d.exo = Presence(True, 4.0)
        s = d.snapshot(7.0)
    assert s.status_at == 5.0 and s.age(s.status_at) == 2.0 and s.exo.present and s.session is None


def test_the_session_tab_shows_the_stopping_rule_line_and_why_it_stopped():
    going = snap(session=base_session(stopping="likely done in about 11 comparisons, then 5 validation pairs"))
    assert "likely done in about 11 comparisons" in render.session_progress(going, judge(going))
    quiet = snap(session=base_session())
    assert "exo-stopping" not in render.session_progress(quiet, judge(quiet))
    why = "stopped after 9 comparisons: the recommendation has not moved beyond 0.3 Nm for 4 votes"
    why += " and beats the next candidate with p = 0.97"
    done = snap(session=base_session(phase="done", va=0.8, stopping=why, message="optimized profile written"))
    html = render.session(done, judge(done))
    assert why in html and "Session done" in html
