"""Every rule of :func:`exo_panel.situation.judge`, one snapshot each, with the banner and reasons it must give;
and its verdict pinned over a grid of thousands of snapshots (``judge_grid.py``)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from exo_panel.data import Presence, Snapshot
from exo_panel.situation import ACTIONS, Banner, judge
from exo_protocol import wire
from tests.panel import judge_grid
from tests.panel.scripted import base_session, base_status

NOW = 1000.0
RESET = "Reset fault once it is safe: the exo then stays off until assistance is asked for."
LOST = "t=95.00s laptop lost during a trial: fell back to table"
EXO_ACTIONS = ("assist", "off", "reset", "profile", "profile_off", "wearer", "table")
SESSION_ACTIONS = ("try", "vote", "pause", "resume")
EXO_THERE = Presence(True, NOW - 30)
SERVICE_THERE = Presence(True, NOW - 8)
HEALTHY = base_status()


def _protocol_state(phase: str) -> wire.ProtocolState:
    return wire.ProtocolState(wearer="x", index=1, total=3, condition="c", mode="transparent", duration_s=300, remaining_s=200, phase=phase)


def snap(
    status: wire.Status | None = HEALTHY,
    session: wire.SessionState | None = None,
    exo: Presence = EXO_THERE,
    service: Presence = SERVICE_THERE,
    status_age: float = 0.1,
    session_age: float = 0.5,
    **kw: object,
) -> Snapshot:
    """A snapshot of a healthy exo assisting, or of ``status`` (None: never heard)."""
    fields: dict[str, object] = {"telemetry_at": NOW - 0.05, "table": wire.Table(rows=[], wearer=""), "table_at": NOW - 1}
    fields.update(kw)
    return Snapshot(
        now=NOW,
        batches=(),
        telemetry_version=1,
        status=status,
        status_at=NOW - status_age if status is not None else None,
        session=session,
        session_at=NOW - session_age if session is not None else None,
        exo=exo,
        service=service,
        **fields,  # type: ignore[arg-type]
    )


# --- the banners, one rule each ------------------------------------------------------------------

BANNERS: dict[str, tuple[Snapshot, Banner]] = {
    "assisting with the wearer's table": (
        snap(base_status(wearer="山田 花子")),
        Banner("assist", "ASSISTING", ("with 山田 花子's table at 1.02 m/s",)),
    ),
    "assisting with a named wearer's table, no speed yet": (
        snap(base_status(wearer="Ana", speed=None)),
        Banner("assist", "ASSISTING", ("with Ana's table",)),
    ),
    "assisting with the default table": (
        snap(base_status(wearer="")),
        Banner("assist", "ASSISTING", ("with the default table at 1.02 m/s",)),
    ),
    "assisting with a trial": (
        snap(base_status(mode="trial", label="pbbo 7: A")),
        Banner("assist", "ASSISTING", ("trial profile: pbbo 7: A",)),
    ),
    "assisting with an unlabelled trial": (
        snap(base_status(mode="trial")),
        Banner("assist", "ASSISTING", ("trial profile",)),
    ),
    "assisting transparent": (
        snap(base_status(mode="transparent")),
        Banner("assist", "ASSISTING", ("transparent: zero interaction torque (the exo carries its own weight and friction)",)),
    ),
    "assisting with the profile off": (
        snap(base_status(mode="off")),
        Banner("off", "NO TORQUE: profile off", ("Assistance is on but no profile is applied.",)),
    ),
    "assistance off": (
        snap(base_status(state="off", wearer="山田 花子")),
        Banner("off", "ASSIST OFF: no motor torque", ("Profile when on: with 山田 花子's table at 1.02 m/s",)),
    ),
    "assistance off, profile off": (
        snap(base_status(state="off", mode="off")),
        Banner("off", "ASSIST OFF: no motor torque", ("Profile when on: profile off: no torque",)),
    ),
    "fault with every reason": (
        snap(base_status(state="fault", faults=["motor left silent for 12 ms", "joint right beyond 1.6 rad"])),
        Banner("fault", "FAULT: torque is zero", ("motor left silent for 12 ms", "joint right beyond 1.6 rad", RESET)),
    ),
    "fault without a reason": (
        snap(base_status(state="fault")),
        Banner("fault", "FAULT: torque is zero", ("(the daemon gave no reason)", RESET)),
    ),
    "e-stop first, then the other reasons": (
        snap(base_status(state="fault", faults=["motor left silent", "E-stop: panel e-stop button (from panel)"])),
        Banner("estop", "E-STOP: torque is zero", ("E-stop: panel e-stop button (from panel)", "motor left silent", RESET)),
    ),
    "exo never heard": (
        snap(None, exo=Presence(False, None)),
        Banner("offline", "EXO OFFLINE", ("No word yet from the daemon of 'exo1': is it running, and does --connect reach it?",)),
    ),
    "exo present but no status yet": (
        snap(None),
        Banner("offline", "EXO OFFLINE", ("No word yet from the daemon of 'exo1': is it running, and does --connect reach it?",)),
    ),
    "exo's presence gone": (
        snap(exo=Presence(False, NOW - 30), status_age=12.0),
        Banner(
            "offline",
            "EXO OFFLINE",
            ("The daemon's presence went away 30 s ago.", "What is shown is 12 s old (grey); buttons that need the exo are off."),
        ),
    ),
    "exo's status stale": (
        snap(status_age=2.5),
        Banner(
            "offline",
            "EXO OFFLINE",
            (
                "No status for 2.5 s: the daemon may be stalled or the link congested.",
                "What is shown is 2.5 s old (grey); buttons that need the exo are off.",
            ),
        ),
    ),
    "a warning lists each problem": (
        snap(base_status(warnings=["exo.yaml did not load", "clock jumped"])),
        Banner("warning", "WARNING", ("exo.yaml did not load", "clock jumped")),
    ),
    "session service gone": (
        snap(session=base_session(), service=Presence(False, NOW - 8), session_age=9.0),
        Banner(
            "service_gone",
            "SESSION SERVICE GONE",
            (
                "No session service for 8.0 s: votes, try again and pause are off.",
                "The session shown is 9.0 s old (grey). Every stored vote is kept: `exo session run` resumes at the same pair.",
            ),
        ),
    ),
    "session service never seen: aged by the session": (
        snap(session=base_session(), service=Presence(False, None), session_age=9.0),
        Banner(
            "service_gone",
            "SESSION SERVICE GONE",
            (
                "No session service for 9.0 s: votes, try again and pause are off.",
                "The session shown is 9.0 s old (grey). Every stored vote is kept: `exo session run` resumes at the same pair.",
            ),
        ),
    ),
    "laptop lost during a session": (
        snap(base_status(laptop_present=False), session=base_session()),
        Banner(
            "laptop_lost",
            "LAPTOP LOST",
            ("The exo no longer sees the session's laptop.", "It falls back on its own (network.on_laptop_lost)."),
        ),
    ),
    "laptop lost, the daemon's event": (
        snap(base_status(laptop_present=False, events=["t=90.00s started", LOST])),
        Banner("laptop_lost", "LAPTOP LOST", ("The exo no longer sees the session's laptop.", f"Daemon: {LOST}")),
    ),
    "laptop lost, an event without its time": (
        snap(base_status(laptop_present=False, t=1000.0, events=["laptop lost: fell back to off"])),
        Banner("laptop_lost", "LAPTOP LOST", ("The exo no longer sees the session's laptop.", "Daemon: laptop lost: fell back to off")),
    ),
    "break with its countdown": (
        snap(session=base_session(phase="break", break_remaining_s=300.0), session_age=4.6),
        Banner("break", "BREAK: 4:55 left", ("Rest now; Resume ends the break early.",)),
    ),
    "break over, still the service's word": (
        snap(session=base_session(phase="break", break_remaining_s=2.0), session_age=9.0),
        Banner("break", "BREAK: 0:00 left", ("Rest now; Resume ends the break early.",)),
    ),
    "break without a countdown": (
        snap(session=base_session(phase="break")),
        Banner("break", "BREAK", ("Rest now; Resume ends the break early.",)),
    ),
    "paused, the service's reason": (
        snap(session=base_session(phase="paused", message="speed 0.62 m/s, not 1.00: paused")),
        Banner("paused", "SESSION PAUSED", ("speed 0.62 m/s, not 1.00: paused",)),
    ),
    "paused without a reason": (
        snap(session=base_session(phase="paused")),
        Banner("paused", "SESSION PAUSED", ("Resume walks the same pair again, the option from its start.",)),
    ),
    "another session's lease": (
        snap(base_status(lease_holder="laptop-3 (pid 41)", lease_session=12, lease_wearer="Ana")),
        Banner(
            "lease",
            "Session 12 holds the exo",
            ("laptop-3 (pid 41), for Ana: the daemon refuses profile, wearer and table changes from others.",),
        ),
    ),
    "a protocol's lease for the default table": (
        snap(base_status(lease_holder="protocol on lab-2 (pid 77)")),
        Banner(
            "lease",
            "protocol on lab-2 (pid 77) holds the exo",
            ("protocol on lab-2 (pid 77), for default table: the daemon refuses profile, wearer and table changes from others.",),
        ),
    ),
    "a finished session's own lease": (
        snap(base_status(lease_holder="laptop-1 (pid 9)", lease_session=7), session=base_session(phase="done")),
        Banner(
            "lease",
            "Session 7 holds the exo",
            ("laptop-1 (pid 9), for default table: the daemon refuses profile, wearer and table changes from others.",),
        ),
    ),
}


@pytest.mark.parametrize("name", list(BANNERS))
def test_each_rule_shows_its_banner(name):
    s, want = BANNERS[name]
    sit = judge(s)
    assert want in [replace(b, clears="") for b in sit.banners], (name, sit.banners)
    assert sit.title == f"exo1 · {sit.banners[0].title}"
    assert all(b.clears.startswith(("Clears when", "Ends ")) for b in sit.banners), sit.banners  # each names its end


# --- banners with an end ------------------------------------------------------------------------

STOPPED = base_session(phase="stopped", message="stopped: 3 votes stored; the same `exo session run` command resumes it")
GONE = Presence(False, NOW - 8)


def test_a_stopped_session_ends_its_banners_and_the_laptop_loss_that_came_with_it():
    # The service said "stopped" 5 s ago, then dropped its token; the daemon's loss event came 1 s later.
    lost = base_status(laptop_present=False, t=100.0, events=["t=96.00s laptop lost during a trial: fell back to table"])
    sit = judge(snap(lost, session=STOPPED, service=GONE, session_age=5.0, event_at=NOW - 4.0))
    assert not {"service_gone", "laptop_lost"} & set(sit.kinds) and not sit.session_active, sit.kinds
    assert sit.why_not["vote"] == "session 7 was stopped"
    # A loss long after the session's end is news again.
    later = base_status(laptop_present=False, t=100.0, events=["t=99.00s laptop lost during a trial: fell back to table"])
    assert "laptop_lost" in judge(snap(later, session=STOPPED, service=GONE, session_age=60.0, event_at=NOW - 1.0)).kinds
    # Without the end on the wire, the same loss keeps both banners (the service may come back).
    under_way = judge(snap(lost, session=base_session(), service=GONE, session_age=5.0, event_at=NOW - 4.0))
    assert {"service_gone", "laptop_lost"} <= set(under_way.kinds)


@pytest.mark.parametrize(
    ("why", "kw"),
    [
        ("the daemon restarted since", {"restarted_at": NOW - 1.0}),
        ("session 12 (laptop-3 (pid 41)) holds the exo now", {"status": base_status(lease_holder="laptop-3 (pid 41)", lease_session=12)}),
        ("protocol on lab-2 (pid 77) holds the exo now", {"status": base_status(lease_holder="protocol on lab-2 (pid 77)")}),
        ("a study protocol ran since", {"protocol": _protocol_state("running"), "protocol_at": NOW - 1.0}),
    ],
)
def test_a_session_whose_service_went_without_a_word_is_over_once_something_else_has_the_exo(why, kw):
    sit = judge(snap(session=base_session(), service=GONE, session_age=30.0, **kw))
    assert "service_gone" not in sit.kinds and "laptop_lost" not in sit.kinds and not sit.session_active
    assert sit.session_over == why
    assert sit.why_not["vote"] == f"session 7 is over: its service went away and {why}"
    # Before any of these the service is only gone: its banner stays.
    assert "service_gone" in judge(snap(session=base_session(), service=GONE, session_age=30.0, restarted_at=NOW - 60.0)).kinds


def test_a_finished_protocol_tile_goes_and_a_silent_one_too():
    def left(phase: str, age: float) -> float | None:
        return judge(snap(protocol=_protocol_state(phase), protocol_at=NOW - age)).protocol_left_s

    assert left("done", 10.0) == 200.0 and left("done", 31.0) is None and left("stopped", 31.0) is None
    assert left("running", 30.0) == 200.0 and left("running", 61.0) is None  # grey, then gone: its process is gone
    assert left("waiting", 600.0) == 200.0  # waiting for the clinician: published once


NO_BANNER: dict[str, tuple[Snapshot, str]] = {
    "a lost laptop's event long ago, no session": (snap(base_status(laptop_present=False, t=1000.0, events=[LOST])), "laptop_lost"),
    "the laptop back": (snap(base_status(events=[LOST]), session=base_session()), "laptop_lost"),
    "a lost laptop's event, not the latest": (snap(base_status(laptop_present=False, events=[LOST, "t=97.00s wearer"])), "laptop_lost"),
    "no laptop and no session": (snap(base_status(laptop_present=False)), "laptop_lost"),
    "a lost laptop while offline": (snap(base_status(laptop_present=False), session=base_session(), status_age=2.5), "laptop_lost"),
    "this session's own lease": (snap(base_status(lease_holder="laptop-1 (pid 9)", lease_session=7), session=base_session()), "lease"),
    "a lease while offline": (snap(base_status(lease_holder="laptop-3 (pid 41)", lease_session=12), status_age=2.5), "lease"),
    "a done session's service gone": (snap(session=base_session(phase="done"), service=Presence(False, NOW - 8)), "service_gone"),
    "a break without its service": (snap(session=base_session(phase="break"), service=Presence(False, NOW - 8)), "break"),
    "a pause without its service": (snap(session=base_session(phase="paused"), service=Presence(False, NOW - 8)), "paused"),
    "warnings while offline": (snap(base_status(warnings=["clock jumped"]), status_age=2.5), "warning"),
    "a fault while offline": (snap(base_status(state="fault", faults=["x"]), status_age=2.5), "fault"),
    "the plain state in a fault": (snap(base_status(state="fault", faults=["x"])), "off"),
}


@pytest.mark.parametrize("name", list(NO_BANNER))
def test_what_does_not_show_a_banner(name):
    s, kind = NO_BANNER[name]
    assert kind not in judge(s).kinds


def test_banners_come_most_severe_first():
    st = base_status(
        state="fault",
        faults=["e-stop: button"],
        laptop_present=False,
        warnings=["clock jumped"],
        lease_holder="laptop-3 (pid 41)",
        lease_session=12,
    )
    assert judge(snap(st, session=base_session(phase="break"))).kinds == ("estop", "laptop_lost", "warning", "break", "lease")
    gone = judge(snap(st, session=base_session(phase="paused"), service=Presence(False, NOW - 8), status_age=5.0))
    assert gone.kinds == ("offline", "service_gone")
    calm = judge(snap(base_status(warnings=["w"], lease_holder="p"), session=base_session(phase="paused")))
    assert calm.kinds == ("warning", "paused", "lease", "assist")


# --- why each action cannot act ----------------------------------------------------------------

OFFLINE = "the exo is offline (no status for 2.5 s)"
HELD = "session 12 (laptop-3 (pid 41)) holds the exo: the daemon takes changes only from it"
NOT_PAUSED = "the session is not paused"
WHY: dict[str, tuple[Snapshot, dict[str, str | None]]] = {
    "assisting": (
        snap(),
        {"assist": "already assisting", "off": None, "reset": "no fault to reset", "profile": None, "profile_off": None},
    ),
    "assistance off": (snap(base_status(state="off")), {"assist": None, "off": "no torque already", "reset": "no fault to reset"}),
    "fault": (
        snap(base_status(state="fault")),
        {"assist": "in fault: reset it first", "off": "no torque already", "reset": None, "profile": "in fault: reset it first"},
    ),
    "offline": (snap(status_age=2.5), dict.fromkeys(EXO_ACTIONS, OFFLINE)),
    "never heard": (snap(None, exo=Presence(False, None)), dict.fromkeys(EXO_ACTIONS, "the exo is offline")),
    "another holder": (
        snap(base_status(lease_holder="laptop-3 (pid 41)", lease_session=12)),
        {"profile": HELD, "profile_off": None, "wearer": HELD, "table": HELD, "off": None},
    ),
    "another holder in a fault": (
        snap(base_status(state="fault", lease_holder="laptop-3 (pid 41)", lease_session=12)),
        {"profile": HELD, "reset": None, "assist": "in fault: reset it first"},
    ),
    "no table yet": (snap(table=None, table_at=None), {"table": "waiting for the daemon's table", "wearer": None}),
    "no session": (snap(), dict.fromkeys(SESSION_ACTIONS, "no session running")),
    "a done session": (snap(session=base_session(phase="done")), dict.fromkeys(SESSION_ACTIONS, "session 7 is done")),
    "an unknown phase": (snap(session=base_session(phase="validating")), dict.fromkeys(SESSION_ACTIONS, "session 7 is done")),
    "service gone": (
        snap(session=base_session(), service=Presence(False, NOW - 8)),
        dict.fromkeys(SESSION_ACTIONS, "the session service is gone"),
    ),
    "starting": (
        snap(session=base_session(phase="starting")),
        {
            "try": "the session is starting",
            "vote": "the session is starting",
            "pause": "the session is starting",
            "resume": NOT_PAUSED,
        },
    ),
    "trial A, nothing walked": (
        snap(session=base_session(phase="trial_A", walked=[])),
        {"try": None, "vote": "walk option A and B first (the daemon has confirmed neither)", "pause": None, "resume": NOT_PAUSED},
    ),
    "trial A, B walked": (
        snap(session=base_session(phase="trial_A", walked=["B"])),
        {"vote": "walk option A first (the daemon has confirmed B)"},
    ),
    "at the vote": (
        snap(session=base_session(phase="vote", walked=["B", "A"])),
        {"try": None, "vote": None, "pause": "at the vote: vote or try an option again", "resume": NOT_PAUSED},
    ),
    "at the vote, offline": (
        snap(session=base_session(phase="vote", walked=["A", "B"]), status_age=2.5),
        {"try": OFFLINE, "vote": None, "resume": NOT_PAUSED},
    ),
    "paused": (
        snap(session=base_session(phase="paused")),
        {
            "try": "the session is paused: resume first",
            "vote": "the session is paused: resume first",
            "pause": "already paused",
            "resume": None,
        },
    ),
    "paused, offline": (snap(session=base_session(phase="paused"), status_age=2.5), {"resume": OFFLINE}),
    "on a break": (
        snap(session=base_session(phase="break")),
        {"try": "on a break: resume first", "vote": "on a break: resume first", "pause": "on a break", "resume": None},
    ),
}


@pytest.mark.parametrize("name", list(WHY))
def test_why_each_action_cannot_act(name):
    s, want = WHY[name]
    why = judge(s).why_not
    assert set(why) == set(ACTIONS)
    assert {a: why[a] for a in want} == want


# --- staleness and countdowns ------------------------------------------------------------------


def _protocol(phase: str) -> wire.ProtocolState:
    return wire.ProtocolState(wearer="x", index=1, total=3, condition="c", mode="transparent", duration_s=300, remaining_s=200, phase=phase)


def test_what_greys_and_what_counts_down():
    sit = judge(snap())
    assert not sit.telemetry_stale and sit.telemetry_age == pytest.approx(0.05) and sit.heart_stale
    assert sit.protocol_left_s is None and not sit.protocol_stale and sit.break_left_s is None
    assert judge(snap(telemetry_at=NOW - 1.5)).telemetry_stale
    assert judge(snap(telemetry_at=None)).telemetry_stale
    assert judge(snap(status_age=2.5)).telemetry_stale  # offline: the plots grey whatever arrives
    assert not judge(snap(heart=wire.HeartRate(bpm=100, t_wall=0.0), heart_at=NOW - 4.0)).heart_stale
    assert judge(snap(heart=wire.HeartRate(bpm=100, t_wall=0.0), heart_at=NOW - 6.0)).heart_stale
    running = judge(snap(protocol=_protocol("running"), protocol_at=NOW - 2.0))
    assert running.protocol_left_s == 198.0 and not running.protocol_stale
    stale = judge(snap(protocol=_protocol("running"), protocol_at=NOW - 7.0))
    assert stale.protocol_left_s == 200.0 and stale.protocol_stale  # grey at its last word, no longer counting
    waiting = judge(snap(protocol=_protocol("waiting"), protocol_at=NOW - 40.0))
    assert waiting.protocol_left_s == 200.0 and not waiting.protocol_stale  # published only on change
    brk = judge(snap(session=base_session(phase="break", break_remaining_s=300.0), session_age=4.6))
    assert brk.break_left_s == pytest.approx(295.4) and brk.session_active and not brk.session_stale
    assert judge(snap(session=base_session(phase="break", break_remaining_s=2.0), session_age=9.0)).break_left_s == 0.0
    gone = judge(snap(session=base_session(phase="break", break_remaining_s=300.0), service=Presence(False, NOW - 8)))
    assert gone.break_left_s is None and gone.session_stale and gone.session_age == 0.5
    assert judge(snap(), "exo-7").title == "exo-7 · ASSISTING"


# --- pinned over the grid -----------------------------------------------------------------------


def test_the_verdict_on_every_case_of_the_grid_is_the_pinned_one():
    cases, pinned = list(judge_grid.cases()), judge_grid.read_pinned()
    assert len(cases) == len(pinned), f"{len(cases)} cases, {len(pinned)} pinned: write them again (python -m tests.panel.judge_grid)"
    changed = []
    for i, (case, pin) in enumerate(zip(cases, pinned)):
        sit = judge(case.snap, case.device_id)
        if judge_grid.digest(sit) != pin:
            changed.append(f"case {i}: {case.label}\n  now: {judge_grid.verdict(sit)}")
    assert not changed, f"{len(changed)} of {len(cases)} verdicts changed; the first:\n" + "\n".join(changed[:5])
