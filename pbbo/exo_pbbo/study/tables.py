"""Reading the CSV exports of outside devices, with a column map and errors that name what is wrong.

A file is read as a stream, line by line, each line at most :data:`MAX_LINE_CHARS` long and
at most ``max_rows`` data rows (the caller's bound: breaths for a metabolic export, samples
for EMG), so that a file of any size (a 2 GB file of zeros, a 10 MB line) costs at most that
much memory and ends in one :class:`InputError` naming the file and the line. Values are then
checked against what a body can do (:class:`Plausible`), the first one outside named with its
row and channel.
"""

from __future__ import annotations

import csv
import datetime as dt
import math
from array import array
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from exo_pbbo.study.text_lines import LineProblem, bounded_lines, open_text

#: characters of one line of a CSV export (a row of a few dozen columns is a few hundred)
MAX_LINE_CHARS = 65_536
#: the header is looked for in the first this many rows
HEADER_ROWS = 60
#: s, the longest file a study reads (a day of recording)
MAX_SPAN_S = 86_400.0
#: wall-clock times a study's files may carry: EDF's own range of dates (1985 to 2084)
WALL_RANGE = (
    dt.datetime(1985, 1, 1, tzinfo=dt.UTC).timestamp(),
    dt.datetime(2085, 1, 1, tzinfo=dt.UTC).timestamp(),
)


class InputError(ValueError):
    """Bad input (a file, a column, a missing value); ``str()`` is one line naming what is wrong."""


@dataclass(frozen=True)
class Plausible:
    """The values a channel can hold (inclusive), with its unit: what a body (or its instrument) gives."""

    channel: str  # e.g. "VO2"
    lo: float
    hi: float
    unit: str

    def check(self, values: np.ndarray, where: str, item: str = "data row", hint: str = "") -> None:
        """:class:`InputError` naming the first value outside (its row or sample, the channel, the range)."""
        v = np.asarray(values, dtype=float)
        bad = ~np.isfinite(v) | (v < self.lo) | (v > self.hi)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise InputError(
                f"{where}, {item} {i + 1}: {self.channel} {v[i]:.6g} {self.unit} is outside what a body gives"
                f" ({self.channel} from {self.lo:g} to {self.hi:g} {self.unit}){hint}"
            )


def _open_text(path: Path, what: str) -> TextIO:
    try:
        return open_text(path, encoding="utf-8-sig", newline="")  # closed by the caller
    except FileNotFoundError:
        raise InputError(f"{what} file {path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{what} file {path}: is a folder, not a file") from None
    except OSError as err:
        raise InputError(f"{what} file {path}: cannot read ({err.strerror or err})") from None


def _lines(f: TextIO, path: Path, what: str) -> Iterator[str]:
    """The file's lines, each at most :data:`MAX_LINE_CHARS` (read no further than that)."""
    try:
        for _, line in bounded_lines(f, MAX_LINE_CHARS):
            yield line
    except LineProblem as p:
        why = {
            "not text": f"not a text (UTF-8) CSV file (line {p.n})",
            "too long": f"line {p.n} is longer than {MAX_LINE_CHARS} characters: not a CSV export",
        }.get(p.kind, f"line {p.n} holds NUL bytes: not a text CSV file")
        raise InputError(f"{what} file {path}: {why}") from None
    except OSError as err:
        raise InputError(f"{what} file {path}: cannot read ({err.strerror or err})") from None


def _rows(path: Path, what: str) -> Generator[list[str], None, None]:
    """The CSV rows of ``path``, streamed (the dialect sniffed from its first 4 kB)."""
    f = _open_text(path, what)
    with f:
        lines = _lines(f, path, what)
        head: list[str] = []
        size = 0
        for line in lines:
            head.append(line)
            size += len(line)
            if size >= 4096:
                break
        try:
            dialect: type[csv.Dialect] | csv.Dialect = csv.Sniffer().sniff("".join(head)[:4096], delimiters=",;\t")
        except csv.Error:
            dialect = csv.excel

        def all_lines() -> Iterator[str]:
            yield from head
            yield from lines

        reader = csv.reader(all_lines(), dialect)
        while True:
            try:
                row = next(reader)
            except StopIteration:
                return
            except csv.Error as err:
                raise InputError(f"{what} file {path}: line {reader.line_num}: not CSV ({err})") from None
            yield row


