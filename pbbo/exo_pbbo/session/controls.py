"""The clinician's controls of a running session (``session/control``), in the order they came."""

from __future__ import annotations

import queue
from collections.abc import Callable

from exo_protocol import wire

#: the phases a ``resume`` ends (a pause, or a break cut short)
RESUMABLE = ("paused", "break")


class Controls:
    """``next`` (cut the trial short), ``try`` A/B again, ``pause`` and ``resume``, queued.

    The panel's queries arrive on a Zenoh thread (:meth:`on_query`); the session takes them
    at its waits (:meth:`take`), and puts back the ones it serves later.
    """

    def __init__(self, phase: Callable[[], str] | None = None) -> None:
        self._queue: queue.Queue[wire.SessionControl] = queue.Queue()
        self._phase = phase  # the session's phase now (Progress.phase), to refuse a resume with nothing to resume

    def on_query(self, payload: bytes | None) -> bytes:
        """The ``session/control`` queryable: queue the control, acknowledge it. A ``resume``
        while nothing is paused (nor on a break) is refused (``stale``), saying what the session
        is doing, so the clinician who sent it is not told it went on."""
        msg = wire.decode_as(payload, wire.SessionControl)
        phase = self._phase() if self._phase is not None else ""
        if msg.op == "resume" and phase and phase not in RESUMABLE:
            raise wire.Refused(wire.Code.STALE, f"nothing is paused: the session is {phase.replace('trial_', 'walking option ')}")
        self._queue.put(msg)
        return wire.ok_reply()

    def put(self, control: wire.SessionControl) -> None:
        self._queue.put(control)

    def take(self, wait_s: float = 0.0) -> wire.SessionControl | None:
        """The oldest control, waiting up to ``wait_s`` (s) for one; None if none came."""
        try:
            return self._queue.get(timeout=wait_s) if wait_s > 0 else self._queue.get_nowait()
        except queue.Empty:
            return None
