"""Live heart rate from a Bluetooth LE strap: the standard Heart Rate service, through ``bleak``.

The strap notifies the Heart Rate Measurement characteristic (0x2A37) about once a second.
:func:`parse_hrm` decodes one notification (Bluetooth SIG, Heart Rate Service 1.0):

====  ==========================================================================
byte  content
====  ==========================================================================
0     flags: bit 0 rate format (0 uint8, 1 uint16); bit 1 contact detected;
      bit 2 contact status supported; bit 3 energy expended present; bit 4 RR
      intervals present
1..   heart rate, bpm (uint8 or little-endian uint16)
..    energy expended, kJ (uint16), if flagged
..    RR intervals, 1/1024 s each (uint16), if flagged, to the end
====  ==========================================================================

:class:`HeartRateBridge` turns each notification into a :class:`exo_protocol.wire.HeartRate`
message published on ``exo/<id>/hr`` (the panel shows it; recorders write it). The strap is
read by :func:`stream_strap` with ``bleak.BleakClient`` (or any class with its
``async with`` / ``start_notify`` / ``stop_notify`` shape: the tests pass a fake one), and
reconnects when the strap drops out. :func:`replay` sends recorded payloads instead.
"""

from __future__ import annotations

import asyncio
import logging
import math
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from exo_pbbo.study.text_lines import LineProblem, bounded_lines, open_text
from exo_protocol import wire

log = logging.getLogger("exo.hr")

HEART_RATE_SERVICE = "0000180d-0000-1000-8000-00805f9b34fb"
HEART_RATE_MEASUREMENT = "00002a37-0000-1000-8000-00805f9b34fb"


@dataclass(frozen=True)
class HeartRateMeasurement:
    """One decoded notification."""

    bpm: int  # beats per minute
    contact: bool | None  # skin contact; None when the strap does not support the status
    energy_kj: int | None  # kJ expended since the strap's reset, when present
    rr_s: list[float] = field(default_factory=list)  # s, RR intervals (1/1024 s resolution)


def parse_hrm(payload: bytes | bytearray) -> HeartRateMeasurement:
    """Decode a Heart Rate Measurement; :class:`ValueError` saying what is wrong otherwise."""
    data = bytes(payload)
    if not data:
        raise ValueError("heart rate measurement: empty payload")
    flags = data[0]
    if flags & 0xE0:
        raise ValueError(f"heart rate measurement: reserved flag bits set (flags 0x{flags:02x})")
    i = 1
    if flags & 0x01:
        if len(data) < i + 2:
            raise ValueError("heart rate measurement: flags say a 16-bit rate, but the payload ends")
        bpm = struct.unpack_from("<H", data, i)[0]
        i += 2
    else:
        if len(data) < i + 1:
            raise ValueError("heart rate measurement: no rate after the flags")
        bpm = data[i]
        i += 1
    contact = bool(flags & 0x02) if flags & 0x04 else None
    energy = None
    if flags & 0x08:
        if len(data) < i + 2:
            raise ValueError("heart rate measurement: flags say energy expended is present, but the payload ends")
        energy = struct.unpack_from("<H", data, i)[0]
        i += 2
    rr: list[float] = []
    if flags & 0x10:
        rest = data[i:]
        if len(rest) % 2:
            raise ValueError(f"heart rate measurement: RR intervals take 2 bytes each, {len(rest)} bytes left")
        rr = [v / 1024.0 for (v,) in struct.iter_unpack("<H", rest)]
    elif len(data) > i:
        raise ValueError(f"heart rate measurement: {len(data) - i} bytes after the last field the flags announce")
    return HeartRateMeasurement(bpm, contact, energy, rr)


def encode_hrm(bpm: int, contact: bool | None = True, energy_kj: int | None = None, rr_s: Iterable[float] = ()) -> bytes:
    """A Heart Rate Measurement payload as a strap sends it (16-bit rate only when needed)."""
    rr = [int(round(r * 1024)) for r in rr_s]
    flags = (0x01 if bpm > 255 else 0) | (0x04 | (0x02 if contact else 0) if contact is not None else 0)
    flags |= (0x08 if energy_kj is not None else 0) | (0x10 if rr else 0)
    out = bytes([flags]) + (struct.pack("<H", bpm) if bpm > 255 else bytes([bpm]))
    if energy_kj is not None:
        out += struct.pack("<H", energy_kj)
    return out + b"".join(struct.pack("<H", min(v, 0xFFFF)) for v in rr)