def read_csv_columns(path: Path, wanted: dict[str, str], what: str, hint: str, max_rows: int = 1_000_000,
                     numeric: frozenset[str] = frozenset(), header_only: bool = False,
                     ) -> tuple[dict[str, list[str] | np.ndarray], list[str]]:  # fmt: skip
    """The columns ``wanted`` (role -> column name) of a CSV, and every column name.

    The header is the first line (of the first 60) that holds every wanted name, so exports
    with lines of device information above the table read as they are. A missing column is
    an :class:`InputError` listing the columns there are and how to map one (``hint``).
    Roles in ``numeric`` come back as float arrays (parsed as they stream in: see
    :func:`number`), the others as text; more than ``max_rows`` data rows is an error.
    ``header_only``: the column names only (nothing past the header is read).
    """
    rows = _rows(path, what)
    first: list[list[str]] = []
    header_at = None
    for row in rows:
        first.append(row)
        names = [c.strip() for c in row]
        if all(w in names for w in wanted.values()):
            header_at = len(first) - 1
            break
        if len(first) >= HEADER_ROWS:
            break
    if header_at is None:
        rows.close()
        head = _likely_header(first, wanted)
        cols = ", ".join(c.strip() for c in head[:20]) or "none"
        have = [c.strip() for c in head]
        missing = [f"{role} ({name!r})" for role, name in wanted.items() if name not in have]
        raise InputError(f"{what} file {path}: no column for {', '.join(missing) or 'every role'} (columns: {cols}); {hint}")
    names = [c.strip() for c in first[header_at]]
    if header_only:
        rows.close()
        return {}, names
    idx = {role: names.index(name) for role, name in wanted.items()}
    text: dict[str, list[str]] = {role: [] for role in wanted if role not in numeric}
    nums: dict[str, array[float]] = {role: array("d") for role in wanted if role in numeric}
    n = 0
    for row in rows:
        if not any(c.strip() for c in row):
            continue
        n += 1
        if n > max_rows:
            rows.close()
            raise InputError(f"{what} file {path}: more than {max_rows} data rows, more than this reads (split the file?)")
        for role, i in idx.items():
            cell = row[i].strip() if i < len(row) else ""
            if role in nums:
                nums[role].append(number(cell, path, wanted[role], what, n))
            else:
                text[role].append(cell)
    out: dict[str, list[str] | np.ndarray] = {}
    for role in wanted:
        out[role] = np.frombuffer(nums[role], dtype=float).copy() if role in nums else text[role]
    return out, names


def _numeric(cell: str) -> bool:
    try:
        float(cell.replace(":", "").strip())
        return True
    except ValueError:
        return False


