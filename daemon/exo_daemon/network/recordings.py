"""The exo's recordings, served to the laptop after a walk (``exo recording fetch``).

An outdoor walk is recorded on the exo's own disk (``exo daemon run --record``): the link home
may be thin or absent. Back in range, the laptop asks ``cmd/recording`` (a command key: the
router's ACL lets only the laptop's identity ask) to ``list`` the recordings, for one's
``info`` (size and SHA-256) and for ``chunk`` s of it, and puts the file together itself,
resuming where a cut link left it.

A file's SHA-256 is computed on a thread of its own, never on the Zenoh thread that answers
(which also answers the e-stop): a large recording's ``info`` is refused ``not_ready`` with how
far the hash has come until it is known, and known hashes are kept while the file is unchanged.

Only regular ``*.mcap`` files directly in the recordings folder are served: a name is a file
name (``wire.RECORDING_NAME``), never a path, a symbolic link is not followed, and the file
the daemon is writing now is refused until its walk ends (it is not a whole MCAP file yet).
"""

from __future__ import annotations

import base64
import logging
import os
import stat
import threading
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from exo_protocol import wire
from exo_protocol.digest import sha256_of

log = logging.getLogger("exo.recordings")
#: Files at most this large are hashed at once, in the answer (a few ms); larger ones on a thread.
HASH_INLINE_BYTES = 4 << 20
#: Recordings one ``list`` names at most (the first by name; ``more`` says there are others).
MAX_LISTED = 500


class RecordingShelf:
    """Answers ``RecordingRequest`` messages from ``folder()`` (None: no recordings folder).

    ``folder`` and ``writing`` are asked at each request: the folder may come from the
    config or from ``--record``'s file, and ``writing()`` is the file being recorded now (or None).
    """

    def __init__(self, folder: Callable[[], Path | None], writing: Callable[[], Path | None]) -> None:
        self._folder = folder
        self._writing = writing
        self.digests = Digests()

    def handle(self, payload: bytes | None) -> bytes:
        """A query's reply: the answer, or ``wire.Refused`` saying why not."""
        msg = wire.decode_as(payload, wire.RecordingRequest)
        folder = self._folder()
        if folder is None:
            raise wire.Refused(wire.Code.NOT_FOUND, "this exo keeps no recordings: set network.recordings_folder or run with --record")
        if msg.op == "list":
            files = self._list(folder)
            return wire.ok_reply(op="list", folder=str(folder), files=files[:MAX_LISTED], more=len(files) > MAX_LISTED)
        path = self._open_path(folder, msg.name)
        if msg.op == "info":
            size, digest = self.digests.of(path, msg.name)
            return wire.ok_reply(op="info", name=msg.name, size=size, sha256=digest)
        with _open(path) as f:
            size = os.fstat(f.fileno()).st_size
            if msg.offset > size:
                raise wire.Refused(wire.Code.OUT_OF_BOUNDS, f"offset {msg.offset} is past the end of {msg.name} ({size} bytes)")
            f.seek(msg.offset)
            data = f.read(msg.length)
        return wire.ok_reply(op="chunk", name=msg.name, offset=msg.offset, size=size, data=base64.b64encode(data).decode("ascii"))

    def _list(self, folder: Path) -> list[dict[str, object]]:
        writing = self._writing()
        out: list[dict[str, object]] = []
        try:
            entries = sorted(os.scandir(folder), key=lambda e: e.name)
        except OSError as err:
            raise wire.Refused(wire.Code.NOT_FOUND, f"the recordings folder {folder} cannot be read: {err.strerror}") from None
        for e in entries:
            if not wire.RECORDING_NAME.fullmatch(e.name) or not e.is_file(follow_symlinks=False):
                continue
            try:
                st = e.stat(follow_symlinks=False)
            except FileNotFoundError:  # removed since the folder was read
                continue
            out.append({"name": e.name, "size": st.st_size, "mtime": int(st.st_mtime), "writing": _same(Path(e.path), writing)})
            if len(out) > MAX_LISTED:  # one more than is listed: there are more
                break
        return out

    def _open_path(self, folder: Path, name: str) -> Path:
        path = folder / name  # name is a plain file name (checked by the message)
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            raise wire.Refused(wire.Code.NOT_FOUND, f"no recording {name} on this exo") from None
        except OSError as err:  # the folder is a file, or cannot be searched
            raise wire.Refused(wire.Code.NOT_FOUND, f"the recordings folder {folder} cannot be read: {err.strerror}") from None
        if not stat.S_ISREG(st.st_mode):
            raise wire.Refused(wire.Code.BAD_REQUEST, f"{name} is not a regular file (links are not followed)")
        if _same(path, self._writing()):
            raise wire.Refused(wire.Code.NOT_READY, f"{name} is being recorded now: fetch it once the walk has ended")
        return path


