"""Walking one option of a comparison: applied on the daemon, walked until it confirms the strides."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from exo_pbbo.session.breaks import GO_ON, NOT_RESUMED, Breaks
from exo_pbbo.session.controls import Controls
from exo_pbbo.session.daemon_link import DaemonLink, DaemonUnavailable, TrialLost
from exo_pbbo.session.daemon_presence import DaemonPresence
from exo_pbbo.session.felt_torque import FeltTorque
from exo_pbbo.session.interrupts import ComparisonSplit, Paused, SessionStopped
from exo_pbbo.session.progress import Progress
from exo_pbbo.session.runner import Comparison, SessionRunner
from exo_pbbo.session.service_settings import ServiceSettings
from exo_pbbo.session.speed_check import SpeedCheck
from exo_pbbo.session.walking_clock import WalkingClock
from exo_protocol import wire
from exo_protocol.profile import Profile

log = logging.getLogger("exo.session")


class TrialWalker:
    """One trial: option A or B of a comparison, applied on the daemon and walked for
    ``settle_strides`` (not judged) then ``strides_per_trial`` strides (the felt torque recorded).

    Strides count only as the daemon confirms them for the trial it applied. A trial the daemon
    drops (the laptop was frozen past its lease, the daemon restarted) is applied again and
    walked from its start, at most ``trial_retries`` times; a pause (the clinician's, or the
    treadmill off the session's speed) or a break also starts it again. A fault, mid-trial or
    while paused (the apply refused ``in_fault``), pauses until the exo is reset and the session
    resumed. The clinician's
    ``next`` cuts a trial short and ``try`` asks for an option again; neither counts it walked.
    """

    def __init__(
        self,
        *,
        settings: ServiceSettings,
        link: Callable[[], DaemonLink],
        runner: Callable[[], SessionRunner],
        progress: Progress,
        felt: FeltTorque,
        clock: WalkingClock,
        speed: SpeedCheck,
        breaks: Breaks,
        presence: DaemonPresence,
        controls: Controls,
        stop: threading.Event,
    ) -> None:
        self.s, self.link, self.runner, self.progress, self.felt = settings, link, runner, progress, felt
        self.clock, self.speed, self.breaks, self.presence = clock, speed, breaks, presence
        self.controls, self.stop = controls, stop
        self._last_trial = ""  # the latest trial applied: the daemon's answer about it tells the exo's state

    def walk(self, cur: Comparison, option: str, second: bool = False, note: str = "") -> np.ndarray:
        """Walk ``option`` ("A" or "B") of ``cur`` until the daemon confirms its strides; the felt
        curve (Nm on :data:`exo_pbbo.wearers.PHASE_GRID`). With ``second`` (the other option was
        walked just before), a break or pause before it ends raises :class:`ComparisonSplit`
        once the rest is over. ``note`` is the message shown while it is walked."""
        s, p = self.s, self.progress
        params = cur.a if option == "A" else cur.b
        p.current = cur
        runner = self.runner()
        label = f"session {runner.session_id} comparison {cur.idx + 1}/{runner.total} option {option}"
        attempt = 0
        while attempt < s.trial_retries:
            if self.breaks.take_if_due() and second:
                raise ComparisonSplit()
            try:
                trial_id = self.link().apply_trial(params, label)
            except wire.Refused as err:  # a fault while paused, in a break or between trials
                if err.code is not wire.Code.IN_FAULT or not self._last_trial:
                    raise
                self.breaks.pause(f"{NOT_RESUMED}: {GO_ON} to walk option {option} ({err})", "off", "fault", self._last_trial)
                if second:
                    raise ComparisonSplit() from None
                continue
            except DaemonUnavailable as err:
                p.message = f"option {option} could not be applied ({err}): trying again"
                log.warning(p.message)
                self.presence.wait_back()
                attempt += 1
                continue
            self._last_trial = trial_id
            self._applied(cur, option, params, attempt, note)
            try:
                self.wait_strides(trial_id, s.settle_strides, interruptible=False)
                self.felt.start()
                outcome = self.wait_strides(trial_id, s.settle_strides + s.strides_per_trial)
            except TrialLost as err:
                self.felt.stop()
                if err.ended_by in ("off", "fault"):  # hold until resumed (and, after a fault, reset)
                    if err.ended_by == "off":  # the clinician's `exo assist off` or the panel
                        self.breaks.pause("assistance was turned off: resume the session when the wearer is ready", "off", "resume")
                    else:
                        self.breaks.pause(f"fault: {GO_ON} to walk option {option} again; {err}", "off", "fault", trial_id)
                    if second:
                        raise ComparisonSplit() from None
                    continue
                p.message = f"the daemon dropped option {option} ({err}): walking it again from the start"
                log.warning(p.message)
                self.presence.wait_back()
                attempt += 1
                continue
            except Paused as paused:
                self.felt.stop()
                self.breaks.pause(str(paused), paused.assist, paused.until, trial_id)
                if second:
                    raise ComparisonSplit() from None
                continue  # the same option, walked again from its start
            curve = self.felt.stop()
            self.clock.save()
            if p.trial_strides >= s.settle_strides + s.strides_per_trial:  # "next" or "try" may cut it short
                p.confirm_walked(cur.idx, option)
            if outcome.startswith("try:"):
                self.controls.put(wire.SessionControl(op="try", option=outcome[-1]))
            return curve
        raise DaemonUnavailable(f"the daemon dropped option {option} {s.trial_retries} times: see its status events")

    def _applied(self, cur: Comparison, option: str, params: list[float], attempt: int, note: str = "") -> None:
        """Tell the panel and the recorders that ``option`` of ``cur`` is applied (``attempt``: 0 the first time)."""
        p = self.progress
        p.publish_event("applied", cur.idx, option=option, params=Profile.of(params))
        p.trial_applied()
        p.phase = f"trial_{option}"
        p.trial_strides = 0
        p.message = note if attempt == 0 else f"option {option} applied again: {p.message}"
        p.publish_state(cur)

    def wait_strides(self, trial_id: str, n: int, interruptible: bool = True) -> str:
        """Wait until the daemon confirms ``n`` strides on ``trial_id``; returns 'done', 'next'
        or 'try:A'/'try:B'. :class:`TrialLost` if the daemon no longer applies it,
        :class:`Paused` to pause."""
        deadline = time.monotonic() + self.s.stride_timeout_s
        link, p = self.link(), self.progress
        while True:
            c = self._next_control(interruptible)
            if c is not None:
                return "next" if c.op == "next" else f"try:{c.option}"
            if self.stop.is_set():
                raise SessionStopped()
            link.check_lease()
            try:
                walked = link.walked(trial_id)
            except DaemonUnavailable as err:  # unconfirmed strides are not counted: walk it again
                raise TrialLost(f"its progress could not be read: {err}") from None
            self.clock.poll(time.monotonic())
            if walked.strides != p.trial_strides:
                self._check_speed(walked.speed_mps)
                p.trial_strides = walked.strides
                if p.current is not None and p.phase.startswith("trial_"):
                    p.publish_state(p.current)
            if walked.strides >= n:
                return "done"
            if time.monotonic() > deadline:
                raise DaemonUnavailable(f"no strides for {self.s.stride_timeout_s:g} s: is the wearer walking, the daemon assisting?")
            if not self.presence.alive:
                raise TrialLost("the daemon's presence went away")
            self.stop.wait(0.1)

    def _next_control(self, interruptible: bool) -> wire.SessionControl | None:
        """A try/next control if one waits (and ``interruptible``); a pause raises :class:`Paused`."""
        c = self.controls.take()
        if c is None:
            return None
        if c.op == "pause":
            raise Paused("paused by the clinician", c.option or self.s.break_assist, "resume")
        if c.op == "resume":
            return None  # nothing is paused
        if not interruptible:
            self.controls.put(c)  # for the trial's counted strides
            return None
        return c

    def _check_speed(self, speed_mps: float | None) -> None:
        """:class:`Paused` once the daemon's speed has been off the session's for ``speed_strides`` strides."""
        why = self.speed.off_speed(speed_mps, float(self.runner().info["speed_mps"]))
        if why is not None:
            raise Paused(why, self.s.break_assist, "speed")
