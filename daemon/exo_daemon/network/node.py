"""The daemon's network side: liveliness, telemetry, status and table publishers, command queryables.

Nothing here is in the control tick's path: the loop offers samples to a bounded queue
(:class:`exo_daemon.control.observers.QueueObserver`, dropping when full) and a publisher thread
sends them in batches, best effort with congestion control DROP. Commands arrive on
Zenoh's callback threads (:mod:`exo_daemon.network.commands`); each is decoded strictly,
checked, and either applied or refused with a reply that says why; a refused command
changes nothing, and no input reaches a traceback (:mod:`exo_protocol.zenoh_guard`). Every
published message is kept under the wire's limits by construction: events and warnings
are cut to their length, the table has its own key instead of riding on each status.

If the laptop's liveliness token disappears while a trial profile is applied, the
daemon falls back to the table (or to off, ``network.on_laptop_lost``) and says so in
its status events. Outdoor assistance with the table needs no laptop at all.
"""

from __future__ import annotations

import functools
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Unpack

import zenoh

from exo_daemon.control.active_profile import ActiveProfile
from exo_daemon.control.loop import ControlLoop
from exo_daemon.control.observers import QueueObserver, TickSample
from exo_daemon.control.table_file import ProfileTables
from exo_daemon.network.commands import Commands
from exo_daemon.network.recordings import RecordingShelf
from exo_daemon.network.remote_stream import RemoteStream
from exo_daemon.network.trials import TrialTracker
from exo_daemon.settings import ExoConfig
from exo_protocol import wire
from exo_protocol.config_loader import config_file
from exo_protocol.zenoh_guard import queryable
from exo_protocol.zenoh_session import Declaration, SessionOptions, close_session, open_session, set_up_or_close

if TYPE_CHECKING:
    from exo_protocol.recording.recorder import Recorder

log = logging.getLogger("exo.net")


def sample_row(s: TickSample) -> list[float | None]:
    L, R = s.legs["left"], s.legs["right"]
    return [
        round(s.t, 4),
        None if s.phase is None else round(s.phase, 2),
        None if s.cycle_time is None else round(s.cycle_time, 4),
        None if s.speed is None else round(s.speed, 4),
        round(L.q, 4), round(R.q, 4),
        round(L.tau_d, 3), round(R.tau_d, 3),
        round(L.tau_hat, 3), round(R.tau_hat, 3),
        round(L.u, 3), round(R.u, 3),
        round(L.current, 3), round(R.current, 3),
        None if L.temperature != L.temperature else round(L.temperature, 1),
        None if R.temperature != R.temperature else round(R.temperature, 1),
        None if L.tau_true is None else round(L.tau_true, 3),
        None if R.tau_true is None else round(R.tau_true, 3),
        s.speed_true,
        round(L.qd, 4), round(R.qd, 4),
    ]  # fmt: skip


