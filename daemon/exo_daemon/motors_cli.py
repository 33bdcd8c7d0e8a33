"""``exo motors``: bringing up the exo's motors, and simulated motors to bring a daemon up against.

* ``check``: enter motor mode on each configured motor, send it zero torque, read its reply
  (id, position, velocity, torque, temperature, error code, reply latency), exit motor mode.
  A silent motor, or a reply from an id ``exo.yaml`` does not name, is said plainly. It ends
  with the direction to check by hand: a thigh moved forwards (flexion) must read a growing
  position, and a positive profile torque must turn it the way ``control.profile_positive`` says.
* ``zero``: with the legs held straight, make the present angles the encoders' zero, after a
  confirmation; then check the new zero from a reply (the motor is silent ~1 s after a zero).
* ``simulate``: the simulated exo's motors as a socketcand server of their own (CAN over TCP),
  for ``exo daemon run`` with ``motors.backend: can`` and ``can.interface: socketcand`` (see
  :mod:`exo_daemon.simulation.motors_server`).

``check`` and ``zero`` talk to the bus of the motors ``motors.backend`` names
(:mod:`exo_daemon.motors.backend`); on the default config (``simulated``) that is a simulated
exo's, so they can be tried anywhere. They never command torque: every command they send is
zero torque with the motor's Kp = Kd = 0, and each ends by taking the motors out of motor mode.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import can

from exo_daemon.motors.backend import open_motors
from exo_daemon.motors.bus import BusUnavailable
from exo_daemon.motors.can_ak80 import (
    ENTER_MOTOR_MODE,
    ERROR_CODES,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    FrameDecodeError,
    MotorReply,
    pack_mit_command,
    unpack_mit_reply,
)
from exo_daemon.settings import CanSettings, ExoConfig, load_exo_config
from exo_protocol.arguments import number, port
from exo_protocol.config_loader import ConfigError, config_file
from exo_protocol.schema import shown_text
from exo_protocol.torque_convention import joint_sign

ZERO_TOLERANCE_RAD = 0.02  # a zeroed encoder reads within this of 0 with the legs still straight


@contextmanager
def motors_bus(cfg: ExoConfig, legs_still: bool = False) -> Iterator[can.BusABC]:
    """The bus of the configured motors (``motors.backend``), closed afterwards; ``legs_still``:
    the wearer holds the legs straight and still (a simulated one stands)."""
    with open_motors(cfg, legs_still=legs_still) as motors:
        yield motors.bus


def bus_line(cfg: ExoConfig, path: Path) -> str:
    """Which motors a command is about to talk to, and from which config file: the first line
    of ``check`` and ``zero``, so a simulated exo is never taken for the real one."""
    b, c = cfg.motors.backend, cfg.can
    if b == "simulated":
        what = "the simulated exo, no hardware (motors.backend: simulated)"
    else:
        where = f"{c.host}:{c.port} ({c.channel})" if c.interface == "socketcand" else c.channel
        what = f"motors.backend: {b}, can.interface: {c.interface} on {where}"
    return f"motors: {what}; config {shown_text(str(path))}"


@dataclass(frozen=True)
class Answer:
    reply: MotorReply | None
    latency_s: float | None  # s from the command to its reply
    strangers: tuple[int, ...]  # ids that replied but are not configured


def ask(bus: can.BusABC, c: CanSettings, motor_id: int, data: bytes, timeout_s: float) -> Answer:
    """Send ``data`` to ``motor_id`` and wait for its reply on the master id."""
    while bus.recv(timeout=0.0) is not None:  # what was waiting belongs to no question of ours
        pass
    known = {c.left_motor_id, c.right_motor_id}
    strangers: set[int] = set()
    t0 = time.monotonic()
    bus.send(can.Message(arbitration_id=motor_id, data=data, is_extended_id=False))
    while (left := timeout_s - (time.monotonic() - t0)) > 0:
        msg = bus.recv(timeout=left)
        if msg is None:
            break
        if msg.is_error_frame or msg.arbitration_id != c.master_id:
            continue
        try:
            reply = unpack_mit_reply(bytes(msg.data), c.limits())
        except FrameDecodeError:
            continue
        if reply.motor_id == motor_id:
            return Answer(reply, time.monotonic() - t0, tuple(sorted(strangers)))
        if reply.motor_id not in known:
            strangers.add(reply.motor_id)
    return Answer(None, None, tuple(sorted(strangers)))


def zero_torque(c: CanSettings) -> bytes:
    """The MIT command that asks nothing: position, velocity, gains and torque all zero."""
    return pack_mit_command(0.0, 0.0, 0.0, 0.0, 0.0, c.limits())


def _motors(c: CanSettings) -> list[tuple[str, int]]:
    return [("left", c.left_motor_id), ("right", c.right_motor_id)]


def _silent(leg: str, mid: int, c: CanSettings, timeout_s: float, strangers: tuple[int, ...]) -> str:
    key = "left_motor_id" if leg == "left" else "right_motor_id"
    text = f"motor {mid} ({leg}): no reply within {1e3 * timeout_s:.0f} ms: check its power, its CAN id (can.{key}) and the bus termination"
    if strangers:
        text += f"; id {', '.join(map(str, strangers))} answered instead: is can.{key} wrong?"
    return text


def cmd_check(cfg: ExoConfig, args: argparse.Namespace, out: Callable[[str], None]) -> int:
    c = cfg.can
    bad = 0
    with motors_bus(cfg) as bus:
        out(f"{'motor':<12} {'position rad':>12} {'velocity rad/s':>14} {'torque Nm':>9} {'temp degC':>9} {'error':<18} {'latency ms':>10}")
        for leg, mid in _motors(c):
            try:
                ask(bus, c, mid, ENTER_MOTOR_MODE, args.timeout)
                a = ask(bus, c, mid, zero_torque(c), args.timeout)
            finally:
                bus.send(can.Message(arbitration_id=mid, data=EXIT_MOTOR_MODE, is_extended_id=False))
            if a.reply is None or a.latency_s is None:
                out(_silent(leg, mid, c, args.timeout, a.strangers))
                bad += 1
                continue
            d = c.directions()[leg]  # the joint's convention (flexion +), as the daemon reads it
            r = replace(a.reply, position=d * a.reply.position, velocity=d * a.reply.velocity, torque=d * a.reply.torque)
            err = ERROR_CODES.get(r.error, f"code {r.error}")
            bad += r.error != 0
            name = f"{mid} ({leg})"
            ms = 1e3 * a.latency_s
            out(f"{name:<12} {r.position:>12.4f} {r.velocity:>14.3f} {r.torque:>9.3f} {r.temperature:>9.0f} {err:<18} {ms:>10.2f}")
        garbled = _malformed(bus, cfg, out)
    out("all motors answered, no errors" if not bad else f"{bad} of 2 motors need attention")
    for line in direction_note(cfg.control.profile_positive):
        out(line)
    return 0 if not bad and not garbled else 1


def direction_note(profile_positive: str) -> list[str]:
    """What the person at bring-up checks by hand: the joint convention (flexion +) of each
    motor's position, and which way a positive profile torque must turn the thigh."""
    joint = "negative" if joint_sign(profile_positive) < 0 else "positive"
    way = "backwards (hip extension)" if joint == "negative" else "forwards (hip flexion)"
    return [
        "direction: move each thigh forwards (hip flexion) by hand and check again: its position must grow;",
        "  if one falls, its motor is mounted mirrored: set can.left_direction or can.right_direction to -1",
        f"  (angles and torques are flexion-positive). control.profile_positive: {profile_positive}: a positive",
        f"  profile torque is sent as {joint} motor torque and must turn the thigh {way}",
    ]


