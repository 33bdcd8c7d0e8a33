"""What the panel must say at a glance, judged from one :class:`exo_panel.data.Snapshot`: no GUI here.

:func:`judge` returns the banners to show (most severe first, one colour per kind), which
values are stale and how old, and for every action either ``None`` (it can act) or the
reason it cannot, which the panel shows beside the disabled button.

Each banner is one rule, a small function of the :class:`Facts` of the snapshot, and
:data:`BANNER_RULES` lists them most severe first: e-stop, fault, exo offline, session
service gone, laptop lost, warning, break, paused, another holder's lease, and the plain
state (assisting, no torque with the profile off, assistance off). Each action's reason is
one rule too, in :data:`WHY_NOT`. Every rule's docstring says what it shows and what clears it.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from exo_panel.data import Snapshot
from exo_protocol import wire

STATUS_STALE_S = 2.0  # s without a status (the daemon sends 5 a second): offline
TELEMETRY_STALE_S = 1.0  # s without telemetry (30 batches a second): plots and numbers grey
HEART_STALE_S = 5.0  # s without a heart-rate notification (about 1 a second): grey
PROTOCOL_STALE_S = 5.0  # s without a protocol state: its countdown grey
LAPTOP_EVENT_S = 120.0  # s (daemon clock) a "laptop lost" event keeps its banner without a session
SESSION_END_S = 10.0  # s: a laptop lost this soon after its session said it ended is that end, not news
PROTOCOL_DONE_S = 30.0  # s a finished or stopped protocol's tile stays after its last word
PROTOCOL_GONE_S = 60.0  # s a running protocol's tile stays (grey) without a word: its process is gone

ACTIVE_PHASES = ("starting", "trial_A", "trial_B", "vote", "paused", "break")
ENDED_PHASES = ("done", "stopped")  # the service said the session ended (stopped: before its end, votes kept)

_EVENT_T = re.compile(r"^t=(-?\d+(?:\.\d+)?)s ")


@dataclass(frozen=True)
class Banner:
    """One band across the panel: ``kind`` picks its colour (``exo_panel.render.BANNER_STYLE``);
    ``clears`` says what makes it go."""

    kind: str
    title: str
    lines: tuple[str, ...] = ()
    clears: str = ""


@dataclass(frozen=True)
class Situation:
    """The verdict on one snapshot (ages in seconds, None when never heard)."""

    banners: tuple[Banner, ...]
    online: bool
    status_age: float | None
    telemetry_stale: bool
    telemetry_age: float | None
    session_active: bool  # a session is under way (its last state is not done)
    session_stale: bool  # its service is gone: its values are grey
    session_age: float | None  # since its last state
    why_not: dict[str, str | None]
    title: str  # the panel's title bar
    break_left_s: float | None = None
    protocol_left_s: float | None = None
    protocol_stale: bool = False
    heart_stale: bool = False
    session_over: str | None = None  # why a session whose service went away without a word is over

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(b.kind for b in self.banners)


def fmt_age(s: float | None) -> str:
    """A duration as a person reads it: '0.4 s', '12 s', '3 min 05 s', '2 h 05 min'."""
    if s is None:
        return "never"
    if s < 10:
        return f"{s:.1f} s"
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


def fmt_clock(s: float) -> str:
    """A countdown: '4:05', '1:02:03'."""
    s = max(0, int(round(s)))
    if s >= 3600:
        return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


def wearer_name(name: str) -> str:
    """How a wearer's name is shown ('' is the default table, no wearer)."""
    return name if name else "default table"


RESET_LINE = "Reset fault once it is safe: the exo then stays off until assistance is asked for."
CLEARS_FAULT = "Clears when the daemon leaves fault (Reset fault, Exo tab), or restarts without one."
WALKING_PHASES = ("trial_A", "trial_B", "vote")
# Why try again and vote wait, in a phase of a session under way that walks no option.
NOT_WALKING_WHY = {
    "paused": "the session is paused: resume first",
    "break": "on a break: resume first",
    "starting": "the session is starting",
}
# The service pauses a trial under way (at the vote it waits for the vote or a try again).
PAUSE_WHY = {
    "paused": "already paused",
    "break": "on a break",
    "vote": "at the vote: vote or try an option again",
    "starting": "the session is starting",
}


def _laptop_event(st: wire.Status) -> str | None:
    """The daemon's latest event if it says the laptop was lost (and is recent on its own clock)."""
    if not st.events or "laptop lost" not in st.events[-1]:
        return None
    m = _EVENT_T.match(st.events[-1])
    if m and st.t - float(m.group(1)) > LAPTOP_EVENT_S:
        return None
    return st.events[-1]


