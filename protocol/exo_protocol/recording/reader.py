"""Reading recordings, whole or cut off: a file that ends mid-chunk (a crash, a power cut) is
read up to its last complete chunk and said to be truncated; anything else that is wrong
raises :class:`RecordingError` with one line naming the file and the problem.

The reader walks the file record by record (``mcap``'s stream reader, chunks emitted whole
and checked against their CRC here), so it needs neither the summary nor the footer a
clean close writes. A file is complete only when its footer and the closing magic bytes
after it are whole and nothing follows them: a file that lacks only its last byte is cut.
Every way a read stops early names the byte it stopped at (``ReadState.stop_byte``) and
what was recovered before it.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from exo_protocol import wire
from exo_protocol.recording import channels as ch


class RecordingError(ValueError):
    """A file that is not a readable recording; ``str()`` is one line naming the file and why."""


@dataclass
class ReadState:
    """What reading found besides the messages: how the file ended, what it holds."""

    path: Path
    complete: bool = False  # the footer and the closing magic were read, and the file ends there: closed cleanly
    truncated: bool = False  # ended inside a record, or a record is damaged: cut off (crash, power cut, full disk)
    problem: str = ""  # why reading stopped early
    stop_byte: int = 0  # the byte offset where the read stopped early (the start of the record it could not read)
    chunks: int = 0
    messages: int = 0
    bytes_read: int = 0
    size: int = 0
    profile: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    counts: dict[str, int] = field(default_factory=dict)  # topic -> messages
    first_ns: int | None = None
    last_ns: int | None = None


def _open(path: Path) -> BinaryIO:
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if path.is_dir():
        raise RecordingError(f"{path}: is a folder, not a recording")
    try:
        f = path.open("rb")
    except OSError as err:
        raise RecordingError(f"{path}: cannot be read ({err.strerror or err})") from None
    try:
        magic = f.read(8)
    except OSError as err:
        f.close()
        raise RecordingError(f"{path}: cannot be read ({err.strerror or err})") from None
    if magic != b"\x89MCAP0\r\n":
        f.close()
        raise RecordingError(f"{path}: not an MCAP recording (the file does not start with the MCAP magic bytes)")
    f.seek(0)
    return f


def iter_records(
    path: str | Path, topics: set[str] | None = None, state: ReadState | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """``(topic, log_time_ns, record)`` for every message (of ``topics`` only, if given).

    Fills ``state`` (if given) as it goes: after the loop it says whether the file was
    complete or truncated, and where it stopped. A file whose first chunk is already
    unreadable, or whose records are not JSON, raises :class:`RecordingError`.
    """
    path = Path(path)
    st = state if state is not None else ReadState(path)
    st.path = path
    st.size = path.stat().st_size if path.exists() else 0
    f = _open(path)
    schemas: dict[int, Schema] = {}
    chans: dict[int, Channel] = {}
    converter = ch.Converter()  # expands the on-exo recorder's /wire/ channels
    footer, footer_at, footer_rec = False, 0, Footer(0, 0, 0)
    try:
        reader = StreamReader(f, emit_chunks=True, record_size_limit=1 << 30, validate_crcs=True)
        records = reader.records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                end = f.tell()
                if footer and end < st.size:
                    st.truncated, st.stop_byte = True, end
                    st.problem = f"{st.size - end} bytes follow the end of the recording at byte {end}"
                elif footer and (bad := _summary_damage(f, footer_at, footer_rec)):
                    st.truncated, st.stop_byte = True, footer_rec.summary_start
                    st.problem = f"{bad} (corrupt between byte {footer_rec.summary_start} and {footer_at}; the chunks before were whole)"
                else:
                    st.complete = footer
                break
            except (McapError, ValueError, EOFError, OSError, MemoryError, Exception) as err:  # noqa: BLE001 - any damage ends the read
                st.truncated, st.stop_byte = True, st.bytes_read
                what = "the file's closing magic bytes are cut or wrong" if footer else _describe(err)
                st.problem = f"{what} (cut or corrupt at byte {st.bytes_read})"
                break
            start, st.bytes_read = st.bytes_read, f.tell()
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except Exception as err:  # noqa: BLE001 - a damaged chunk
                    st.truncated, st.stop_byte, st.bytes_read = True, start, start
                    st.problem = f"chunk {st.chunks + 1} is damaged ({_describe(err)}; corrupt at byte {start})"
                    break
                st.chunks += 1
                items: list[McapRecord] = list(inner)
            else:
                items = [rec]
            for r in items:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    chans[r.id] = r
                    st.channels[r.topic] = schemas[r.schema_id].name if r.schema_id in schemas else ""
                elif isinstance(r, Metadata):
                    st.metadata[r.name] = dict(r.metadata)
                elif isinstance(r, Message):
                    c = chans.get(r.channel_id)
                    if c is None:
                        continue
                    st.messages += 1
                    st.counts[c.topic] = st.counts.get(c.topic, 0) + 1
                    st.first_ns = r.log_time if st.first_ns is None else min(st.first_ns, r.log_time)
                    st.last_ns = r.log_time if st.last_ns is None else max(st.last_ns, r.log_time)
                    if c.topic.startswith(ch.WIRE_PREFIX):
                        if topics is not None and not topics:
                            continue
                        try:
                            msg = wire.decode(r.data, versions=wire.RECORDED_VERSIONS)
                        except wire.ProtocolError as err:
                            raise RecordingError(
                                f"{path}: a message on {c.topic} is not a wire message ({err}); corrupt in the record at byte {start}"
                            ) from None
                        for topic, derived in converter.convert(msg, r.log_time / 1e9, r.publish_time / 1e9):
                            if topics is None or topic in topics:
                                yield topic, r.log_time, derived
                        continue
                    if topics is not None and c.topic not in topics:
                        continue
                    try:
                        data = json.loads(r.data)
                    except ValueError:
                        raise RecordingError(f"{path}: a message on {c.topic} is not JSON: corrupt in the record at byte {start}") from None
                    yield c.topic, r.log_time, data
                elif isinstance(r, DataEnd):
                    pass
                elif isinstance(r, Footer):
                    footer = True  # complete once the closing magic after it is read whole
                    footer_at, footer_rec = start, r
            if hasattr(rec, "profile") and not st.profile:
                st.profile = getattr(rec, "profile", "")
    finally:
        f.close()
    if st.chunks == 0 and st.messages == 0 and not st.complete:
        raise RecordingError(f"{path}: no readable data ({st.problem or 'empty recording'})")


def _summary_damage(f: BinaryIO, footer_at: int, footer: Footer) -> str:
    """Why the summary (the indexes a clean close writes before the footer) does not match its
    CRC, or '' if it does or has none. The CRC covers the summary and the footer's first fields."""
    if footer.summary_crc == 0:
        return ""
    start = footer.summary_start or footer_at
    if not 0 < start <= footer_at:
        return f"the footer names a summary at byte {start}, outside the file"
    f.seek(start)
    covered = f.read(footer_at - start + 1 + 8 + 8 + 8)  # to the footer's summary_offset_start
    if zlib.crc32(covered) != footer.summary_crc:
        return "the summary's CRC does not match"
    return ""