def _malformed(bus: can.BusABC, cfg: ExoConfig, out: Callable[[str], None]) -> int:
    """Say how many malformed frames the interface sent (a socketcand server's garbage), if any."""
    n = int(getattr(bus, "malformed_frames", 0))
    if n:
        c = cfg.can
        where = f"{c.host}:{c.port} ({c.channel})" if c.interface == "socketcand" else c.channel
        out(f"the {c.interface} interface {where} sent {n} malformed frame(s), latest "
            f"{getattr(bus, 'last_malformed', '')!r}: is it a socketcand server, and the link sound?")  # fmt: skip
    return n


def cmd_zero(cfg: ExoConfig, args: argparse.Namespace, out: Callable[[str], None]) -> int:
    c = cfg.can
    if not args.yes:
        out("Hold both legs straight and still (standing, thighs vertical): the present angles become the encoders' zero.")
        try:
            answer = input("Type 'zero' to continue: ").strip()
        except EOFError:
            answer = ""
        if answer != "zero":
            out("not zeroed: nothing was sent")
            return 1
    bad = 0
    with motors_bus(cfg, legs_still=True) as bus:
        for leg, mid in _motors(c):
            try:
                if ask(bus, c, mid, ENTER_MOTOR_MODE, args.timeout).reply is None:
                    out(_silent(leg, mid, c, args.timeout, ()))
                    bad += 1
                    continue
                bus.send(can.Message(arbitration_id=mid, data=SET_ZERO, is_extended_id=False))
                time.sleep(args.settle)  # the motor is silent while it stores the zero
                a = ask(bus, c, mid, zero_torque(c), args.timeout)
            finally:
                bus.send(can.Message(arbitration_id=mid, data=EXIT_MOTOR_MODE, is_extended_id=False))
            if a.reply is None:
                out(f"motor {mid} ({leg}): no reply after the zero: power-cycle it and run `exo motors check`")
                bad += 1
            elif abs(a.reply.position) > ZERO_TOLERANCE_RAD:
                got = a.reply.position
                out(f"motor {mid} ({leg}): reads {got:+.4f} rad after the zero (over {ZERO_TOLERANCE_RAD} rad): was the leg moving?")
                bad += 1
            else:
                out(f"motor {mid} ({leg}): zeroed, reads {a.reply.position:+.4f} rad")
        garbled = _malformed(bus, cfg, out)
    return 0 if not bad and not garbled else 1


