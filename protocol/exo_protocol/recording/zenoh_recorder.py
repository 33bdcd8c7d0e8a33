"""The laptop-side recorder: subscribes to every stream of one device over Zenoh and records it.

Each key of :func:`exo_protocol.wire.keys` that carries a stream (telemetry, status, gait events,
session state and events, condition marks, heart rate) gets a callback subscriber; each
payload is decoded strictly (:func:`exo_protocol.wire.decode`) and handed to
:meth:`exo_protocol.recording.recorder.Recorder.record`, which only queues it. A payload the
decoder refuses is counted and its reason kept in the recording's health records.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import zenoh

from exo_protocol import wire
from exo_protocol.recording.recorder import Recorder
from exo_protocol.zenoh_session import close_session, make_config, set_up_or_close

log = logging.getLogger("exo.recording")

#: The keys recorded, and the message each carries.
STREAMS: dict[str, type[wire.Message]] = {
    "telemetry": wire.Telemetry,
    "status": wire.Status,
    "gait": wire.GaitEvents,
    "session_state": wire.SessionState,
    "session_event": wire.SessionEvent,
    "condition": wire.ConditionMark,
    "heart_rate": wire.HeartRate,
}


class ZenohRecorder:
    """Records one device's streams into ``recorder`` while open (use as a context manager)."""

    def __init__(
        self,
        recorder: Recorder,
        device_id: str = "exo1",
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        mode: str = "peer",
        lease_ms: int = 3000,
        zenoh_config: str | None = None,
        session: zenoh.Session | None = None,
    ) -> None:
        self.recorder = recorder
        self.keys = wire.keys(device_id)
        # Listening too (an ephemeral loopback port) lets other laptop-side peers (the condition
        # protocol, the heart-rate bridge) reach this recorder directly through zenoh's gossip.
        self._conf = (
            mode,
            ["tcp/127.0.0.1:0"] if listen is None else listen,
            ["tcp/127.0.0.1:7447"] if connect is None else connect,
            lease_ms,
            zenoh_config,
        )
        self.session: zenoh.Session | None = session
        self._own_session = session is None
        self._decl: list[zenoh.Subscriber[None]] = []
        self.received: dict[str, int] = {k: 0 for k in STREAMS}

    def open(self) -> ZenohRecorder:
        if self.session is None:
            mode, listen, connect, lease, conf_file = self._conf
            self.session = zenoh.open(make_config(mode, listen, connect, False, lease, conf_file))
        set_up_or_close(self._declare, self.close)
        return self

    def _declare(self) -> None:
        z = self.session
        assert z is not None
        for name, cls in STREAMS.items():
            self._decl.append(z.declare_subscriber(getattr(self.keys, name), self._handler(name, cls)))

    def _handler(self, name: str, cls: type[wire.Message]) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            recv_wall, recv_mono = time.time(), time.monotonic()
            try:
                msg = wire.decode(sample.payload.to_bytes(), cls)
            except wire.ProtocolError as err:
                self.recorder.note_rejected(f"{name}: {err}")
                return
            self.received[name] += 1
            self.recorder.record(msg, recv_wall, recv_mono)

        return on_sample

    def close(self) -> None:
        if self._own_session:
            close_session(self.session, self._decl)
            self.session = None
        else:
            for d in self._decl:
                try:
                    d.undeclare()
                except Exception:  # noqa: BLE001 - gone with its session
                    pass
            self._decl.clear()

    def __enter__(self) -> ZenohRecorder:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()
