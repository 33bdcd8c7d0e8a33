"""The recordings folder stays within its bound: a run's start removes this exo's oldest runs.

With ``network.record_every_run`` each ``exo daemon run`` adds a file of some 57 MB an hour of
walking, and nothing else ever removes one: the exo's disk would fill within weeks of clinic
days. So before a run starts recording into ``recordings_folder``, :func:`prune_recordings`
removes the oldest of this exo's own run recordings until those left take at most
``network.recordings_keep_mb`` and the disk that holds them has at least
``network.recordings_min_free_mb`` free (the system's journal and updates need room too);
the folder then holds at most that much plus the run now being recorded.

Only files that ``record_every_run`` itself names are ever removed: regular files (a symbolic
link is neither followed nor removed) named ``<device_id>-<YYYYmmddTHHMMSSZ>[-N].mcap``, the
oldest first by that UTC start (and ``N``; so an exo whose clock ran behind at a start, with
no network time outdoors, has that run counted as older than it is). What was not fetched
before it was removed is gone, a fetch of it cut off before the run started included (the
laptop is told it is not on the exo), so the bound is the clinic's choice: fetch after each
day, or raise the bound. The bound is kept at each run's start; one run's own file grows with
it (some 460 MB in an 8-hour day).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

MB = 1_000_000  # bytes


@dataclass(frozen=True)
class Removed:
    """One run recording :func:`prune_recordings` removed, and why."""

    name: str
    size: int  # bytes
    why: str  # "size": beyond recordings_keep_mb; "room": to leave recordings_min_free_mb free


@dataclass(frozen=True)
class Pruned:
    """What :func:`prune_recordings` did, and what it could not."""

    removed: list[Removed]
    free: int | None  # bytes free on the disk before (None: not asked, or it could not be)
    short: int  # bytes the disk is still short of the floor (0: the floor is met, or none asked)
    left: int  # this exo's run recordings still in the folder


def run_recording_pattern(device_id: str) -> re.Pattern[str]:
    """The names ``record_every_run`` gives this exo's runs; group 1 the UTC start, 2 the ``N`` of ``-N``."""
    return re.compile(re.escape(device_id) + r"-([0-9]{8}T[0-9]{6}Z)(?:-([2-9]|[1-9][0-9]))?\.mcap")


def free_bytes(folder: Path) -> int:
    """Bytes free to this process on the disk that holds ``folder``, or its nearest existing
    parent folder (``OSError`` if it cannot be asked)."""
    while not folder.exists() and folder.parent != folder:
        folder = folder.parent
    return shutil.disk_usage(folder).free


def prune_recordings(
    folder: Path, device_id: str, keep_mb: float | None, min_free_mb: float = 0.0, free: Callable[[Path], int] | None = None
) -> Pruned:
    """Remove the oldest of ``device_id``'s run recordings in ``folder`` until the rest take at
    most ``keep_mb`` MB (10^6 bytes; None: any size) and the disk has ``min_free_mb`` MB free
    (0: no floor). The free space is asked once (``free``, :func:`free_bytes` by default); a removal counts what it frees on
    the disk (its blocks; nothing for a file with another link), so a disk that does not
    free what it should never costs more than its own files' worth. A folder that does not
    exist yet has nothing to remove; a file that cannot be removed is left; a disk that
    cannot be asked is no floor (``OSError`` only if the folder cannot be read)."""
    pattern = run_recording_pattern(device_id)
    runs: list[tuple[tuple[str, int], str, int, int]] = []  # (order, name, size, bytes a removal frees)
    try:
        with os.scandir(folder) as entries:
            for e in entries:
                m = pattern.fullmatch(e.name)
                if m is None:
                    continue
                try:
                    st = e.stat(follow_symlinks=False)
                except FileNotFoundError:
                    continue
                if stat.S_ISREG(st.st_mode):
                    frees = st.st_blocks * 512 if st.st_nlink == 1 else 0
                    runs.append(((m.group(1), int(m.group(2) or 1)), e.name, st.st_size, frees))
    except FileNotFoundError:
        pass
    runs.sort()
    total = sum(r[2] for r in runs)
    bound = math.inf if keep_mb is None else keep_mb * MB
    free_now: int | None = None
    if min_free_mb > 0:
        try:
            free_now = (free or free_bytes)(folder)
        except OSError:
            free_now = None
    missing = max(0, int(min_free_mb * MB) - free_now) if free_now is not None else 0
    removed: list[Removed] = []
    left = len(runs)
    for _, name, size, frees in runs:
        why = "size" if total > bound else "room" if missing > 0 else ""
        if not why:
            break
        try:
            os.unlink(folder / name)
        except FileNotFoundError:
            pass
        except OSError:
            continue  # not ours to remove after all (permissions): it still counts
        total -= size
        missing = max(0, missing - frees)
        left -= 1
        removed.append(Removed(name, size, why))
    return Pruned(removed, free_now, missing, left)