def _clip(text: str, limit: int = wire.MAX_TEXT) -> str:
    """``text`` cut to what a status field may carry (a reason from the network can be long)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


class DaemonNode:
    def __init__(
        self,
        cfg: ExoConfig,
        loop: ControlLoop,
        profile: ActiveProfile,
        table_path: Path | None = None,
        warnings: list[str] | None = None,
        tables: ProfileTables | None = None,
        extra: dict[str, Callable[[bytes | None], bytes]] | None = None,
        **session_overrides: Unpack[SessionOptions],
    ) -> None:
        """The Zenoh side of one daemon; ``table_path`` is where table changes are saved,
        ``warnings`` the problems found at start (published in every status), ``tables`` every
        wearer's table (default: the active profile's table as the default table);
        ``extra`` more queryables, by key under ``exo/<device>/`` (the simulated treadmill);
        ``session_overrides`` replace what ``cfg.network`` gives :func:`~exo_protocol.zenoh_session.open_zenoh`."""
        self.cfg = cfg
        self.net = cfg.network
        self.loop = loop
        self.profile = profile
        self.table_path = Path(table_path or config_file("profiles.yaml"))
        self.keys = wire.keys(cfg.device_id)
        self.queue = QueueObserver(self.net.telemetry_queue)
        self._every = self.net.telemetry_every
        self._tick = 0
        self.events: deque[str] = deque(maxlen=wire.MAX_EVENTS)
        self.warnings = [_clip(w) for w in (warnings or [])][: wire.MAX_EVENTS]
        self.laptop_present = False
        self.trials = TrialTracker()
        self._stop = threading.Event()
        self._status_dirty = threading.Event()
        self._table_dirty = threading.Event()
        self._table_dirty.set()  # published once at start
        tables = tables or ProfileTables(profile.table, {})
        self.commands = Commands(
            cfg, loop, profile, self.trials, tables, self.table_path, self.event, self._status_dirty.set, self._table_dirty.set
        )
        self._session_overrides = session_overrides
        self._extra = extra or {}
        self.session: zenoh.Session | None = None
        self._decl: list[Declaration] = []
        self._thread: threading.Thread | None = None
        self.published = 0
        self.started = time.time()  # with the pid in every status: a panel tells a restart by them
        # Gait events seen on any tick (telemetry keeps only every few): (leg, t, cycle s, cycles).
        self._gait: deque[tuple[str, float, float | None, int]] = deque(maxlen=200)
        # An optional on-exo recorder (exo_protocol.recording): gets every message this node publishes.
        self.recorder: Recorder | None = None
        self.shelf = RecordingShelf(self._recordings_folder, self._writing)

    # The loop calls this every tick: count trial strides, decimate, hand over without blocking.
    def offer(self, sample: TickSample) -> None:
        if self.trials.on_tick(sample, self.loop.gait["left"].n_cycles):
            self.profile.set_off()  # the ended trial's profile: never torque again without an apply
        self._tick += 1
        if self._tick % self._every == 0:
            self.queue.offer(sample)
        if sample.gait_event:
            for leg, g in self.loop.gait.items():
                if g.last_event == sample.t:
                    self._gait.append((leg, sample.t, g.last_cycle_time, g.n_cycles))

    def event(self, text: str) -> None:
        stamp = self.loop.last_sample.t if self.loop.last_sample else 0.0
        self.events.append(_clip(f"t={stamp:.2f}s {text}"))
        log.warning(_clip(text))
        self._status_dirty.set()

    @property
    def label(self) -> str:
        return self.commands.label

    # --- lifetime -----------------------------------------------------------------------
    def start(self) -> DaemonNode:
        self.session = open_session(self.net, **self._session_overrides)
        set_up_or_close(self._declare, self.close)
        return self

    def _declare(self) -> None:
        s = self.session
        assert s is not None  # opened by start()
        c = self.commands
        self._decl = [
            s.liveliness().declare_token(self.keys.alive),
            s.declare_queryable(self.keys.apply, queryable(c.apply, log, "cmd/apply", with_source=True)),
            s.declare_queryable(self.keys.table, queryable(c.table, log, "cmd/table", with_source=True)),
            s.declare_queryable(self.keys.state, queryable(c.state, log, "cmd/state")),
            s.declare_queryable(self.keys.estop, queryable(c.estop, log, "cmd/estop")),
            s.declare_queryable(self.keys.trial, queryable(c.trial, log, "cmd/trial")),
            s.declare_queryable(self.keys.wearer, queryable(c.wearer, log, "cmd/wearer", with_source=True)),
            s.declare_queryable(self.keys.lease, queryable(c.lease_request, log, "cmd/lease", with_source=True)),
            s.declare_queryable(self.keys.recording, queryable(self.shelf.handle, log, "cmd/recording")),
            s.liveliness().declare_subscriber(self.keys.laptop_alive, self._on_laptop, history=True),
            *(s.declare_queryable(f"exo/{self.cfg.device_id}/{k}", queryable(h, log, k)) for k, h in self._extra.items()),
        ]
        # Telemetry at the lowest priority, status above it: on a link that telemetry fills,
        # Zenoh sends the status (state, faults, e-stop) and command replies first.
        drop, low = zenoh.CongestionControl.DROP, zenoh.Priority.DATA_LOW
        self._pub_tel = s.declare_publisher(self.keys.telemetry, congestion_control=drop, priority=low)
        self._pub_remote = s.declare_publisher(self.keys.remote_telemetry, congestion_control=drop, priority=low)
        urgent = zenoh.Priority.INTERACTIVE_HIGH
        self._pub_status = s.declare_publisher(self.keys.status, congestion_control=drop, priority=urgent, express=True)
        self._pub_table = s.declare_publisher(self.keys.table_state, priority=zenoh.Priority.DATA_HIGH)
        self._pub_gait = s.declare_publisher(self.keys.gait, priority=zenoh.Priority.DATA_HIGH)
        self.loop.observers.append(self)
        self._thread = threading.Thread(target=self._publish_forever, name="exo-telemetry", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self in self.loop.observers:
            self.loop.observers.remove(self)
        close_session(self.session, self._decl)
        self.session = None

    def __enter__(self) -> DaemonNode:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _writing(self) -> Path | None:
        """The file the on-exo recorder is writing now (None: none, or it has stopped)."""
        rec = self.recorder
        return rec.path if rec is not None and not rec.stopped else None

    def _recordings_folder(self) -> Path | None:
        if self.net.recordings_folder:
            return Path(self.net.recordings_folder)
        return self.recorder.path.parent if self.recorder is not None else None

    # --- publishing ---------------------------------------------------------------------
    def status_message(self) -> wire.Status:
        s = self.loop.last_sample
        speed = s.speed if s else None
        params: wire.Profile | None = self.profile.trial
        if params is None and self.profile.mode == "table" and speed is not None and len(self.profile.table):
            params = self.profile.table.params_at(speed)
        trial_id, trial_strides = self.trials.current
        lease = self.commands.lease.current()
        faults = self.loop.supervisor.fault_list()[: wire.MAX_EVENTS]
        return wire.Status(
            device_id=self.cfg.device_id,
            state=s.state if s else "off",
            faults=[_clip(f.describe()) for f in faults],
            fault_counts=[min(f.count, wire.MAX_COUNT) for f in faults],
            cycle_time=s.cycle_time if s else None,
            mode=self.profile.mode,
            params=params,
            label=self.commands.label,
            strides=self.loop.gait["left"].n_cycles,
            speed=speed,
            t=s.t if s else 0.0,
            laptop_present=self.laptop_present,
            events=list(self.events),
            trial_id=trial_id,
            trial_strides=trial_strides,
            warnings=list(self.warnings),
            wearer=self.commands.tables.selected,
            lease_holder=_clip(lease.holder) if lease else "",
            lease_session=lease.session_id if lease else 0,
            lease_wearer=lease.wearer if lease else "",
            pid=os.getpid(),
            started=self.started,
        )

    def _publish_forever(self) -> None:
        period = 1.0 / self.net.telemetry_rate_hz
        status_every = max(1, int(round(self.net.telemetry_rate_hz / self.net.status_rate_hz)))
        table_every = status_every * 25  # the table again every few seconds, for late subscribers
        remote = RemoteStream(self.net.remote_rate_hz) if self.net.remote_rate_hz > 0 else None
        remote_every = max(1, int(round(self.net.telemetry_rate_hz / self.net.remote_batch_hz)))
        n = 0
        last_dropped = 0
        positive = self.cfg.control.profile_positive  # how the torque columns map to the profile's convention
        # A fixed-rate schedule: waiting "period minus this batch's work" would add every
        # wake-up's lateness (this thread shares the GIL with the control thread) to the period.
        due = time.monotonic()
        while not self._stop.is_set():
            batch = self.queue.drain()
            if batch:
                dropped = self.queue.dropped - last_dropped
                last_dropped = self.queue.dropped
                clock_t, clock_wall = self.loop.clock.now(), time.time()
                rows = [sample_row(x) for x in batch]
                tel = wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=rows, dropped=dropped, clock_t=clock_t, clock_wall=clock_wall,
                                     profile_positive=positive)  # fmt: skip
                self._put(self._pub_tel, tel, functools.partial(wire.encode, tel, validate=False))
                self.published += len(batch)
                if remote is not None:
                    remote.offer(rows)
            if remote is not None and n % remote_every == 0 and remote.pending:
                far = wire.Telemetry(columns=remote.columns, rows=remote.take(), clock_t=self.loop.clock.now(), clock_wall=time.time(),
                                     profile_positive=positive)  # fmt: skip
                self._put(self._pub_remote, far, functools.partial(wire.encode, far, validate=False), record=False)
            if self._gait:
                self._publish_gait()
            n += 1
            if n % status_every == 0 or self._status_dirty.is_set():
                self._status_dirty.clear()
                self._put(self._pub_status, self.status_message())
            if n % table_every == 0 or self._table_dirty.is_set():
                self._table_dirty.clear()
                self._put(self._pub_table, self.commands.table_message())
            now = time.monotonic()
            due = due + period if now < due + period else now  # behind by a whole period: start afresh, no burst
            self._stop.wait(max(0.0, due - now))

    def _put(self, publisher: zenoh.Publisher, msg: wire.Message, encode: Callable[[], bytes] | None = None, record: bool = True) -> None:
        """Publish ``msg`` (and, with ``record``, hand its bytes to the on-exo recorder, if any);
        a message that breaks the wire's rules or a closing session is logged, never raised."""
        try:
            payload = encode() if encode is not None else wire.encode(msg)
            publisher.put(payload)
        except Exception as err:  # noqa: BLE001 - keep publishing whatever one message did
            log.error("%s not published: %s: %s", msg.TYPE, type(err).__name__, str(err)[:300])
            return
        if record and self.recorder is not None:
            self.recorder.record_raw(msg.TYPE, payload)

    def _publish_gait(self) -> None:
        events: list[wire.GaitEvent] = []
        while self._gait and len(events) < wire.MAX_EVENTS:
            leg, t, ct, n = self._gait.popleft()
            events.append(wire.GaitEvent(leg=leg, t=t, cycle_time=ct, phase_pct=self.cfg.gait.event_phase_pct, n=n))
        self._put(self._pub_gait, wire.GaitEvents(events=events, clock_t=self.loop.clock.now(), clock_wall=time.time()))

    # --- the laptop's presence ----------------------------------------------------------
    def _on_laptop(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            if not self.laptop_present:
                self.event("laptop connected")
            self.laptop_present = True
            return
        self.laptop_present = False
        self.commands.laptop_lost(self.net.on_laptop_lost)
