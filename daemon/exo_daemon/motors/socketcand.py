"""CAN over TCP to a socketcand server (raw mode), as a python-can bus with bounded waits.

The exo reaches a remote CAN adapter, or ``exo motors simulate``, through socketcand's ASCII
protocol: ``< hi >``, ``< open CHANNEL >`` ``< ok >``, ``< rawmode >`` ``< ok >``, then
``< send ID DLC B0 B1 ... >`` out and ``< frame ID SECONDS.USECONDS HEXDATA >`` in. This bus
speaks it as python-can's ``socketcand`` interface does, with what the daemon needs of it:

* every wait is bounded: the connection and each step of the greeting take at most
  ``connect_timeout_s``, so a silent server is an error naming it, never a hang;
* what the server sends that is no frame (bytes that are not ASCII, a malformed frame, a
  message too long) is counted in :attr:`SocketcandBus.malformed_frames` (the latest kept in
  :attr:`SocketcandBus.last_malformed`) and skipped, never raised and never logged per
  frame: the daemon's supervisor faults on it (:func:`exo_daemon.control.safety.malformed_frames`);
* a server that closes the connection raises :class:`can.CanOperationError` from ``recv``
  and ``send``, which the driver counts as bus errors.

:func:`parse` is the receive side's parser on its own (fuzzed by the tests).
"""

from __future__ import annotations

import select
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import can

MAX_MESSAGE = 256  # bytes of one "< ... >" message at most (a frame of 8 bytes takes ~45)
MAX_KEPT = 80  # characters of a malformed message kept for the reason


class SocketcandError(can.CanInitializationError):
    """The server cannot be reached or does not greet as socketcand does; ``str()`` says which."""


@dataclass(frozen=True)
class Parsed:
    """What :func:`parse` made of a buffer: the frames, the malformed messages (as text, cut
    short), the other messages (``< ok >``, ``< error ... >``) and the bytes left for later."""

    frames: list[can.Message]
    malformed: list[str]
    others: list[str]
    rest: bytes


def _shown(raw: bytes) -> str:
    text = raw.decode("ascii", errors="backslashreplace")
    return text if len(text) <= MAX_KEPT else text[: MAX_KEPT - 3] + "..."


def parse_frame(text: str) -> can.Message | None:
    """``< frame ID SECONDS DATA >`` as a received message (``ID`` 3 hex digits standard, 8
    extended; ``DATA`` up to 8 bytes in hex), or None if it is not exactly that."""
    parts = text[1:-1].split()
    if len(parts) not in (3, 4) or parts[0] != "frame":
        return None
    ident, stamp, data = parts[1], parts[2], parts[3] if len(parts) == 4 else ""
    hexdigits = set("0123456789abcdefABCDEF")
    if len(ident) not in (3, 8) or not set(ident) <= hexdigits:
        return None
    arbitration_id = int(ident, 16)
    if arbitration_id > (0x7FF if len(ident) == 3 else 0x1FFFFFFF):
        return None
    if len(data) % 2 or len(data) > 16 or not set(data) <= hexdigits:
        return None
    seconds, dot, micros = stamp.partition(".")
    if not seconds.isdigit() or not seconds.isascii() or (dot and not (micros.isdigit() and micros.isascii())):
        return None
    if len(seconds) > 12 or len(micros) > 9:
        return None
    payload = bytes.fromhex(data)
    return can.Message(
        timestamp=float(stamp),
        arbitration_id=arbitration_id,
        is_extended_id=len(ident) == 8,
        data=payload,
        dlc=len(payload),
        is_rx=True,
    )


def parse(buffer: bytes) -> Parsed:
    """Split ``buffer`` (bytes received from the server) into messages ``< ... >`` and parse
    each; a message that is not ASCII, is longer than ``MAX_MESSAGE``, or a ``frame`` that is
    malformed, goes to ``malformed``; bytes outside a message are malformed too. An unfinished
    message at the end is left in ``rest`` (unless it is too long already)."""
    frames: list[can.Message] = []
    malformed: list[str] = []
    others: list[str] = []
    i = 0
    n = len(buffer)
    while i < n:
        start = buffer.find(b"<", i)
        if start == -1:
            junk = buffer[i:].strip()
            if junk:
                malformed.append(_shown(junk))
            i = n
            break
        junk = buffer[i:start].strip()
        if junk:
            malformed.append(_shown(junk))
        end = buffer.find(b">", start)
        nested = buffer.find(b"<", start + 1)
        if nested != -1 and (end == -1 or nested < end):  # a message cut off by the next one
            malformed.append(_shown(buffer[start:nested]))
            i = nested
            continue
        if end == -1:
            if n - start > MAX_MESSAGE:
                malformed.append(_shown(buffer[start:]))
                i = n
            else:
                i = start
            break
        raw = buffer[start : end + 1]
        i = end + 1
        if len(raw) > MAX_MESSAGE or not raw.isascii():
            malformed.append(_shown(raw))
            continue
        text = raw.decode("ascii")
        if text[1:].lstrip().startswith("frame"):
            msg = parse_frame(text)
            if msg is None:
                malformed.append(_shown(raw))
            else:
                frames.append(msg)
        else:
            others.append(text)
    return Parsed(frames, malformed, others, buffer[i:])


