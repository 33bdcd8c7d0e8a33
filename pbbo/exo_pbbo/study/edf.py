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
import math
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: the most signals a header may declare (its header is then 1 MB)
MAX_SIGNALS = 4096
#: Hz, the fastest sampling of any signal (no physiological amplifier samples faster)
MAX_RATE_HZ = 100_000.0
#: s, the longest file read (a day)
MAX_DURATION_S = 86_400.0
#: samples loaded at most, all loaded signals together (1.6 GB as float64)
MAX_VALUES = 200_000_000
#: EDF's physical minimum and maximum are 8 characters: no plain number beyond this fits
MAX_PHYSICAL = 99_999_999.0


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
    signals: list[EdfSignal]  # those read (every one but the annotations, unless a few were asked for)
    record_s: float
    labels: list[str] = field(default_factory=list)  # every signal's label in the header but the annotations'
    rates: dict[str, float] = field(default_factory=dict)  # label -> Hz, every signal in the header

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
        value = float(text)
    except ValueError:
        raise EdfError(f"{path}: the header's {what} is not a number ({text!r})") from None
    if not math.isfinite(value):
        raise EdfError(f"{path}: the header's {what} is not a finite number ({text!r})")
    return value


def _integer(text: str, path: Path, what: str, lo: int, hi: int) -> int:
    value = _number(text, path, what)
    if value != int(value) or not lo <= value <= hi:
        raise EdfError(f"{path}: the header's {what} must be a whole number from {lo} to {hi}, got {text!r}")
    return int(value)


@dataclass
class _Header:
    start: dt.datetime
    header_bytes: int
    n_records: int  # -1: unknown (count the file's records)
    record_s: float
    labels: list[str]
    units: list[str]
    pmin: list[float]
    pmax: list[float]
    dmin: list[int]
    dmax: list[int]
    spr: list[int]


def _read_header(path: Path) -> _Header:
    try:
        with open(path, "rb") as f:
            raw = f.read(256)
            if len(raw) < 256 or raw[:8].strip() != b"0":
                raise EdfError(f"{path}: not an EDF file (the header does not start with version '0')")
            ns = _integer(_field(raw[252:256], path, "number of signals"), path, "number of signals", 1, MAX_SIGNALS)
            h = f.read(256 * ns)
    except OSError as err:
        raise EdfError(f"{path}: cannot read ({err.strerror or err})") from None
    date = _field(raw[168:176], path, "start date")
    time_ = _field(raw[176:184], path, "start time")
    try:
        d, m, y = (int(x) for x in date.split("."))
        hh, mm, ss = (int(x) for x in time_.split("."))
        start = dt.datetime(1900 + y if y >= 85 else 2000 + y, m, d, hh, mm, ss)
    except ValueError:
        raise EdfError(f"{path}: bad start date/time {date!r} {time_!r} (expected dd.mm.yy hh.mm.ss)") from None
    header_bytes = _integer(_field(raw[184:192], path, "header size"), path, "number of header bytes", 512, 256 * (MAX_SIGNALS + 1))
    reserved = _field(raw[192:236], path, "reserved field")
    if reserved.startswith("EDF+D"):
        raise EdfError(f"{path}: EDF+D (discontinuous) is not supported; export it as EDF+C")
    n_records = _integer(_field(raw[236:244], path, "number of records"), path, "number of records", -1, 99_999_999)
    record_s = _number(_field(raw[244:252], path, "record duration"), path, "record duration")
    if header_bytes != 256 * (ns + 1) or len(h) < 256 * ns:
        raise EdfError(f"{path}: header says {ns} signals and {header_bytes} header bytes, which do not agree")
    if not 0 < record_s <= MAX_DURATION_S:
        raise EdfError(f"{path}: record duration must be > 0 s and at most a day, got {record_s:g}")

    def col(offset: int, width: int, what: str) -> list[str]:
        base = offset * ns
        return [_field(h[base + i * width : base + (i + 1) * width], path, what) for i in range(ns)]

    labels = col(0, 16, "label")
    spr = [_integer(x, path, f"samples per record of {lab!r}", 1, 10**8) for x, lab in zip(col(216, 8, "samples per record"), labels)]
    hd = _Header(start, header_bytes, n_records, record_s, labels, col(96, 8, "physical dimension"),
                 [_number(x, path, "physical minimum") for x in col(104, 8, "physical minimum")],
                 [_number(x, path, "physical maximum") for x in col(112, 8, "physical maximum")],
                 [_integer(x, path, "digital minimum", -32768, 32767) for x in col(120, 8, "digital minimum")],
                 [_integer(x, path, "digital maximum", -32768, 32767) for x in col(128, 8, "digital maximum")], spr)  # fmt: skip
    for i, lab in enumerate(labels):
        if lab.startswith("EDF Annotations"):
            continue
        rate = spr[i] / record_s
        if rate > MAX_RATE_HZ:
            raise EdfError(f"{path}: signal {lab!r}: {spr[i]} samples per {record_s:g} s record is {rate:.3g} Hz,"
                           f" faster than any amplifier samples ({MAX_RATE_HZ:g} Hz at most)")  # fmt: skip
        if hd.dmax[i] <= hd.dmin[i]:
            raise EdfError(f"{path}: signal {lab!r} has an empty digital range ({hd.dmin[i]} to {hd.dmax[i]})")
        if hd.pmax[i] == hd.pmin[i] or max(abs(hd.pmin[i]), abs(hd.pmax[i])) > MAX_PHYSICAL:
            raise EdfError(f"{path}: signal {lab!r} has no usable physical range ({hd.pmin[i]:g} to {hd.pmax[i]:g})")
    return hd


