"""The simulated exo's motors in a process of their own, reached through a python-can bus.

In real time the emulated motors must not share the daemon's interpreter: a thread of the
daemon's process competes with the control loop for the GIL, which real AK80-9s never do.
So for real-time runs the motor emulator, hip plant and walker live in a child process,
and every command and reply crosses to it as a python-can ``Message`` carrying the AK80-9
bytes, over one of two transports (``simulation.realtime_transport``):

- ``datagram`` (default): Linux ``can_frame`` datagrams over a Unix socket pair
  (:mod:`exo_daemon.simulation.can_datagram`), one system call per frame as on the exo's SocketCAN;
- ``socketcand``: python-can's own ``socketcand`` interface (text over TCP on loopback),
  the one that would also reach a remote CAN adapter; several times the cost per frame.

The socketcand raw mode spoken here (the part python-can's client uses): the server greets
``< hi >``; the client sends ``< open CHANNEL >`` then ``< rawmode >``, each answered
``< ok >``; then the client sends ``< send ID DLC B0 B1 ... >`` (hex) and the server sends
``< frame ID SECONDS.MICROS DATAHEX >``.

The child is a plain ``python -m exo_daemon.simulation.motors_process`` (no multiprocessing: a spawn
would re-run the caller's main script). It gets the pickled config and speed schedule on
stdin, prints ``ready`` (datagram) or its port (socketcand), and quits when the daemon's
end of the bus closes or stdin does. Simulation truth (interaction torque per leg, true
speed, distance walked) is shared through a small memory-mapped file, read without a lock
(a torn read only affects a benchmark figure of one tick). Fault injection is available
on the in-process simulated exo (:class:`exo_daemon.simulation.simulated_exo.SimulatedExo`), not here.
"""

from __future__ import annotations

import logging
import mmap
import os
import pickle
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from typing import TYPE_CHECKING, BinaryIO

import can

from exo_daemon.simulation.can_datagram import DatagramCanBus

if TYPE_CHECKING:
    from exo_daemon.settings import ExoConfig
    from exo_daemon.simulation.simulated_exo import Truth
    from exo_daemon.simulation.walker import SpeedSchedule

# Shared-memory layout of the truth block.
_TAU_LEFT, _TAU_RIGHT, _SPEED, _DISTANCE = range(4)
_N_TRUTH = 4


class SocketcandServerSide:
    """The server end of one socketcand connection, with the ``send`` a motor emulator uses."""

    def __init__(self, conn: socket.socket) -> None:
        self.conn = conn
        self._buf = b""
        self.malformed = 0  # "< send ... >" messages that were no frame, skipped

    def handshake(self, timeout_s: float = 10.0) -> str:
        """Greet the client, accept ``open`` and ``rawmode``; return the channel name."""
        self.conn.settimeout(timeout_s)
        self.conn.sendall(b"< hi >")
        channel = self._expect(b"< open ")[len(b"< open ") : -2].decode("ascii").strip()
        self.conn.sendall(b"< ok >")
        self._expect(b"< rawmode >")
        self.conn.sendall(b"< ok >")
        self.conn.settimeout(None)
        return channel

    def _expect(self, prefix: bytes) -> bytes:
        while b">" not in self._buf:
            chunk = self.conn.recv(256)
            if not chunk:
                raise ConnectionError("socketcand client closed during the handshake")
            self._buf += chunk
        end = self._buf.index(b">") + 1
        msg, self._buf = self._buf[:end].strip(), self._buf[end:]
        if not msg.startswith(prefix):
            raise ConnectionError(f"socketcand handshake: expected {prefix!r}..., got {msg!r}")
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        ts = time.time()
        line = f"< frame {msg.arbitration_id:03X} {ts:.6f} {bytes(msg.data).hex().upper()} >"
        try:
            self.conn.sendall(line.encode("ascii"))
        except BlockingIOError:  # the client reads nothing: its replies are lost, as on a bus nobody listens to
            pass

    def read_frames(self) -> list[can.Message] | None:
        """Frames the client has sent (non-blocking after select); None once it has closed."""
        try:
            chunk = self.conn.recv(4096)
        except BlockingIOError:
            return []
        if not chunk:
            return None
        self._buf += chunk
        out = []
        while b">" in self._buf:
            end = self._buf.index(b">") + 1
            item, self._buf = self._buf[:end].strip(), self._buf[end:]
            parts = item[1:-1].split()
            if len(parts) >= 3 and parts[0] == b"send":
                try:
                    dlc = int(parts[2], 16)
                    data = bytes(int(b, 16) for b in parts[3 : 3 + dlc])
                    out.append(can.Message(arbitration_id=int(parts[1], 16), data=data, is_extended_id=len(parts[1]) > 3))
                except ValueError:  # not a frame (bad hex, a byte over 255, an id too large): what a bus would not carry
                    self.malformed += 1
        return out


