"""argparse ``type=`` functions every ``exo`` command shares: a slip on the command line is
refused before anything runs, in one line naming the option (argparse's own
``error: argument --port: ...``, exit status 2), instead of a traceback later or a value
nothing can use.

* :func:`port` (and :func:`port_or_off`): a TCP port, 0 to 65535;
* :func:`number`: a finite float in a range (``number(gt=0)`` for durations and rates);
* :func:`integer`: an int in a range; :data:`row_id` an SQLite row id (1 to 2**63 - 1);
* :func:`output_file`, :func:`output_folder`: where a command will write, checked to be
  writable first (the folder exists or can be made, and this user may write there), so a run
  does not end with its results and a traceback;
* :func:`store_file`: an SQLite file that exists, or that can be made there;
* :func:`device_id`: an exo's device id, the part of every key ``exo/<id>/...`` (no '/', no
  wildcard, nothing empty: :func:`exo_protocol.wire.device_id_problem`), for every ``--device-id``.

A file can still fail at the write (a full disk, a folder removed meanwhile): the commands
catch that too; these checks make the usual slips fail at the start, with nothing changed.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

from exo_protocol.seeds import MAX_SEED
from exo_protocol.wire import device_id_problem

MAX_PORT = 65535


def _refuse(what: str, text: str) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f"expected {what}, got {text!r}")


def port(text: str) -> int:
    """A TCP port: an integer from 0 (any free one) to 65535."""
    try:
        value = int(text, 10)
    except ValueError:
        raise _refuse("a TCP port from 0 to 65535", text) from None
    if not 0 <= value <= MAX_PORT:
        raise _refuse("a TCP port from 0 to 65535", text)
    return value


def port_or_off(text: str) -> int:
    """A TCP port, or -1 for none (the panel's observer view)."""
    if text.strip() == "-1":
        return -1
    try:
        return port(text)
    except argparse.ArgumentTypeError:
        raise _refuse("a TCP port from 0 to 65535, or -1 for none", text) from None


def _bounds(ge: float | None, gt: float | None, le: float | None, lt: float | None) -> str:
    parts = []
    if ge is not None:
        parts.append(f">= {ge:g}")
    if gt is not None:
        parts.append(f"> {gt:g}")
    if le is not None:
        parts.append(f"<= {le:g}")
    if lt is not None:
        parts.append(f"< {lt:g}")
    return " and ".join(parts)


def number(*, ge: float | None = None, gt: float | None = None, le: float | None = None, lt: float | None = None,
           unit: str = "") -> Callable[[str], float]:  # fmt: skip
    """A type for a finite float within the bounds given (``nan`` and ``inf`` are never numbers here)."""
    bounds = _bounds(ge, gt, le, lt)
    what = "a finite number" + (f" {bounds}" if bounds else "") + (f" ({unit})" if unit else "")

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise _refuse(what, text) from None
        if not math.isfinite(value) or (ge is not None and value < ge) or (gt is not None and value <= gt):
            raise _refuse(what, text)
        if (le is not None and value > le) or (lt is not None and value >= lt):
            raise _refuse(what, text)
        return value

    parse.__name__ = "number"
    return parse


def numbers(*, ge: float | None = None, gt: float | None = None, le: float | None = None, lt: float | None = None,
            unit: str = "") -> Callable[[str], tuple[float, ...]]:  # fmt: skip
    """A type for a comma-separated list of :func:`number` (at least one)."""
    one = number(ge=ge, gt=gt, le=le, lt=lt, unit=unit)
    bounds = _bounds(ge, gt, le, lt)
    what = "comma-separated finite numbers" + (f" {bounds}" if bounds else "") + (f" ({unit})" if unit else "")

    def parse(text: str) -> tuple[float, ...]:
        parts = [p.strip() for p in text.split(",")]
        if not text.strip() or len(parts) > 100:
            raise _refuse(what, text)
        try:
            return tuple(one(p) for p in parts)
        except argparse.ArgumentTypeError:
            raise _refuse(what, text) from None

    parse.__name__ = "numbers"
    return parse


def integer(*, ge: int | None = None, le: int | None = None, what: str | None = None) -> Callable[[str], int]:
    """A type for an int within the bounds given (``what`` says what is expected instead, bounds and all)."""
    bounds = _bounds(ge, None, le, None)
    desc = what or "an integer" + (f" {bounds}" if bounds else "")

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise _refuse(desc, text) from None
        if (ge is not None and value < ge) or (le is not None and value > le):
            raise _refuse(desc, text)
        return value

    parse.__name__ = "integer"
    return parse


#: A row id of an SQLite table (a session's id): what SQLite can look up.
row_id = integer(ge=1, le=MAX_SEED, what="an id from 1 to 2**63 - 1")
row_id.__doc__ = "A session's (an SQLite row's) id: 1 to 2**63 - 1."


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _writable_folder(path: Path, folder: Path) -> str | None:
    """Why ``folder`` (which exists) cannot take ``path``, or None."""
    if not folder.is_dir():
        return f"cannot write {path}: {folder} is not a folder"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"cannot write {path}: no permission to write in {folder}"
    return None


def writable_file_problem(path: Path, make_parents: bool = False) -> str | None:
    """Why a file cannot be written at ``path`` (replacing what is there), or None."""
    if path.is_dir():
        return f"cannot write {path}: it is a folder"
    if path.exists():
        return None if os.access(path, os.W_OK) else f"cannot write {path}: no permission"
    parent = path.parent if not make_parents else _nearest_existing(path.parent)
    if not parent.exists():
        return f"cannot write {path}: no folder {path.parent}"
    return _writable_folder(path, parent)


def writable_folder_problem(path: Path) -> str | None:
    """Why files cannot be written in the folder ``path`` (made if missing), or None."""
    return _writable_folder(path, path if path.exists() else _nearest_existing(path))


def _checked_path(text: str, what: str, problem: Callable[[Path], str | None]) -> Path:
    """``text`` as a path, refused as ``what`` when empty, or saying ``problem``'s reason."""
    if not text:
        raise _refuse(what, text)
    why = problem(Path(text))
    if why:
        raise argparse.ArgumentTypeError(why)
    return Path(text)


def output_file(text: str) -> Path:
    """A file a command will write (its folder exists and may be written in)."""
    return _checked_path(text, "a file to write", writable_file_problem)


def output_file_in_new_folder(text: str) -> Path:
    """A file a command will write, its missing folders made first."""
    return _checked_path(text, "a file to write", lambda p: writable_file_problem(p, make_parents=True))


def output_folder(text: str) -> Path:
    """A folder a command will write files in (made if missing)."""
    return _checked_path(text, "a folder to write in", writable_folder_problem)


def store_file(text: str) -> Path:
    """An SQLite file: one that exists, or one that can be made there (with its folders)."""
    if not text:
        raise _refuse("an SQLite file", text)
    p = Path(text)
    if p.exists() and not p.is_dir():
        if not os.access(p, os.R_OK):
            raise argparse.ArgumentTypeError(f"cannot read {p}")
        return p
    if p.is_dir():
        return p  # the store's own check says what to do with a folder
    why = writable_file_problem(p, make_parents=True)
    if why:
        raise argparse.ArgumentTypeError(why)
    return p


def device_id(text: str) -> str:
    """An exo's device id: 1 to 64 letters, digits, '-' or '_' (``*``, ``a/b``, ``$`` or '' would
    name no key, or every exo at once)."""
    if why := device_id_problem(text):
        raise argparse.ArgumentTypeError(why)
    return text