def _mode_line(st: wire.Status) -> str:
    who = wearer_name(st.wearer)
    at = f" at {st.speed:.2f} m/s" if st.speed is not None else ""
    return {
        "table": (f"with {who}'s table" if st.wearer else "with the default table") + at,
        "trial": f"trial profile{': ' + st.label if st.label else ''}",
        "transparent": "transparent: zero interaction torque (the exo carries its own weight and friction)",
        "off": "profile off: no torque",
    }.get(st.mode, st.mode)


def _estops(faults: list[str]) -> list[str]:
    return [f for f in faults if f.lower().startswith("e-stop")]


@dataclass(frozen=True)
class Facts:
    """What the rules read from one snapshot, worked out once (ages in seconds, None when never heard)."""

    snap: Snapshot
    device_id: str
    status_age: float | None
    online: bool  # the daemon's token is there and its status at most STATUS_STALE_S old
    session_age: float | None
    active: bool  # a session is under way: its last state is not done, stopped, or over (below)
    service_gone: bool  # ... and the session service's token is gone
    over: str | None = None  # why a session whose service went away without a word is over

    @classmethod
    def of(cls, snap: Snapshot, device_id: str) -> Facts:
        st, ss = snap.status, snap.session
        status_age = snap.age(snap.status_at)
        online = snap.exo.present and st is not None and status_age is not None and status_age <= STATUS_STALE_S
        under_way = ss is not None and ss.phase in ACTIVE_PHASES
        over = _over(snap, online) if under_way and not snap.service.present else None
        active = under_way and over is None
        return cls(
            snap=snap,
            device_id=device_id,
            status_age=status_age,
            online=online,
            session_age=snap.age(snap.session_at),
            active=active,
            service_gone=active and not snap.service.present,
            over=over,
        )

    @property
    def live(self) -> wire.Status | None:
        """The daemon's status while it is online; None while it is offline."""
        return self.snap.status if self.online else None

    @property
    def running(self) -> wire.SessionState | None:
        """The session under way while its service is there; None otherwise."""
        return self.snap.session if self.active and not self.service_gone else None

    @property
    def offline_why(self) -> str:
        """Why an action that needs the exo cannot act while it is offline."""
        return "the exo is offline" + (f" (no status for {fmt_age(self.status_age)})" if self.status_age is not None else "")

    @property
    def held(self) -> str | None:
        """Why the daemon takes no profile, wearer or table change from this panel: a session or a
        protocol holds the exo (the panel sends no lease, so this holds for the session it shows too)."""
        st = self.live
        if st is None or not st.lease_holder:
            return None
        who = f"session {st.lease_session} ({st.lease_holder})" if st.lease_session else st.lease_holder
        return f"{who} holds the exo: the daemon takes changes only from it"


def _over(snap: Snapshot, online: bool) -> str | None:
    """Why a session under way whose service is gone is over although the service never said so
    (killed, or its laptop gone for good): the daemon restarted since its last state (the
    new process holds no lease of it), another holder has the exo, or a protocol ran since."""
    ss, st, at = snap.session, snap.status, snap.session_at
    assert ss is not None
    if at is not None and snap.restarted_at is not None and snap.restarted_at > at:
        return "the daemon restarted since"
    if online and st is not None and st.lease_holder and st.lease_session != ss.session_id:
        who = f"session {st.lease_session} ({st.lease_holder})" if st.lease_session else st.lease_holder
        return f"{who} holds the exo now"
    if at is not None and snap.protocol_at is not None and snap.protocol_at > at:
        return "a study protocol ran since"
    return None


# --- the banners, most severe first ------------------------------------------------------------


def estop(f: Facts) -> Banner | None:
    """E-STOP: the daemon is in fault and a reason starts with 'e-stop'; the e-stops are listed
    first, then every other reason. Clears when the daemon leaves fault (Reset fault)."""
    st = f.live
    if st is None or st.state != "fault":
        return None
    estops = _estops(st.faults)
    if not estops:
        return None
    others = [r for r in st.faults if r not in estops]
    return Banner("estop", "E-STOP: torque is zero", (*estops, *others, RESET_LINE), CLEARS_FAULT)


def fault(f: Facts) -> Banner | None:
    """FAULT: the daemon is in fault with no e-stop among its reasons; every reason is listed.
    Clears when the daemon leaves fault (Reset fault)."""
    st = f.live
    if st is None or st.state != "fault" or _estops(st.faults):
        return None
    return Banner("fault", "FAULT: torque is zero", (*(st.faults or ["(the daemon gave no reason)"]), RESET_LINE), CLEARS_FAULT)


