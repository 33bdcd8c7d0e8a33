"""Every exo a router knows: ``exo status --all`` (a group walk seen from one shell).

:class:`Fleet` listens to ``exo/*/status`` and the liveliness tokens ``exo/*/alive``; each exo
is a :class:`FleetRow`: its state, faults, speed, cadence, wearer, and its link age (s since
this listener last heard its status). :func:`fleet_table` prints them one per line.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import zenoh

from exo_protocol import wire
from exo_protocol.columns import ljust, width


@dataclass(frozen=True)
class FleetRow:
    """One exo as a listener sees it; ``age_s`` None: alive but no status heard."""

    device_id: str
    alive: bool
    status: wire.Status | None
    age_s: float | None

    def as_json(self) -> dict[str, object]:
        st = self.status
        return {
            "device_id": self.device_id,
            "alive": self.alive,
            "state": None if st is None else st.state,
            "faults": [] if st is None else list(st.faults),
            "speed": None if st is None else st.speed,
            "cycle_time": None if st is None else st.cycle_time,
            "wearer": None if st is None else st.wearer,
            "link_age_s": None if self.age_s is None else round(self.age_s, 2),
        }


def _device(key: object) -> str | None:
    """The device id in ``exo/<id>/...``, or None when it is not one (``wire.device_id_problem``)."""
    parts = str(key).split("/")
    dev = parts[1] if len(parts) > 2 else ""
    return None if wire.device_id_problem(dev) else dev


#: Exos one listener keeps at most: a peer publishing statuses on thousands of made-up ids
#: (anyone may, without the router's ACL) fills no more than this; the rest are counted.
MAX_EXOS = 256
#: s after which an exo whose token is gone and whose status is this old is forgotten.
FORGET_S = 600.0


class Fleet:
    """Collects every exo's latest status and presence from a Zenoh session (callbacks), at most
    :data:`MAX_EXOS` of them (``refused`` counts the samples of any beyond)."""

    def __init__(self) -> None:
        self.refused = 0
        self.lock = threading.Lock()
        self._status: dict[str, tuple[float, wire.Status]] = {}
        self._alive: dict[str, bool] = {}

    def listen(self, session: zenoh.Session) -> list[zenoh.Subscriber[None]]:
        """Declare the subscribers on ``session``; the declarations, to undeclare."""
        return [
            session.declare_subscriber("exo/*/status", self.on_status),
            session.liveliness().declare_subscriber("exo/*/alive", self.on_alive, history=True),
        ]

    def on_status(self, sample: zenoh.Sample) -> None:
        try:
            msg = wire.decode_as(sample.payload.to_bytes(), wire.Status)
        except wire.ProtocolError:
            return  # a malformed status names no exo worth listing
        dev = _device(sample.key_expr)
        if dev is None or msg.device_id != dev:
            return  # not an exo's key, or another exo's status on it
        with self.lock:
            if self._room_for(dev):
                self._status[dev] = (time.monotonic(), msg)

    def on_alive(self, sample: zenoh.Sample) -> None:
        dev = _device(sample.key_expr)
        if dev is None:
            return
        with self.lock:
            if self._room_for(dev):
                self._alive[dev] = sample.kind == zenoh.SampleKind.PUT

    def _room_for(self, dev: str) -> bool:
        """Whether ``dev`` is kept: known already, or there is room for one more (with ``lock`` held)."""
        if dev in self._status or dev in self._alive:
            return True
        if len(set(self._status) | set(self._alive)) < MAX_EXOS:
            return True
        self.refused += 1
        return False

    def rows(self, now: float | None = None) -> list[FleetRow]:
        """Every exo heard of, by device id."""
        now = time.monotonic() if now is None else now
        with self.lock:
            for d in [d for d, (at, _) in self._status.items() if now - at > FORGET_S and not self._alive.get(d, False)]:
                del self._status[d]
                self._alive.pop(d, None)
            names = sorted(set(self._status) | set(self._alive))
            out = []
            for d in names:
                heard = self._status.get(d)
                out.append(FleetRow(d, self._alive.get(d, False), heard[1] if heard else None, None if heard is None else now - heard[0]))
        return out


def fleet_table(rows: list[FleetRow]) -> str:
    """One line per exo: device, state, faults, speed (m/s), cadence (steps/min), wearer, link age (s)."""
    head = ["exo", "state", "faults", "speed", "cadence", "wearer", "link"]
    lines = [head]
    for r in rows:
        st = r.status
        if st is None:
            lines.append([r.device_id, "ALIVE" if r.alive else "GONE", "-", "-", "-", "-", "no status"])
            continue
        state = st.state.upper() if r.alive else f"OFFLINE ({st.state})"
        steps = f"{120.0 / st.cycle_time:.0f}/min" if st.cycle_time and st.cycle_time > 0 else "-"
        age = r.age_s or 0.0
        lines.append([
            r.device_id, state, str(len(st.faults)) + (f": {st.faults[0]}" if st.faults else ""),
            "-" if st.speed is None else f"{st.speed:.2f} m/s", steps, st.wearer or "(default)",
            f"{age:.1f} s ago",
        ])  # fmt: skip
    widths = [max(width(line[i]) for line in lines) for i in range(len(head))]
    return "\n".join("  ".join(ljust(c, w) for c, w in zip(line, widths)).rstrip() for line in lines)
