"""The MCAP recorder: wire messages in, one channel per stream out, readable after a crash.

:meth:`Recorder.record` only puts the message on a bounded queue (dropping, and counting
drops, when it is full) and returns: it may be called from a Zenoh callback or from the
daemon's publisher thread, never blocks and does no encoding. A writer thread converts
(:class:`exo_protocol.recording.channels.Converter`), encodes to JSON and adds to the MCAP chunk.

Crash safety: every ``flush_s`` (1 s by default) the writer closes the chunk in progress,
flushes it to the file and ``fsync``s it, so a process killed (``kill -9``) or a power cut
loses at most the last ``flush_s`` of data; :func:`exo_protocol.recording.reader.iter_records`
reads such a file up to its last complete chunk. A clean :meth:`Recorder.close` writes the
MCAP summary (indexes, statistics) as usual.

A write that fails (a full disk, an I/O error, a file-size limit) stops the recording, never
its caller: the error is kept in :attr:`Recorder.stopped` (one line: the file, the reason, the
bytes on disk), ``on_stop`` is told once, what arrives afterwards is counted as dropped, and
:meth:`Recorder.close` closes the file without writing more. The file then reads as cut at
its last whole chunk.

Each message is logged at its own time (a telemetry sample at the sample's ``t_wall``, not
its batch's arrival), every log time on the file's one clock (:class:`~exo_protocol.recording.clock.FileClock`:
a record on another clock is written at the recording's time and counted in the health
records as ``off_clock``). A channel is registered when its first message is written, so a
file lists only the channels it has messages on.

Nothing here imports ``pbbo`` or ``ui``: the daemon can record to its own disk with it.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import queue
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from exo_protocol import wire
from exo_protocol.recording import channels as ch
from exo_protocol.recording.clock import FileClock

log = logging.getLogger("exo.recording")


class RecordingWriteError(OSError):
    """The recording's file cannot be written (at start); ``str()`` is one line naming the file and why."""

    def __str__(self) -> str:
        return str(self.strerror)


