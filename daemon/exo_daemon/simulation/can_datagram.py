"""A python-can bus over a Unix datagram socket: the kernel's SocketCAN path, without a CAN kernel.

On the exo the daemon talks to the motors through SocketCAN: one ``send``/``recv`` system
call per frame, each frame a 16-byte Linux ``struct can_frame``. A machine without the CAN
protocol family (this CI's VM, a laptop in a container) cannot open ``vcan``; for the
real-time simulation :class:`DatagramCanBus` carries the very same ``can_frame`` bytes, built
and parsed by python-can's own SocketCAN helpers, one frame per datagram over one end of a
``socketpair(AF_UNIX, SOCK_SEQPACKET)`` whose other end the simulated motors hold. The cost
per frame is a system call, as on SocketCAN; python-can's ``socketcand`` interface (text over
TCP, kept as ``simulation.realtime_transport: socketcand``) costs several times that.

The bus is a plain :class:`can.BusABC`: filters, ``recv(timeout)``, ``send``, ``shutdown``
and context management behave as on any python-can interface. A full socket buffer, a
closed peer or a malformed frame raise python-can's :class:`can.CanOperationError`, never
a bare ``OSError``, so a caller handles this bus exactly as it handles SocketCAN.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from typing import TYPE_CHECKING

import can
from can.interfaces.socketcan.socketcan import build_can_frame

if TYPE_CHECKING:
    from can.typechecking import CanFilters

FRAME_BYTES = 16  # struct can_frame: u32 can_id (with flags), u8 len, u8 pad, u8 res0, u8 len8_dlc, 8 data
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
_HEADER = struct.Struct("=IB3x")


def frame_to_message(frame: bytes, timestamp: float) -> can.Message:
    """One Linux ``can_frame`` (16 bytes) as a python-can Message; ValueError if malformed."""
    if len(frame) != FRAME_BYTES:
        raise ValueError(f"a can_frame is {FRAME_BYTES} bytes, got {len(frame)}")
    can_id, dlc = _HEADER.unpack_from(frame)
    if dlc > 8:
        raise ValueError(f"classic CAN carries at most 8 data bytes, got a length of {dlc}")
    extended = bool(can_id & CAN_EFF_FLAG)
    return can.Message(
        timestamp=timestamp,
        arbitration_id=can_id & (0x1FFFFFFF if extended else 0x7FF),
        is_extended_id=extended,
        is_remote_frame=bool(can_id & CAN_RTR_FLAG),
        is_error_frame=bool(can_id & CAN_ERR_FLAG),
        dlc=dlc,
        data=frame[8 : 8 + dlc],
    )


class DatagramCanBus(can.BusABC):
    """python-can bus over a connected ``AF_UNIX``/``SOCK_SEQPACKET`` socket (it takes ownership)."""

    def __init__(self, sock: socket.socket, channel: str = "datagram", can_filters: CanFilters | None = None, **kwargs: object) -> None:
        if sock.family != socket.AF_UNIX or sock.type != socket.SOCK_SEQPACKET:
            raise ValueError("DatagramCanBus needs a connected AF_UNIX SOCK_SEQPACKET socket")
        sock.setblocking(False)
        self.socket = sock
        self._poller = select.poll()
        self._poller.register(sock, select.POLLIN)
        self.channel_info = f"can_frame datagrams on fd {sock.fileno()}"
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def fileno(self) -> int:
        return self.socket.fileno()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # poll() first: an empty non-blocking recv() would raise, and raising costs more
        # than the system call (the control loop's poll ends on an empty read every tick).
        wait_ms = None if timeout is None else (0 if timeout <= 0 else math.ceil(timeout * 1e3))
        try:
            if not self._poller.poll(wait_ms):
                return None, False
            frame = self.socket.recv(FRAME_BYTES)
        except BlockingIOError:
            return None, False
        except OSError as err:
            raise can.CanOperationError(f"receive failed: {err}") from err
        if not frame:
            raise can.CanOperationError("the other end of the CAN datagram socket has closed")
        try:
            return frame_to_message(frame, time.time()), False
        except ValueError as err:
            raise can.CanOperationError(f"malformed can_frame: {err}") from err

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame; :class:`can.CanOperationError` if the buffer is full or the peer gone.

        ``timeout`` is accepted for the Bus API; like a SocketCAN socket with a full tx
        queue in non-blocking mode, a full buffer fails at once instead of waiting.
        """
        if msg.is_fd:
            raise can.CanOperationError("CAN FD frames are not carried (the AK80-9 speaks classic CAN)")
        try:
            self.socket.send(build_can_frame(msg))
        except OSError as err:
            raise can.CanOperationError(f"send failed: {err}") from err

    def shutdown(self) -> None:
        super().shutdown()
        self.socket.close()


def bus_pair(channel: str = "datagram") -> tuple[DatagramCanBus, DatagramCanBus]:
    """Two buses joined to each other (a frame sent on one is received on the other)."""
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    return DatagramCanBus(a, channel), DatagramCanBus(b, channel)
