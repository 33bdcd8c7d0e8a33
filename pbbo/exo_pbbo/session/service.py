"""The PbBO session service (laptop): drives a stored session against the daemon over Zenoh.

For each comparison it applies option A on the daemon, lets the wearer walk
``strides_per_trial`` strides (or until "next"), applies B, waits again, then waits for
the vote: from the panel (``session/vote`` queryable), from a prompt, or from a
simulated wearer that judges what it felt (the interaction torque of the trial's
strides). The vote is committed to SQLite before the next pair is proposed. After the
optimization votes come the blind validation pairs; then the recommendation is written
into the daemon's profile table at the session's speed and the daemon switches to it.

Strides count only as the daemon confirms them for the trial it applied
(:mod:`exo_pbbo.session.daemon_link`); a trial the daemon no longer applies (the laptop was
frozen past its lease, the daemon restarted) is applied again and walked from its start;
a vote is accepted only once the daemon confirmed both options walked. The laptop's
liveliness token tells the daemon it is here; if the laptop vanishes mid-trial the daemon
falls back on its own (``network.on_laptop_lost``).

:class:`SessionService` puts together the parts, each in a module of its own:

- :mod:`exo_pbbo.session.daemon_presence`: whether the daemon is there, and waiting for it;
- :mod:`exo_pbbo.session.lease`: the session's hold on the exo (one session per exo);
- :mod:`exo_pbbo.session.trials`: walking one option until the daemon confirms its strides;
- :mod:`exo_pbbo.session.breaks`: a break after enough walking, and pauses mid-trial;
- :mod:`exo_pbbo.session.speed_check`: the treadmill at the session's speed, stride by stride;
- :mod:`exo_pbbo.session.vote_intake`: the vote, from the panel or a prompt, stored;
- :mod:`exo_pbbo.session.simulated_voter`: a simulated wearer's vote on what it felt;
- :mod:`exo_pbbo.session.progress`: the state and events the panel and recorders see.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Callable
from typing import TypedDict

import numpy as np
import zenoh

from exo_pbbo.session.breaks import Breaks
from exo_pbbo.session.controls import Controls
from exo_pbbo.session.daemon_link import DaemonLink, DaemonUnavailable
from exo_pbbo.session.daemon_presence import DaemonPresence
from exo_pbbo.session.felt_torque import FeltTorque
from exo_pbbo.session.interrupts import ComparisonSplit, SessionStopped
from exo_pbbo.session.lease import ExoLease
from exo_pbbo.session.progress import Progress
from exo_pbbo.session.runner import Comparison, SessionRunner
from exo_pbbo.session.service_settings import ServiceSettings
from exo_pbbo.session.simulated_voter import SimulatedVoter
from exo_pbbo.session.speed_check import SpeedCheck
from exo_pbbo.session.trials import TrialWalker
from exo_pbbo.session.vote_intake import PanelVotes, PromptVotes, VoteIntake, VoteSource
from exo_pbbo.session.walking_clock import WalkingClock, walked_before
from exo_pbbo.wearers import SimulatedWearer
from exo_protocol import wire
from exo_protocol.profile import Profile
from exo_protocol.zenoh_guard import queryable, subscriber
from exo_protocol.zenoh_session import close_session, open_zenoh, set_up_or_close

__all__ = ["DaemonUnavailable", "ServiceSettings", "SessionResult", "SessionService", "SessionStopped"]

log = logging.getLogger("exo.session")


class SessionResult(TypedDict):
    """What :meth:`SessionService.run` returns once the session is done."""

    session_id: int
    va: float | None  # validation accuracy, C_opt / C_total
    best: list[float]  # the recommendation, written to the wearer's table at speed_mps
    speed_mps: float
    message: str


class SessionService:
    """One session against one daemon. Use as a context manager (closes Zenoh).

    The vote comes from ``wearer`` (a simulated wearer) if given, else from ``prompt`` if
    given, else from the panel; the panel's votes are taken in every case. ``on_progress``
    hears every published :class:`exo_protocol.wire.SessionState`.
    """

    def __init__(
        self,
        runner: SessionRunner | None,
        settings: ServiceSettings,
        wearer: SimulatedWearer | None = None,
        prompt: Callable[[Comparison], str] | None = None,
        on_progress: Callable[[wire.SessionState], None] | None = None,
    ) -> None:
        self._runner = runner  # None until :meth:`attach` (connect first, then create the session)
        self.s = settings
        self.keys = wire.keys(settings.device_id)
        self.session: zenoh.Session | None = None
        self.link: DaemonLink | None = None
        self._decl: list[zenoh.LivelinessToken | zenoh.Subscriber | zenoh.Queryable] = []
        self._stop = threading.Event()

        def attached() -> SessionRunner:
            return self.runner

        self.controls = Controls(lambda: self.progress.phase)
        self.felt = FeltTorque()
        clock = self.clock = WalkingClock()
        speed = SpeedCheck(settings.speed_margin_mps, settings.speed_strides)
        self.progress = Progress(settings, clock, attached, on_progress)
        self.presence = DaemonPresence(settings, self._link, self._stop)
        self.lease = ExoLease(settings, self._link)
        breaks = Breaks(settings, self._link, attached, self.progress, clock, speed, self.controls, self._stop)
        self.trials = TrialWalker(
            settings=settings, link=self._link, runner=attached, progress=self.progress, felt=self.felt, clock=clock,
            speed=speed, breaks=breaks, presence=self.presence, controls=self.controls, stop=self._stop,
        )  # fmt: skip
        intake = VoteIntake(attached, self.progress)
        self.panel_votes = PanelVotes(intake, attached, self.progress, self.controls, self._stop)
        self.votes: VoteSource = self.panel_votes
        if wearer is not None:
            self.votes = SimulatedVoter(wearer, intake)
        elif prompt is not None:
            self.votes = PromptVotes(prompt, intake)

    # --- lifetime -----------------------------------------------------------------------
    def open(self) -> SessionService:
        self.session = open_zenoh(self.s.mode, self.s.listen, self.s.connect, False, self.s.lease_ms, self.s.zenoh_config)
        set_up_or_close(self._declare, self.close)
        return self

    def _declare(self) -> None:
        z = self.session
        assert z is not None  # opened by open()
        self.link = DaemonLink(z, self.keys, self.s.command_timeout_s)
        refuse_vote = lambda err: wire.error_reply(err, wire.VoteAck)  # noqa: E731
        self._decl = [
            z.liveliness().declare_token(self.keys.laptop_alive),
            z.declare_subscriber(self.keys.telemetry, subscriber(self._on_telemetry, log, "telemetry")),
            z.declare_queryable(self.keys.vote, queryable(self.panel_votes.on_query, log, "session/vote", refuse_vote)),
            z.declare_queryable(self.keys.session_control, queryable(self.controls.on_query, log, "session/control")),
            z.liveliness().declare_subscriber(self.keys.alive, self.presence.on_liveliness, history=True),
        ]
        self.progress.connect(z.declare_publisher(self.keys.session_state), z.declare_publisher(self.keys.session_event))

    def close(self) -> None:
        """Let the exo's lease go, then close the Zenoh session (idempotent)."""
        self._stop.set()
        if self.session is not None:
            self.progress.publish_end()
            self.let_go()
        close_session(self.session, self._decl)
        self.session = None
        self.progress.disconnect()

    def stop(self) -> None:
        """End the session at the next wait (from a signal handler or another thread)."""
        self._stop.set()

    def __enter__(self) -> SessionService:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- what the session is --------------------------------------------------------------
    @property
    def runner(self) -> SessionRunner:
        if self._runner is None:
            raise wire.Refused(wire.Code.NOT_READY, "no session yet: the service is still connecting to the daemon")
        return self._runner

    def attach(self, runner: SessionRunner) -> None:
        """The session this service runs (made once the daemon is there and the exo is held)."""
        self._runner = runner
        if self.link is not None:
            self.lease.name(runner.session_id)

    @property
    def phase(self) -> str:
        """starting, trial_A, trial_B, vote, paused, break, done or stopped."""
        return self.progress.phase

    @property
    def message(self) -> str:
        return self.progress.message

    @property
    def timings(self) -> list[float]:
        """Vote stored -> next trial applied (s), one per vote that had a next trial."""
        return self.progress.timings

    def walked(self, idx: int) -> set[str]:
        """Options of comparison ``idx`` the daemon confirmed walked."""
        return self.progress.walked(idx)

    # --- talking to the daemon ----------------------------------------------------------
    def _on_telemetry(self, payload: bytes | None) -> None:
        self.felt.on_telemetry(wire.decode_as(payload, wire.Telemetry))

    def _link(self) -> DaemonLink:
        if self.link is None:
            raise DaemonUnavailable("the service is not open")
        return self.link

    def command(self, key: str, msg: wire.Message) -> wire.Message:
        return self._link().command(key, msg)

    def wait_for_daemon(self) -> None:
        """The daemon's token within ``daemon_wait_s``, then bind to the one daemon that answers."""
        self.presence.wait_first()

    def hold_exo(self, wearer: str | None = None) -> None:
        """Take the exo's lease for this session (``wearer``'s; default the attached session's)
        and select its wearer, before any trial; ``ValueError`` naming the holder if another
        session has it. Called before the session is made, :meth:`attach` names it."""
        name = wearer if wearer is not None else self.runner.info["wearer"]
        self.lease.hold(name, self._runner.session_id if self._runner is not None else 0)

    def let_go(self) -> None:
        """Release the exo's lease (at the end, or when stopped)."""
        if self.link is not None:
            self.link.release()

    # --- the protocol -------------------------------------------------------------------
    def run(self) -> SessionResult:
        """Run (or resume) the session to its end; returns VA and the recommendation."""
        if self._link().daemon_zid is None:
            self.wait_for_daemon()
        if not self._link().token:
            self.hold_exo()
        self._carry_walking()
        self.command("state", wire.StateRequest(op="assist"))
        while (cur := self.runner.current()) is not None:
            felt = self._walk_both(cur)
            while (c := self.controls.take()) is not None:  # "try A/B again" asked during a trial
                if c.op == "try":
                    felt[c.option] = self.trials.walk(cur, c.option)
            self.progress.phase = "vote"
            self.progress.publish_state(cur)
            self.votes.collect(cur, felt, functools.partial(self._walk_again, cur, felt))
        return self._finish()

    def _carry_walking(self) -> None:
        """Start the walking clock from the wearer's walking today since their last rest
        (``walking_budget_per: wearer_day``), and keep it in the store as it grows."""
        r = self.runner
        wearer = r.info["wearer"]
        if self.s.walking_budget_per == "wearer_day":
            walked, at = r.store.walking(wearer)
            self.clock.walked_s = walked_before(walked, at, time.time(), self.s.break_s)
            if self.clock.walked_s:
                log.info("%s walked %.0f s today since their last rest: the session goes on from it", wearer, self.clock.walked_s)
        self.clock.on_save = lambda walked_s: r.store.save_walking(wearer, walked_s, time.time())

    def _walk_both(self, cur: Comparison) -> dict[str, np.ndarray]:
        """Option A then B, back to back: a rest before B is over walks the comparison again from A."""
        note = ""
        while True:
            a = self.trials.walk(cur, "A", note=note)
            try:
                return {"A": a, "B": self.trials.walk(cur, "B", second=True)}
            except ComparisonSplit:
                self.progress.forget_walked(cur.idx)
                note = "after the rest the comparison is walked again from option A"
                log.info(note)

    def _walk_again(self, cur: Comparison, felt: dict[str, np.ndarray], option: str) -> None:
        """The wearer asked to feel ``option`` of ``cur`` again before voting."""
        felt[option] = self.trials.walk(cur, option)
        self.progress.phase = "vote"
        self.progress.publish_state(cur)

    def _finish(self) -> SessionResult:
        """Write the recommendation into the wearer's table at the session's speed and assist
        with it; a session validated below ``accept_min_va`` is stored but not written."""
        r, p = self.runner, self.progress
        best = r.best()
        speed = float(r.info["speed_mps"])
        wearer = r.info["wearer"]
        before = r.store.accepted(wearer, speed)
        va = r.va()
        p.phase = "done"
        if va is not None and va < self.s.accept_min_va:
            p.message = (
                f"validation accuracy {va:.2f} is below {self.s.accept_min_va:g} (protocol.accept_min_va): the profile is stored, "
                f"not written into {wearer}'s table; {r.store.row_in_words(wearer, speed)} stays. "
                f"`exo wearer accept {r.session_id} --confirm` writes it"
            )
            log.warning(p.message)
        else:
            self.command("table", wire.TableSet(wearer=wearer, speed_mps=speed, params=Profile.of(best)))
            r.store.accept(r.session_id)
            p.message = f"optimized profile written to {wearer}'s table at {speed:g} m/s"
            if before is not None and before != r.session_id:
                p.message += f" (replacing session {before}'s, still stored: `exo wearer accept {before}` puts it back)"
        try:
            self.command("apply", wire.Apply(mode="table", label="profile table"))
        except wire.Refused as err:  # a fault during the last vote: the session is done all the same
            if err.code is not wire.Code.IN_FAULT:
                raise
            p.message += "; the exo is in fault, so the table is not applied yet: `exo assist reset`, then `exo assist on`"
            log.warning(p.message)
        p.publish_event("done", r.total, params=Profile.of(best), va=r.va())
        p.publish_state(None)
        return {"session_id": r.session_id, "va": r.va(), "best": best, "speed_mps": speed, "message": p.message}
