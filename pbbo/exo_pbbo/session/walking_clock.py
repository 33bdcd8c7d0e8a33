"""How long the wearer has walked since their last rest."""

from __future__ import annotations

import time
from collections.abc import Callable


def walked_before(walked_s: float, last_walk: float | None, now: float, break_s: float) -> float:
    """Seconds of walking a new session starts from: ``walked_s`` stored at ``last_walk`` (s,
    Unix time) still counts unless the wearer has rested ``break_s`` since, or it was another
    (local) day."""
    if last_walk is None or now - last_walk >= break_s:
        return 0.0
    if time.localtime(last_walk)[:3] != time.localtime(now)[:3]:
        return 0.0
    return max(0.0, walked_s)


class WalkingClock:
    """Seconds walked since the last rest, counted at the session's polls of a trial's strides.

    Each poll adds the time since the one before, at most :attr:`MAX_STEP_S`: the time between
    two trials (a vote, applying the next option) and a poll that hung are not walking.
    :meth:`save` hands the figure to ``on_save`` (the wearer's record in the store), so that
    the next session of the day goes on from it.
    """

    MAX_STEP_S = 1.0

    def __init__(self, walked_s: float = 0.0) -> None:
        self.walked_s = walked_s
        self._last: float | None = None
        self.on_save: Callable[[float], None] | None = None

    def poll(self, now: float) -> None:
        """A poll at ``now`` (s, monotonic) while the wearer walks a trial."""
        if self._last is not None:
            self.walked_s += min(now - self._last, self.MAX_STEP_S)
        self._last = now

    def restart(self) -> None:
        """After a pause: counting goes on from the next poll, the pause not counted."""
        self._last = None

    def reset(self) -> None:
        """After a break: from zero, at the next poll."""
        self.walked_s = 0.0
        self._last = None
        self.save()

    def save(self) -> None:
        """Hand the seconds walked to ``on_save``, if set."""
        if self.on_save is not None:
            self.on_save(self.walked_s)