def _open(path: Path) -> BinaryIO:
    """``path`` opened to read, a link not followed and a file that is not regular refused
    (it may have been swapped since it was looked at); an error that stops it is a refusal."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as err:
        raise wire.Refused(wire.Code.BAD_REQUEST, f"{path.name} cannot be read: {err.strerror}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise wire.Refused(wire.Code.BAD_REQUEST, f"{path.name} is not a regular file (links are not followed)")
    return os.fdopen(fd, "rb")


def _same(a: Path, b: Path | None) -> bool:
    if b is None:
        return False
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


class Digests:
    """SHA-256s of recordings, each computed once per version of its file (device, inode, size,
    modification time), a large one on a thread of its own, one file at a time."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._known: dict[tuple[int, int, int, int], tuple[int, str]] = {}
        self._busy: tuple[tuple[int, int, int, int], str, int, int] | None = None  # (version, name, bytes hashed, size)

    def of(self, path: Path, name: str) -> tuple[int, str]:
        """``(size, hex SHA-256)`` of ``path`` (shown as ``name``) if known or quick to know;
        else ``wire.Refused(NOT_READY)`` saying how far its hash has come (started if it was not)."""
        with _open(path) as f:
            st = os.fstat(f.fileno())
            version = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
            with self._lock:
                known = self._known.get(version)
                busy = self._busy
            if known is not None:
                return known
            if st.st_size <= HASH_INLINE_BYTES:
                return self._keep(version, sha256_of(f, limit=st.st_size))
        if busy is None:
            busy = self._start(path, name, version)
        if busy[0] != version:
            raise wire.Refused(wire.Code.NOT_READY, f"the exo is computing the SHA-256 of {busy[1]} first: ask again in a moment")
        done = 100.0 * busy[2] / busy[3] if busy[3] else 100.0
        raise wire.Refused(
            wire.Code.NOT_READY,
            f"the exo is computing the SHA-256 of {name}: {done:.0f} % of {busy[3] / 1e6:.1f} MB; ask again in a moment",
            hashed=busy[2],
            size=busy[3],
        )

    def _keep(self, version: tuple[int, int, int, int], result: tuple[int, str]) -> tuple[int, str]:
        with self._lock:
            if len(self._known) >= 4 * MAX_LISTED:  # a long-running exo's many walks: forget the oldest
                self._known.pop(next(iter(self._known)))
            self._known[version] = result
        return result

    def _start(self, path: Path, name: str, version: tuple[int, int, int, int]) -> tuple[tuple[int, int, int, int], str, int, int]:
        """Hash ``path`` on a thread unless one is hashing already; what is being hashed now."""
        with self._lock:
            if self._busy is not None:
                return self._busy
            self._busy = started = (version, name, 0, version[2])

        def progress(n: int) -> None:
            with self._lock:
                self._busy = (version, name, n, version[2])

        def work() -> None:
            try:
                with _open(path) as f:
                    st = os.fstat(f.fileno())
                    if (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns) == version:
                        self._keep(version, sha256_of(f, progress, limit=version[2]))
            except (OSError, wire.Refused) as err:  # gone or swapped since: the next info says so
                log.info("SHA-256 of %s not computed: %s", name, err)
            finally:
                with self._lock:
                    self._busy = None

        threading.Thread(target=work, name="recording-sha256", daemon=True).start()
        return started