def offline(f: Facts) -> Banner | None:
    """EXO OFFLINE: no status yet, the daemon's liveliness token is gone, or its status is older
    than ``STATUS_STALE_S`` (a hung daemon or a congested link keeps its token for a while).
    Clears when a fresh status arrives while the token is there."""
    if f.online:
        return None
    clears = "Clears when the daemon's status arrives again."
    if f.snap.status is None:
        return Banner(
            "offline",
            "EXO OFFLINE",
            (f"No word yet from the daemon of '{f.device_id}': is it running, and does --connect reach it?",),
            clears,
        )
    exo = f.snap.exo
    gone = f.snap.age(exo.since) if not exo.present else None
    first = (
        f"The daemon's presence went away {fmt_age(gone)} ago."
        if gone is not None
        else f"No status for {fmt_age(f.status_age)}: the daemon may be stalled or the link congested."
    )
    return Banner(
        "offline",
        "EXO OFFLINE",
        (first, f"What is shown is {fmt_age(f.status_age)} old (grey); buttons that need the exo are off."),
        clears,
    )


def service_gone(f: Facts) -> Banner | None:
    """SESSION SERVICE GONE: a session is under way and the service's token (``laptop/alive``)
    is gone; the session's values are grey. Clears when the service's token is back, when the
    service says the session ended, or once the session is over without its word (:func:`_over`:
    a daemon restart, another holder, a protocol)."""
    if not f.service_gone:
        return None
    since = f.snap.service.since
    gone_for = f.snap.age(since) if since is not None else f.session_age
    return Banner(
        "service_gone",
        "SESSION SERVICE GONE",
        (
            f"No session service for {fmt_age(gone_for)}: votes, try again and pause are off.",
            f"The session shown is {fmt_age(f.session_age)} old (grey). Every stored vote is kept:"
            " `exo session run` resumes at the same pair.",
        ),
        "Clears when the service is back, or another session, a protocol or a daemon restart takes the exo.",
    )


def laptop_lost(f: Facts) -> Banner | None:
    """LAPTOP LOST: the online daemon no longer sees the laptop, while a session is under way or
    while its latest event says it fell back because the laptop was lost (quoted). Clears when
    the daemon sees the laptop again, or, with no session under way, once another event is the
    latest or that one is ``LAPTOP_EVENT_S`` old on the daemon's clock. A loss that came with
    the end of the session shown (its service said done or stopped at most ``SESSION_END_S``
    before) is that end, and shows none."""
    st = f.live
    if st is None or st.laptop_present:
        return None
    event = _laptop_event(st)
    if event and not f.active and _ended_with_session(f, event):
        event = None
    if not (f.active or event):
        return None
    said = f"Daemon: {event}" if event else "It falls back on its own (network.on_laptop_lost)."
    clears = "Clears when the exo sees the laptop again" + (
        "." if f.active else f", at the daemon's next event, or {fmt_age(LAPTOP_EVENT_S)} after this one."
    )
    return Banner("laptop_lost", "LAPTOP LOST", ("The exo no longer sees the session's laptop.", said), clears)


def _ended_with_session(f: Facts, event: str) -> bool:
    """Whether the daemon's ``event`` (its latest) came with the end the session's service
    announced: this panel heard it at most ``SESSION_END_S`` after that end (or just before)."""
    ss, at = f.snap.session, f.snap.session_at
    if ss is None or ss.phase not in ENDED_PHASES or at is None:
        return False
    heard = f.snap.event_at
    return heard is not None and at - 2.0 <= heard <= at + SESSION_END_S


def warning(f: Facts) -> Banner | None:
    """WARNING: every lasting problem the online daemon lists. Clears when it lists none."""
    st = f.live
    if st is None or not st.warnings:
        return None
    return Banner("warning", "WARNING", tuple(st.warnings), "Clears when the daemon lists none (fixed, and the daemon restarted).")


def break_left(f: Facts) -> float | None:
    """Seconds left of the break under way, counted down from the session's last state (None: no break, or no countdown)."""
    ss = f.running
    if ss is None or ss.phase != "break" or ss.break_remaining_s is None:
        return None
    return max(0.0, ss.break_remaining_s - (f.session_age or 0.0))


def on_break(f: Facts) -> Banner | None:
    """BREAK with its countdown: the session (its service there) is on a break. The countdown
    stops at 0:00; the banner clears when the service moves the session on (or Resume)."""
    ss = f.running
    if ss is None or ss.phase != "break":
        return None
    left = break_left(f)
    title = "BREAK" + (f": {fmt_clock(left)} left" if left is not None else "")
    return Banner("break", title, ("Rest now; Resume ends the break early.",), "Clears when the service ends the break, or on Resume.")


