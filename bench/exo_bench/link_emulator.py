"""A userspace link emulator: a TCP proxy that shapes what it forwards like a thin mobile link.

Between the exo and its router (or a router and a remote panel), with no ``tc netem`` on the
machine. Each direction of each connection is shaped on its own:

- **delay and jitter**: a chunk read at time t arrives no earlier than ``t + delay_s + U(0, jitter_s)``
  (s), and never before the chunk ahead of it (TCP keeps order);
- **bandwidth**: chunks leave one after another at ``rate_bps`` (bit/s), a queue in front of
  them holding at most ``queue_bytes``; when it is full the proxy stops reading, so the sender's
  socket fills and its own congestion handling (Zenoh's drop of telemetry) takes over;
- **loss**: a TCP link does not lose bytes, it stalls: each 1448-byte segment is lost with
  probability ``loss`` and the chunk carrying it waits one retransmission timeout
  (``rto_s``, Linux's minimum 0.2 s plus the round trip) before it moves on;
- **outages**: :meth:`LinkEmulator.cut` holds every byte (nothing forwarded, connections kept,
  as when a phone loses its cell) until :meth:`LinkEmulator.restore`; new connections wait too.

The proxy runs an asyncio loop on a thread of its own; ``with LinkEmulator(shape, upstream) as
link: link.port`` is the port to connect to. ``link.bytes_up`` / ``bytes_down`` count what was
delivered (client -> upstream / upstream -> client).
"""

from __future__ import annotations

import asyncio
import random
import threading
import time
from dataclasses import dataclass

SEGMENT_BYTES = 1448  # a TCP segment's payload on a 1500-byte MTU
CHUNK_BYTES = 4096


@dataclass(frozen=True)
class LinkShape:
    """One direction of a link. ``delay_s`` is one way (s): a round trip is twice it."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    rate_bps: float | None = None  # bit/s; None: unlimited
    loss: float = 0.0  # probability that a segment is lost (0 to 1)
    queue_bytes: int = 64 * 1024  # bytes waiting for the link before the proxy stops reading

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s"):
            if not 0.0 <= getattr(self, name) <= 10.0:
                raise ValueError(f"{name} must be 0 to 10 s, got {getattr(self, name)}")
        if self.rate_bps is not None and not self.rate_bps > 0:
            raise ValueError(f"rate_bps must be > 0 (or None: unlimited), got {self.rate_bps}")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must be from 0 to below 1, got {self.loss}")
        if self.queue_bytes < CHUNK_BYTES:
            raise ValueError(f"queue_bytes must be >= {CHUNK_BYTES}, got {self.queue_bytes}")

    @property
    def rto_s(self) -> float:
        """s, how long a chunk with a lost segment waits: Linux's minimum RTO and one round trip."""
        return 0.2 + 2.0 * self.delay_s


@dataclass(frozen=True)
class Link:
    """Both directions: ``up`` from the client (the exo) to the upstream (the router)."""

    up: LinkShape
    down: LinkShape

    @staticmethod
    def symmetric_rtt(rtt_s: float, up_bps: float | None, down_bps: float | None, loss: float = 0.0, jitter_s: float = 0.0) -> Link:
        """A link of round trip ``rtt_s`` (s), split evenly, with the given rates (bit/s) and loss."""
        half = rtt_s / 2.0
        return Link(LinkShape(half, jitter_s, up_bps, loss), LinkShape(half, jitter_s, down_bps, loss))


