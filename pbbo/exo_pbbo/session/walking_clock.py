"""How long the wearer has walked since the last break."""

from __future__ import annotations


class WalkingClock:
    """Seconds walked since the last break, counted at the session's polls of a trial's strides.

    Each poll adds the time since the one before, at most :attr:`MAX_STEP_S`: the time between
    two trials (a vote, applying the next option) and a poll that hung are not walking.
    """

    MAX_STEP_S = 1.0

    def __init__(self) -> None:
        self.walked_s = 0.0
        self._last: float | None = None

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