class DatagramServerSide:
    """The motors' end of a :class:`~exo_daemon.simulation.can_datagram.DatagramCanBus` pair, read in batches."""

    def __init__(self, bus: DatagramCanBus) -> None:
        self.bus = bus
        self.conn = bus.socket
        self.send = bus.send

    def read_frames(self) -> list[can.Message] | None:
        """Every frame waiting (non-blocking); None once the daemon's end has closed."""
        out: list[can.Message] = []
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
            except can.CanOperationError:
                return None
            if msg is None:
                return out
            out.append(msg)


def _accept_socketcand(timeout_s: float = 30.0) -> SocketcandServerSide | None:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    print(srv.getsockname()[1], flush=True)
    srv.settimeout(timeout_s)
    try:
        conn, _ = srv.accept()
    except TimeoutError:
        return None
    finally:
        srv.close()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    side = SocketcandServerSide(conn)
    side.handshake()
    conn.setblocking(False)
    return side


def _serve(
    cfg: ExoConfig,
    schedule: SpeedSchedule,
    truth: memoryview[float],
    stop: BinaryIO,
    side: SocketcandServerSide | DatagramServerSide | None,
) -> None:
    from exo_daemon.simulation.motor_emulator import MotorEmulator
    from exo_daemon.simulation.outdoor_walk import walker_for

    prio = cfg.control.realtime_priority
    if prio > 1:  # the motors are hardware: they must not wait behind the panel or a browser
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio - 1))
        except OSError:
            pass
    if side is None:
        side = _accept_socketcand()
        if side is None:
            return
    conn = side.conn
    walker = walker_for(schedule, cfg.gait, cfg.simulation.stride_cv, cfg.simulation.seed)
    ids = {"left": cfg.can.left_motor_id, "right": cfg.can.right_motor_id}
    emu = MotorEmulator(side, ids, cfg.can.limits(), walker, cfg, cfg.can.master_id)
    left, right = emu.by_leg["left"], emu.by_leg["right"]
    last = time.monotonic()
    poll_s = cfg.simulation.motors_poll_s
    watched: list[socket.socket | BinaryIO] = [conn, stop]
    try:
        while True:
            # motors_poll_s > 0: polled on a timer like a CAN controller's firmware loop, so the
            # daemon's sends never have to wake this process (a cross-CPU interrupt); it costs
            # this process about twice the CPU. 0 (default): block on the socket.
            ready, _, _ = select.select(watched, [], [], 0.0 if poll_s > 0 else 0.002)
            if stop in ready:  # the parent closed our stdin
                break
            if poll_s > 0 and conn not in ready:
                time.sleep(poll_s)
            now = time.monotonic()
            if now > last:
                emu.advance(now - last)
                last = now
                truth[_TAU_LEFT], truth[_TAU_RIGHT] = left.tau_int, right.tau_int
                truth[_SPEED], truth[_DISTANCE] = walker.speed, walker.distance
            if conn in ready:
                frames = side.read_frames()
                if frames is None:
                    break
                for msg in frames:
                    emu.handle(msg)
    except (ConnectionError, OSError, can.CanError):
        pass
    finally:
        conn.close()