def cmd_simulate(cfg: ExoConfig, args: argparse.Namespace, out: Callable[[str], None]) -> int:
    from exo_daemon.simulation.motors_server import serve
    from exo_daemon.simulation.walker import OutdoorRoute, SpeedSchedule, Standing, Treadmill

    stopping: list[str] = []

    def stop_on(signum: int, _frame: object) -> None:
        stopping.append(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, stop_on)
    signal.signal(signal.SIGINT, stop_on)
    schedule: SpeedSchedule = OutdoorRoute(cfg.simulation.route_m) if args.route else Standing() if args.stand else Treadmill(args.speed)
    serve(cfg, schedule, args.host, args.port, lambda: bool(stopping), out)
    out("stopped")
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="exo motors", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", type=Path, default=None, help="config folder or exo.yaml (default $EXO_CONFIG_DIR)")

    chk = sub.add_parser("check", help="each motor: enter motor mode, one zero-torque reply, exit; print what it says")
    common(chk)
    chk.add_argument("--timeout", type=number(gt=0, le=60), default=0.2, help="s to wait for each reply")
    chk.set_defaults(func=cmd_check)
    zero = sub.add_parser("zero", help="make the present angles (legs straight) the encoders' zero, then verify it")
    common(zero)
    zero.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    zero.add_argument("--timeout", type=number(gt=0, le=60), default=0.2, help="s to wait for each reply")
    zero.add_argument("--settle", type=number(ge=0, le=60), default=1.2, help="s to wait after the zero (the motor is silent ~1 s)")
    zero.set_defaults(func=cmd_zero)
    sim = sub.add_parser(
        "simulate", help="simulated motors as a socketcand server, for `exo daemon run` (motors.backend: can, can.interface: socketcand)"
    )
    common(sim)
    sim.add_argument("--host", default="127.0.0.1")
    sim.add_argument("--port", type=port, default=29536, help="TCP port (0: any free one; printed)")
    where = sim.add_mutually_exclusive_group()
    where.add_argument("--speed", type=number(gt=0), default=1.0, help="the simulated wearer's treadmill speed, m/s")
    where.add_argument("--route", action="store_true", help="the outdoor route")
    where.add_argument("--stand", action="store_true", help="the wearer stands still, legs straight")
    sim.set_defaults(func=cmd_simulate)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        path = args.config if args.config is not None else config_file("exo.yaml")
        file = path / "exo.yaml" if path.is_dir() else path
        cfg = load_exo_config(file)
        if args.cmd in ("check", "zero"):
            print(bus_line(cfg, file), flush=True)
        return int(args.func(cfg, args, lambda text: print(text, flush=True)))
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        return 2
    except BusUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except (OSError, can.CanError) as err:  # the port is taken, the connection dropped
        print(f"error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
