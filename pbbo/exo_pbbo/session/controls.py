"""The clinician's controls of a running session (``session/control``), in the order they came."""

from __future__ import annotations

import queue

from exo_protocol import wire


class Controls:
    """``next`` (cut the trial short), ``try`` A/B again, ``pause`` and ``resume``, queued.

    The panel's queries arrive on a Zenoh thread (:meth:`on_query`); the session takes them
    at its waits (:meth:`take`), and puts back the ones it serves later.
    """

    def __init__(self) -> None:
        self._queue: queue.Queue[wire.SessionControl] = queue.Queue()

    def on_query(self, payload: bytes | None) -> bytes:
        """The ``session/control`` queryable: queue the control, acknowledge it."""
        self._queue.put(wire.decode_as(payload, wire.SessionControl))
        return wire.ok_reply()

    def put(self, control: wire.SessionControl) -> None:
        self._queue.put(control)

    def take(self, wait_s: float = 0.0) -> wire.SessionControl | None:
        """The oldest control, waiting up to ``wait_s`` (s) for one; None if none came."""
        try:
            return self._queue.get(timeout=wait_s) if wait_s > 0 else self._queue.get_nowait()
        except queue.Empty:
            return None