class HeartRateBridge:
    """Notification bytes in, :class:`exo_protocol.wire.HeartRate` out (published on ``exo/<id>/hr``)."""

    def __init__(self, session: Any | None, device_id: str, sensor: str = "",
                 on_message: Callable[[wire.HeartRate], None] | None = None) -> None:  # fmt: skip
        self.session = session
        self.key = wire.keys(device_id).heart_rate
        self.sensor = sensor[: wire.MAX_ID]
        self.on_message = on_message
        self.received = 0
        self.rejected = 0
        self.last: wire.HeartRate | None = None
        self._pub = session.declare_publisher(self.key) if session is not None else None

    def on_payload(self, payload: bytes | bytearray, t_wall: float | None = None) -> wire.HeartRate | None:
        """Decode and publish one notification; a bad one is logged and counted, never raised."""
        try:
            m = parse_hrm(payload)
        except ValueError as err:
            self.rejected += 1
            log.warning("%s (payload %s)", err, bytes(payload).hex())
            return None
        msg = wire.HeartRate(bpm=m.bpm, t_wall=time.time() if t_wall is None else t_wall, contact=m.contact, energy_kj=m.energy_kj,
                             rr_s=[round(r, 6) for r in m.rr_s[:32]], sensor=self.sensor, raw=bytes(payload).hex()[:512])  # fmt: skip
        self.received += 1
        self.last = msg
        if self._pub is not None:
            self._pub.put(wire.encode(msg))
        if self.on_message is not None:
            self.on_message(msg)
        return msg

    def close(self) -> None:
        if self._pub is not None:
            self._pub.undeclare()
            self._pub = None


async def stream_strap(
    address: str,
    on_payload: Callable[[bytes], Any],
    stop: asyncio.Event,
    client_factory: Callable[..., Any] | None = None,
    connect_timeout_s: float = 20.0,
    retry_s: float = 2.0,
    max_failures: int | None = None,
) -> None:
    """Subscribe to ``address``'s heart-rate notifications until ``stop`` is set; reconnect after a drop.

    ``client_factory(address, timeout=...)`` defaults to ``bleak.BleakClient``. After
    ``max_failures`` connection attempts in a row that fail (None: never give up) the last
    error is raised.
    """
    if client_factory is None:
        from bleak import BleakClient

        client_factory = BleakClient
    failures = 0
    while not stop.is_set():
        try:
            async with client_factory(address, timeout=connect_timeout_s) as client:
                failures = 0
                await client.start_notify(HEART_RATE_MEASUREMENT, lambda _char, data: on_payload(bytes(data)))
                log.info("heart rate: subscribed to %s", address)
                while not stop.is_set() and getattr(client, "is_connected", True):
                    try:
                        await asyncio.wait_for(stop.wait(), timeout=0.5)
                    except TimeoutError:
                        pass
                if getattr(client, "is_connected", False):
                    await client.stop_notify(HEART_RATE_MEASUREMENT)
                if not stop.is_set():
                    log.warning("heart rate: %s disconnected; reconnecting", address)
        except Exception as err:  # noqa: BLE001 - bleak raises its own and OS errors
            failures += 1
            if max_failures is not None and failures >= max_failures:
                raise
            log.warning("heart rate: %s: %s; retrying in %g s", address, err, retry_s)
            try:
                await asyncio.wait_for(stop.wait(), timeout=retry_s)
            except TimeoutError:
                pass


async def scan(timeout_s: float = 8.0) -> list[tuple[str, str]]:
    """``(address, name)`` of the straps advertising the Heart Rate service nearby."""
    from bleak import BleakScanner

    found = await BleakScanner.discover(timeout=timeout_s, service_uuids=[HEART_RATE_SERVICE])
    return [(d.address, d.name or "") for d in found]


#: notifications a payload file may hold (one a second for a day), and the longest line of one
MAX_PAYLOADS = 86_400
MAX_PAYLOAD_LINE = 1024


def read_payloads(path: str | Path) -> list[tuple[float, bytes]]:
    """A file of recorded notifications: one ``<seconds from start> <hex payload>`` per line (``#`` comments).

    Times are seconds from 0, in order, within a day; each line is read only up to
    :data:`MAX_PAYLOAD_LINE` characters, so any file ends in one :class:`ValueError` naming its line.
    """
    out: list[tuple[float, bytes]] = []
    last = 0.0
    try:
        f = open_text(path)
    except OSError as err:
        raise ValueError(f"{path}: cannot read ({err.strerror or err})") from None
    with f:
        try:
            for n, raw in bounded_lines(f, MAX_PAYLOAD_LINE):
                line = raw.strip()
                if line and not line.startswith("#"):
                    last = _payload_line(path, n, line, last, out)
        except LineProblem as p:
            why = "not text" if p.kind == "not text" else "not a line of recorded payloads (too long, or binary)"
            raise ValueError(f"{path}:{p.n}: {why}") from None
        except OSError as err:
            raise ValueError(f"{path}: cannot read ({err.strerror or err})") from None
    return out


