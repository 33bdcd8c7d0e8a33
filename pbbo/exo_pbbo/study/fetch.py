"""``exo recording fetch``: an outdoor walk's on-exo recording, brought home over Zenoh.

``exo recording fetch --list`` lists the exo's recordings; ``exo recording fetch NAME --to DIR``
copies one into ``DIR`` (a study's folder) in chunks of 64 KiB, as ``NAME.part`` until it is
whole, then checks its size and SHA-256 against the exo's and renames it to ``NAME``. A cut
link, a timeout or Ctrl-C leaves the ``.part`` file: the same command again resumes from its
end. An existing ``NAME`` in ``DIR`` is never overwritten.

Exit status: 0 fetched (or listed, or already there and identical); 1 the file came whole but
its SHA-256 differs (the ``.part`` is kept, for a look); 2 bad arguments; 3 the exo did not
answer or refused (the reason is printed); 4 it cannot be written into ``DIR`` (read-only, full,
a ``.part`` that is a folder or a link: the reason is printed, what was fetched is kept).
"""

from __future__ import annotations

import argparse
import base64
import binascii
import os
import re
import stat
import sys
import time
from pathlib import Path

from exo_protocol import wire
from exo_protocol.arguments import device_id
from exo_protocol.digest import sha256_of
from exo_protocol.progress_bar import ProgressBar
from exo_protocol.schema import shown_text
from exo_protocol.zenoh_session import NoAnswer, ZenohUnavailable, ask, close_session, open_zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
HASH_WAIT_S = 900.0  # s at most for the exo to hash a recording (a 2 GB walk on a slow board)
HASH_POLL_S = 0.5  # s between asks while it does
SHA256_HEX = re.compile(r"[0-9a-f]{64}")


class FetchError(RuntimeError):
    """The exo refused or did not answer: ``str()`` says why, ``code`` the exo's refusal code (None: no answer)."""

    def __init__(self, message: str, code: wire.Code | None = None) -> None:
        super().__init__(message)
        self.code = code


class Exo:
    """The exo's ``cmd/recording`` key over one Zenoh session."""

    def __init__(self, session, device_id: str, timeout_s: float) -> None:
        self.session = session
        self.key = wire.keys(device_id).recording
        self.timeout_s = timeout_s

    def ask(self, req: wire.RecordingRequest) -> dict:
        try:
            reply = wire.decode_as(ask(self.session, self.key, wire.encode(req), self.timeout_s, urgent=req.op == "list"), wire.Reply)
        except NoAnswer as err:
            raise FetchError(f"the exo did not answer: {err}") from None
        except wire.ProtocolError as err:
            raise FetchError(f"the exo's answer is not one this side reads: {err}") from None
        if not reply.ok:
            raise FetchError(f"the exo refused: {reply.error}", reply.code)
        return dict(reply.detail)


class CannotWrite(RuntimeError):
    """The fetched file cannot be written into the folder: ``str()`` says why."""


