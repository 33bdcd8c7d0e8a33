"""What interrupts a session's waits: the service was stopped, or the session is to pause."""

from __future__ import annotations


class SessionStopped(Exception):
    """The service was closed while the session ran; every stored vote stays stored."""


class Paused(Exception):
    """A trial interrupted to pause the session; ``str()`` says why.

    ``assist`` is what assists meanwhile (``table`` or ``off``); ``until`` what ends the pause:
    ``resume`` (the clinician's control) or ``speed`` (the daemon's speed back in range).
    """

    def __init__(self, why: str, assist: str, until: str) -> None:
        super().__init__(why)
        self.assist, self.until = assist, until


class ComparisonSplit(Exception):
    """A rest (a break or a pause) fell between or during a comparison's two options: the
    wearer would compare one option before the rest with the other after it, so the
    comparison is walked again from option A."""
