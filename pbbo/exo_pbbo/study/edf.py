"""EDF and EDF+C files (European Data Format), the usual export of EMG amplifiers: read and write.

A file is a 256-byte ASCII header, 256 bytes per signal, then data records of 16-bit
little-endian integers, each record holding ``samples`` values of every signal in turn.
Physical value = ``(digital - dmin) * (pmax - pmin) / (dmax - dmin) + pmin``. The
"EDF Annotations" signal of EDF+ is skipped; discontinuous EDF+D files are refused (their
records do not follow each other in time). The header's start time has a resolution of
one second and no time zone: give the exact start (``start`` in the study manifest) when
it matters.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class EdfError(ValueError):
    """Not a readable EDF file; ``str()`` names the file and the problem."""


@dataclass
class EdfSignal:
    label: str
    unit: str  # physical dimension, e.g. "uV"
    fs: float  # Hz
    data: np.ndarray  # physical values


@dataclass
class EdfFile:
    start: dt.datetime  # naive: the recorder's local time, 1 s resolution
    signals: list[EdfSignal]
    record_s: float

    def signal(self, label: str) -> EdfSignal:
        for s in self.signals:
            if s.label == label:
                return s
        raise KeyError(label)


def _field(raw: bytes, path: Path, what: str) -> str:
    try:
        return raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise EdfError(f"{path}: the header's {what} is not ASCII") from None


def _number(text: str, path: Path, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise EdfError(f"{path}: the header's {what} is not a number ({text!r})") from None


def read_edf(path: str | Path) -> EdfFile:
    """Read an EDF / EDF+C file; :class:`EdfError` with the file and the problem otherwise."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise EdfError(f"{path}: cannot read ({err.strerror})") from None
    if len(raw) < 256 or raw[:8].strip() not in (b"0",):
        raise EdfError(f"{path}: not an EDF file (the header does not start with version '0')")
    date = _field(raw[168:176], path, "start date")
    time_ = _field(raw[176:184], path, "start time")
    try:
        d, m, y = (int(x) for x in date.split("."))
        hh, mm, ss = (int(x) for x in time_.split("."))
        start = dt.datetime(1900 + y if y >= 85 else 2000 + y, m, d, hh, mm, ss)
    except ValueError:
        raise EdfError(f"{path}: bad start date/time {date!r} {time_!r} (expected dd.mm.yy hh.mm.ss)") from None
    header_bytes = int(_number(_field(raw[184:192], path, "header size"), path, "header size"))
    reserved = _field(raw[192:236], path, "reserved field")
    if reserved.startswith("EDF+D"):
        raise EdfError(f"{path}: EDF+D (discontinuous) is not supported; export it as EDF+C")
    n_records = int(_number(_field(raw[236:244], path, "number of records"), path, "number of records"))
    record_s = _number(_field(raw[244:252], path, "record duration"), path, "record duration")
    ns = int(_number(_field(raw[252:256], path, "number of signals"), path, "number of signals"))
    if ns < 1 or header_bytes != 256 * (ns + 1) or len(raw) < header_bytes:
        raise EdfError(f"{path}: header says {ns} signals and {header_bytes} header bytes, which do not agree")
    if record_s <= 0:
        raise EdfError(f"{path}: record duration must be > 0 s, got {record_s}")
    h = raw[256:header_bytes]

    def col(offset: int, width: int, what: str) -> list[str]:
        base = offset * ns
        return [_field(h[base + i * width : base + (i + 1) * width], path, what) for i in range(ns)]

    labels = col(0, 16, "label")
    units = col(16 + 80, 8, "physical dimension")
    pmin = [_number(x, path, "physical minimum") for x in col(16 + 80 + 8, 8, "physical minimum")]
    pmax = [_number(x, path, "physical maximum") for x in col(16 + 80 + 16, 8, "physical maximum")]
    dmin = [_number(x, path, "digital minimum") for x in col(16 + 80 + 24, 8, "digital minimum")]
    dmax = [_number(x, path, "digital maximum") for x in col(16 + 80 + 32, 8, "digital maximum")]
    spr = [int(_number(x, path, "samples per record")) for x in col(16 + 80 + 40 + 80, 8, "samples per record")]
    per_record = sum(spr)
    body = np.frombuffer(raw[header_bytes:], dtype="<i2", count=(len(raw) - header_bytes) // 2)
    complete = len(body) // per_record
    if n_records < 0:
        n_records = complete
    if complete < n_records:
        raise EdfError(f"{path}: header says {n_records} records, the file holds {complete} (cut off?)")
    block = body[: n_records * per_record].reshape(n_records, per_record)
    signals = []
    at = 0
    for i in range(ns):
        dig = block[:, at : at + spr[i]].reshape(-1).astype(np.float64)
        at += spr[i]
        if labels[i].startswith("EDF Annotations"):
            continue
        if dmax[i] == dmin[i] or pmax[i] == pmin[i]:
            raise EdfError(f"{path}: signal {labels[i]!r} has an empty digital or physical range")
        phys = (dig - dmin[i]) * (pmax[i] - pmin[i]) / (dmax[i] - dmin[i]) + pmin[i]
        signals.append(EdfSignal(labels[i], units[i], spr[i] / record_s, phys))
    return EdfFile(start, signals, record_s)


def _ascii(text: str, width: int) -> bytes:
    b = text.encode("ascii", "replace")[:width]
    return b + b" " * (width - len(b))


def _num(v: float, width: int = 8) -> bytes:
    text = f"{v:g}"
    if len(text) > width:
        text = f"{v:.{max(0, width - 6)}e}" if abs(v) >= 1 else f"{v:.{width - 2}f}"[:width]
    return _ascii(text, width)


def write_edf(path: str | Path, start: dt.datetime, signals: list[EdfSignal], record_s: float = 1.0) -> None:
    """Write ``signals`` (equal duration) as EDF+C; each is scaled to 16 bits over its own range."""
    ns = len(signals)
    spr = [int(round(s.fs * record_s)) for s in signals]
    n_records = min(len(s.data) // n for s, n in zip(signals, spr))
    head = _ascii("0", 8) + _ascii("X X X X", 80) + _ascii(f"Startdate {start:%d-%b-%Y}".upper() + " X X X", 80)
    head += _ascii(f"{start:%d.%m.%y}", 8) + _ascii(f"{start:%H.%M.%S}", 8) + _ascii(str(256 * (ns + 1)), 8)
    head += _ascii("EDF+C", 44) + _ascii(str(n_records), 8) + _num(record_s) + _ascii(str(ns), 4)
    ranges = []
    for s in signals:
        lo, hi = float(np.min(s.data)), float(np.max(s.data))
        if hi == lo:
            hi = lo + 1.0
        ranges.append((lo, hi))
    parts = [b"".join(_ascii(s.label, 16) for s in signals), b"".join(_ascii("", 80) for _ in signals),
             b"".join(_ascii(s.unit, 8) for s in signals), b"".join(_num(lo) for lo, _ in ranges),
             b"".join(_num(hi) for _, hi in ranges), b"".join(_ascii("-32768", 8) for _ in signals),
             b"".join(_ascii("32767", 8) for _ in signals), b"".join(_ascii("", 80) for _ in signals),
             b"".join(_ascii(str(n), 8) for n in spr), b"".join(_ascii("", 32) for _ in signals)]  # fmt: skip
    # the header's physical range is rounded to 8 characters: scale with the written values
    ranges = [(float(_num(lo).decode()), float(_num(hi).decode())) for lo, hi in ranges]
    blocks = []
    for s, n, (lo, hi) in zip(signals, spr, ranges):
        dig = np.round((np.asarray(s.data[: n_records * n]) - lo) / (hi - lo) * 65535.0 - 32768.0)
        blocks.append(np.clip(dig, -32768, 32767).astype("<i2").reshape(n_records, n))
    body = np.concatenate(blocks, axis=1).tobytes()
    Path(path).write_bytes(head + b"".join(parts) + body)