def paused(f: Facts) -> Banner | None:
    """SESSION PAUSED with the service's reason: the session (its service there) is paused.
    Clears when the service resumes it (Resume)."""
    ss = f.running
    if ss is None or ss.phase != "paused":
        return None
    return Banner(
        "paused",
        "SESSION PAUSED",
        (ss.message or "Resume walks the same pair again, the option from its start.",),
        "Clears when the session resumes (Resume, or the service on its own).",
    )


def lease(f: Facts) -> Banner | None:
    """Another holder's lease: the online daemon says a session or a protocol other than the
    session under way here holds the exo. Clears when the daemon says nobody (or this session) holds it."""
    st = f.live
    if st is None or not st.lease_holder:
        return None
    ss = f.snap.session
    if f.active and ss is not None and ss.session_id == st.lease_session:
        return None
    return Banner(
        "lease",
        f"Session {st.lease_session} holds the exo" if st.lease_session else f"{st.lease_holder} holds the exo",
        (f"{st.lease_holder}, for {wearer_name(st.lease_wearer)}: the daemon refuses profile, wearer and table changes from others.",),
        "Clears when the holder lets go, or stops renewing its lease (it then expires).",
    )


def assisting(f: Facts) -> Banner | None:
    """ASSISTING with the profile it assists with: the online daemon assists with a profile on.
    Clears on assistance off, profile off, a fault or offline."""
    st = f.live
    if st is None or st.state != "assist" or st.mode == "off":
        return None
    return Banner("assist", "ASSISTING", (_mode_line(st),), "Ends on Assist off, a fault, or the exo offline.")


def profile_off(f: Facts) -> Banner | None:
    """NO TORQUE: the online daemon assists with the profile off. Clears when a profile is applied."""
    st = f.live
    if st is None or st.state != "assist" or st.mode != "off":
        return None
    return Banner("off", "NO TORQUE: profile off", ("Assistance is on but no profile is applied.",), "Ends when a profile is applied.")


def assist_off(f: Facts) -> Banner | None:
    """ASSIST OFF with the profile it would assist with: the online daemon is neither assisting
    nor in fault. Clears on Assist on (or a fault, or offline)."""
    st = f.live
    if st is None or st.state in ("assist", "fault"):
        return None
    return Banner("off", "ASSIST OFF: no motor torque", (f"Profile when on: {_mode_line(st)}",), "Ends on Assist on.")


#: Every banner rule, most severe first: the panel shows their banners in this order.
BANNER_RULES: tuple[Callable[[Facts], Banner | None], ...] = (
    estop,
    fault,
    offline,
    service_gone,
    laptop_lost,
    warning,
    on_break,
    paused,
    lease,
    assisting,
    profile_off,
    assist_off,
)


# --- why each action cannot act (None: it can) ------------------------------------------------


def why_assist(f: Facts) -> str | None:
    """Assist on: not while offline, in a fault, or already assisting."""
    st = f.live
    if st is None:
        return f.offline_why
    if st.state == "fault":
        return "in fault: reset it first"
    return "already assisting" if st.state == "assist" else None


def why_off(f: Facts) -> str | None:
    """Assist off: whenever the exo assists (and is online)."""
    st = f.live
    if st is None:
        return f.offline_why
    return None if st.state == "assist" else "no torque already"


def why_reset(f: Facts) -> str | None:
    """Reset fault: only in a fault (and online)."""
    st = f.live
    if st is None:
        return f.offline_why
    return None if st.state == "fault" else "no fault to reset"


def why_profile(f: Facts) -> str | None:
    """A profile (the table, transparent): not while offline, while a lease holds the exo, or in a fault."""
    st = f.live
    if st is None:
        return f.offline_why
    return f.held or ("in fault: reset it first" if st.state == "fault" else None)


def why_profile_off(f: Facts) -> str | None:
    """Profile off: whenever online (no torque: the daemon never refuses it, whoever holds the exo)."""
    return None if f.online else f.offline_why


def why_wearer(f: Facts) -> str | None:
    """Select a wearer: not while offline or while a lease holds the exo."""
    return f.held if f.online else f.offline_why


def why_table(f: Facts) -> str | None:
    """Edit or delete a row: not while offline, while a lease holds the exo, or before the daemon's table arrived."""
    if not f.online:
        return f.offline_why
    return f.held or (None if f.snap.table is not None else "waiting for the daemon's table")


