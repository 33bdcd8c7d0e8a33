"""A scripted stand-in for the daemon and the session service, for driving the panel through states.

It speaks the real wire (``exo_protocol.wire``) on the real keys over Zenoh: liveliness tokens it
can drop, status and telemetry it publishes at the daemon's rates while "walking", and
queryables that record each command and answer as the test says (accept, or refuse with a
reason). States the real processes reach only slowly or by accident (a fault with three
reasons, a break, a dead service, a heart-rate strap) are one call each here; the tests
that need the real daemon and session service use them.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace

import zenoh

from exo_protocol import wire
from exo_protocol.profile_curve import torque_curves
from exo_protocol.torque_convention import to_joint
from exo_protocol.zenoh_guard import queryable
from exo_protocol.zenoh_session import close_session, open_zenoh

log = logging.getLogger("tests.scripted")
PARAMS = [15.0, 6.0, 35.0, 1.0, 65.0, -9.0]
ANSWERS = {
    "apply": wire.Reply,
    "state": wire.Reply,
    "estop": wire.Reply,
    "wearer": wire.Reply,
    "session_control": wire.Reply,
    "vote": wire.VoteAck,
    "table": wire.Table,
}


def base_status(**kw: object) -> wire.Status:
    fields: dict[str, object] = dict(
        device_id="exo1",
        state="assist",
        faults=[],
        mode="table",
        params=wire.Profile.of(PARAMS),
        label="",
        strides=120,
        speed=1.02,
        t=100.0,
        laptop_present=True,
    )
    fields.update(kw)
    return wire.Status(**fields)  # type: ignore[arg-type]


def base_session(**kw: object) -> wire.SessionState:
    fields: dict[str, object] = dict(
        session_id=7,
        wearer="山田 花子",
        speed_mps=1.0,
        phase="trial_B",
        iteration=3,
        total=25,
        votes_stored=3,
        option_a=wire.Profile(12.0, 5.0, 33.0, 1.0, 62.0, -8.0),
        option_b=wire.Profile(20.0, 7.5, 40.0, 2.0, 72.0, -11.0),
        past=[wire.Profile(12.0 + i, 5.0, 33.0, 1.0, 62.0, -8.0 - i / 3) for i in range(8)],
        walked=["A"],
        strides_walked=6,
        strides_needed=11,
        strides_settle=1,
        walking_s=420.0,
        walking_budget_s=900.0,
    )
    fields.update(kw)
    return wire.SessionState(**fields)  # type: ignore[arg-type]


class ScriptedExo:
    """Listens on ``endpoint`` (the panel connects there) and plays both peers of the panel."""

    def __init__(self, endpoint: str, device_id: str = "exo1") -> None:
        self.endpoint = endpoint
        self.keys = wire.keys(device_id)
        self.z: zenoh.Session | None = None
        self._decl: list = []
        self._tokens: dict[str, zenoh.LivelinessToken] = {}
        self.received: dict[str, list[wire.Message]] = {k: [] for k in ANSWERS}
        self.refuse: dict[str, str | wire.Refused] = {}  # key -> the reason to refuse with (a sentence: code bad_request)
        self.table_msg = wire.Table(rows=[], wearer="")
        self.status_msg: wire.Status | None = None
        self.walking = False
        self.heart_bpm: int | None = None  # published once a second when set, as a strap does
        self._protocol: tuple[wire.ProtocolState, float] | None = None  # (state, when its remaining_s held)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()

    def __enter__(self) -> ScriptedExo:
        self.z = open_zenoh("peer", [self.endpoint], [], False, 3000)
        for key in ANSWERS:
            self._decl.append(self.z.declare_queryable(getattr(self.keys, key), queryable(self._answer(key), log, key)))
        self._thread = threading.Thread(target=self._publish_forever, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self._decl.extend(self._tokens.values())
        self._tokens.clear()
        close_session(self.z, self._decl)

    # --- presence -------------------------------------------------------------------------
    def presence(self, name: str, on: bool) -> None:
        """Declare or drop the ``alive`` (daemon) or ``laptop_alive`` (service) token."""
        assert self.z is not None
        if on and name not in self._tokens:
            self._tokens[name] = self.z.liveliness().declare_token(getattr(self.keys, name))
        elif not on and name in self._tokens:
            self._tokens.pop(name).undeclare()

    # --- publishing -------------------------------------------------------------------------
    def put(self, key: str, msg: wire.Message) -> None:
        assert self.z is not None
        self.z.put(getattr(self.keys, key), wire.encode(msg))

    def status(self, msg: wire.Status | None = None, **kw: object) -> wire.Status:
        """Publish this status now and, while ``daemon`` runs, 5 times a second."""
        with self._lock:
            self.status_msg = msg if msg is not None else replace(self.status_msg or base_status(), **kw)  # type: ignore[arg-type]
            st = self.status_msg
        self.put("status", st)
        return st

    def stop_daemon(self) -> None:
        """As a daemon killed outright: its token goes, nothing more is published."""
        with self._lock:
            self.status_msg = None
            self.walking = False
        self.presence("alive", False)

    def start_daemon(self, **kw: object) -> None:
        self.presence("alive", True)
        self.walking = True
        self.status(base_status(**kw))
        self.table(self.table_msg)

    def table(self, msg: wire.Table) -> None:
        with self._lock:
            self.table_msg = msg
        self.put("table_state", msg)

    def protocol(self, msg: wire.ProtocolState) -> None:
        """Run a study protocol's condition: published now and once a second, counting down."""
        with self._lock:
            self._protocol = (msg, time.monotonic())
        self.put("protocol_state", msg)

    def _protocol_now(self) -> wire.ProtocolState | None:
        with self._lock:
            if self._protocol is None:
                return None
            msg, t0 = self._protocol
        return replace(msg, remaining_s=max(0.0, msg.remaining_s - (time.monotonic() - t0)))

    def _publish_forever(self) -> None:
        n = 0
        while not self._stop.wait(1 / 30):
            n += 1
            with self._lock:
                st, walking, bpm = self.status_msg, self.walking, self.heart_bpm
            if walking:
                self.put("telemetry", self._batch())
            if st is not None and n % 6 == 0:
                self.put("status", st)
            if n % 30 == 0:
                if bpm is not None:
                    self.put("heart_rate", wire.HeartRate(bpm=bpm, t_wall=time.time()))
                p = self._protocol_now()
                if p is not None:
                    self.put("protocol_state", p)

    def _batch(self) -> wire.Telemetry:
        """A 30th of a second of walking at 1 m/s (cycle 1.1 s), 200 samples/s, the profile's torque."""
        now = time.monotonic() - self._t0
        rows = []
        curve = to_joint(torque_curves([PARAMS], [float(p) for p in range(101)])[0], "extension")  # the daemon's flexion +
        for i in range(7):
            t = now - (6 - i) / 200
            ph = (t / 1.1 * 100) % 100
            phr = (ph + 50) % 100
            td_l, td_r = float(curve[int(ph)]), float(curve[int(phr)])
            q_l = 0.35 * math.sin(2 * math.pi * ph / 100 + 1.0)
            q_r = 0.35 * math.sin(2 * math.pi * phr / 100 + 1.0)
            row: dict[str, float | None] = dict.fromkeys(wire.TELEMETRY_COLUMNS)
            row.update(
                t=round(t, 4), phase=round(ph, 2), cycle_time=1.1, speed=1.02, q_l=q_l, q_r=q_r, tau_d_l=td_l, tau_d_r=td_r,
                tau_hat_l=0.92 * td_l, tau_hat_r=0.92 * td_r, u_l=td_l + 0.88 * math.sin(q_l), u_r=td_r + 0.88 * math.sin(q_r),
                i_l=0.1, i_r=0.1, temp_l=38.0, temp_r=39.0, qd_l=0.0, qd_r=0.0,
            )  # fmt: skip
            rows.append([row[c] for c in wire.TELEMETRY_COLUMNS])
        return wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=rows, profile_positive="extension")

    # --- commands ---------------------------------------------------------------------------
    def _answer(self, key: str) -> Callable[[bytes | None], bytes]:
        def handler(payload: bytes | None) -> bytes:
            msg = wire.decode(payload)
            self.received[key].append(msg)
            why = self.refuse.get(key)
            refusal = why if isinstance(why, wire.Refused) or why is None else wire.Refused(wire.Code.BAD_REQUEST, why)
            if key == "vote":
                return wire.encode(wire.VoteAck(ok=True, stored=True)) if refusal is None else wire.error_reply(refusal, wire.VoteAck)
            if key == "table":
                if refusal is not None:
                    t = self.table_msg
                    return wire.encode(wire.Table(rows=t.rows, wearer=t.wearer, ok=False, error=str(refusal), code=refusal.code))
                return wire.encode(self._table_command(msg))
            return wire.ok_reply() if refusal is None else wire.error_reply(refusal)

        return handler

    def _table_command(self, msg: wire.Message) -> wire.Table:
        t = self.table_msg
        if isinstance(msg, wire.TableSet):
            rows = [r for r in t.rows if msg.delete_speed_mps is None or abs(r.speed_mps - msg.delete_speed_mps) > 1e-9]
            if msg.speed_mps is not None and msg.params is not None:
                rows = [r for r in rows if abs(r.speed_mps - msg.speed_mps) > 1e-9] + [wire.TableRow(msg.speed_mps, msg.params)]
            t = replace(t, rows=sorted(rows, key=lambda r: r.speed_mps))
            self.table(t)
        return t

    def wait_for(self, key: str, n: int = 1, timeout: float = 60.0) -> wire.Message:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if len(self.received[key]) >= n:
                return self.received[key][n - 1]
            time.sleep(0.02)
        raise AssertionError(f"no {key} command received")