class LinkEmulator:
    """A TCP proxy on ``127.0.0.1:port`` to ``upstream`` (host, port), shaped by ``link``."""

    def __init__(self, link: Link, upstream: tuple[str, int], seed: int = 0) -> None:
        self.link = link
        self.upstream = upstream
        self.port = 0
        self.bytes_up = 0
        self.bytes_down = 0
        self.connections = 0
        self._rng = random.Random(seed)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: asyncio.base_events.Server | None = None
        self._open = threading.Event()
        self._open.set()
        self._async_open: asyncio.Event | None = None
        self._writers: set[asyncio.StreamWriter] = set()

    # --- lifetime -----------------------------------------------------------------------
    def start(self) -> LinkEmulator:
        ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ready,), name="link-emulator", daemon=True)
        self._thread.start()
        if not ready.wait(10.0) or not self.port:
            raise RuntimeError("the link emulator did not start listening within 10 s")
        return self

    def close(self) -> None:
        loop = self._loop
        if loop is None:
            return
        asyncio.run_coroutine_threadsafe(self._shutdown(), loop).result(timeout=10.0)
        loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self._loop = None

    def __enter__(self) -> LinkEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- outages ------------------------------------------------------------------------
    def cut(self) -> None:
        """Hold every byte from now on (an outage), connections kept."""
        self._set_open(False)

    def restore(self) -> None:
        """End the outage: what was held moves on, shaped as before."""
        self._set_open(True)

    @property
    def is_cut(self) -> bool:
        return not self._open.is_set()

    def _set_open(self, open_: bool) -> None:
        (self._open.set if open_ else self._open.clear)()
        loop, ev = self._loop, self._async_open
        if loop is not None and ev is not None:
            loop.call_soon_threadsafe(ev.set if open_ else ev.clear)

    # --- the proxy ----------------------------------------------------------------------
    def _run(self, ready: threading.Event) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        asyncio.set_event_loop(loop)

        async def listen() -> None:
            self._async_open = asyncio.Event()
            if self._open.is_set():
                self._async_open.set()
            self._server = await asyncio.start_server(self._accept, "127.0.0.1", 0)
            self.port = self._server.sockets[0].getsockname()[1]

        loop.run_until_complete(listen())
        ready.set()
        loop.run_forever()
        loop.close()

    async def _shutdown(self) -> None:
        if self._server is not None:
            self._server.close()
        for w in list(self._writers):
            w.close()
        tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    async def _accept(self, c_reader: asyncio.StreamReader, c_writer: asyncio.StreamWriter) -> None:
        assert self._async_open is not None
        await self._async_open.wait()
        try:
            u_reader, u_writer = await asyncio.open_connection(*self.upstream)
        except OSError:
            c_writer.close()
            return
        self.connections += 1
        self._writers.update((c_writer, u_writer))
        up = asyncio.ensure_future(self._pipe(c_reader, u_writer, self.link.up, "up"))
        down = asyncio.ensure_future(self._pipe(u_reader, c_writer, self.link.down, "down"))
        try:
            await asyncio.wait((up, down), return_when=asyncio.FIRST_COMPLETED)
        except asyncio.CancelledError:
            pass  # the emulator is closing
        finally:
            for task in (up, down):
                task.cancel()
            for w in (c_writer, u_writer):
                w.close()
                self._writers.discard(w)

    async def _pipe(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, shape: LinkShape, direction: str) -> None:
        """Read chunks, queue them (at most ``shape.queue_bytes``), deliver each when it is due."""
        queue: asyncio.Queue[tuple[float, bytes] | None] = asyncio.Queue()
        room = asyncio.Semaphore(max(1, shape.queue_bytes // CHUNK_BYTES))
        deliver = asyncio.ensure_future(self._deliver(queue, room, writer, shape, direction))
        link_free_at = 0.0  # s (monotonic): when the link has sent what is queued
        last_arrival = 0.0
        try:
            while True:
                await room.acquire()
                data = await reader.read(CHUNK_BYTES)
                if not data:
                    break
                now = time.monotonic()
                depart = max(now, link_free_at)
                if shape.rate_bps is not None:
                    depart += len(data) * 8.0 / shape.rate_bps
                link_free_at = depart
                arrival = depart + shape.delay_s + (self._rng.uniform(0.0, shape.jitter_s) if shape.jitter_s else 0.0)
                segments = -(-len(data) // SEGMENT_BYTES)
                if shape.loss and self._rng.random() < 1.0 - (1.0 - shape.loss) ** segments:
                    arrival += shape.rto_s
                    link_free_at += shape.rto_s / 2.0  # the sender's window shrinks after a loss
                last_arrival = max(arrival, last_arrival)
                queue.put_nowait((last_arrival, data))
        finally:
            queue.put_nowait(None)
            await deliver

    async def _deliver(
        self, queue: asyncio.Queue, room: asyncio.Semaphore, writer: asyncio.StreamWriter, shape: LinkShape, direction: str
    ) -> None:
        assert self._async_open is not None
        while True:
            item = await queue.get()
            if item is None:
                return
            due, data = item
            await self._async_open.wait()
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            await self._async_open.wait()  # cut while it was on its way: held until the link is back
            if direction == "up":  # counted as it is handed on (the far side may read it at once)
                self.bytes_up += len(data)
            else:
                self.bytes_down += len(data)
            try:
                writer.write(data)
                await writer.drain()
            except (ConnectionError, RuntimeError):
                return
            room.release()
