"""The wearer's rests: a break once enough walking is done, and pauses mid-trial."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from exo_pbbo.session.controls import Controls
from exo_pbbo.session.daemon_link import DaemonLink, TrialLost
from exo_pbbo.session.interrupts import SessionStopped
from exo_pbbo.session.progress import Progress
from exo_pbbo.session.runner import SessionRunner
from exo_pbbo.session.service_settings import ServiceSettings
from exo_pbbo.session.speed_check import SpeedCheck
from exo_pbbo.session.walking_clock import WalkingClock
from exo_protocol import wire
from exo_protocol.units import duration_words

log = logging.getLogger("exo.session")

#: what a clinician does after a fault: a reset clears it, only a resume starts the trial's torque again
GO_ON = "reset the exo (`exo assist reset` or the panel), then resume the session (`exo session resume` or the panel)"
#: how the session's message begins when it does not go on at a resume because the exo is in fault
NOT_RESUMED = "still in fault, so not resumed"


class Breaks:
    """Breaks (``walking_budget_s`` of walking, then ``break_s`` of rest) and pauses (asked by
    the clinician, or the treadmill off the session's speed). Meanwhile the daemon assists as
    ``break_assist`` says (``table`` or ``off``); the trial interrupted is walked again from its
    start afterwards. Every wait ends with :class:`SessionStopped` once ``stop`` is set.
    """

    def __init__(
        self,
        settings: ServiceSettings,
        link: Callable[[], DaemonLink],
        runner: Callable[[], SessionRunner],
        progress: Progress,
        clock: WalkingClock,
        speed: SpeedCheck,
        controls: Controls,
        stop: threading.Event,
    ) -> None:
        self.s, self.link, self.runner, self.progress = settings, link, runner, progress
        self.clock, self.speed, self.controls, self.stop = clock, speed, controls, stop

    def take_if_due(self) -> bool:
        """A rest once ``walking_budget_s`` of walking is done: assistance as ``break_assist``,
        a countdown of ``break_s``, then on at once (``auto``) or at ``resume`` (``manual``).
        True if a break was taken."""
        s, p = self.s, self.progress
        if not s.walking_budget_s or self.clock.walked_s < s.walking_budget_s:
            return False
        self._assist(s.break_assist, "break")
        p.phase = "break"
        p.message = f"break: {duration_words(self.clock.walked_s)} walked; rest {duration_words(s.break_s)}"
        log.warning(p.message)
        end = time.monotonic() + s.break_s
        while (left := end - time.monotonic()) > 0:
            if self.stop.is_set():
                raise SessionStopped()
            p.break_remaining_s = left
            p.publish_state(p.current)
            self.link().check_lease()
            c = self.controls.take(min(1.0, left))  # other controls than resume mean nothing in a break
            if c is not None and c.op == "resume":
                break
        p.break_remaining_s = None
        self.clock.reset()
        if s.break_resume == "manual":
            self.pause("break over: resume when the wearer is ready", s.break_assist, "resume")
        return True

    def pause(self, why: str, assist: str, until: str, trial_id: str | None = None) -> None:
        """Pause: assistance ``table`` or ``off`` meanwhile, until a ``resume`` control or, for
        ``until == "speed"``, until the daemon's speed on ``trial_id`` is back within the margin
        for :attr:`SpeedCheck.RESUME_STRIDES` strides. For ``until == "fault"`` (a fault ended
        ``trial_id``, or refused the next one) only a ``resume`` goes on, and only once the exo is
        out of fault: a ``resume`` while the daemon's answer about ``trial_id`` says ``fault`` is
        answered with a message, not obeyed. A reset alone never starts torque again. A ``try``
        asked meanwhile is done once resumed."""
        p = self.progress
        p.phase, p.message = "paused", why
        log.warning("session paused: %s", why)
        if until != "speed":  # the wearer keeps walking the trial while the treadmill is set right
            self._assist(assist, "session paused")
        p.publish_state(p.current)
        good, last_strides = 0, -1
        target = float(self.runner().info["speed_mps"])
        held: list[wire.SessionControl] = []  # put back only once resumed: taken again at once, they would spin this loop
        while not self.stop.is_set():
            c = self.controls.take(0.1)
            if c is not None:
                if c.op == "resume" and until == "fault" and trial_id is not None and self.link().exo_state(trial_id) == "fault":
                    p.message = f"{NOT_RESUMED}: {why}"
                    log.warning("session paused: %s", p.message)
                    p.publish_state(p.current)
                elif c.op == "resume":
                    break
                if c.op == "try":
                    held.append(c)
            self.link().check_lease()
            if until == "speed" and trial_id is not None:
                try:
                    w = self.link().walked(trial_id)
                except TrialLost:
                    break
                if w.strides != last_strides:
                    last_strides = w.strides
                    good = good + 1 if self.speed.in_range(w.speed_mps, target) else 0
                    if good >= SpeedCheck.RESUME_STRIDES:
                        break
        else:
            raise SessionStopped()
        for c in held:
            self.controls.put(c)
        p.message = "resumed: the option is walked again from its start"
        self.clock.restart()

    def _assist(self, assist: str, label: str) -> None:
        """Assist with the table (``assist == "table"``) or not at all meanwhile; off if the exo
        is in fault (the table is refused then, and no torque is what a fault commands anyway)."""
        try:
            self.link().command("apply", wire.Apply(mode="table" if assist == "table" else "off", label=label))
        except wire.Refused as err:
            if err.code is not wire.Code.IN_FAULT:
                raise
            self.link().command("apply", wire.Apply(mode="off", label=label))
