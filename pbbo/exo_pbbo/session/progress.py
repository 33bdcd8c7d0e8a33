"""What a session shows of itself: its state and events on Zenoh, and to a local callback."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import zenoh

from exo_pbbo.session.runner import Comparison, SessionRunner
from exo_pbbo.session.service_settings import ServiceSettings
from exo_pbbo.session.walking_clock import WalkingClock
from exo_protocol import wire
from exo_protocol.profile import Profile

log = logging.getLogger("exo.session")


class Progress:
    """The session's phase and message, the options the daemon confirmed walked, the strides of
    the trial under way, the walking time and a break's countdown: published as a
    :class:`exo_protocol.wire.SessionState` (and given to ``on_progress``), with
    :class:`exo_protocol.wire.SessionEvent` s for recorders.

    Also measures the time the wearer waits: vote stored -> next trial applied (s), in
    :attr:`timings`, for the benchmark.
    """

    def __init__(
        self,
        settings: ServiceSettings,
        clock: WalkingClock,
        runner: Callable[[], SessionRunner],
        on_progress: Callable[[wire.SessionState], None] | None = None,
    ) -> None:
        self.s, self.clock, self.runner, self.on_progress = settings, clock, runner, on_progress
        self.phase = "starting"
        self.message = ""
        self.current: Comparison | None = None  # the comparison under way
        self.trial_strides = 0  # strides the daemon confirmed on the trial under way
        self.break_remaining_s: float | None = None
        self.timings: list[float] = []
        self._walked: dict[int, set[str]] = {}  # comparison index -> options the daemon confirmed walked
        self._vote_time: float | None = None
        self._state_pub: zenoh.Publisher | None = None
        self._event_pub: zenoh.Publisher | None = None

    def connect(self, state: zenoh.Publisher, event: zenoh.Publisher) -> None:
        """Publish on these from now on (``session_state`` and ``session_event``)."""
        self._state_pub, self._event_pub = state, event

    def disconnect(self) -> None:
        """The Zenoh session is closed: only ``on_progress`` hears of the state."""
        self._state_pub = self._event_pub = None

    def walked(self, idx: int) -> set[str]:
        """Options of comparison ``idx`` the daemon confirmed walked."""
        return set(self._walked.get(idx, set()))

    def confirm_walked(self, idx: int, option: str) -> None:
        self._walked.setdefault(idx, set()).add(option)

    def forget_walked(self, idx: int) -> None:
        """Comparison ``idx`` is walked again from its start: no option counts walked."""
        self._walked.pop(idx, None)

    def vote_stored(self) -> None:
        """A vote was stored: the wearer's wait for the next trial starts."""
        self._vote_time = time.monotonic()

    def trial_applied(self) -> None:
        """The next trial is applied: the wait since the last stored vote is one timing."""
        if self._vote_time is not None:
            self.timings.append(time.monotonic() - self._vote_time)
            self._vote_time = None

    def publish_state(self, cur: Comparison | None) -> wire.SessionState:
        """The state now, with ``cur`` as the comparison shown (None: between or after them)."""
        r = self.runner()
        state = wire.SessionState(
            session_id=r.session_id,
            wearer=r.info["wearer"][:100],
            speed_mps=r.info["speed_mps"],
            phase=self.phase,
            iteration=cur.idx if cur else r.total,
            total=r.total,
            votes_stored=r.votes_stored,
            option_a=Profile.of(cur.a) if cur else None,
            option_b=Profile.of(cur.b) if cur else None,
            past=[Profile.of(x) for x in r.past_proposals()[-wire.MAX_PAST :]],
            validation=cur is not None and cur.kind == "val",
            va=r.va() if r.done else None,
            best=Profile.of(r.best()) if r.votes_stored >= r.n_opt else None,
            message=self.message[: wire.MAX_TEXT],
            stopping=r.stopping_text[: wire.MAX_TEXT],
            walked=sorted(self._walked.get(cur.idx, set())) if cur else [],
            strides_walked=self.trial_strides,
            strides_needed=self.s.settle_strides + self.s.strides_per_trial,
            strides_settle=self.s.settle_strides,
            walking_s=self.clock.walked_s,
            walking_budget_s=self.s.walking_budget_s,
            break_remaining_s=self.break_remaining_s,
        )
        if self._state_pub is not None:
            try:
                self._state_pub.put(wire.encode(state))
            except Exception as err:  # noqa: BLE001 - a closing session: the session itself goes on
                log.error("session state not published: %s", err)
        if self.on_progress:
            self.on_progress(state)
        return state

    def publish_end(self) -> None:
        """Say on the wire that a session that is not done ends here (the service closes:
        stopped, interrupted or its lease lost): phase ``stopped``, so a panel lets go of its
        banners. Nothing when no session was attached or it is done."""
        try:
            r = self.runner()
        except wire.Refused:
            return
        if self.phase in ("done", "stopped"):
            return
        self.phase = "stopped"
        self.message = f"stopped: {r.votes_stored} votes stored; the same `exo session run` command resumes it"
        try:
            self.publish_state(None)
        except Exception as err:  # noqa: BLE001 - closing goes on whatever the store says
            log.error("session end not published: %s", err)

    def publish_event(
        self, kind: str, iteration: int, option: str = "", params: Profile | None = None, choice: str = "", va: float | None = None
    ) -> None:
        """Publish a :class:`exo_protocol.wire.SessionEvent` (recorders write it); never fails the session.

        A validation pair's event says it is one, never which option is the optimized one."""
        r = self.runner()
        try:
            msg = wire.SessionEvent(
                kind=kind,
                session_id=r.session_id,
                wearer=r.info["wearer"][:100],
                speed_mps=float(r.info["speed_mps"]),
                iteration=iteration,
                validation=kind != "done" and iteration >= r.n_opt,
                option=option,
                params=params,
                choice=choice,
                va=va,
                t_wall=time.time(),
            )
            if self._event_pub is not None:
                self._event_pub.put(wire.encode(msg))
        except Exception as err:  # noqa: BLE001 - an event that cannot be sent is only logged
            log.error("session event %s not published: %s", kind, err)