def _payload_line(path: str | Path, n: int, line: str, last: float, out: list[tuple[float, bytes]]) -> float:
    """Line ``n``'s ``(seconds, payload)`` appended to ``out``; its time (s), no earlier than ``last``."""
    parts = line.split()
    try:
        t, payload = float(parts[0]), bytes.fromhex(parts[1])
    except (IndexError, ValueError):
        raise ValueError(f"{path}:{n}: expected '<seconds> <hex payload>', got {line[:60]!r}") from None
    if len(parts) != 2 or not payload or not math.isfinite(t) or not last <= t <= 86_400.0:
        raise ValueError(f"{path}:{n}: expected '<seconds> <hex payload>' with seconds from 0, in order, within a day,"
                         f" got {line[:60]!r}")  # fmt: skip
    if len(out) >= MAX_PAYLOADS:
        raise ValueError(f"{path}: more than {MAX_PAYLOADS} notifications (a day of them)")
    out.append((t, payload))
    return t


def write_payloads(path: str | Path, payloads: Iterable[tuple[float, bytes]]) -> None:
    """Write notifications as :func:`read_payloads` reads them."""
    lines = ["# seconds-from-start  heart-rate-measurement-payload-hex"]
    lines += [f"{t:.3f} {p.hex()}" for t, p in payloads]
    Path(path).write_text("\n".join(lines) + "\n")


async def replay(payloads: list[tuple[float, bytes]], on_payload: Callable[[bytes], Any], stop: asyncio.Event, pace: float = 1.0) -> None:
    """Send recorded payloads at their recorded times (``pace`` x faster), until done or ``stop``."""
    t0 = time.monotonic()
    for t, p in payloads:
        delay = t / pace - (time.monotonic() - t0)
        if delay > 0:
            try:
                await asyncio.wait_for(stop.wait(), timeout=delay)
            except TimeoutError:
                pass
        if stop.is_set():
            return
        on_payload(p)


class FakeStrapClient:
    """A stand-in for ``bleak.BleakClient``: notifies recorded payloads (for tests and demos).

    ``FakeStrapClient.factory(payloads, interval_s)`` gives a ``client_factory`` for
    :func:`stream_strap`; ``drop_after`` disconnects after that many notifications (once).
    """

    def __init__(self, address: str, payloads: list[bytes], interval_s: float, drop_after: int | None, state: dict[str, Any],
                 timeout: float = 0.0) -> None:  # fmt: skip
        self.address = address
        self.payloads = payloads
        self.interval_s = interval_s
        self.drop_after = drop_after
        self.state = state
        self.is_connected = False
        self._task: asyncio.Task[None] | None = None

    @classmethod
    def factory(cls, payloads: list[bytes], interval_s: float = 0.01, drop_after: int | None = None,
                fail_first: int = 0) -> Callable[..., FakeStrapClient]:  # fmt: skip
        state: dict[str, Any] = {"sent": 0, "connects": 0, "fail": fail_first, "dropped": False}

        def make(address: str, timeout: float = 0.0) -> FakeStrapClient:
            return cls(address, payloads, interval_s, drop_after, state, timeout)

        make.state = state  # type: ignore[attr-defined]
        return make

    async def __aenter__(self) -> FakeStrapClient:
        if self.state["fail"] > 0:
            self.state["fail"] -= 1
            raise OSError(f"device {self.address} was not found")
        self.state["connects"] += 1
        self.is_connected = True
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
        self.is_connected = False

    async def start_notify(self, uuid: str, callback: Callable[[Any, bytearray], None]) -> None:
        if uuid != HEART_RATE_MEASUREMENT:
            raise ValueError(f"characteristic {uuid} not found")

        async def run() -> None:
            while self.state["sent"] < len(self.payloads):
                await asyncio.sleep(self.interval_s)
                callback(None, bytearray(self.payloads[self.state["sent"]]))
                self.state["sent"] += 1
                if self.drop_after is not None and not self.state["dropped"] and self.state["sent"] >= self.drop_after:
                    self.state["dropped"] = True
                    self.is_connected = False
                    return

        self._task = asyncio.get_running_loop().create_task(run())

    async def stop_notify(self, uuid: str) -> None:
        if self._task is not None:
            self._task.cancel()