def _no_session(f: Facts) -> str:
    """Why no session action can act when no session runs with its service."""
    ss = f.snap.session
    if ss is None:
        return "no session running"
    if f.over:
        return f"session {ss.session_id} is over: its service went away and {f.over}"
    if ss.phase == "stopped":
        return f"session {ss.session_id} was stopped"
    if not f.active:
        return f"session {ss.session_id} is done"
    return "the session service is gone"


def why_try(f: Facts) -> str | None:
    """Try again: while an option is walked or voted on, with the exo online."""
    ss = f.running
    if ss is None:
        return _no_session(f)
    if ss.phase not in WALKING_PHASES:
        return NOT_WALKING_WHY.get(ss.phase)
    return None if f.online else f.offline_why


def why_vote(f: Facts) -> str | None:
    """Vote: once the daemon has confirmed both options walked (online or not: it goes to the service)."""
    ss = f.running
    if ss is None:
        return _no_session(f)
    if ss.phase not in WALKING_PHASES:
        return NOT_WALKING_WHY.get(ss.phase)
    walked = set(ss.walked)
    missing = [o for o in ("A", "B") if o not in walked]
    if not missing:
        return None
    seen = " and ".join(sorted(walked)) if walked else "neither"
    return f"walk option {' and '.join(missing)} first (the daemon has confirmed {seen})"


def why_pause(f: Facts) -> str | None:
    """Pause: while a trial is walked."""
    ss = f.running
    if ss is None:
        return _no_session(f)
    return PAUSE_WHY.get(ss.phase)


def why_resume(f: Facts) -> str | None:
    """Resume: while paused or on a break, with the exo online."""
    ss = f.running
    if ss is None:
        return _no_session(f)
    if ss.phase not in ("paused", "break"):
        return "the session is not paused"
    return None if f.online else f.offline_why


#: Each action the panel offers and its rule.
WHY_NOT: dict[str, Callable[[Facts], str | None]] = {
    "assist": why_assist,
    "off": why_off,
    "reset": why_reset,
    "profile": why_profile,
    "profile_off": why_profile_off,
    "wearer": why_wearer,
    "table": why_table,
    "try": why_try,
    "vote": why_vote,
    "pause": why_pause,
    "resume": why_resume,
}
#: Every action the panel offers.
ACTIONS = tuple(WHY_NOT)


def protocol_countdown(snap: Snapshot) -> tuple[float | None, bool]:
    """A study protocol's seconds left (None: never heard) and whether its countdown is stale.

    It publishes each second only while it counts down: a running countdown moves on with the
    message's age, and greys at its last word after ``PROTOCOL_STALE_S``; a waiting one keeps its
    word. None (no tile) once a done or stopped protocol's word is ``PROTOCOL_DONE_S`` old, or a
    running one has been silent ``PROTOCOL_GONE_S`` (its process is gone)."""
    p_age = snap.age(snap.protocol_at)
    if snap.protocol is None or p_age is None:
        return None, False
    if p_age > (PROTOCOL_GONE_S if snap.protocol.phase == "running" else PROTOCOL_DONE_S) and snap.protocol.phase != "waiting":
        return None, False  # finished (or its process gone): the tile goes
    run = snap.protocol.phase == "running"
    stale = run and p_age > PROTOCOL_STALE_S
    return max(0.0, snap.protocol.remaining_s - (p_age if run and not stale else 0.0)), stale


def judge(snap: Snapshot, device_id: str = "exo1") -> Situation:
    """The banners (:data:`BANNER_RULES`), staleness and action reasons (:data:`WHY_NOT`) for ``snap``."""
    f = Facts.of(snap, device_id)
    banners = tuple(b for rule in BANNER_RULES if (b := rule(f)) is not None)
    protocol_left, protocol_stale = protocol_countdown(snap)
    tel_age = snap.age(snap.telemetry_at)
    h_age = snap.age(snap.heart_at)
    return Situation(
        banners=banners,
        online=f.online,
        status_age=f.status_age,
        telemetry_stale=not f.online or tel_age is None or tel_age > TELEMETRY_STALE_S,
        telemetry_age=tel_age,
        session_active=f.active,
        session_stale=f.service_gone,
        session_age=f.session_age,
        why_not={action: rule(f) for action, rule in WHY_NOT.items()},
        title=f"{device_id} · {banners[0].title}" if banners else device_id,
        break_left_s=break_left(f),
        protocol_left_s=protocol_left,
        protocol_stale=protocol_stale,
        heart_stale=h_age is None or h_age > HEART_STALE_S,
        session_over=f.over,
    )
