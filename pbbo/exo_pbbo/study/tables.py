"""Reading the CSV exports of outside devices, with a column map and errors that name what is wrong."""

from __future__ import annotations

import csv
import datetime as dt
import io
from pathlib import Path

import numpy as np


class InputError(ValueError):
    """Bad input (a file, a column, a missing value); ``str()`` is one line naming what is wrong."""


def read_csv_columns(path: Path, wanted: dict[str, str], what: str, hint: str) -> tuple[dict[str, list[str]], list[str]]:
    """The text of the columns ``wanted`` (role -> column name) of a CSV, and every column name.

    The header is the first line (of the first 60) that holds every wanted name, so exports
    with lines of device information above the table read as they are. A missing column is
    an :class:`InputError` listing the columns there are and how to map one (``hint``).
    """
    try:
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except FileNotFoundError:
        raise InputError(f"{what} file {path}: no such file") from None
    except UnicodeDecodeError:
        raise InputError(f"{what} file {path}: not a text (UTF-8) CSV file") from None
    except OSError as err:
        raise InputError(f"{what} file {path}: cannot read ({err.strerror})") from None
    sample = text[:4096]
    try:
        dialect: type[csv.Dialect] | csv.Dialect = csv.Sniffer().sniff(sample, delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    rows = list(csv.reader(io.StringIO(text), dialect))
    header_at = None
    for i, row in enumerate(rows[:60]):
        names = [c.strip() for c in row]
        if all(w in names for w in wanted.values()):
            header_at = i
            break
    if header_at is None:
        head = _likely_header(rows[:60], wanted)
        cols = ", ".join(c.strip() for c in head[:20]) or "none"
        have = [c.strip() for c in head]
        missing = [f"{role} ({name!r})" for role, name in wanted.items() if name not in have]
        raise InputError(f"{what} file {path}: no column for {', '.join(missing) or 'every role'} (columns: {cols}); {hint}")
    names = [c.strip() for c in rows[header_at]]
    idx = {role: names.index(name) for role, name in wanted.items()}
    out: dict[str, list[str]] = {role: [] for role in wanted}
    for row in rows[header_at + 1 :]:
        if not any(c.strip() for c in row):
            continue
        for role, i in idx.items():
            out[role].append(row[i].strip() if i < len(row) else "")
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


def numbers(values: list[str], path: Path, column: str, what: str) -> np.ndarray:
    """Floats of a column; the first value that is not a number is named with its row."""
    out = np.empty(len(values))
    for i, v in enumerate(values):
        try:
            out[i] = float(v.replace(",", ".")) if v.count(",") == 1 and "." not in v else float(v)
        except ValueError:
            raise InputError(f"{what} file {path}: column {column!r}, data row {i + 1}: {v[:30]!r} is not a number") from None
    if not np.all(np.isfinite(out)):
        raise InputError(f"{what} file {path}: column {column!r} holds a non-finite value")
    return out


def parse_wall(text: str, what: str) -> float:
    """An ISO 8601 date and time (a time zone, or the machine's local time) -> s since the Unix epoch."""
    try:
        t = dt.datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except ValueError:
        raise InputError(f"{what}: {text!r} is not an ISO 8601 date and time (e.g. 2026-12-16T09:00:00+01:00)") from None
    return t.timestamp()


def times(values: list[str], path: Path, column: str, what: str, start_wall: float | None) -> np.ndarray:
    """Wall-clock times (s since the epoch) of a time column.

    A column of ISO 8601 dates and times is absolute. Anything else is time from the file's
    start: seconds (``12.5``), ``mm:ss`` or ``h:mm:ss`` (``0:01:23.4``), and needs
    ``start_wall``, the wall-clock time of zero.
    """
    if not values:
        raise InputError(f"{what} file {path}: no data rows")
    first = values[0].strip()
    if "-" in first[1:] and ("T" in first or " " in first):
        return np.array([parse_wall(v, f"{what} file {path}, column {column!r}") for v in values])
    rel = np.empty(len(values))
    for i, v in enumerate(values):
        try:
            parts = [float(p) for p in v.split(":")]
        except ValueError:
            raise InputError(f"{what} file {path}: column {column!r}, data row {i + 1}: {v[:30]!r} is not a time") from None
        if len(parts) > 3:
            raise InputError(f"{what} file {path}: column {column!r}, data row {i + 1}: {v[:30]!r} is not a time")
        s = 0.0
        for p in parts:
            s = s * 60.0 + p
        rel[i] = s
    if start_wall is None:
        raise InputError(
            f"{what} file {path}: its times are relative to its start; give the wall-clock start (--{what.lower()}-start ISO-TIME)"
        )
    if np.any(np.diff(rel) < 0):
        i = int(np.argmax(np.diff(rel) < 0))
        raise InputError(f"{what} file {path}: column {column!r} goes back in time at data row {i + 2}")
    return start_wall + rel