def _open_part(part: Path):
    """``part`` opened to append (made if missing), a link never followed: a ``.part`` that is a
    link or not a regular file is refused rather than written through."""
    try:
        fd = os.open(part, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except IsADirectoryError:
        raise CannotWrite(f"{part} is a folder, not a part of a fetch: move it away") from None
    except OSError as err:
        if os.path.islink(part):
            raise CannotWrite(f"{part} is a symbolic link, not a part of a fetch: remove it (links are not followed)") from None
        raise CannotWrite(f"{part}: {err.strerror}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise CannotWrite(f"{part} is not a regular file: move it away")
    return os.fdopen(fd, "ab", buffering=0)  # unbuffered: a write that fails leaves nothing to flush


def _sha256(path: Path) -> str:
    with path.open("rb") as f:
        return sha256_of(f)[1]


def _info(exo: Exo, name: str, progress: bool) -> dict:
    """The exo's ``info`` on ``name`` (size, SHA-256), waiting while the exo computes the hash of
    a large file (it answers ``not_ready`` until then), at most ``HASH_WAIT_S``."""
    end = time.monotonic() + HASH_WAIT_S
    said = False
    while True:
        try:
            return exo.ask(wire.RecordingRequest(op="info", name=name))
        except FetchError as err:
            if err.code != wire.Code.NOT_READY or "SHA-256" not in str(err) or time.monotonic() > end:
                raise
            if progress and not said:
                print(str(err).removeprefix("the exo refused: "), file=sys.stderr, flush=True)
                said = True
            time.sleep(HASH_POLL_S)


def fetch(exo: Exo, name: str, folder: Path, progress: bool = True) -> tuple[Path, int, int]:
    """Fetch ``name`` into ``folder``: ``(path, bytes in the file, bytes fetched now)``.

    Raises :class:`FetchError` (refused, no answer, a reply that does not fit) or
    :class:`ValueError` (the file arrived whole but its SHA-256 differs; the part is kept)."""
    info = _info(exo, name, progress)
    size, digest = info.get("size"), info.get("sha256")
    if type(size) is not int or size < 0 or not isinstance(digest, str) or not SHA256_HEX.fullmatch(digest):
        raise FetchError(f"the exo's info on {name} is not a size and a SHA-256: {str(info)[:200]}")
    try:  # made once the exo has the file, not for a name it refuses
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CannotWrite(f"{folder}: cannot make the folder ({err.strerror or err})") from None
    final, part = folder / name, folder / f"{name}.part"
    if final.exists():
        if final.stat().st_size == size and _sha256(final) == digest:
            return final, size, 0
        raise FetchError(f"{final} exists and is not the exo's {name}: move it away first")
    with _open_part(part) as f:
        have = os.fstat(f.fileno()).st_size
        if have > size:
            raise FetchError(f"{part} is larger than the exo's {name} ({have} > {size} bytes): it is not a part of it; remove it")
        fetched = 0
        bar = ProgressBar(size / 1e6, "MB", f"fetching {name}") if progress else None
        while have < size:
            d = exo.ask(wire.RecordingRequest(op="chunk", name=name, offset=have, length=wire.MAX_CHUNK_BYTES))
            try:
                data = base64.b64decode(str(d["data"]), validate=True)
            except (KeyError, binascii.Error):
                raise FetchError("the exo's chunk is not base64 data") from None
            if d.get("offset") != have or not data or have + len(data) > size or d.get("size") != size:
                raise FetchError(f"{name} changed on the exo while it was fetched (offset {d.get('offset')}, size {d.get('size')})")
            try:
                view = memoryview(data)
                while view:
                    view = view[f.write(view) :]
                os.fsync(f.fileno())
            except OSError as err:
                raise CannotWrite(f"{part}: {err.strerror}: what was fetched is kept; the same command resumes") from None
            have += len(data)
            fetched += len(data)
            if bar is not None:
                bar.update(round(have / 1e6, 1))
    if bar is not None:
        bar.close()
    got = _sha256(part)
    if got != digest:
        raise ValueError(f"{part}: SHA-256 {got[:16]}... is not the exo's {digest[:16]}...: kept for a look; remove it and fetch again")
    try:
        os.replace(part, final)
    except OSError as err:
        raise CannotWrite(f"{part} cannot be renamed to {final.name}: {err.strerror}") from None
    return final, size, fetched


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="exo recording fetch", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("name", nargs="?", help="the recording's file name on the exo (see --list)")
    ap.add_argument("--list", action="store_true", help="list the exo's recordings")
    ap.add_argument("--to", type=Path, default=Path("."), help="folder to put it in (a study's folder, made if missing; default: here)")
    ap.add_argument("--device-id", type=device_id, default="exo1")
    ap.add_argument("--connect", action="append", default=None, help=f"the daemon's or a router's endpoint (default {DEFAULT_ENDPOINT})")
    ap.add_argument("--zenoh-config", default=None, help="a zenoh JSON5 file (TLS, user/password)")
    ap.add_argument("--timeout", type=float, default=10.0, help="s to wait for each answer")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.list == bool(args.name):
        ap.error("give a recording's NAME to fetch, or --list")
    if args.name and not wire.RECORDING_NAME.fullmatch(args.name):
        ap.error(f"{args.name!r} is not a recording's file name (letters, digits, . _ - ending in .mcap; no folders)")
    if not 0 < args.timeout <= 600:
        ap.error(f"--timeout must be a number of seconds in (0, 600], got {args.timeout}")
    if not args.list:
        try:
            if args.to.exists() and not args.to.is_dir():
                ap.error(f"--to {shown_text(str(args.to))}: not a folder")
        except OSError as err:  # a name too long for the file system
            ap.error(f"--to {shown_text(str(args.to))[:200]}: {err.strerror or err}")
    try:
        session = open_zenoh("client", [], args.connect or [DEFAULT_ENDPOINT], False, 3000, args.zenoh_config)
    except ZenohUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    try:
        exo = Exo(session, args.device_id, args.timeout)
        if args.list:
            d = exo.ask(wire.RecordingRequest(op="list"))
            files = list(d.get("files", []))
            print(f"{len(files)} recording{'s' if len(files) != 1 else ''} on {args.device_id} in {d.get('folder')}")
            for f in files:
                if not isinstance(f, dict) or not wire.RECORDING_NAME.fullmatch(str(f.get("name"))) or type(f.get("size")) is not int:
                    continue  # not a recording this side would fetch: nothing of it is printed
                note = "  (being recorded now)" if f.get("writing") else ""
                print(f"  {f['name']}  {f['size'] / 1e6:.1f} MB{note}")
            if d.get("more"):
                print(f"  ... and more: the exo lists the first {len(files)} by name")
            return 0
        path, size, fetched = fetch(exo, args.name, args.to, progress=not args.quiet)
        how = "already here, identical" if fetched == 0 else f"{fetched} bytes fetched" + ("" if fetched == size else ", resumed")
        print(f"{path.resolve()}: {size} bytes, SHA-256 checked ({how})")
        return 0
    except FetchError as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    except CannotWrite as err:
        print(f"error: {err}", file=sys.stderr)
        return 4
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nstopped: the part fetched so far is kept; the same command resumes", file=sys.stderr)
        return 130
    finally:
        close_session(session, [])


if __name__ == "__main__":
    raise SystemExit(main())
