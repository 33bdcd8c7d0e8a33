"""An AK80-9 emulator that speaks the real protocol on a python-can bus, driving a hip plant.

Each emulated motor answers every command frame addressed to it with one reply to the
master id (byte 0 = its id), like the firmware: position (16 bit, so quantized), velocity
(with noise), torque, temperature and error code. The motor's output torque follows the
MIT law ``kp (p_des - p) + kd (v_des - v) + t_ff`` through a first-order current-loop lag,
and only in motor mode. The plant is the hip link ``M qddot = u - G(q) - C qdot - tau_int``
with the strap ``tau_int = k (q - q_h) + c (qdot - qdot_h)`` to the walker's thigh, so the
true interaction torque is known and tracking can be measured against it.

Faults on demand: per motor ``drop_replies`` (stop answering), ``error_code`` (reply
with a motor error), ``heat`` (temperature offset); for the whole bus ``bus_stuck``
(frames are swallowed: no motor hears a command or answers). Like the firmware, a
motor that hears no command for ``motor_command_timeout_s`` drops its torque to zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import can
import numpy as np

from exo_daemon.motors.can_ak80 import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    MotorLimits,
    pack_mit_reply,
    unpack_mit_command,
)

if TYPE_CHECKING:
    from exo_daemon.settings import ExoConfig
    from exo_daemon.simulation.outdoor_walk import RouteWalker
    from exo_daemon.simulation.walker import Walker


@dataclass
class EmulatedMotor:
    motor_id: int
    leg: str
    enabled: bool = False
    q: float = 0.0  # rad, link angle
    qd: float = 0.0  # rad/s
    torque: float = 0.0  # Nm, actual output (after the current-loop lag)
    target: float = 0.0  # Nm, commanded
    temperature: float = 25.0  # degC
    zero_offset: float = 0.0
    silent_until: float = -1.0
    drop_replies: bool = False
    error_code: int = 0
    heat: float = 0.0
    tau_int: float = 0.0  # Nm, true interaction torque (simulation truth)
    commands: int = 0
    last_command_time: float = 0.0
    last_command: tuple[float, float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))
    direction: int = 1  # +1: the shaft turns with the hip's flexion; -1: mounted mirrored (can.<leg>_direction)


MAX_PHYSICS_STEP_S = 0.0005  # s: semi-implicit Euler is stable on the strapped link far below 2/113 s


class FrameSender(Protocol):
    """Where the emulator's replies go when it is not on a python-can bus of its own (the
    motors' process end of a socketcand or datagram connection)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None: ...


class MotorEmulator:
    """The two motors on ``bus``: frames in (:meth:`handle`, or :meth:`service` on a python-can
    bus), replies out, the hip plant integrated by :meth:`advance`."""

    def __init__(
        self,
        bus: can.BusABC | FrameSender,
        motor_ids: dict[str, int],
        limits: MotorLimits,
        walker: Walker | RouteWalker,
        exo_cfg: ExoConfig,
        master_id: int = 0,
    ) -> None:
        self.bus = bus
        self.limits = limits
        self.master_id = master_id
        self.walker = walker
        self.cfg = exo_cfg
        way, ambient = exo_cfg.can.directions(), exo_cfg.simulation.ambient_c
        self.motors = {mid: EmulatedMotor(mid, leg, temperature=ambient, direction=way.get(leg, 1)) for leg, mid in motor_ids.items()}
        self.by_leg = {m.leg: m for m in self.motors.values()}
        self.rng = np.random.default_rng([exo_cfg.simulation.seed, 77])
        self.time = 0.0
        self.bus_stuck = False
        for m in self.motors.values():  # start strapped to the thigh, at rest relative to it
            m.q, m.qd = walker.thigh(m.leg)

    # --- CAN side -----------------------------------------------------------------
    def service(self) -> int:
        """Answer every pending frame; return how many were handled."""
        n = 0
        bus = self.bus
        assert isinstance(bus, can.BusABC), "service() reads a python-can bus; the motors' process reads its own end"
        while True:
            msg = bus.recv(timeout=0.0)
            if msg is None:
                return n
            self.handle(msg)
            n += 1

    def handle(self, msg: can.Message) -> None:
        m = self.motors.get(msg.arbitration_id)
        if m is None or msg.is_error_frame or msg.is_remote_frame or self.bus_stuck:
            return
        data = bytes(msg.data)
        if data == ENTER_MOTOR_MODE:
            m.enabled = True
        elif data == EXIT_MOTOR_MODE:
            m.enabled, m.target = False, 0.0
        elif data == SET_ZERO:
            m.zero_offset = m.q
            m.silent_until = self.time + 1.0
            return
        else:
            try:
                m.last_command = unpack_mit_command(data, self.limits)
            except ValueError:
                return
            m.commands += 1
            m.last_command_time = self.time
            p, v, kp, kd, t = m.last_command  # in the shaft's convention; the link's is direction times it
            d = m.direction
            pos = d * (m.q - m.zero_offset)
            m.target = d * (kp * (p - pos) + kd * (v - d * m.qd) + t) if m.enabled else 0.0
        if m.drop_replies or self.time < m.silent_until:
            return
        vel = m.qd + self.cfg.simulation.velocity_noise * float(self.rng.standard_normal())
        d = m.direction
        hot = m.temperature + m.heat
        reply = pack_mit_reply(m.motor_id, d * (m.q - m.zero_offset), d * vel, d * m.torque, hot, m.error_code, self.limits)
        self.bus.send(can.Message(arbitration_id=self.master_id, data=reply, is_extended_id=False))

    # --- physics ------------------------------------------------------------------
    def advance(self, dt: float) -> None:
        """Integrate walker, motors and hip links over ``dt`` (semi-implicit Euler, substeps).

        The strap makes the link stiff (200 Nm/rad on 0.0156 kg m^2: ~113 rad/s), so a step
        is never longer than ``MAX_PHYSICS_STEP_S``: a motors' process that was not scheduled
        for 100 ms integrates those 100 ms in many small steps instead of blowing up.
        """
        sim, dyn = self.cfg.simulation, self.cfg.dynamics
        n = max(sim.physics_substeps, math.ceil(dt / MAX_PHYSICS_STEP_S))
        h = dt / n
        lag = sim.current_lag_s
        kt_n = self.cfg.actuator.torque_constant * self.cfg.actuator.gear_ratio
        for _ in range(n):
            self.walker.advance(h)
            for m in self.motors.values():
                if self.time - m.last_command_time > sim.motor_command_timeout_s:
                    m.target = 0.0  # the firmware's own CAN timeout
                target = m.target if m.enabled else 0.0
                target = max(-self.limits.t_max, min(self.limits.t_max, target))
                m.torque += (target - m.torque) * (1.0 - math.exp(-h / lag)) if lag > 0 else target - m.torque
                qh, qdh = self.walker.thigh(m.leg)
                m.tau_int = sim.strap_stiffness * (m.q - qh) + sim.strap_damping * (m.qd - qdh)
                qdd = (m.torque - dyn.gravity * math.sin(m.q) - dyn.damping * m.qd - m.tau_int) / dyn.inertia
                m.qd += qdd * h
                m.q += m.qd * h
                current = m.torque / kt_n
                power = sim.winding_resistance * current * current
                m.temperature += h * (power - (m.temperature - sim.ambient_c) / sim.thermal_resistance) / sim.thermal_capacity
        self.time += dt