def _describe(err: BaseException) -> str:
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    name = type(err).__name__
    if name == "EndOfFile" or isinstance(err, EOFError):
        return "the file ends inside a record"
    return f"{name}: {text}"[:200] if text else name


def read_topics(path: str | Path, topics: set[str]) -> tuple[dict[str, list[dict[str, Any]]], ReadState]:
    """Every record of ``topics``, by topic, in log-time order; and how the read ended."""
    st = ReadState(Path(path))
    out: dict[str, list[dict[str, Any]]] = {t: [] for t in topics}
    for topic, _ns, rec in iter_records(path, topics, st):
        out[topic].append(rec)
    for recs in out.values():
        recs.sort(key=lambda r: r.get("t_wall", r.get("recv_wall", 0.0)))
    return out, st


def info(path: str | Path) -> ReadState:
    """Walk the whole file (decoding no message) and say what it holds."""
    st = ReadState(Path(path))
    for _ in iter_records(path, set(), st):
        pass
    return st


def describe(st: ReadState) -> str:
    """:func:`info`'s findings as the lines ``exo recording info`` prints."""
    span = (st.last_ns - st.first_ns) / 1e9 if st.first_ns is not None and st.last_ns is not None else 0.0
    import datetime as _dt

    if st.complete:
        how = "complete (closed cleanly)"
    elif st.truncated:
        how = (f"CUT SHORT: TRUNCATED at byte {st.stop_byte} of {st.size}: {st.messages} messages in {st.chunks} chunks recovered,"
               f" everything before that byte ({st.problem})")  # fmt: skip
    else:
        how = (f"CUT SHORT: not closed (no footer: the writer was killed, lost power or is still writing);"
               f" read to its end, {st.messages} messages in {st.chunks} chunks")  # fmt: skip

    def utc(ns: int) -> str:
        return _dt.datetime.fromtimestamp(ns / 1e9, _dt.UTC).isoformat(timespec="milliseconds")

    when = f" (log times {utc(st.first_ns)} to {utc(st.last_ns)})" if st.first_ns is not None and st.last_ns is not None else ""
    lines = [f"{st.path}: {how}", f"  {st.messages} messages in {st.chunks} chunks over {span:.1f} s{when}"]
    rec = st.metadata.get("recording", {})
    if "wall_s" in rec:
        start = _dt.datetime.fromtimestamp(float(rec["wall_s"]), _dt.UTC).isoformat(timespec="seconds")
        lines.append(f"  started {start} on {rec.get('host', '?')}" + (f", device {rec['device_id']}" if "device_id" in rec else ""))
    for topic in sorted(t for t in set(st.channels) | set(st.counts) if st.counts.get(t)):
        schema = st.channels.get(topic, "")
        lines.append(f"  {topic:<24} {st.counts.get(topic, 0):>9}  {schema}")
    empty = sorted(t for t in st.channels if not st.counts.get(t))
    if empty:
        lines.append(f"  no messages on: {', '.join(empty)}")
    if any(t.startswith(ch.WIRE_PREFIX) and st.counts.get(t) for t in st.counts):
        lines.append("  (/wire/ channels: messages as the daemon published them; export expands them into the per-sample tables,"
                     " `exo recording expand` into a file for Foxglove)")  # fmt: skip
    return "\n".join(lines)


KNOWN_TOPICS = {c.topic for c in ch.ALL}
