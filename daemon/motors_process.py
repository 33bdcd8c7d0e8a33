"""The simulated exo's motors in a process of their own, reached over the socketcand protocol.

In real time the emulated motors must not share the daemon's interpreter: a thread of the
daemon's process competes with the control loop for the GIL, which real AK80-9s never do.
So for real-time runs the motor emulator, hip plant and walker live in a child process
that serves them as a socketcand server on loopback, and the daemon reaches them through
python-can's own ``socketcand`` interface, the one that would also reach a remote CAN
adapter. Every command and reply is still a python-can ``Message`` carrying the AK80-9
bytes; only the transport differs from the in-process ``virtual`` bus.

The socketcand raw mode spoken here (the part python-can's client uses): the server greets
``< hi >``; the client sends ``< open CHANNEL >`` then ``< rawmode >``, each answered
``< ok >``; then the client sends ``< send ID DLC B0 B1 ... >`` (hex) and the server sends
``< frame ID SECONDS.MICROS DATAHEX >``.

The child is a plain ``python -m daemon.motors_process`` (no multiprocessing: a spawn
would re-run the caller's main script). It gets the pickled config and speed schedule on
stdin, prints its port, and quits when the daemon's connection closes or stdin does.
Simulation truth (interaction torque per leg, true speed, distance walked) is shared
through a small memory-mapped file, read without a lock (a torn read only affects a
benchmark figure of one tick). Fault injection is available on the in-process simulated
exo (:class:`daemon.simulated_exo.SimulatedExo`), not here.
"""

from __future__ import annotations

import logging
import mmap
import os
import pickle
import select
import socket
import subprocess
import sys
import tempfile
import time

import can

# Shared-memory layout of the truth block.
_TAU_LEFT, _TAU_RIGHT, _SPEED, _DISTANCE = range(4)
_N_TRUTH = 4


class SocketcandServerSide:
    """The server end of one socketcand connection, with the ``send`` a motor emulator uses."""

    def __init__(self, conn: socket.socket) -> None:
        self.conn = conn
        self._buf = b""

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
        self.conn.sendall(line.encode("ascii"))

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
                dlc = int(parts[2], 16)
                data = bytes(int(b, 16) for b in parts[3 : 3 + dlc])
                out.append(can.Message(arbitration_id=int(parts[1], 16), data=data, is_extended_id=len(parts[1]) > 3))
        return out


def _serve(cfg, schedule, truth, stop) -> None:
    from daemon.motor_emulator import MotorEmulator
    from daemon.sim_walker import Walker

    prio = cfg.control.realtime_priority
    if prio > 1:  # the motors are hardware: they must not wait behind the panel or a browser
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio - 1))
        except OSError:
            pass
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    print(srv.getsockname()[1], flush=True)
    srv.settimeout(30.0)
    try:
        conn, _ = srv.accept()
    except TimeoutError:
        return
    finally:
        srv.close()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    side = SocketcandServerSide(conn)
    side.handshake()
    conn.setblocking(False)
    walker = Walker(schedule, cfg.gait, cfg.simulation.stride_cv, cfg.simulation.seed)
    ids = {"left": cfg.can.left_motor_id, "right": cfg.can.right_motor_id}
    emu = MotorEmulator(side, ids, cfg.can.limits(), walker, cfg, cfg.can.master_id)
    left, right = emu.by_leg["left"], emu.by_leg["right"]
    last = time.monotonic()
    try:
        while True:
            ready, _, _ = select.select([conn, stop], [], [], 0.002)
            if stop in ready:  # the parent closed our stdin
                break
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
    except (ConnectionError, OSError):
        pass
    finally:
        conn.close()


class SimulatedExoProcess:
    """Real-time simulated exo in a child process; :meth:`open_bus` gives the daemon's bus."""

    def __init__(self, cfg, schedule) -> None:
        self.cfg = cfg
        self._truth_file = tempfile.TemporaryFile()
        self._truth_file.write(bytes(8 * _N_TRUTH))
        self._truth_file.flush()
        self._map = mmap.mmap(self._truth_file.fileno(), 8 * _N_TRUTH)
        self._truth = memoryview(self._map).cast("d")
        fd = self._truth_file.fileno()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "daemon.motors_process", str(fd)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, pass_fds=(fd,)
        )
        self._proc.stdin.write(pickle.dumps((cfg, schedule)))
        self._proc.stdin.flush()
        line = self._proc.stdout.readline()
        if not line.strip().isdigit():
            self._proc.kill()
            raise RuntimeError("the simulated motors' process did not start (see its error output)")
        self.port = int(line)
        self._bus: can.BusABC | None = None

    @property
    def pid(self) -> int:
        """The motors' process id (benchmarks pin it to a core)."""
        return self._proc.pid

    def open_bus(self) -> can.BusABC:
        """python-can's socketcand bus to the simulated motors (one per process)."""
        # The client warns on every TCP read that splits a frame, which it then reassembles.
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
        if self._bus is None:
            self._bus = can.Bus(interface="socketcand", host="127.0.0.1", port=self.port, channel=self.cfg.can.channel, tcp_tune=True)
        return self._bus

    def truth(self) -> dict:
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
        if self._proc.stdin and not self._proc.stdin.closed:
            self._proc.stdin.close()
        try:
            self._proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=5.0)
        self._proc.stdout.close()
        self._truth.release()
        self._map.close()
        self._truth_file.close()

    def __enter__(self) -> SimulatedExoProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def main() -> None:
    """Child entry point: ``python -m daemon.motors_process TRUTH_FD``, pickled (cfg, schedule) on stdin."""
    fd = int(sys.argv[1])
    cfg, schedule = pickle.load(sys.stdin.buffer)
    with mmap.mmap(fd, 8 * _N_TRUTH) as m:
        truth = memoryview(m).cast("d")
        try:
            _serve(cfg, schedule, truth, sys.stdin.buffer)
        finally:
            truth.release()


if __name__ == "__main__":
    main()
