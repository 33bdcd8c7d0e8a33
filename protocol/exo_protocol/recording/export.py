"""Recordings as tables: one CSV or Parquet file per stream, for people who want tables.

The three telemetry channels (left leg, right leg, gait state) become one wide table
``telemetry`` (a row per sample: ``t``, ``t_wall``, phase, cycle time, speed, then each
leg's columns suffixed ``_l`` / ``_r``); every other channel is a table of its own, its
columns the channel's schema fields. Lists (profile parameters, RR intervals, faults) are
written as JSON text. Parquet needs ``pyarrow`` (``pip install 'exo-pbbo[parquet]'``).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from exo_protocol.recording import channels as ch
from exo_protocol.recording.reader import ReadState, RecordingError, iter_records

_TELEMETRY = {ch.TELEMETRY_LEFT.topic: "_l", ch.TELEMETRY_RIGHT.topic: "_r", ch.GAIT_STATE.topic: ""}
TABLE_NAMES = {
    ch.TELEMETRY_BATCH.topic: "telemetry_batches",
    ch.GAIT_EVENTS.topic: "gait_events",
    ch.STATUS.topic: "status",
    ch.FAULTS.topic: "events",
    ch.SESSION_STATE.topic: "session_state",
    ch.SESSION_EVENTS.topic: "session_events",
    ch.CONDITIONS.topic: "conditions",
    ch.HEART_RATE.topic: "heart_rate",
    ch.RECORDER.topic: "recorder_health",
}
_STAMP_COLS = ("t_wall", "recv_wall", "recv_mono")


def telemetry_columns() -> list[tuple[str, str]]:
    """The wide telemetry table's ``(column, kind)``s."""
    cols = [("t", "number")] + [(c, "number") for c in _STAMP_COLS]
    cols += [(k, v[0]) for k, v in ch.GAIT_STATE.fields.items() if k != "t" and k not in _STAMP_COLS]
    for suffix in ("_l", "_r"):
        cols += [(k + suffix, v[0]) for k, v in ch.TELEMETRY_LEFT.fields.items() if k != "t" and k not in _STAMP_COLS]
    return cols


def table_columns(topic: str) -> list[tuple[str, str]]:
    """A channel's table ``(column, kind)``s: its schema fields, the stamps last."""
    f = ch.BY_TOPIC[topic].fields
    return [(k, v[0]) for k, v in f.items() if k not in _STAMP_COLS] + [(c, "number") for c in _STAMP_COLS]


def _cell(v: Any) -> Any:
    return json.dumps(v) if isinstance(v, (list, dict)) else v


def tables(path: str | Path, state: ReadState) -> Iterator[tuple[str, dict[str, Any]]]:
    """``(table, row)`` for every message, the telemetry joined per sample."""
    pending: dict[float, dict[str, Any]] = {}
    parts: dict[float, int] = {}
    for topic, _ns, rec in iter_records(path, None, state):
        suffix = _TELEMETRY.get(topic)
        if suffix is None:
            name = TABLE_NAMES.get(topic)
            if name is not None:
                yield name, {k: _cell(v) for k, v in rec.items()}
            continue
        t = float(rec["t"])
        row = pending.setdefault(t, {"t": t})
        for k, v in rec.items():
            if k == "t":
                continue
            if k in _STAMP_COLS:
                row.setdefault(k, v)
            else:
                row[k + suffix] = v
        parts[t] = parts.get(t, 0) + 1
        if parts[t] == 3:
            yield "telemetry", pending.pop(t)
            del parts[t]
    for t in sorted(pending):  # samples of which a part was cut off
        yield "telemetry", pending[t]


def export(
    path: str | Path, out_dir: str | Path, fmt: str = "csv", progress: Callable[[ReadState], None] | None = None
) -> tuple[list[Path], ReadState]:
    """Write every table of ``path`` into ``out_dir`` as ``fmt`` (csv / parquet); returns the
    files. ``progress`` is called with the read state (``bytes_read`` of ``size``) every
    10,000 rows."""
    if fmt not in ("csv", "parquet"):
        raise ValueError(f"--format must be csv or parquet, got {fmt!r}")
    out = Path(out_dir)
    cols = {"telemetry": telemetry_columns()} | {name: table_columns(t) for t, name in TABLE_NAMES.items()}
    st = ReadState(Path(path))
    if fmt == "csv":
        writers: dict[str, Any] = {}
        files: dict[str, Any] = {}
        try:
            for i, (name, row) in enumerate(tables(path, st)):
                if progress is not None and i % 10_000 == 0:
                    progress(st)
                w = writers.get(name)
                if w is None:
                    out.mkdir(parents=True, exist_ok=True)
                    files[name] = (out / f"{name}.csv").open("w", newline="")
                    w = writers[name] = csv.DictWriter(files[name], fieldnames=[c for c, _ in cols[name]], extrasaction="ignore")
                    w.writeheader()
                w.writerow(row)
        finally:
            for f in files.values():
                f.close()
        return [out / f"{n}.csv" for n in sorted(files)], st
    return _parquet(path, out, cols, st, progress), st


def _parquet(
    path: str | Path, out: Path, cols: dict[str, list[tuple[str, str]]], st: ReadState, progress: Callable[[ReadState], None] | None
) -> list[Path]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise RecordingError("parquet export needs pyarrow: pip install 'exo-pbbo[parquet]' (or use --format csv)") from None
    kinds = {"number": pa.float64(), "number?": pa.float64(), "integer": pa.int64(), "string": pa.string(),
             "boolean": pa.bool_(), "boolean?": pa.bool_()}  # fmt: skip
    schemas = {n: pa.schema([(c, kinds.get(k, pa.string())) for c, k in cs]) for n, cs in cols.items()}
    buffers: dict[str, list[dict[str, Any]]] = {}
    writers: dict[str, Any] = {}

    def flush(name: str) -> None:
        rows = buffers.get(name)
        if not rows:
            return
        if name not in writers:
            out.mkdir(parents=True, exist_ok=True)
            writers[name] = pq.ParquetWriter(out / f"{name}.parquet", schemas[name])
        names = schemas[name].names
        writers[name].write_table(pa.Table.from_pylist([{c: r.get(c) for c in names} for r in rows], schema=schemas[name]))
        rows.clear()

    try:
        for i, (name, row) in enumerate(tables(path, st)):
            if progress is not None and i % 10_000 == 0:
                progress(st)
            buffers.setdefault(name, []).append(row)
            if len(buffers[name]) >= 50_000:
                flush(name)
        for name in list(buffers):
            flush(name)
    finally:
        for w in writers.values():
            w.close()
    return [out / f"{n}.parquet" for n in sorted(writers)]