class SimulatedExoProcess:
    """Real-time simulated exo in a child process; :meth:`open_bus` gives the daemon's bus.

    ``transport`` is ``datagram`` or ``socketcand`` (default: ``simulation.realtime_transport``).
    """

    def __init__(self, cfg: ExoConfig, schedule: SpeedSchedule, transport: str | None = None) -> None:
        self.cfg = cfg
        self.transport = transport or cfg.simulation.realtime_transport
        if self.transport not in ("datagram", "socketcand"):
            raise ValueError(f"simulation.realtime_transport: 'datagram' or 'socketcand', got {self.transport!r}")
        self._truth_file = tempfile.TemporaryFile()
        self._truth_file.write(bytes(8 * _N_TRUTH))
        self._truth_file.flush()
        self._map = mmap.mmap(self._truth_file.fileno(), 8 * _N_TRUTH)
        self._truth = memoryview(self._map).cast("d")
        fd = self._truth_file.fileno()
        args, fds, ours = [str(fd), self.transport], [fd], None
        if self.transport == "datagram":
            ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            args.append(str(theirs.fileno()))
            fds.append(theirs.fileno())
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "exo_daemon.simulation.motors_process", *args],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                pass_fds=fds,
            )
        finally:
            if ours is not None:
                theirs.close()  # the child has its own copy
        assert self._proc.stdin is not None and self._proc.stdout is not None  # both are pipes
        self._proc.stdin.write(pickle.dumps((cfg, schedule)))
        self._proc.stdin.flush()
        line = self._proc.stdout.readline().strip()
        if not (line.isdigit() or line == b"ready"):
            self._proc.kill()
            if ours is not None:
                ours.close()
            raise RuntimeError("the simulated motors' process did not start (see its error output)")
        self.port = int(line) if line.isdigit() else None
        self._ours = ours
        self._bus: can.BusABC | None = None

    @property
    def pid(self) -> int:
        """The motors' process id (benchmarks pin it to a core)."""
        return self._proc.pid

    def open_bus(self) -> can.BusABC:
        """The daemon's python-can bus to the simulated motors (one per process)."""
        if self._bus is None:
            if self._ours is not None:
                self._bus = DatagramCanBus(self._ours, channel=self.cfg.can.channel)
                self._ours = None
            else:
                # The client warns on every TCP read that splits a frame, which it then reassembles.
                logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
                self._bus = can.Bus(interface="socketcand", host="127.0.0.1", port=self.port, channel=self.cfg.can.channel, tcp_tune=True)
        return self._bus

    def truth(self) -> Truth:
        t = self._truth
        return {"tau_int": {"left": t[_TAU_LEFT], "right": t[_TAU_RIGHT]}, "speed": t[_SPEED]}

    @property
    def distance(self) -> float:
        """Metres walked by the simulated wearer."""
        return self._truth[_DISTANCE]

    def close(self) -> None:
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None
        if self._ours is not None:
            self._ours.close()
            self._ours = None
        if self._proc.stdin and not self._proc.stdin.closed:
            self._proc.stdin.close()
        try:
            self._proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=5.0)
        if self._proc.stdout is not None:
            self._proc.stdout.close()
        self._truth.release()
        self._map.close()
        self._truth_file.close()

    def __enter__(self) -> SimulatedExoProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main() -> None:
    """Child entry point: ``python -m exo_daemon.simulation.motors_process TRUTH_FD TRANSPORT [CAN_FD]``.

    The pickled (cfg, schedule) come on stdin; ``CAN_FD`` is the motors' end of the datagram
    socket pair when ``TRANSPORT`` is ``datagram``.
    """
    # The daemon stops this process (it closes our stdin) after its own shutdown ramp. A Ctrl-C
    # or a SIGTERM to the whole process group (a terminal, `timeout`, systemd's control group)
    # must not take the motors away first: the daemon would fault in its ramp for lack of them.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    fd, transport = int(sys.argv[1]), sys.argv[2]
    cfg, schedule = pickle.load(sys.stdin.buffer)
    side = None
    if transport == "datagram":
        side = DatagramServerSide(DatagramCanBus(socket.socket(fileno=int(sys.argv[3])), channel=cfg.can.channel))
        print("ready", flush=True)
    with mmap.mmap(fd, 8 * _N_TRUTH) as m:
        truth = memoryview(m).cast("d")
        try:
            _serve(cfg, schedule, truth, sys.stdin.buffer, side)
        finally:
            truth.release()
            if side is not None:
                side.bus.shutdown()


if __name__ == "__main__":
    main()
