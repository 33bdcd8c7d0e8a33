"""The simulated exo's motors as a server of their own: ``exo motors simulate``.

A standalone process that speaks the AK80-9 protocol as a socketcand server (CAN frames
over TCP, the interface python-can's ``socketcand`` bus reaches), so that the deployed
daemon, ``exo daemon run`` with ``can.interface: socketcand``, drives it exactly as it
would drive a remote CAN adapter: nothing of the daemon is special-cased. The wearer walks
on (treadmill or route) between connections, as a real wearer would while the daemon
restarts; a new connection is a new daemon on the same motors.

It prints one line per event (``listening``, ``connected``, ``motor 1 enter``, ``motor 1
exit``, ``motor 1 zero``, ``disconnected {...}`` with the connection's counts as JSON) so
a test or a person bringing up a daemon sees what reached the motors.
"""

from __future__ import annotations

import json
import select
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from exo_daemon.motors.can_ak80 import SPECIAL_FRAMES, unpack_mit_command
from exo_daemon.settings import ExoConfig
from exo_daemon.simulation.motor_emulator import MotorEmulator
from exo_daemon.simulation.motors_process import SocketcandServerSide
from exo_daemon.simulation.outdoor_walk import walker_for
from exo_daemon.simulation.walker import SpeedSchedule


@dataclass
class ConnectionCounts:
    """What one daemon connection sent the motors."""

    commands: dict[int, int] = field(default_factory=dict)  # per motor id
    max_torque_nm: dict[int, float] = field(default_factory=dict)  # largest |torque| commanded
    last_torque_nm: dict[int, float] = field(default_factory=dict)  # the last torque commanded
    mode: dict[int, str] = field(default_factory=dict)  # enter / exit: the last special frame

    def count(self, msg: can.Message, emu: MotorEmulator, say: Callable[[str], None]) -> None:
        mid, data = msg.arbitration_id, bytes(msg.data)
        if mid not in emu.motors:
            return
        special = SPECIAL_FRAMES.get(data)
        if special is not None:
            say(f"motor {mid} {special}")
            if special in ("enter", "exit"):
                self.mode[mid] = special
            return
        try:
            torque = unpack_mit_command(data, emu.limits)[4]
        except ValueError:
            return
        self.commands[mid] = self.commands.get(mid, 0) + 1
        self.last_torque_nm[mid] = round(torque, 4)
        self.max_torque_nm[mid] = round(max(self.max_torque_nm.get(mid, 0.0), abs(torque)), 4)


def serve(cfg: ExoConfig, schedule: SpeedSchedule, host: str, port: int, stop: Callable[[], bool], say: Callable[[str], None]) -> None:
    """Serve socketcand connections on ``host:port`` until ``stop()``; the motors' physics runs
    in real time throughout."""
    walker = walker_for(schedule, cfg.gait, cfg.simulation.stride_cv, cfg.simulation.seed)
    ids = {"left": cfg.can.left_motor_id, "right": cfg.can.right_motor_id}
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind((host, port))
    srv.listen(1)
    say(f"listening {host}:{srv.getsockname()[1]}")
    emu: MotorEmulator | None = None
    last = time.monotonic()
    try:
        while not stop():
            ready, _, _ = select.select([srv], [], [], 0.05)
            now = time.monotonic()
            if emu is not None:
                emu.advance(now - last)
            last = now
            if srv not in ready:
                continue
            conn, _ = srv.accept()
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            side = SocketcandServerSide(conn)
            try:
                side.handshake()
            except (ConnectionError, OSError, ValueError) as err:  # a client that is no socketcand client
                say(f"handshake failed: {err}")
                conn.close()
                continue
            conn.setblocking(False)
            if emu is None:
                emu = MotorEmulator(side, ids, cfg.can.limits(), walker, cfg, cfg.can.master_id)
            emu.bus = side
            say("connected")
            counts = ConnectionCounts()
            last = _serve_connection(emu, side, counts, last, stop, say)
            say("disconnected " + json.dumps({"commands": counts.commands, "max_torque_nm": counts.max_torque_nm,
                                              "last_torque_nm": counts.last_torque_nm, "mode": counts.mode}))  # fmt: skip
    finally:
        srv.close()


def _serve_connection(
    emu: MotorEmulator,
    side: SocketcandServerSide,
    counts: ConnectionCounts,
    last: float,
    stop: Callable[[], bool],
    say: Callable[[str], None],
) -> float:
    """Answer one daemon until it closes the connection; returns the time physics ran up to."""
    conn = side.conn
    try:
        while not stop():
            ready, _, _ = select.select([conn], [], [], 0.002)
            now = time.monotonic()
            emu.advance(now - last)
            last = now
            if ready:
                frames = side.read_frames()
                if frames is None:
                    break
                gone = False
                for msg in frames:  # every frame reaches its motor, as on a CAN bus, even when a reply cannot go back
                    counts.count(msg, emu, say)
                    try:
                        emu.handle(msg)
                    except (ConnectionError, OSError, can.CanError):
                        gone = True  # the daemon closed its end: its last frames (exit motor mode) still count
                if gone:
                    break
    except (ConnectionError, OSError, can.CanError):
        pass
    finally:
        conn.close()
    return last


def say_line(text: str) -> None:
    print(text, flush=True)


if __name__ == "__main__":  # pragma: no cover - run through `exo motors simulate`
    sys.exit("run `exo motors simulate`")