def _likely_header(rows: list[list[str]], wanted: dict[str, str]) -> list[str]:
    """The row that names the most wanted columns, else the row above the first row of numbers."""
    best = max(rows, key=lambda r: sum(c.strip() in wanted.values() for c in r), default=[])
    if best and any(c.strip() in wanted.values() for c in best):
        return best
    for i in range(len(rows) - 1):
        nxt = [c for c in rows[i + 1] if c.strip()]
        if nxt and sum(_numeric(c) for c in nxt) >= max(1, len(nxt) // 2) and sum(not _numeric(c) for c in rows[i] if c.strip()) >= 2:
            return rows[i]
    return next((r for r in rows if any(c.strip() for c in r)), [])


def number(v: str, path: Path, column: str, what: str, row: int) -> float:
    """One cell as a finite float (a decimal comma read as a point); :class:`InputError` naming its row otherwise."""
    try:
        x = float(v.replace(",", ".")) if v.count(",") == 1 and "." not in v else float(v)
    except ValueError:
        raise InputError(f"{what} file {path}: column {column!r}, data row {row}: {v[:30]!r} is not a number") from None
    if not math.isfinite(x):
        raise InputError(f"{what} file {path}: column {column!r}, data row {row}: {v[:30]!r} is not a finite number")
    return x


def numbers(values: list[str] | np.ndarray, path: Path, column: str, what: str) -> np.ndarray:
    """Floats of a column; the first value that is not a finite number is named with its row."""
    if isinstance(values, np.ndarray):
        return values
    return np.array([number(v, path, column, what, i + 1) for i, v in enumerate(values)], dtype=float)


def parse_wall(text: str, what: str) -> float:
    """An ISO 8601 date and time (a time zone, or the machine's local time) -> s since the Unix epoch,
    from 1985 to 2084 (the dates an EDF file can carry: no recording of a study is dated outside)."""
    try:
        t = dt.datetime.fromisoformat(text.strip().replace("Z", "+00:00")).timestamp()
    except (ValueError, OverflowError, OSError):
        raise InputError(f"{what}: {text[:40]!r} is not an ISO 8601 date and time (e.g. 2026-12-16T09:00:00+01:00)") from None
    if not WALL_RANGE[0] <= t < WALL_RANGE[1]:
        raise InputError(f"{what}: {text[:40]!r} is not a date of a recording (1985 to 2084)")
    return t


def times(values: list[str], path: Path, column: str, what: str, start_wall: float | None) -> np.ndarray:
    """Wall-clock times (s since the epoch) of a time column, strictly increasing, at most a day long.

    A column of ISO 8601 dates and times is absolute. Anything else is time from the file's
    start: seconds (``12.5``), ``mm:ss`` or ``h:mm:ss`` (``0:01:23.4``), from 0, and needs
    ``start_wall``, the wall-clock time of zero.
    """
    if not values:
        raise InputError(f"{what} file {path}: no data rows")
    first = values[0].strip()
    if "-" in first[1:] and ("T" in first or " " in first):
        t = np.array([parse_wall(v, f"{what} file {path}, column {column!r}, data row {i + 1}") for i, v in enumerate(values)])
        _increasing(t - t[0], path, column, what)
        return t
    rel = np.empty(len(values))
    for i, v in enumerate(values):
        try:
            parts = [float(p) for p in v.split(":")]
        except ValueError:
            raise InputError(f"{what} file {path}: column {column!r}, data row {i + 1}: {v[:30]!r} is not a time") from None
        if len(parts) > 3 or not all(math.isfinite(p) for p in parts):
            raise InputError(f"{what} file {path}: column {column!r}, data row {i + 1}: {v[:30]!r} is not a time")
        s = 0.0
        for p in parts:
            s = s * 60.0 + p
        rel[i] = s
    if start_wall is None:
        raise InputError(
            f"{what} file {path}: its times are relative to its start; give the wall-clock start (--{what.lower()}-start ISO-TIME)"
        )
    if np.any(rel < 0):
        i = int(np.argmax(rel < 0))
        raise InputError(f"{what} file {path}: column {column!r}, data row {i + 1}: {values[i][:30]!r} is before the file's start")
    _increasing(rel, path, column, what)
    return start_wall + rel


def _increasing(rel: np.ndarray, path: Path, column: str, what: str) -> None:
    """Times from the first: each after the one before, within :data:`MAX_SPAN_S`."""
    d = np.diff(rel)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0))
        how = "repeats the time of the row before" if d[i] == 0 else "goes back in time"
        raise InputError(f"{what} file {path}: column {column!r} {how} at data row {i + 2}")
    if len(rel) and rel[-1] - rel[0] > MAX_SPAN_S:
        i = int(np.argmax(rel - rel[0] > MAX_SPAN_S))
        raise InputError(f"{what} file {path}: column {column!r}, data row {i + 1}: more than a day after the first row (a day at most)")