_WIRE_SCHEMA = json.dumps({"title": "A exo_protocol.wire message as published", "type": "object",
                           "properties": {"v": {"type": "integer"}, "type": {"type": "string"}}}).encode()  # fmt: skip
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class Recorder:
    """Writes one MCAP file. Use :meth:`start` / :meth:`close`, or as a context manager.

    ``threaded=False`` converts and writes in the caller's thread (the synthetic study
    generator, tests); the default hands everything to a writer thread.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        flush_s: float = 1.0,
        fsync: bool = True,
        queue_max: int = 20_000,
        compression: str = "zstd",
        chunk_bytes: int = 512 * 1024,
        metadata: dict[str, str] | None = None,
        threaded: bool = True,
        health_every_s: float = 5.0,
        wall_clock: Callable[[], float] = time.time,
        clock_guard_s: float = 600.0,
        health: bool = True,
        exclusive: bool = False,
    ) -> None:
        """``exclusive``: the file must not exist yet, not even as a link (``FileExistsError``
        from :meth:`start` then, nothing touched), and a start that fails removes it."""
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}, got {compression!r}")
        self.path = Path(path)
        self.exclusive = exclusive
        self.flush_s = flush_s
        self.fsync = fsync
        self.compression = compression
        self.chunk_bytes = chunk_bytes
        self.metadata = dict(metadata or {})
        self.threaded = threaded
        self.health_every_s = health_every_s
        self.wall_clock = wall_clock  # s since the epoch: the receipt stamp of what is recorded, and the health records' time
        self.clock = FileClock(guard_s=clock_guard_s)
        self.health = health  # write /recording/health records (every health_every_s and at close)
        self._queue: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=queue_max)
        self._converter = ch.Converter()
        self._ids: dict[str, int] = {}  # topic -> channel id, registered at its first message
        self._schema_ids: dict[str, int] = {}
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()  # the writer: the thread, or callers when not threaded
        self._last_flush = 0.0
        self._last_health = 0.0
        self.messages = 0  # MCAP messages written
        self.dropped = 0  # wire messages dropped at a full queue
        self.rejected = 0  # wire messages the decoder refused (counted by the Zenoh side)
        self.last_error = ""
        self.stopped = ""  # why the recording stopped early ('' while it runs): a write failed
        self.on_stop: Callable[[str], None] | None = None  # told ``stopped`` once, from the writer's thread
        self._closing = False  # close() has begun: what still arrives (a subscriber's last callback) is dropped

    # --- lifetime -----------------------------------------------------------------------
    def start(self) -> Recorder:
        """Create the file, write the header, the channels and the start metadata."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "xb" if self.exclusive else "wb")  # noqa: SIM115 - closed in close()
            self._begin()
        except FileExistsError:
            if self.exclusive and self.path.parent.is_dir():
                raise  # the name is another's file (or a link), left as it is: the caller picks another
            raise RecordingWriteError(17, f"{self.path}: the recording cannot be written: {self.path.parent} is not a folder") from None
        except OSError as err:
            if self._file is not None:
                self._close_file()
                if self.exclusive:  # made by this start: no empty file is left behind
                    self.path.unlink(missing_ok=True)
            raise RecordingWriteError(err.errno, f"{self.path}: the recording cannot be written: {err.strerror or err}") from None
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="exo-recorder", daemon=True)
            self._thread.start()
        return self

    def _begin(self) -> None:
        assert self._file is not None
        w = Writer(self._file, chunk_size=self.chunk_bytes, compression=_COMPRESSION[self.compression], enable_data_crcs=True)
        w.start(profile=ch.PROFILE, library="exo-pbbo recorder")
        start = {"wall_s": f"{self.wall_clock():.6f}", "monotonic_s": f"{time.monotonic():.6f}", "host": socket.gethostname()}
        w.add_metadata("recording", start | self.metadata)
        self._file.flush()  # the header on disk now: a disk already full is told at start
        self._writer = w
        self._last_flush = self._last_health = time.monotonic()

    def _channel(self, topic: str) -> int:
        """The channel id of ``topic``, registering it (and its schema) at its first message."""
        cid = self._ids.get(topic)
        if cid is not None:
            return cid
        assert self._writer is not None
        if topic.startswith(ch.WIRE_PREFIX):
            name, data = "exo.wire", _WIRE_SCHEMA
        else:
            c = ch.BY_TOPIC[topic]
            name, data = c.schema, c.json_schema()
        sid = self._schema_ids.get(name)
        if sid is None:
            sid = self._schema_ids[name] = self._writer.register_schema(name, SchemaEncoding.JSONSchema, data)
        cid = self._ids[topic] = self._writer.register_channel(topic, MessageEncoding.JSON, sid)
        return cid

    def close(self) -> None:
        """Write what is queued, the summary and the footer; close the file."""
        if self._writer is None:
            return
        self._closing = True  # from here on what arrives is dropped, never queued behind the drain
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        with self._lock:
            if not self.stopped:
                try:
                    self._drain()
                    if self.health:
                        self._health(time.monotonic())
                    self._writer.finish()
                    assert self._file is not None  # opened with the writer
                    self._file.flush()
                    self._sync()
                except OSError as err:
                    self._fail(err)
            self._close_file()
            self._writer = None

    def _close_file(self) -> None:
        assert self._file is not None
        try:
            self._file.close()
        except OSError:  # the buffered tail could not be written either: the file is cut there
            pass

    def _fail(self, err: OSError) -> None:
        """Stop the recording after a failed write (called with the lock held)."""
        if self.stopped:
            return
        try:
            size = os.fstat(self._file.fileno()).st_size if self._file is not None else 0
        except (OSError, ValueError):
            size = 0
        self.stopped = (f"{self.path}: recording stopped: {err.strerror or err}; the file keeps the {size} bytes written before"
                        " (`exo recording info` reads it up to its last whole chunk)")  # fmt: skip
        self.last_error = self.stopped[:300]
        with self._queue.mutex:  # what is queued cannot be written: counted as dropped
            self.dropped += len(self._queue.queue)
            self._queue.queue.clear()
        log.error("%s", self.stopped)
        if self.on_stop is not None:
            try:
                self.on_stop(self.stopped)
            except Exception:  # noqa: BLE001 - whoever listens must not break the recorder
                log.error("recording: on_stop failed")

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- input --------------------------------------------------------------------------
    def record(self, msg: wire.Message, recv_wall: float | None = None, recv_mono: float | None = None) -> bool:
        """Queue one wire message (stamped now unless given); False if the queue was full."""
        item = ("msg", msg, self.wall_clock() if recv_wall is None else recv_wall, time.monotonic() if recv_mono is None else recv_mono)
        return self._put(item)

    def record_raw(self, msg_type: str, payload: bytes) -> bool:
        """Queue a wire message's encoded bytes as published (the on-exo recorder: no decoding,
        no conversion here; readers expand them). False if the queue was full."""
        if msg_type not in ch.WIRE_TYPES:
            return False
        return self._put(("raw", msg_type, payload, time.time_ns(), time.monotonic_ns()))

    def write(self, topic: str, record: dict[str, Any]) -> bool:
        """Queue one ready record of ``topic`` (see :mod:`exo_protocol.recording.channels`); its
        ``recv_wall`` is the MCAP log time, its ``t_wall`` the publish time."""
        if topic not in ch.BY_TOPIC:
            raise ValueError(f"unknown recording topic {topic!r}")
        return self._put(("rec", topic, record))

    def mark_condition(
        self,
        condition: str,
        edge: str,
        *,
        wearer: str = "",
        speed_mps: float | None = None,
        label: str = "",
        planned_s: float | None = None,
        t_wall: float | None = None,
    ) -> wire.ConditionMark:
        """Record the start or end (``edge``) of a study condition; returns the mark (checked
        by the wire's rules: publish it with :class:`exo_protocol.recording.marks.ConditionMarker`)."""
        from exo_protocol import schema

        mark = wire.ConditionMark(condition=condition, edge=edge, t_wall=self.wall_clock() if t_wall is None else t_wall,
                                  wearer=wearer, speed_mps=speed_mps, label=label, planned_s=planned_s)  # fmt: skip
        schema.check(mark, wire.ProtocolError)
        self.record(mark)
        return mark

    def note_rejected(self, reason: str) -> None:
        """Count a message the wire decoder refused (written in the next health record)."""
        self.rejected += 1
        self.last_error = reason[:300]

    def _put(self, item: tuple[Any, ...]) -> bool:
        if self._closing:  # a message racing the close, e.g. from a subscriber not yet undeclared
            self.dropped += 1
            return False
        if self._writer is None:
            raise RuntimeError("the recorder is not started")
        if self.stopped:
            self.dropped += 1
            return False
        if not self.threaded:
            with self._lock:
                self._handle(item)
                self._maybe_flush()
            return not self.stopped
        try:
            self._queue.put_nowait(item)
            return True
        except queue.Full:
            self.dropped += 1
            return False

    # --- the writer ---------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set() and not self.stopped:
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                item = None
            with self._lock:
                if item is not None:
                    self._handle(item)
                    self._drain(max_items=2000)
                self._maybe_flush()

    def _drain(self, max_items: int | None = None) -> None:
        n = 0
        while (max_items is None or n < max_items) and not self.stopped:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            self._handle(item)
            n += 1

    def _handle(self, item: tuple[Any, ...]) -> None:
        if self.stopped:
            self.dropped += 1
            return
        try:
            if item[0] == "raw":
                _, mtype, payload, wall_ns, mono_ns = item
                assert self._writer is not None
                log_ns = self.clock.place(ch.WIRE_PREFIX + mtype, wall_ns, time.monotonic(), wall_ns)
                self._writer.add_message(self._channel(ch.WIRE_PREFIX + mtype), log_time=log_ns, data=payload, publish_time=mono_ns,
                                         sequence=self.messages)  # fmt: skip
                self.messages += 1
            elif item[0] == "msg":
                _, msg, recv_wall, recv_mono = item
                for topic, rec in self._converter.convert(msg, recv_wall, recv_mono):
                    self._add(topic, rec)
            else:
                self._add(item[1], item[2])
        except OSError as err:  # the file cannot be written (full disk, I/O error): the recording stops
            self._fail(err)
        except Exception as err:  # a record that cannot be converted must not stop the recording
            log.error("recording: a message could not be written: %s: %s", type(err).__name__, str(err)[:300])
            self.last_error = f"write failed: {err}"[:300]

    def _add(self, topic: str, rec: dict[str, Any], log_ns: int | None = None) -> None:
        """Write one record, logged at its own time (:func:`channels.log_time_s`) placed on the file's clock."""
        assert self._writer is not None
        if log_ns is None:
            own = ch.log_time_s(rec)
            log_ns = self.clock.place(topic, None if own is None else int(round(own * 1e9)), time.monotonic(), int(self.wall_clock() * 1e9))
        data = json.dumps(rec, separators=(",", ":"), allow_nan=False).encode()
        self._writer.add_message(self._channel(topic), log_time=log_ns, data=data, publish_time=log_ns, sequence=self.messages)
        self.messages += 1

    def _health(self, mono: float) -> None:
        """The recorder's own counts, at the recording's time now (the newest log time and the
        monotonic time since; its receipt stamp from :attr:`wall_clock`)."""
        log_ns = self.clock.place(ch.RECORDER.topic, None, mono, int(self.wall_clock() * 1e9))
        off = f"; {self.clock.off_clock} records off the recording's clock ({self.clock.last})" if self.clock.off_clock else ""
        self._add(ch.RECORDER.topic, {"messages": self.messages, "dropped": self.dropped, "rejected": self.rejected,
                                      "off_clock": self.clock.off_clock, "last_error": (self.last_error + off)[:300],
                                      "t_wall": log_ns / 1e9, "recv_wall": self.wall_clock(), "recv_mono": mono}, log_ns)  # fmt: skip

    def _maybe_flush(self) -> None:
        if self.stopped:
            return
        now = time.monotonic()
        try:
            if self.health and self.threaded and now - self._last_health >= self.health_every_s:
                self._last_health = now
                self._health(now)
            if now - self._last_flush >= self.flush_s:
                self._last_flush = now
                self.flush()
        except OSError as err:
            self._fail(err)

    def flush(self) -> None:
        """Close the chunk in progress and put it on disk (``fsync`` unless disabled); an
        ``OSError`` if the file cannot be written."""
        assert self._writer is not None and self._file is not None
        self._writer.flush()
        self._file.flush()
        self._sync()

    def _sync(self) -> None:
        if not self.fsync:
            return
        assert self._file is not None
        try:
            os.fsync(self._file.fileno())
        except OSError as err:
            if err.errno != errno.EINVAL:  # EINVAL: a file that cannot be synced (a pipe, /dev/null): nothing to wait for
                raise
            self.fsync = False
