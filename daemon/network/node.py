"""The daemon's network side: liveliness, telemetry and status publishers, command queryables.

Nothing here is in the control tick's path: the loop offers samples to a bounded queue
(:class:`daemon.control.observers.QueueObserver`, dropping when full) and a publisher thread
sends them in batches, best effort with congestion control DROP. Commands arrive on
Zenoh's callback threads; each is decoded strictly (:mod:`shared.wire`), checked, and
either applied or refused with a reply that says why; a refused command changes nothing.

If the laptop's liveliness token disappears while a trial profile is applied, the
daemon falls back to the table (or to off, ``network.on_laptop_lost``) and says so in
its status events. Outdoor assistance with the table needs no laptop at all.
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

import yaml
import zenoh

from daemon.control.active_profile import ActiveProfile
from daemon.control.observers import QueueObserver, TickSample
from daemon.control.profile_table import ProfileTable
from shared import wire
from shared.config_loader import DEFAULT_CONFIG_DIR
from shared.zenoh_session import close_session, open_session, set_up_or_close

if TYPE_CHECKING:
    from shared.recording.recorder import Recorder

log = logging.getLogger("exo.net")


def sample_row(s: TickSample) -> list:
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


def write_table_atomically(table: ProfileTable, path: Path) -> None:
    """Write ``profiles.yaml`` so that a crash leaves either the old or the new file."""
    text = "# Written by the exo daemon; per-speed profiles [a1 %, b1 Nm, a2 %, b2 Nm, a3 %, b3 Nm].\n"
    text += yaml.safe_dump({"profiles": table.rows()}, sort_keys=False, default_flow_style=None)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".profiles-", suffix=".yaml")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class DaemonNode:
    def __init__(self, cfg, loop, profile: ActiveProfile, table_path: Path | None = None, **session_overrides) -> None:
        self.cfg = cfg
        self.net = cfg.network
        self.loop = loop
        self.profile = profile
        self.table_path = Path(table_path or DEFAULT_CONFIG_DIR / "profiles.yaml")
        self.keys = wire.keys(cfg.device_id)
        self.queue = QueueObserver(self.net.telemetry_queue)
        self._every = self.net.telemetry_every
        self._tick = 0
        self.events: deque[str] = deque(maxlen=20)
        self.label = ""
        self.laptop_present = False
        self._stop = threading.Event()
        self._status_dirty = threading.Event()
        self._session_overrides = session_overrides
        self.session: zenoh.Session | None = None
        self._decl: list = []
        self._thread: threading.Thread | None = None
        self.published = 0
        # Gait events seen on any tick (telemetry keeps only every few): (leg, t, cycle s, cycles).
        self._gait: deque[tuple[str, float, float | None, int]] = deque(maxlen=200)
        # An optional on-exo recorder (shared.recording): gets every message this node publishes.
        self.recorder: Recorder | None = None

    # The loop calls this every tick: decimate, then hand over without blocking.
    def offer(self, sample: TickSample) -> None:
        self._tick += 1
        if self._tick % self._every == 0:
            self.queue.offer(sample)
        if sample.gait_event:
            for leg, g in self.loop.gait.items():
                if g.last_event == sample.t:
                    self._gait.append((leg, sample.t, g.last_cycle_time, g.n_cycles))

    def event(self, text: str) -> None:
        stamp = self.loop.last_sample.t if self.loop.last_sample else 0.0
        self.events.append(f"t={stamp:.2f}s {text}")
        log.warning(text)
        self._status_dirty.set()

    # --- lifetime -----------------------------------------------------------------------
    def start(self) -> DaemonNode:
        self.session = open_session(self.net, **self._session_overrides)
        set_up_or_close(self._declare, self.close)
        return self

    def _declare(self) -> None:
        s = self.session
        assert s is not None  # opened by start()
        self._decl = [
            s.liveliness().declare_token(self.keys.alive),
            s.declare_queryable(self.keys.apply, self._guard(self._on_apply)),
            s.declare_queryable(self.keys.table, self._guard(self._on_table)),
            s.declare_queryable(self.keys.state, self._guard(self._on_state)),
            s.declare_queryable(self.keys.estop, self._guard(self._on_estop)),
            s.liveliness().declare_subscriber(self.keys.laptop_alive, self._on_laptop, history=True),
        ]
        self._pub_tel = s.declare_publisher(self.keys.telemetry, congestion_control=zenoh.CongestionControl.DROP)
        self._pub_status = s.declare_publisher(self.keys.status, congestion_control=zenoh.CongestionControl.DROP)
        self._pub_gait = s.declare_publisher(self.keys.gait)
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

    def __exit__(self, *exc) -> None:
        self.close()

    # --- publishing ---------------------------------------------------------------------
    def status_message(self) -> wire.Status:
        s = self.loop.last_sample
        speed = s.speed if s else None
        params = self.profile.trial_params
        if params is None and self.profile.mode == "table" and speed is not None:
            params = [float(v) for v in self.profile.table.lookup(speed)]
        return wire.Status(
            device_id=self.cfg.device_id,
            state=s.state if s else "off",
            faults=list(s.faults) if s else [],
            mode=self.profile.mode,
            params=params,
            label=self.label,
            strides=self.loop.gait["left"].n_cycles,
            speed=speed,
            t=s.t if s else 0.0,
            laptop_present=self.laptop_present,
            events=list(self.events),
            table=[wire.TableRow(**r) for r in self.profile.table.rows()],
        )

    def _publish_forever(self) -> None:
        period = 1.0 / self.net.telemetry_rate_hz
        status_every = max(1, int(round(self.net.telemetry_rate_hz / self.net.status_rate_hz)))
        n = 0
        last_dropped = 0
        # A fixed-rate schedule: waiting "period minus this batch's work" would add every
        # wake-up's lateness (this thread shares the GIL with the control thread) to the period.
        due = time.monotonic()
        while not self._stop.is_set():
            batch = self.queue.drain()
            if batch:
                dropped = self.queue.dropped - last_dropped
                last_dropped = self.queue.dropped
                clock_t, clock_wall = self.loop.clock.now(), time.time()
                msg = wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=[sample_row(x) for x in batch], dropped=dropped,
                                     clock_t=clock_t, clock_wall=clock_wall)  # fmt: skip
                payload = wire.encode(msg, validate=False)
                try:
                    self._pub_tel.put(payload)
                    self.published += len(batch)
                except Exception:  # a closing session: keep the loop alive
                    log.exception("telemetry publish failed")
                self._record(msg, payload)
            if self._gait:
                self._publish_gait()
            n += 1
            if n % status_every == 0 or self._status_dirty.is_set():
                self._status_dirty.clear()
                try:
                    status = self.status_message()
                    payload = wire.encode(status)
                    self._pub_status.put(payload)
                    self._record(status, payload)
                except Exception:
                    log.exception("status publish failed")
            now = time.monotonic()
            due = due + period if now < due + period else now  # behind by a whole period: start afresh, no burst
            self._stop.wait(max(0.0, due - now))

    def _publish_gait(self) -> None:
        events: list[wire.GaitEvent] = []
        while self._gait and len(events) < wire.MAX_EVENTS:
            leg, t, ct, n = self._gait.popleft()
            events.append(wire.GaitEvent(leg=leg, t=t, cycle_time=ct, phase_pct=self.cfg.gait.event_phase_pct, n=n))
        msg = wire.GaitEvents(events=events, clock_t=self.loop.clock.now(), clock_wall=time.time())
        payload = wire.encode(msg)
        try:
            self._pub_gait.put(payload)
        except Exception:
            log.exception("gait events publish failed")
        self._record(msg, payload)

    def _record(self, msg: wire.Message, payload: bytes) -> None:
        """Hand the published bytes to the on-exo recorder, if any (it queues them and returns)."""
        if self.recorder is not None:
            self.recorder.record_raw(msg.TYPE, payload)

    # --- commands -----------------------------------------------------------------------
    def _guard(self, handler):
        def on_query(query: zenoh.Query) -> None:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else None
                reply = handler(payload)
            except wire.ProtocolError as err:
                reply = wire.error_reply(err)
            except ValueError as err:  # refused on its merits (bounds, limits, state)
                reply = wire.error_reply(err)
            except Exception as err:  # never let a query kill a zenoh thread silently
                log.exception("command failed")
                reply = wire.error_reply(RuntimeError(f"internal error: {err}"))
            query.reply(query.key_expr, reply)

        return on_query

    def _check_limits(self, params: list[float]) -> None:
        peak = self.cfg.actuator.peak_torque
        over = [f"{n}={v:g} Nm" for n, v in zip(("b1", "b2", "b3"), (params[1], params[3], params[5])) if abs(v) > peak]
        if over:
            raise ValueError(f"trial profile refused: {', '.join(over)} beyond the daemon's torque limit {peak:g} Nm")

    def _on_apply(self, payload: bytes | None) -> bytes:
        msg = wire.decode(payload, wire.Apply)
        assert isinstance(msg, wire.Apply)
        if self.loop.supervisor.state.value == "fault" and msg.mode != "off":
            raise ValueError(f"in fault ({'; '.join(self.loop.supervisor.faults)}): reset first")
        if msg.mode == "trial":
            params = list(msg.params or [])
            self._check_limits(params)
            self.profile.set_trial(params)  # raises (changing nothing) if outside the safe bounds
        elif msg.mode == "table":
            self.profile.set_table()
        else:
            self.profile.set_off()
        if msg.mode != "off":
            self.loop.supervisor.request_assist()
        self.label = msg.label
        self._status_dirty.set()
        return wire.ok_reply(mode=msg.mode, strides=self.loop.gait["left"].n_cycles)

    def _on_table(self, payload: bytes | None) -> bytes:
        msg = wire.decode(payload, (wire.TableGet, wire.TableSet))
        if isinstance(msg, wire.TableSet):
            table = self.profile.table
            if msg.rows is not None:
                new = ProfileTable([(r.speed_mps, r.params) for r in msg.rows], self.cfg.safe_bounds)
            else:
                assert msg.speed_mps is not None and msg.params is not None  # TableSet.validate
                new = table.with_entry(msg.speed_mps, msg.params)
            for row in new.rows():
                self._check_limits(row["params"])
            write_table_atomically(new, self.table_path)
            self.profile.replace_table(new)
            self.event(f"profile table updated ({len(new.rows())} speeds) and saved to {self.table_path.name}")
        return wire.encode(wire.Table(rows=[wire.TableRow(**r) for r in self.profile.table.rows()]))

    def _on_state(self, payload: bytes | None) -> bytes:
        msg = wire.decode(payload, wire.StateRequest)
        assert isinstance(msg, wire.StateRequest)
        sup = self.loop.supervisor
        if msg.op == "assist":
            if not sup.request_assist():
                raise ValueError(f"in fault ({'; '.join(sup.faults)}): reset first")
        elif msg.op == "off":
            sup.request_off()
        else:
            sup.reset()
        self._status_dirty.set()
        return wire.ok_reply(op=msg.op)

    def _on_estop(self, payload: bytes | None) -> bytes:
        msg = wire.decode(payload, wire.EStop)
        assert isinstance(msg, wire.EStop)
        reason = f"e-stop: {msg.reason}" + (f" (from {msg.source})" if msg.source else "")
        self.loop.supervisor.estop(reason)
        self.event(reason)
        return wire.ok_reply(state="fault")

    def _on_laptop(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            if not self.laptop_present:
                self.event("laptop connected")
            self.laptop_present = True
            return
        self.laptop_present = False
        if self.profile.mode == "trial":
            if self.net.on_laptop_lost == "off":
                self.profile.set_off()
            else:
                self.profile.set_table()
            self.label = ""
            self.event(f"laptop lost during a trial: fell back to {self.net.on_laptop_lost}")
        else:
            self.event("laptop disconnected")