def read_edf(path: str | Path, labels: Collection[str] | None = None, max_values: int = MAX_VALUES) -> EdfFile:
    """Read an EDF / EDF+C file (only the signals ``labels``, if given); :class:`EdfError` with the file and the problem otherwise.

    The data is mapped, not read whole: a file of any size costs the signals asked for, and
    those at most ``max_values`` samples together.
    """
    path = Path(path)
    hd = _read_header(path)
    ns = len(hd.labels)
    per_record = sum(hd.spr)
    try:
        size = path.stat().st_size
    except OSError as err:
        raise EdfError(f"{path}: cannot read ({err.strerror or err})") from None
    complete = max(0, size - hd.header_bytes) // (2 * per_record)
    n_records = complete if hd.n_records < 0 else hd.n_records
    if complete < n_records:
        raise EdfError(f"{path}: header says {n_records} records, the file holds {complete} (cut off?)")
    if complete > n_records:
        raise EdfError(f"{path}: the file holds {complete} records, its header says {n_records}: not one EDF file")
    if n_records * hd.record_s > MAX_DURATION_S:
        raise EdfError(f"{path}: {n_records} records of {hd.record_s:g} s is more than a day, more than a study reads")
    names = [lab for lab in hd.labels if not lab.startswith("EDF Annotations")]
    rates = {hd.labels[i]: hd.spr[i] / hd.record_s for i in range(ns) if not hd.labels[i].startswith("EDF Annotations")}
    take = [i for i in range(ns) if hd.labels[i] in names and (labels is None or hd.labels[i] in labels)]
    total = sum(n_records * hd.spr[i] for i in take)
    if total > max_values:
        raise EdfError(f"{path}: the signals read hold {total} samples, more than this reads ({max_values} at most):"
                       " map only the muscles needed, or split the file")  # fmt: skip
    signals = []
    if n_records:
        body = np.memmap(path, dtype="<i2", mode="r", offset=hd.header_bytes, shape=(n_records, per_record))
        starts = np.cumsum([0, *hd.spr])
        for i in take:
            dig = np.array(body[:, starts[i] : starts[i + 1]], dtype=np.float64).reshape(-1)
            phys = (dig - hd.dmin[i]) * ((hd.pmax[i] - hd.pmin[i]) / (hd.dmax[i] - hd.dmin[i])) + hd.pmin[i]
            signals.append(EdfSignal(hd.labels[i], hd.units[i], hd.spr[i] / hd.record_s, phys))
        del body
    else:
        signals = [EdfSignal(hd.labels[i], hd.units[i], hd.spr[i] / hd.record_s, np.zeros(0)) for i in take]
    return EdfFile(hd.start, signals, hd.record_s, names, rates)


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
