"""Condition marks: how a study protocol says "No Exo starts now" so that every recording hears it.

The clinic's condition protocol (``exo protocol run``) calls, for each timed condition::

    with ConditionMarker(session, device_id, wearer="AB01") as marks:   # an open Zenoh session
        marks.start("No Exo", speed_mps=1.0, planned_s=300)
        ...                                  # 5 minutes of walking
        marks.end("No Exo", speed_mps=1.0)

Each call publishes a :class:`exo_protocol.wire.ConditionMark` on ``exo/<id>/study/condition``
(any recorder subscribed, on the laptop or the exo, writes it into its MCAP) and, if a
local :class:`~exo_protocol.recording.recorder.Recorder` is given, records it there directly.
The mark's ``t_wall`` is taken when the call is made. Condition names are free text
(at most 64 characters); the analysis compares against ``"No Exo"`` and ``"Assist Off"``
(:data:`exo_protocol.wire.CONDITIONS`).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, TypedDict, Unpack

from exo_protocol import schema, wire
from exo_protocol.recording.recorder import Recorder

if TYPE_CHECKING:
    import zenoh


class MarkFields(TypedDict, total=False):
    """The optional keywords of :meth:`ConditionMarker.mark`."""

    speed_mps: float | None
    label: str
    planned_s: float | None
    t_wall: float | None


class ConditionMarker:
    """Publishes condition marks for one device (and records them locally if given a recorder)."""

    def __init__(self, session: zenoh.Session | None, device_id: str, *, wearer: str = "", recorder: Recorder | None = None) -> None:
        self.session = session
        self.key = wire.keys(device_id).condition
        self.wearer = wearer
        self.recorder = recorder
        self._pub: zenoh.Publisher | None = None
        self.sent: list[wire.ConditionMark] = []

    def __enter__(self) -> ConditionMarker:
        if self.session is not None:
            self._pub = self.session.declare_publisher(self.key)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pub is not None:
            self._pub.undeclare()
            self._pub = None

    def mark(self, condition: str, edge: str, *, speed_mps: float | None = None, label: str = "",
             planned_s: float | None = None, t_wall: float | None = None) -> wire.ConditionMark:  # fmt: skip
        """Publish (and record) one mark; raises :class:`exo_protocol.wire.ProtocolError` for a bad one."""
        mark = wire.ConditionMark(condition=condition, edge=edge, t_wall=time.time() if t_wall is None else t_wall,
                                  wearer=self.wearer, speed_mps=speed_mps, label=label, planned_s=planned_s)  # fmt: skip
        schema.check(mark, wire.ProtocolError)
        payload = wire.encode(mark)
        if self.session is not None:
            if self._pub is not None:
                self._pub.put(payload)
            else:
                self.session.put(self.key, payload)
        if self.recorder is not None:
            self.recorder.record(mark)
        self.sent.append(mark)
        return mark

    def start(self, condition: str, **kw: Unpack[MarkFields]) -> wire.ConditionMark:
        """The condition starts now (keywords as :meth:`mark`)."""
        return self.mark(condition, "start", **kw)

    def end(self, condition: str, **kw: Unpack[MarkFields]) -> wire.ConditionMark:
        """The condition ends now (keywords as :meth:`mark`)."""
        return self.mark(condition, "end", **kw)
