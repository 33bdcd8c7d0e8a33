"""Trials the daemon applied: an id per trial and the strides walked on it with assistance on.

The session service counts strides only through the daemon's own answer for the trial it
applied (``cmd/trial``), never through the status that any publisher could imitate; the
id ties an answer to one application of one profile, so a trial that was replaced, or
dropped when the laptop was lost, is never mistaken for the one being walked.
"""

from __future__ import annotations

import math
import secrets
import threading
from dataclasses import dataclass

from exo_daemon.control.observers import TickSample
from exo_protocol import wire


@dataclass
class _Trial:
    trial_id: str
    started_t: float  # s, loop clock
    strides: int = 0
    ended: str = ""  # why it is no longer applied ("" while applied)
    ended_by: str = ""  # what ended it, one of wire.TrialProgress.ended_by's choices


class TrialTracker:
    """Updated by the control thread every tick (:meth:`on_tick`, a few comparisons), read
    and changed by the network threads (:meth:`start`, :meth:`end`, :meth:`progress`)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._current: _Trial | None = None
        self._recent: dict[str, _Trial] = {}  # ended trials, newest last, for their last answer
        self._cycles: int | None = None
        self._now = 0.0
        self._state = "off"  # the supervisor's state at the last tick

    def start(self) -> str:
        """A new trial applied now; returns its id (ending the one before)."""
        trial = _Trial(secrets.token_hex(6), self._now)
        with self._lock:
            self._end_locked("replaced by another trial", "replaced")
            self._current = trial
        return trial.trial_id

    def end(self, why: str, by: str) -> None:
        """The applied trial (if any) is no longer applied: ``why`` in words, ``by`` what ended it
        (``mode``, ``off``, ``laptop_lost`` or ``fault``)."""
        with self._lock:
            self._end_locked(why, by)

    def _end_locked(self, why: str, by: str) -> None:
        if self._current is not None:
            self._current.ended, self._current.ended_by = why, by
            self._recent[self._current.trial_id] = self._current
            while len(self._recent) > 16:
                self._recent.pop(next(iter(self._recent)))
            self._current = None

    @property
    def current(self) -> tuple[str, int]:
        """(id, strides walked) of the applied trial, or ("", 0)."""
        t = self._current
        return ("", 0) if t is None else (t.trial_id, t.strides)

    def on_tick(self, sample: TickSample, left_cycles: int) -> bool:
        """Count a completed left gait cycle towards the applied trial while assisting with it.
        A fault ends the trial (``ended_by`` ``fault``); True on the tick it does."""
        self._now, self._state = sample.t, sample.state
        before, self._cycles = self._cycles, left_cycles
        t = self._current
        if t is not None and sample.state == "fault":
            why = f"the exo went into fault ({'; '.join(sample.faults) or 'see its status'})"
            self.end(why[: wire.MAX_TEXT], "fault")
            return True
        if t is not None and before is not None and left_cycles > before and sample.state == "assist" and sample.profile_mode == "trial":
            t.strides += left_cycles - before
        return False

    def progress(self, trial_id: str, speed_mps: float | None = None) -> wire.TrialProgress:
        """The daemon's answer about ``trial_id`` (with its speed estimate now, m/s); ``ValueError`` if it never applied it."""
        with self._lock:
            t = self._current if self._current is not None and self._current.trial_id == trial_id else self._recent.get(trial_id)
            if t is None:
                raise ValueError(f"no trial {trial_id!r} was applied here (or it ended long ago)")
            return wire.TrialProgress(
                trial_id=t.trial_id,
                applied=not t.ended,
                strides=t.strides,
                elapsed_s=max(0.0, self._now - t.started_t),
                why=t.ended,
                ended_by=t.ended_by,
                speed_mps=speed_mps if speed_mps is not None and math.isfinite(speed_mps) else None,
                state=self._state,
            )
