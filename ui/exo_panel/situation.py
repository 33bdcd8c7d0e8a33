"""What the panel must say at a glance, judged from one :class:`exo_panel.data.Snapshot`: no GUI here.

:func:`judge` returns the banners to show (most severe first, one colour per kind), which
values are stale and how old, and for every action either ``None`` (it can act) or the
reason it cannot, which the panel shows beside the disabled button. The rules:

* **offline**: the daemon's liveliness token is gone, or no status for ``STATUS_STALE_S``
  (a hung daemon or a congested link keeps its token for a while);
* **e-stop** / **fault**: the daemon's state is ``fault``; every reason it gives is listed,
  an e-stop (a reason starting ``e-stop``) in its own colour;
* **session service gone**: a session is under way (its last state is not ``done``) and
  the service's liveliness token (``laptop/alive``) is gone;
* **laptop lost**: the daemon says it no longer sees the laptop while a session is under
  way, or its latest event says it fell back because the laptop was lost;
* then warnings, a break (with its countdown), a pause, another holder's lease, and the
  plain state (assisting, or no torque).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from exo_panel.data import Snapshot
from exo_protocol import wire

STATUS_STALE_S = 2.0  # s without a status (the daemon sends 5 a second): offline
TELEMETRY_STALE_S = 1.0  # s without telemetry (30 batches a second): plots and numbers grey
HEART_STALE_S = 5.0  # s without a heart-rate notification (about 1 a second): grey
PROTOCOL_STALE_S = 5.0  # s without a protocol state: its countdown grey
LAPTOP_EVENT_S = 120.0  # s (daemon clock) a "laptop lost" event keeps its banner without a session

ACTIVE_PHASES = ("starting", "trial_A", "trial_B", "vote", "paused", "break")
#: Every action the panel offers, each judged by :func:`judge`.
ACTIONS = ("assist", "off", "reset", "profile", "profile_off", "wearer", "table", "try", "vote", "pause", "resume")

_EVENT_T = re.compile(r"^t=(-?\d+(?:\.\d+)?)s ")


@dataclass(frozen=True)
class Banner:
    """One band across the panel: ``kind`` picks its colour (``exo_panel.render.BANNER_STYLE``)."""

    kind: str
    title: str
    lines: tuple[str, ...] = ()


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
    return {
        "table": f"with {who}'s table" + (f" at {st.speed:.2f} m/s" if st.speed is not None else ""),
        "trial": f"trial profile{': ' + st.label if st.label else ''}",
        "transparent": "transparent: zero interaction torque (the exo carries its own weight and friction)",
        "off": "profile off: no torque",
    }.get(st.mode, st.mode)


def judge(snap: Snapshot, device_id: str = "exo1") -> Situation:
    """The banners, staleness and action reasons for ``snap`` (see the module's rules)."""
    st, ss = snap.status, snap.session
    st_age = snap.age(snap.status_at)
    online = snap.exo.present and st is not None and st_age is not None and st_age <= STATUS_STALE_S
    banners: list[Banner] = []

    # --- the exo --------------------------------------------------------------------------
    if not online:
        if st is None:
            lines: tuple[str, ...] = (f"No word yet from the daemon of '{device_id}': is it running, and does --connect reach it?",)
            banners.append(Banner("offline", "EXO OFFLINE", lines))
        else:
            gone = snap.age(snap.exo.since) if not snap.exo.present else None
            first = (
                f"The daemon's presence went away {fmt_age(gone)} ago."
                if gone is not None
                else f"No status for {fmt_age(st_age)}: the daemon may be stalled or the link congested."
            )
            banners.append(
                Banner(
                    "offline",
                    "EXO OFFLINE",
                    (first, f"What is shown is {fmt_age(st_age)} old (grey); buttons that need the exo are off."),
                )
            )
    elif st is not None and st.state == "fault":
        estops = [f for f in st.faults if f.lower().startswith("e-stop")]
        others = [f for f in st.faults if f not in estops]
        end = "Reset fault once it is safe: the exo then stays off until assistance is asked for."
        if estops:
            banners.append(Banner("estop", "E-STOP: torque is zero", (*estops, *others, end)))
        else:
            banners.append(Banner("fault", "FAULT: torque is zero", (*(st.faults or ["(the daemon gave no reason)"]), end)))

    # --- the session and the laptop -------------------------------------------------------
    active = ss is not None and ss.phase in ACTIVE_PHASES
    session_age = snap.age(snap.session_at)
    service_gone = active and not snap.service.present
    if service_gone:
        gone_for = snap.age(snap.service.since) if snap.service.since is not None else session_age
        banners.append(
            Banner(
                "service_gone",
                "SESSION SERVICE GONE",
                (
                    f"No session service for {fmt_age(gone_for)}: votes, try again and pause are off.",
                    f"The session shown is {fmt_age(session_age)} old (grey). Every stored vote is kept:"
                    " `exo session run` resumes at the same pair.",
                ),
            )
        )
    if online and st is not None:
        lost_event = _laptop_event(st)
        if (active and not st.laptop_present) or (lost_event and not st.laptop_present):
            lines = ("The exo no longer sees the session's laptop.",)
            lines += (f"Daemon: {lost_event}",) if lost_event else ("It falls back on its own (network.on_laptop_lost).",)
            banners.append(Banner("laptop_lost", "LAPTOP LOST", lines))
        if st.warnings:
            banners.append(Banner("warning", "WARNING", tuple(st.warnings)))

    break_left = None
    if active and ss is not None and not service_gone:
        if ss.phase == "break":
            left = ss.break_remaining_s
            break_left = None if left is None else max(0.0, left - (session_age or 0.0))
            title = "BREAK" + (f": {fmt_clock(break_left)} left" if break_left is not None else "")
            banners.append(Banner("break", title, ("Rest now; Resume ends the break early.",)))
        elif ss.phase == "paused":
            banners.append(
                Banner("paused", "SESSION PAUSED", (ss.message or "Resume walks the same pair again, the option from its start.",))
            )

    lease_holder = st.lease_holder if st is not None and online else ""
    own_lease = lease_holder and active and ss is not None and ss.session_id == (st.lease_session if st else -1)
    if lease_holder and not own_lease and st is not None:
        banners.append(
            Banner(
                "lease",
                f"Session {st.lease_session} holds the exo" if st.lease_session else f"{lease_holder} holds the exo",
                (f"{lease_holder}, for {wearer_name(st.lease_wearer)}: the daemon refuses profile, wearer and table changes from others.",),
            )
        )

    if online and st is not None and st.state != "fault":
        if st.state == "assist" and st.mode != "off":
            banners.append(Banner("assist", "ASSISTING", (_mode_line(st),)))
        elif st.state == "assist":
            banners.append(Banner("off", "NO TORQUE: profile off", ("Assistance is on but no profile is applied.",)))
        else:
            banners.append(Banner("off", "ASSIST OFF: no motor torque", (f"Profile when on: {_mode_line(st)}",)))

    order = ("estop", "fault", "offline", "service_gone", "laptop_lost", "warning", "break", "paused", "lease", "assist", "off")
    banners.sort(key=lambda b: order.index(b.kind))

    # --- what each action can do now ------------------------------------------------------
    why: dict[str, str | None] = dict.fromkeys(ACTIONS)
    offline_why = "the exo is offline" + (f" (no status for {fmt_age(st_age)})" if st_age is not None else "")
    fault = online and st is not None and st.state == "fault"
    held = None
    if lease_holder and st is not None:
        who = f"session {st.lease_session} ({lease_holder})" if st.lease_session else lease_holder
        held = f"{who} holds the exo: the daemon takes changes only from it"
    for a in ("assist", "off", "reset", "profile", "profile_off", "wearer", "table"):
        why[a] = offline_why if not online else None
    if online and st is not None:
        why["assist"] = "in fault: reset it first" if fault else ("already assisting" if st.state == "assist" else None)
        why["off"] = None if st.state == "assist" else "no torque already"
        why["reset"] = None if fault else "no fault to reset"
        why["profile"] = held or ("in fault: reset it first" if fault else None)
        why["profile_off"] = None  # no torque: the daemon never refuses it, whoever holds the exo
        why["wearer"] = held
        why["table"] = held or (None if snap.table is not None else "waiting for the daemon's table")
    if ss is None or not active:
        none = "no session running" if ss is None else f"session {ss.session_id} is done"
        for a in ("try", "vote", "pause", "resume"):
            why[a] = none
    elif service_gone:
        for a in ("try", "vote", "pause", "resume"):
            why[a] = "the session service is gone"
    else:
        walking = ss.phase in ("trial_A", "trial_B", "vote")
        phase_why = {
            "paused": "the session is paused: resume first",
            "break": "on a break: resume first",
            "starting": "the session is starting",
        }.get(ss.phase)
        why["try"] = phase_why if not walking else (None if online else offline_why)
        walked = set(ss.walked)
        missing = [o for o in ("A", "B") if o not in walked]
        if not walking:
            why["vote"] = phase_why
        elif missing:
            seen = " and ".join(sorted(walked)) if walked else "neither"
            why["vote"] = f"walk option {' and '.join(missing)} first (the daemon has confirmed {seen})"
        # The service pauses a trial under way (at the vote it waits for the vote or a try again).
        why["pause"] = {
            "paused": "already paused",
            "break": "on a break",
            "vote": "at the vote: vote or try an option again",
            "starting": "the session is starting",
        }.get(ss.phase)
        why["resume"] = (None if online else offline_why) if ss.phase in ("paused", "break") else "the session is not paused"

    protocol_left = None
    protocol_stale = False
    p_age = snap.age(snap.protocol_at)
    if snap.protocol is not None and p_age is not None:
        run = snap.protocol.phase == "running"  # it publishes each second only while it counts down
        protocol_stale = run and p_age > PROTOCOL_STALE_S
        protocol_left = max(0.0, snap.protocol.remaining_s - (p_age if run and not protocol_stale else 0.0))
    h_age = snap.age(snap.heart_at)
    tel_age = snap.age(snap.telemetry_at)
    title = f"{device_id} · {banners[0].title}" if banners else device_id
    return Situation(
        banners=tuple(banners),
        online=online,
        status_age=st_age,
        telemetry_stale=not online or tel_age is None or tel_age > TELEMETRY_STALE_S,
        telemetry_age=tel_age,
        session_active=active,
        session_stale=service_gone,
        session_age=session_age,
        why_not=why,
        title=title,
        break_left_s=break_left,
        protocol_left_s=protocol_left,
        protocol_stale=protocol_stale,
        heart_stale=h_age is None or h_age > HEART_STALE_S,
    )