def send_text(msg: can.Message) -> str:
    """The ``< send ... >`` command for ``msg``."""
    ident = f"{msg.arbitration_id & 0x1FFFFFFF:08X}" if msg.is_extended_id else f"{msg.arbitration_id & 0x7FF:03X}"
    data = bytes(msg.data)[: msg.dlc]
    return f"< send {ident} {len(data):X} {' '.join(f'{b:02X}' for b in data)} >".replace("  >", " >")


class SocketcandBus(can.BusABC):
    """A python-can bus to ``channel`` on the socketcand server at ``host:port``.

    ``connect_timeout_s``: s for the connection and for each reply of the greeting;
    ``send_timeout_s``: s a send may wait for the server to take the frame; ``cancelled``:
    asked while waiting, True gives up (a stop signal during start-up)."""

    def __init__(
        self,
        channel: str,
        host: str,
        port: int,
        connect_timeout_s: float = 2.0,
        send_timeout_s: float = 0.05,
        cancelled: Callable[[], bool] | None = None,
        **kwargs: object,
    ) -> None:
        self.channel = channel
        self.channel_info = f"socketcand {channel} at {host}:{port}"
        self.where = f"the socketcand server at {host}:{port} ({channel})"
        self.malformed_frames = 0
        self.last_malformed = ""
        self._send_timeout = send_timeout_s
        self._cancelled = cancelled or (lambda: False)
        self._buffer = b""
        self._queue: deque[can.Message] = deque()
        self._others: deque[str] = deque(maxlen=16)
        self._closed = False
        try:
            self._sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        except TimeoutError:
            raise SocketcandError(f"{self.where} did not accept a connection within {connect_timeout_s:g} s") from None
        except OSError as err:
            raise SocketcandError(f"cannot connect to {self.where}: {err.strerror or err}") from None
        try:
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._greet(connect_timeout_s)
            self._sock.settimeout(send_timeout_s)
        except BaseException:
            self._sock.close()
            raise
        super().__init__(channel=channel, **kwargs)  # type: ignore[arg-type]

    def _greet(self, timeout_s: float) -> None:
        self._expect("< hi >", timeout_s, "its greeting")
        self._sock.sendall(f"< open {self.channel} >".encode("ascii"))
        self._expect("< ok >", timeout_s, f"an answer to opening {self.channel}")
        self._sock.sendall(b"< rawmode >")
        self._expect("< ok >", timeout_s, "an answer to rawmode")

    def _expect(self, wanted: str, timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while not self._others:
            left = end - time.monotonic()
            if left <= 0:
                raise SocketcandError(f"{self.where} accepted the connection but sent no {what} within {timeout_s:g} s")
            if self._cancelled():
                raise SocketcandError(f"stopped while waiting for {what} of {self.where}")
            self._read(min(left, 0.1))
        got = self._others.popleft()
        if got != wanted:
            shown = got if len(got) <= MAX_KEPT else got[: MAX_KEPT - 3] + "..."
            raise SocketcandError(f"{self.where} sent {shown!r} instead of {wanted!r} ({what}): is it a socketcand server?")

    def _read(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for bytes and parse them; False if none came."""
        if self._closed:
            raise can.CanOperationError(f"{self.where} closed the connection")
        try:
            ready, _, _ = select.select([self._sock], [], [], max(timeout_s, 0.0))
            if not ready:
                return False
            chunk = self._sock.recv(4096)
        except OSError as err:
            raise can.CanOperationError(f"reading from {self.where}: {err.strerror or err}") from None
        if not chunk:
            self._closed = True
            raise can.CanOperationError(f"{self.where} closed the connection")
        p = parse(self._buffer + chunk)
        self._buffer = p.rest
        self._queue.extend(p.frames)
        self._others.extend(p.others)
        if p.malformed:
            self.malformed_frames += len(p.malformed)
            self.last_malformed = p.malformed[-1]
        return True

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._queue:
            return self._queue.popleft(), False
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = 0.1 if end is None else max(0.0, end - time.monotonic())
            self._read(min(left, 0.1))
            if self._queue:
                return self._queue.popleft(), False
            if end is not None and time.monotonic() >= end:
                return None, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._closed:
            raise can.CanOperationError(f"{self.where} closed the connection")
        try:
            self._sock.sendall(send_text(msg).encode("ascii"))
        except TimeoutError:
            raise can.CanOperationError(f"{self.where} took no frame within {self._send_timeout:g} s") from None
        except OSError as err:
            raise can.CanOperationError(f"sending to {self.where}: {err.strerror or err}") from None

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
